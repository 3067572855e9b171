"""The control daemon: one supervised run of the control loop over a (re)connecting link.

Owns the run's life cycle (issue 6): connect and enable the motors, anchor the reference to
the robot's odometry, run :class:`control.loop.ControlLoop` until the reference ends, the
duration passes or a stop is requested, then stop the robot, disable the motors, close the
link and write the summary. On a lost link (``LinkLost``: no SIP for ``link.link_timeout_s``,
a pty hangup, a TCP reset) it stops commanding, reconnects with bounded exponential backoff,
and resumes only on a *new* client after a fresh handshake and motor enable, with the
controller reset from fresh state. After ``reconnect.max_failures`` consecutive failed
attempts it gives up (exit code 4).

Not here: the records (``app.runlog``), the setup checks (``app.runchecks``), the stop paths
and the safety hold (``app.link``, on ``arcos.rest``), exit codes (``app.exits``), the
reference's odometry frame (``control.references.Frame``), the stale-pose policy (the loop's
``stale_stop_s``). Everything that touches the outside world is injected (clock, connector,
factories, field log); ``app.run`` builds them from the config.

Time: ``t`` in records is clock seconds since the daemon started; the reference's own time
pauses while the link is down (the robot was stopped, the reference waits), ticks carry it as
``t_ref``.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Literal, overload

import structlog

from powerbot.app import exits, runchecks
from powerbot.app.config import Config
from powerbot.app.errors import AppError
from powerbot.app.exits import EXIT_OK, Outcome
from powerbot.app.fieldlog import FieldLog
from powerbot.app.link import SafetyStop, close, hold, open_robot, sleep_unless
from powerbot.app.runlog import RunLog, dataclass_fields
from powerbot.arcos.client import ArcosClient
from powerbot.arcos.clock import Clock
from powerbot.arcos.codec import Packet
from powerbot.arcos.errors import ConnectError, LinkLost, TransportError
from powerbot.control.latency import DelayIdentifier, LatencyCompensator
from powerbot.control.loop import Controller, ControlLoop, LoopError
from powerbot.control.records import TickRecord
from powerbot.control.references import Frame, FramedReference, Reference, anchor
from powerbot.control.safety import Limits, limits_for
from powerbot.control.supervisor import SafetySupervisor, Trip
from powerbot.control.velocity import SipTimestamps, VelocitySource

log = structlog.get_logger(__name__)

#: errors that mean "the link is not usable", handled by reconnecting
LINK_ERRORS: tuple[type[BaseException], ...] = (LinkLost, ConnectError, TransportError, OSError,
                                                LoopError)


class DaemonError(AppError, RuntimeError):
    """The daemon could not run (e.g. the first connection failed)."""


#: ``Daemon._run_loop``'s "the link was lost" answer (an Outcome no run ends with)
_LINK_LOST = Outcome(exits.EXIT_LINK_FAILED, "link_lost", "link lost")
_SIGNAL = ("signal", "stopped by signal")


@dataclass(slots=True)
class PacketHooks:
    """Callbacks a connector gives the client so every packet lands in the field log."""

    on_rx: Callable[[Packet, float], None]
    on_tx: Callable[[bytes, float, str], None]


class Daemon:
    """One ``powerbot run``.

    Args:
        config: the validated configuration.
        clock: the loop clock.
        connect: ``connect(hooks) -> client``: open, handshake and return a client whose
            ``on_rx``/``on_tx`` are ``hooks``'; raise a ``LINK_ERRORS`` member on failure.
        reference: the reference (world frame; ``initial_pose`` anchors it to odometry).
        make_controller, make_velocity_source: ``make(client)``, called per connection.
        fieldlog: where records go (``None``: nowhere).
        should_stop: polled by the loop; true after the first SIGINT/SIGTERM.
        progress: called with a one-line status now and then (``None``: silent).
        session_extra: extra fields for the ``session`` record (URL, truth log ...).
        version: package version for the ``session`` record.
        com_offset_m: d, for the reference's initial pose of the mass centre.
        loop_options: extra keyword arguments for ``ControlLoop``.
        resume_requested: true once per operator resume (SIGUSR1) under ``safety.policy:
            hold``; reading it consumes the request.
    """

    def __init__(self, config: Config, *, clock: Clock,
                 connect: Callable[[PacketHooks], ArcosClient], reference: Reference,
                 make_controller: Callable[[ArcosClient], Controller],
                 make_velocity_source: Callable[[ArcosClient], VelocitySource],
                 fieldlog: FieldLog | None = None,
                 should_stop: Callable[[], bool] = lambda: False,
                 progress: Callable[[str], None] | None = None,
                 session_extra: Mapping[str, object] | None = None, version: str = "0",
                 com_offset_m: float | None = None,
                 loop_options: Mapping[str, float | bool | None] | None = None,
                 resume_requested: Callable[[], bool] = lambda: False) -> None:
        self.cfg = config
        self.clock = clock
        self._connect = connect
        self.reference = reference
        self.make_controller = make_controller
        self.make_velocity_source = make_velocity_source
        self.fieldlog = fieldlog
        self._stop_requested = should_stop
        self.resume_requested = resume_requested
        self.session_extra = dict(session_extra or {})
        self.version = version
        self.com_offset_m = com_offset_m
        self.loop_options = dict(loop_options or {})
        d, lim = reference.duration_s, config.run.duration_s
        total = lim if not math.isfinite(d) else (min(d, lim) if lim is not None else d)
        self.runlog = RunLog(clock, fieldlog, config.run.settle_s, progress, total)
        self.client: ArcosClient | None = None
        self._held: Trip | None = None
        self._lost_at = 0.0
        self._ref_offset = 0.0
        self._new_loop = True
        self._speed_warned = False
        self._frame: Frame | None = None
        lat = config.controller.latency
        #: the identified delay outlives a reconnection (the robot is the same)
        self._identifier = DelayIdentifier(max_delay_s=lat.max_delay_s)
        self._compensator: LatencyCompensator | None = None
        self.gains: runchecks.GainsOutcome | None = None   # of the last connection

    def should_stop(self) -> bool:
        """A stop was requested (signal), or the field log can no longer be written."""
        return self._stop_requested() or self.runlog.failed

    # ---------------------------------------------------------------- connecting
    def _open(self) -> ArcosClient:
        """``app.link.open_robot``: handshake, motors enabled, a first state."""
        hooks = PacketHooks(self.runlog.on_rx, self.runlog.on_tx)
        return open_robot(lambda: self._connect(hooks), self.clock,
                          self.cfg.link.link_timeout_s, self.should_stop, self._close_client)

    def _close_client(self, client: ArcosClient | None, *, settle: bool = False) -> None:
        """``app.link.close`` (braked to rest first with ``settle``), rejections counted."""
        if client is not None:
            self.runlog.account_rejections(client)
            close(client, self.clock, self.cfg.run.stop_timeout_s, self.runlog.warn,
                  settle=settle)

    def _session_record(self, client: ArcosClient) -> None:
        lat = self.cfg.controller.latency
        self.runlog.session(client, version=self.version, config=self.cfg.to_dict(),
                            frame=self._frame.to_dict() if self._frame else None,
                            extra=self.session_extra, latency={
                                "compensation": lat.compensation,
                                "delay_s_at_start": round(self._identifier.delay_s, 4),
                                "max_delay_s": lat.max_delay_s,
                                "lead_periods": lat.lead_periods})

    def _anchor(self, client: ArcosClient, first: bool) -> Frame:
        """``control.references.anchor``: the reference's initial pose onto the robot's on
        the first connection, the old frame across odometry wraps and resets after."""
        st, params, last = client.state, client.params, self.runlog.last_pose
        assert st is not None  # _open waited for it
        pose = (st.x_m, st.y_m, st.th_rad)
        frame, reset = anchor(self.reference, pose, com_offset_m=self.com_offset_m,
                              frame=None if first else self._frame, last_pose=last,
                              dist_conv_mm=params.dist_conv_mm if params else None)
        if reset:
            self.runlog.warn("odometry_reset", "robot odometry was reset across the "
                             "reconnect; re-anchored the reference on the last known pose",
                             before=list(last or ()), after=list(pose))
        return frame

    # ---------------------------------------------------------------- ticks
    def _on_record(self, rec: TickRecord) -> None:
        if self._new_loop:
            self._new_loop = False
            if self.client is not None:
                self.runlog.warning(runchecks.line_saturated(self.client))
        comp = self._compensator
        extra = (RunLog.compensator_fields(comp.identified_delay_s, comp.horizon_s,
                                           comp.sip_age_s) if comp is not None else None)
        self.runlog.tick(rec, rec.t + self._ref_offset, self.client, extra)

    def _on_stale(self, holding: bool, age: float) -> None:
        self.runlog.stale(holding, age, self.cfg.link.stale_stop_s)

    # ---------------------------------------------------------------- run
    def run(self) -> Outcome:
        """Run to the end; never raises except ``KeyboardInterrupt`` (a second SIGINT),
        after which the robot has been stopped and the summary written."""
        self.runlog.start()
        outcome: Outcome | None = None
        try:
            outcome = self._run()
        except KeyboardInterrupt:
            self.runlog.fault("signal", "interrupted again: robot stopped, motors disabled, "
                           "exiting")
            outcome = Outcome(exits.EXIT_INTERRUPTED, "signal", "interrupted")
            raise
        except Exception as exc:  # noqa: BLE001 - a bug or a controller error: stop the robot, say so
            self.runlog.fault("error", f"run failed: {exc!r}")
            outcome = Outcome(exits.EXIT_ERROR, "error", f"run failed: {exc}")
        finally:
            self._close_client(self.client, settle=True)
            self.client = None
            if self.runlog.failed and outcome is not None and outcome.code == EXIT_OK:
                assert self.fieldlog is not None
                outcome = Outcome(exits.EXIT_LOG, "log_failed",
                                  f"field log {self.fieldlog.path} could not be written "
                                  f"({self.fieldlog.error}): robot stopped, motors disabled, "
                                  "link closed")
            self._finish(outcome or Outcome(exits.EXIT_INTERRUPTED, "signal", "interrupted"))
        return outcome

    def _finish(self, outcome: Outcome) -> None:
        g, ident = self.gains, self._identifier
        self.runlog.summary(outcome, gains={
            "mode": self.cfg.controller.gains, "used": dataclass_fields(g.used) if g else None,
            "check": g.check.to_dict() if g else None}, latency={
            "compensation": self.cfg.controller.latency.compensation,
            "identified_delay_s": round(ident.delay_s, 4), "identified": ident.identified,
            "sips": ident.samples})

    def _sleep_interruptible(self, dt: float) -> None:
        sleep_unless(self.clock, dt, self.should_stop)

    def _run(self) -> Outcome:
        """Connect, run, reconnect after a lost link: every exit path of a run (safety)."""
        rc = self.cfg.reconnect
        first, failures, backoff = True, 0, rc.backoff_initial_s
        lost_at: float | None = None
        while not self.should_stop():
            try:
                self.client = client = self._open()
            except LINK_ERRORS as exc:
                self.client = None
                failures += 1
                out = self._connect_failed(exc, first, failures, lost_at)
                if out is not None:
                    return out
                self.runlog.say(f"link DOWN: retrying in {backoff:.1f} s "
                             f"({failures}/{rc.max_failures})")
                self._sleep_interruptible(backoff)
                backoff = min(backoff * 2.0, rc.backoff_max_s)
                continue
            self.runlog.link_up = True
            self.runlog.new_client(client)
            if self.should_stop():
                break
            self._connected(client, first, lost_at)
            first, failures, backoff, lost_at = False, 0, rc.backoff_initial_s, None
            outcome = self._serve(client)
            if outcome is not None:
                return outcome
            self.runlog.link_up = False
            self._close_client(client)
            self.client = None
            self._sleep_interruptible(backoff)
            backoff = min(backoff * 2.0, rc.backoff_max_s)
            lost_at = self._lost_at
        return Outcome(EXIT_OK, *_SIGNAL)

    def _connect_failed(self, exc: BaseException, first: bool, failures: int,
                        lost_at: float | None) -> Outcome | None:
        """A (re)connection attempt failed: the run's outcome when it ends the run."""
        rc = self.cfg.reconnect
        if first:
            self.runlog.fault("connect_failed", f"could not connect: {exc}")
            return Outcome(exits.EXIT_CONNECT, "connect_failed", f"could not connect: {exc}")
        self.runlog.fault("reconnect_failed", f"reconnect attempt {failures}/{rc.max_failures} "
                       f"failed: {exc}", attempt=failures)
        if failures < rc.max_failures:
            return None
        if lost_at is not None:
            self.runlog.time_without_link_s += self.clock.now() - lost_at
        msg = (f"link lost and {failures} reconnect attempt(s) failed "
               f"(reconnect.max_failures = {rc.max_failures}); last error: {exc}")
        self.runlog.fault("link_failed", msg)
        return Outcome(exits.EXIT_LINK_FAILED, "link_failed", msg)

    def _connected(self, client: ArcosClient, first: bool, lost_at: float | None) -> None:
        """A new connection is up: anchor the reference; the session record on the first,
        the ``reconnected`` warning on the others."""
        self._frame = self._anchor(client, first)
        if first:
            self._session_record(client)
            self.runlog.warning(runchecks.model_mismatch(client.identity))
            return
        assert lost_at is not None
        down = self.clock.now() - lost_at
        self.runlog.time_without_link_s += down
        self.runlog.reconnects += 1
        self.runlog.warn("reconnected", f"link back after {down:.2f} s: fresh handshake, motors "
                      "enabled, controller reset", down_s=round(down, 6),
                      reconnects=self.runlog.reconnects, identity=dataclass_fields(client.identity))

    def _serve(self, client: ArcosClient) -> Outcome | None:
        """Run the loop on this connection (again after a held safety trip); None when the
        link was lost."""
        while True:
            if self._held is not None:
                try:
                    resumed = self._hold(client, self._held)
                except SafetyStop as stop:
                    return self._safety_outcome(stop.trip, hold=False)
                except LINK_ERRORS as exc:
                    self._lost_at = self.clock.now()
                    self.runlog.link_up = False
                    self.runlog.fault("link_lost", f"link lost while held: {exc}; "
                                   "reconnecting (the hold goes on)", error=repr(exc))
                    return None
                if not resumed:
                    return Outcome(EXIT_OK, "signal", "stopped by signal while held")
                self._held = None
            outcome = self._run_loop(client)
            if outcome is _LINK_LOST:
                return None
            if outcome is not None:
                return outcome

    def _make_loop(self, client: ArcosClient, ref: FramedReference) -> ControlLoop:
        cfg = self.cfg
        inner = self.make_controller(client)
        lat = cfg.controller.latency
        r, b = runchecks.controller_geometry(inner)
        comp = self._compensator = LatencyCompensator(
            inner, client, self.clock, ref, Limits(), period_s=cfg.run.period_s,
            mode=lat.compensation, fixed_delay_s=lat.delay_s, lead_periods=lat.lead_periods,
            max_delay_s=lat.max_delay_s, min_delay_s=lat.min_delay_s, wheel_radius_m=r,
            half_track_m=b, on_delay=self._on_delay, identifier=self._identifier)
        dv = client.config.low_battery_dv if client.config is not None else None
        supervisor = SafetySupervisor(cfg.safety, low_battery_v=dv / 10.0 if dv else None,
                                      stale_s=cfg.link.stale_stop_s,
                                      on_warning=self._on_safety_warning)
        loop = ControlLoop(self.clock, client, comp, ref, self.make_velocity_source(client),
                           period_s=cfg.run.period_s, on_record=self._on_record,
                           limits=limits_for(cfg.limits, client.limits),
                           convergence_s=cfg.run.settle_s,
                           first_state_timeout_s=cfg.link.link_timeout_s,
                           supervisor=supervisor, stale_stop_s=cfg.link.stale_stop_s,
                           on_stale=self._on_stale,
                           **self.loop_options)  # type: ignore[arg-type]  # ControlLoop's options
        comp.set_limits(loop.limits)
        comp.timestamps = SipTimestamps(loop.sip_cycle_s)
        delay = lat.delay_s if lat.compensation == "fixed" else 0.0
        self.gains = runchecks.gains_check(inner, ref, loop.limits, period_s=loop.period_s,
                                           delay_s=delay, mode=cfg.controller.gains)
        self.runlog.warning(self.gains.warning if self.gains else None)
        if not self._speed_warned:  # once per run
            w = runchecks.reference_too_fast(ref, loop.limits)
            self._speed_warned = w is not None
            self.runlog.warning(w)
        return loop

    def _run_loop(self, client: ArcosClient) -> Outcome | None:
        """One ``ControlLoop`` run on ``client``. Returns the outcome, ``None`` when a safety
        trip under ``policy: hold`` put the run on hold (``self._held``), or ``_LINK_LOST``."""
        cfg = self.cfg
        ref = FramedReference(self.reference, self._frame or Frame(), self._ref_offset)
        duration = None
        if cfg.run.duration_s is not None:
            duration = cfg.run.duration_s - self._ref_offset
            if duration <= 1e-9:
                return Outcome(EXIT_OK, "duration", "duration reached")
        loop = self._make_loop(client, ref)
        self._new_loop = True
        self.runlog.last_tick = None
        try:
            summary = loop.run(duration_s=duration, should_stop=self.should_stop)
        except LINK_ERRORS as exc:
            self._account_loop(loop)
            self._lost_at = self.clock.now()
            self.runlog.link_up = False
            self._advance_reference()
            self.runlog.fault("link_lost", f"link lost: {exc}; stopped commanding, reconnecting",
                           error=repr(exc))
            self.runlog.say(f"link LOST at t_ref {self.runlog.t_ref:.1f} s: reconnecting")
            return _LINK_LOST
        except BaseException:
            self._account_loop(loop)
            raise
        self._account_loop(loop)
        return self._loop_outcome(summary.reason, loop.trip)

    def _loop_outcome(self, reason: str, trip: Trip | None) -> Outcome | None:
        ends = {"reference_end": ("completed", "reference completed"),
                "duration": ("duration", "duration reached"), "should_stop": _SIGNAL}
        if reason in ends:
            return Outcome(EXIT_OK, *ends[reason])
        if reason == "safety" and trip is not None:
            self._advance_reference()
            return self._safety_outcome(trip, hold=trip.holdable
                                        and self.cfg.safety.policy == "hold")
        if reason == "fault":
            self.runlog.fault("command_fault", "the controller produced a non-finite command; "
                           "robot stopped")
            return Outcome(exits.EXIT_ERROR, "error", "non-finite command")
        return Outcome(exits.EXIT_ERROR, "error", f"loop ended: {reason}")

    @overload
    def _safety_outcome(self, trip: Trip, *, hold: Literal[False]) -> Outcome: ...
    @overload
    def _safety_outcome(self, trip: Trip, *, hold: bool) -> Outcome | None: ...

    def _safety_outcome(self, trip: Trip, *, hold: bool) -> Outcome | None:
        """Record a trip as a ``fault``; ``None`` (and ``self._held``) to hold, else the
        safety stop's outcome (the robot is braked to rest and closed on the way out)."""
        self.runlog.fault(trip.kind, trip.message, action="hold" if hold else "stop",
                       policy=self.cfg.safety.policy, **trip.bits)
        self.runlog.say(f"SAFETY {trip.kind}: {trip.message}")
        if hold:
            self._held = trip
            return None
        return Outcome(exits.EXIT_SAFETY, "safety", f"safety stop ({trip.kind}): {trip.message}")

    def _advance_reference(self) -> None:
        """The reference waits while the robot is stopped (link down, safety hold)."""
        if self.runlog.last_tick is not None:
            self._ref_offset = self.runlog.t_ref + self.cfg.run.period_s

    def _on_safety_warning(self, kind: str, message: str,
                           fields: dict[str, float | int | bool]) -> None:
        self.runlog.warn(kind, message, **fields)

    def _on_delay(self, delay_s: float) -> None:
        # the field log carries it in every tick (delay_s) and in the summary (latency)
        log.debug("latency_identified", delay_s=round(delay_s, 4), t=self.runlog.t())

    def _hold(self, client: ArcosClient, trip: Trip) -> bool:
        """``app.link.hold``: braked, motors off at rest, resumed on the operator's word."""
        return hold(client, trip, safety=self.cfg.safety, clock=self.clock,
                    stop_timeout_s=self.cfg.run.stop_timeout_s,
                    motors_timeout_s=self.cfg.link.link_timeout_s, warn=self.runlog.warn,
                    should_stop=self.should_stop, resume_requested=self.resume_requested)

    def _account_loop(self, loop: ControlLoop) -> None:
        self.runlog.account_loop(loop.summary, self.client)
