"""The control daemon: one supervised run of the control loop over a (re)connecting link.

Owns the run's life cycle (issue 6): connect and enable the motors, anchor the reference to
the robot's odometry, run :class:`control.loop.ControlLoop` until the reference ends, the
duration passes or a stop is requested, then stop the robot, disable the motors and close the
link, and write the summary. On a lost link (``LinkLost``: no SIP for ``link.link_timeout_s``,
a pty hangup, a TCP reset) it stops commanding, logs the loss, reconnects with bounded
exponential backoff, and resumes only on a *new* client after a fresh handshake and motor
enable, with the controller reset from fresh state, so no stale command is ever in flight.
After ``reconnect.max_failures`` consecutive failed attempts it gives up (exit code 4).

What it does not own: the records it writes (``app.runlog``), the setup checks
(``app.runchecks``), exit codes (``app.exits``), the reference's odometry frame
(``control.references.Frame``), the stale-pose policy (the loop's ``stale_stop_s``) and
braking to rest (``arcos.rest``).

Everything that touches the outside world is injected: the clock, a ``connect`` callable
returning a connected client, the controller and velocity-source factories, the field log.
``app.run`` builds them from the config (a URL, a child ``powerbot sim`` on a pty, or the
in-process lockstep simulator).

Time: ``t`` in records is clock seconds since the daemon started; the reference's own time
pauses while the link is down (the robot was stopped, the reference waits for it), and ticks
carry it as ``t_ref``.
"""

from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import TYPE_CHECKING, Literal, overload

import structlog

from powerbot.app import runchecks
from powerbot.app.config import Config
from powerbot.app.errors import AppError
from powerbot.app.exits import (
    EXIT_CONNECT,
    EXIT_ERROR,
    EXIT_INTERRUPTED,
    EXIT_LINK_FAILED,
    EXIT_LOG,
    EXIT_OK,
    EXIT_SAFETY,
    Outcome,
)
from powerbot.app.fieldlog import FieldLog
from powerbot.app.runlog import RunLog
from powerbot.arcos.client import ArcosClient
from powerbot.arcos.clock import Clock
from powerbot.arcos.codec import Packet
from powerbot.arcos.errors import ConnectError, LinkLost, TransportError
from powerbot.arcos.rest import at_rest, brake_to_rest
from powerbot.control.latency import DelayIdentifier, LatencyCompensator
from powerbot.control.loop import Controller, ControlLoop, LoopError
from powerbot.control.records import TickRecord
from powerbot.control.references import (
    Frame,
    FramedReference,
    Reference,
    initial_axle_pose,
    reanchor,
)
from powerbot.control.safety import Limits, limits_for
from powerbot.control.supervisor import SafetySupervisor, Trip, state_bits
from powerbot.control.velocity import SipTimestamps, VelocitySource

if TYPE_CHECKING:
    from _typeshed import DataclassInstance

log = structlog.get_logger(__name__)

#: errors that mean "the link is not usable", handled by reconnecting
LINK_ERRORS: tuple[type[BaseException], ...] = (LinkLost, ConnectError, TransportError, OSError,
                                                LoopError)


class DaemonError(AppError, RuntimeError):
    """The daemon could not run (e.g. the first connection failed)."""


class _SafetyStop(AppError):
    """A held run met a condition that always stops (e-stop, motors off)."""

    def __init__(self, trip: Trip) -> None:
        super().__init__(trip.message)
        self.trip = trip


#: ``Daemon._run_loop``'s "the link was lost" answer (an Outcome no run ends with)
_LINK_LOST = Outcome(EXIT_LINK_FAILED, "link_lost", "link lost")
_SIGNAL = ("signal", "stopped by signal")


@dataclass(slots=True)
class PacketHooks:
    """Callbacks a connector gives the client so every packet lands in the field log."""

    on_rx: Callable[[Packet, float], None]
    on_tx: Callable[[bytes, float, str], None]


def _fields(obj: DataclassInstance | None) -> dict[str, object] | None:
    """A dataclass's fields, one level deep (``None`` stays ``None``)."""
    if obj is None:
        return None
    return {f.name: getattr(obj, f.name) for f in dataclasses.fields(obj)}


class Daemon:
    """One ``powerbot run``.

    Args:
        config: the validated configuration.
        clock: the loop clock (``now``, ``sleep_until``, ``sleep``).
        connect: ``connect(hooks) -> client``: open, handshake and return a client whose
            ``on_rx``/``on_tx`` call ``hooks``; raise a ``LINK_ERRORS`` member on failure.
            The daemon enables the motors itself.
        reference: the reference (world frame; ``initial_pose`` anchors it to odometry).
        make_controller: ``make_controller(client) -> controller`` (called per connection).
        make_velocity_source: ``make_velocity_source(client) -> source`` (per connection).
        fieldlog: where records go (``None``: nowhere).
        should_stop: polled by the loop; true after the first SIGINT/SIGTERM.
        progress: called with a one-line status now and then (``None``: silent).
        session_extra: extra fields for the ``session`` record (URL, truth log ...).
        version: package version for the ``session`` record.
        com_offset_m: d, for the reference's initial pose of the mass centre.
        loop_options: extra keyword arguments for ``ControlLoop``.
        resume_requested: true once per operator resume (SIGUSR1), for ``safety.policy:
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
        self.runlog = RunLog(clock, fieldlog, config.run.settle_s, progress, self._progress_line)
        self.client: ArcosClient | None = None
        self.reconnects = 0
        self.overruns = 0
        self.clamps = 0
        self.time_without_link_s = 0.0
        self._held: Trip | None = None
        self._lost_at = 0.0
        self._ref_offset = 0.0
        self._new_loop = True
        self._speed_warned = False
        self._link_up = False
        self._frame: Frame | None = None
        self._wall0, self._cpu0 = time.time(), time.process_time()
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
        """Connect (handshake), enable the motors, wait for the first state."""
        client = self._connect(PacketHooks(self.runlog.on_rx, self.runlog.on_tx))
        try:
            client.enable_motors(True)
            deadline = self.clock.now() + self.cfg.link.link_timeout_s
            while client.state is None:
                if self.should_stop():
                    break
                if self.clock.now() >= deadline:
                    raise LinkLost(f"no SIP within {self.cfg.link.link_timeout_s} s after "
                                   "motor enable", expected="a SIP", found="nothing")
                client.poll(min(0.05, max(0.0, deadline - self.clock.now())))
        except BaseException:
            self._close_client(client)
            raise
        return client

    def _close_client(self, client: ArcosClient | None, *, settle: bool = False) -> None:
        """Close a client (stop, ENABLE 0, CLOSE). With ``settle``, first stop the robot and
        wait (up to ``run.stop_timeout_s``) until its SIPs show it standing still: motors
        disabled while moving would let it coast instead of braking."""
        if client is None:
            return
        self.runlog.account_rejections(client)
        if settle:
            try:
                self._bring_to_rest(client)
            except Exception as exc:  # noqa: BLE001 - the link may be gone; close anyway
                log.info("stop_wait_failed", error=repr(exc))
        try:
            client.close()
        except Exception as exc:  # noqa: BLE001 - link may be gone already; closing is best effort
            log.info("close_failed", error=repr(exc))

    def _bring_to_rest(self, client: ArcosClient) -> None:
        """``arcos.rest.brake_to_rest`` within ``run.stop_timeout_s``; a further interrupt
        does not cut it short (a second SIGINT must still stop the robot)."""
        timeout = self.cfg.run.stop_timeout_s

        def interrupted() -> None:
            self.runlog.warn("signal", "interrupted while braking: still braking (at most "
                          f"run.stop_timeout_s = {timeout} s)")
        if not brake_to_rest(client, self.clock, timeout, on_interrupt=interrupted):
            st = client.state
            self.runlog.warn("stop_timeout", f"robot still moving {timeout} s after the stop "
                          "command; disabling the motors anyway",
                          v=st.v_m_s if st else None, w=st.w_rad_s if st else None)

    def _session_record(self, client: ArcosClient) -> None:
        if self.fieldlog is None:
            return
        extra = dict(self.session_extra)
        t0 = extra.pop("truth_t0_clock", None)
        if isinstance(t0, (int, float)):  # log time at which the truth log's t_s is 0
            extra["truth_t0_s"] = round(t0 - self.runlog.t_start, 6)
        lat = self.cfg.controller.latency
        extra["latency"] = {"compensation": lat.compensation,
                            "delay_s_at_start": round(self._identifier.delay_s, 4),
                            "max_delay_s": lat.max_delay_s, "lead_periods": lat.lead_periods}
        self.fieldlog.session(version=self.version, config=self.cfg.to_dict(),
                              identity=_fields(client.identity),
                              robot_config=_fields(client.config),
                              params=_fields(client.params),
                              frame=self._frame.to_dict() if self._frame else None, **extra)

    def _anchor(self, client: ArcosClient, first: bool) -> Frame:
        """World→odometry transform: on the first connection the reference's initial pose
        onto the robot's; on a reconnect the old one, across odometry wraps and resets
        (``control.references.reanchor``)."""
        st = client.state
        assert st is not None  # _open waited for it
        pose = (st.x_m, st.y_m, st.th_rad)
        if first or self._frame is None:
            world = initial_axle_pose(self.reference, self.com_offset_m)
            return Frame() if world is None else Frame.anchoring(world, pose)
        last = self.runlog.last_pose
        params = client.params
        frame, reset = reanchor(self._frame, last, pose,
                                params.dist_conv_mm if params is not None else None)
        if reset:
            assert last is not None
            self.runlog.warn("odometry_reset", "robot odometry was reset across the reconnect; "
                          "re-anchored the reference on the last known pose",
                          before=list(last), after=list(pose))
        return frame

    # ---------------------------------------------------------------- ticks
    def _on_record(self, rec: TickRecord) -> None:
        if self._new_loop:
            self._new_loop = False
            w = runchecks.line_saturated(self.client) if self.client is not None else None
            if w is not None:
                self.runlog.warn(w[0], w[1], **w[2])
        comp = self._compensator
        extra = (RunLog.compensator_fields(comp.identified_delay_s, comp.horizon_s,
                                           comp.sip_age_s) if comp is not None else None)
        self.runlog.tick(rec, rec.t + self._ref_offset, self.client, extra)

    def _on_stale(self, holding: bool, age: float) -> None:
        if holding:
            self.runlog.warn("stale_state", f"newest SIP is {age:.2f} s old (link.stale_stop_s = "
                          f"{self.cfg.link.stale_stop_s}): commanding zero until SIPs return",
                          age_s=round(age, 6))
        else:
            self.runlog.warn("fresh_state", "SIPs are back: controller reset from fresh state")

    def _progress_line(self, t: float) -> str:
        d, lim = self.reference.duration_s, self.cfg.run.duration_s
        total = lim if not math.isfinite(d) else (min(d, lim) if lim is not None else d)
        tot = f"/{total:.1f}" if total is not None else ""
        e = f"{self.runlog.last_e:.3f} m" if self.runlog.last_e is not None else "—"
        return (f"t {self.runlog.t_ref:6.1f}{tot} s  e_track {e}  link "
                f"{'up' if self._link_up else 'DOWN'}  reconnects {self.reconnects}")

    # ---------------------------------------------------------------- run
    def run(self) -> Outcome:
        """Run to the end; never raises except ``KeyboardInterrupt`` (a second SIGINT),
        after which the robot has been stopped and the summary written."""
        self.runlog.start()
        self._wall0, self._cpu0 = time.time(), time.process_time()
        outcome: Outcome | None = None
        try:
            outcome = self._run()
        except KeyboardInterrupt:
            self.runlog.fault("signal", "interrupted again: robot stopped, motors disabled, "
                           "exiting")
            outcome = Outcome(EXIT_INTERRUPTED, "signal", "interrupted")
            raise
        except Exception as exc:  # noqa: BLE001 - a bug or a controller error: stop the robot, say so
            self.runlog.fault("error", f"run failed: {exc!r}")
            outcome = Outcome(EXIT_ERROR, "error", f"run failed: {exc}")
        finally:
            self._close_client(self.client, settle=True)
            self.client = None
            if self.runlog.failed and outcome is not None and outcome.code == EXIT_OK:
                assert self.fieldlog is not None
                outcome = Outcome(EXIT_LOG, "log_failed",
                                  f"field log {self.fieldlog.path} could not be written "
                                  f"({self.fieldlog.error}): robot stopped, motors disabled, "
                                  "link closed")
            self._finish(outcome or Outcome(EXIT_INTERRUPTED, "signal", "interrupted"))
        return outcome

    def _finish(self, outcome: Outcome) -> None:
        st, g, ident = self.runlog.stats, self.gains, self._identifier
        outcome.summary = {
            "exit": outcome.exit, "ticks": st.ticks, "overruns": self.overruns,
            "clamps": self.clamps, "reconnects": self.reconnects,
            "time_without_link_s": round(self.time_without_link_s, 6),
            "rmse_track": st.rmse_track, "max_track": st.max_track, "settle_s": st.settle_s,
            "window_ticks": st.window_ticks, "rx_rejected": dict(self.runlog.rx_rejected),
            "duration_s": round(self.clock.now() - self.runlog.t_start, 6),
            "t_ref_end": round(self.runlog.t_ref, 6),
            "wall_s": round(time.time() - self._wall0, 6),
            "cpu_s": round(time.process_time() - self._cpu0, 6),
            "message": outcome.message,
            "gains": {"mode": self.cfg.controller.gains,
                      "used": _fields(g.used) if g else None,
                      "check": g.check.to_dict() if g else None},
            "latency": {"compensation": self.cfg.controller.latency.compensation,
                        "identified_delay_s": round(ident.delay_s, 4),
                        "identified": ident.identified, "sips": ident.samples},
        }
        if self.fieldlog is not None:
            self.fieldlog.summary(**outcome.summary)

    def _sleep_interruptible(self, dt: float) -> None:
        end = self.clock.now() + dt
        while not self.should_stop():
            remaining = end - self.clock.now()
            if remaining <= 0:
                return
            self.clock.sleep(min(remaining, 0.05))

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
            self._link_up = True
            self.runlog.new_client(client)
            if self.should_stop():
                break
            self._connected(client, first, lost_at)
            first, failures, backoff, lost_at = False, 0, rc.backoff_initial_s, None
            outcome = self._serve(client)
            if outcome is not None:
                return outcome
            self._link_up = False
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
            return Outcome(EXIT_CONNECT, "connect_failed", f"could not connect: {exc}")
        self.runlog.fault("reconnect_failed", f"reconnect attempt {failures}/{rc.max_failures} "
                       f"failed: {exc}", attempt=failures)
        if failures < rc.max_failures:
            return None
        if lost_at is not None:
            self.time_without_link_s += self.clock.now() - lost_at
        msg = (f"link lost and {failures} reconnect attempt(s) failed "
               f"(reconnect.max_failures = {rc.max_failures}); last error: {exc}")
        self.runlog.fault("link_failed", msg)
        return Outcome(EXIT_LINK_FAILED, "link_failed", msg)

    def _connected(self, client: ArcosClient, first: bool, lost_at: float | None) -> None:
        """A new connection is up: anchor the reference; the session record on the first,
        the ``reconnected`` warning on the others."""
        self._frame = self._anchor(client, first)
        if first:
            self._session_record(client)
            w = runchecks.model_mismatch(client.identity)
            if w is not None:
                self.runlog.warn(w[0], w[1], **w[2])
            return
        assert lost_at is not None
        down = self.clock.now() - lost_at
        self.time_without_link_s += down
        self.reconnects += 1
        self.runlog.warn("reconnected", f"link back after {down:.2f} s: fresh handshake, motors "
                      "enabled, controller reset", down_s=round(down, 6),
                      reconnects=self.reconnects, identity=_fields(client.identity))

    def _serve(self, client: ArcosClient) -> Outcome | None:
        """Run the loop on this connection (again after a held safety trip); None when the
        link was lost."""
        while True:
            if self._held is not None:
                try:
                    resumed = self._hold(client, self._held)
                except _SafetyStop as stop:
                    return self._safety_outcome(stop.trip, hold=False)
                except LINK_ERRORS as exc:
                    self._lost_at = self.clock.now()
                    self._link_up = False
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
        for w in (self.gains.warning if self.gains else None,
                  None if self._speed_warned else runchecks.reference_too_fast(ref,
                                                                               loop.limits)):
            if w is not None:
                self._speed_warned |= w[0] == "reference_too_fast"
                self.runlog.warn(w[0], w[1], **w[2])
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
            self._link_up = False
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
            return Outcome(EXIT_ERROR, "error", "non-finite command")
        return Outcome(EXIT_ERROR, "error", f"loop ended: {reason}")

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
        return Outcome(EXIT_SAFETY, "safety", f"safety stop ({trip.kind}): {trip.message}")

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
        """Brake the robot to rest, then disable its motors (at rest only: a robot held
        against a wall may be pushed clear by hand, and a wheel controller wound up against
        a stall cannot lurch when the stall clears). Wait until the trip's condition is
        clear *and* the operator asks to resume, then ENABLE 1 again; True to resume, False
        when a stop was requested. The link's errors propagate (the daemon reconnects and
        holds again on the new connection)."""
        cfg = self.cfg
        self.runlog.warn("safety_hold", f"holding after {trip.kind}: robot braked, motors off "
                      "at rest; resume with SIGUSR1 once the contact is clear", trip=trip.kind)
        self._bring_to_rest(client)
        self.resume_requested()  # a resume sent before the hold began does not count
        motors_off = False
        while not self.should_stop():
            st = client.state
            if not motors_off:
                client.stop()
                if st is not None and at_rest(st):
                    client.enable_motors(False)
                    motors_off = True
            client.poll(0.1)
            st = client.state
            if st is None:
                continue
            if st.estop:  # the robot's e-stop while held: the run ends, nothing re-enables
                raise _SafetyStop(Trip("estop", "the robot's e-stop was pressed while held: "
                                       "run stopped; the motors are not re-enabled",
                                       False, state_bits(st)))
            if not self.resume_requested():
                continue
            clear = not ((cfg.safety.bumpers and (st.bumpers_front or st.bumpers_rear))
                         or (cfg.safety.stalls and (st.stall_left or st.stall_right)))
            if clear and motors_off:
                client.enable_motors(True)
                self._wait_motors_on(client)
                self.runlog.warn("safety_resume", f"operator resumed after {trip.kind}: motors "
                              "enabled, controller reset from fresh state", trip=trip.kind)
                return True
            self.runlog.warn("resume_refused", f"resume refused: {trip.kind} still present"
                          if not clear else "resume refused: robot not at rest yet",
                          trip=trip.kind, **state_bits(st))
        return False

    def _wait_motors_on(self, client: ArcosClient) -> None:
        """Poll until a SIP shows the motors enabled (at most ``link.link_timeout_s``)."""
        deadline = self.clock.now() + self.cfg.link.link_timeout_s
        while self.clock.now() < deadline:
            client.poll(0.05)
            st = client.state
            if st is not None and st.motors_enabled:
                return

    def _account_loop(self, loop: ControlLoop) -> None:
        s = loop.summary
        if s is not None:
            self.overruns += s.overruns
            self.clamps += s.clamps_total
        if self.client is not None:
            self.clamps += sum(self.client.stats.clamps.values())
