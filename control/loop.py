"""The fixed-rate control loop: one tick per period, on absolute deadlines, robot stopped on exit.

Owns scheduling, the order of work inside a tick, timing statistics and the stop-first exit.
It does not own the controller, the reference, the estimator or the link: they are injected
(``docs/interfaces.md``, "control.loop.ControlLoop").

Scheduling (issue 4, "The fixed-rate loop"; project style rules):

- Tick ``k`` is due at ``t_k = t0 + k*T``. Between ticks the loop *waits by polling the
  client* (``client.poll(t_k - now)``), so received bytes are decoded while it waits; the
  client is single-threaded and the lockstep transport advances virtual time inside that poll.
- ``t0`` is aligned to the receipt of a SIP (plus ``sip_phase_s``) when ``align_to_sip`` is
  on, so with ``T`` = the SIP cycle each tick uses a SIP that is only ``sip_phase_s`` old.
- If at ``t_k`` no SIP newer than the last tick's has arrived and one is due (the newest is at
  least 0.9 SIP cycles old), the loop waits up to ``sip_wait_s`` more for it, like ARIA's
  SIP-chained cycle (arcos-protocol.md §8). Otherwise it runs with the state it has (a
  *stale* tick, counted).
- A tick that ends after the next deadline is an *overrun* (counted and logged); every slot
  whose deadline passed while it ran is *skipped* (counted), and the loop resumes on the grid
  at the first deadline still ahead. Ticks are never run back to back to catch up.

A tick, in order: (1) take the latest state (``client.state``); (2) update the velocity
estimate; (3) sample the reference and compute the control; (4) clamp it with the
``SafetyGate`` and send it (``client.set_velocity``); (5) hand one ``TickRecord`` to
``on_record``.

State age and extrapolation: each tick records the age of the SIP it used
(``now - state.t_s``). With ``extrapolate_after_s`` set, a state older than that has its pose
moved forward to the tick's time along an arc with the SIP's measured ``(v, w)`` (off by
default: with an aligned grid the age is ``sip_phase_s``). The velocity source always sees the
SIP as received.

Exit: the loop ends at the reference's end, after ``duration_s``, when ``should_stop()`` is
true, on a non-finite command (fault), or on any exception (``LinkLost`` included). On every
path it first calls ``client.stop()`` (errors from that are logged, not raised over the
original exception), then records a ``LoopSummary``; exceptions are re-raised after that and
the summary is still available as ``loop.summary``. Disabling the motors and closing the link
belong to the client's context manager / the daemon.

Imports: ``arcos.errors``, ``control`` siblings, stdlib, structlog.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import TYPE_CHECKING, Protocol

import structlog

from powerbot.arcos.angles import wrap_angle
from powerbot.arcos.clock import Clock
from powerbot.arcos.constants import DEFAULT_SIP_CYCLE_S
from powerbot.arcos.errors import LinkLost
from powerbot.control.errors import ControlError
from powerbot.control.records import LoopSummary, TickRecord
from powerbot.control.safety import CLAMP_KINDS, Limits, ReportsClamps, SafetyGate
from powerbot.control.streamstats import RunningMoments, StreamingQuantiles
from powerbot.control.supervisor import SafetySupervisor, Trip

if TYPE_CHECKING:
    from powerbot.arcos.packets import ConfigPacket
    from powerbot.arcos.units import RobotState
    from powerbot.control.references import RefSample
    from powerbot.control.velocity import VelocitySource

__all__ = ["ControlLoop", "Controller", "LoopError", "Reference", "RobotLink",
           "extrapolate_pose", "sip_cycle_from_config"]

Pose = tuple[float, float, float]


class RobotLink(Protocol):
    """The robot the loop drives: ``ArcosClient`` over any transport (a device, a pty, TCP, or
    the lockstep simulator's in-memory link) satisfies it."""

    @property
    def state(self) -> RobotState | None: ...
    @property
    def config(self) -> ConfigPacket | None: ...
    @property
    def limits(self) -> Limits | None: ...
    def poll(self, timeout_s: float = 0.0) -> list[RobotState]:
        """Read what arrived within ``timeout_s``; the states decoded, oldest first."""
    def set_velocity(self, v_m_s: float, w_rad_s: float) -> None: ...
    def set_velocity_limits(self, v_max_m_s: float | None = None,
                            w_max_rad_s: float | None = None) -> None: ...
    def set_accel_limits(self, accel_m_s2: float | None = None,
                         decel_m_s2: float | None = None,
                         rot_accel_rad_s2: float | None = None,
                         rot_decel_rad_s2: float | None = None) -> None: ...
    def stop(self) -> None: ...


class Controller(Protocol):
    """A tracking controller: the linearizing (seed 000) and Kanayama (seed 001) ones."""

    def reset(self, t_s: float, pose: Pose, wheel_rates: tuple[float, float]) -> None: ...
    def update(self, t_s: float, dt_s: float, pose: Pose, wheel_rates: tuple[float, float],
               ref: RefSample) -> tuple[float, float]:
        """The command ``(v, w)`` in m/s and rad/s for this tick."""
        ...
    def controlled_point(self, pose: Pose) -> tuple[float, float]:
        """The point whose tracking error the records report (the look-ahead point)."""
        ...


class Reference(Protocol):
    """A reference trajectory: ``control.references`` and the daemon's framed wrapper."""

    @property
    def duration_s(self) -> float | None: ...
    def sample(self, t: float) -> RefSample: ...

log = structlog.get_logger(__name__)

#: most states kept between two ticks for the velocity source (a longer stall: the newest)
_BACKLOG = 16


class LoopError(ControlError, RuntimeError):
    """The loop could not run: bad arguments, or no state from the robot to start from."""


def sip_cycle_from_config(config: ConfigPacket | None) -> float | None:
    """The SIP cycle in seconds from a CONFIG packet (field ``SipCycle``, ms), or None."""
    if config is None or not config.sip_cycle_ms or config.sip_cycle_ms <= 0:
        return None
    return config.sip_cycle_ms * 1e-3


def extrapolate_pose(x: float, y: float, th: float, v: float, w: float, dt: float
                     ) -> tuple[float, float, float]:
    """Pose after ``dt`` s at constant forward speed ``v`` and yaw rate ``w`` (exact arc).

    Same arc update as model.md §4.4; the straight-line limit for small ``w*dt``.
    """
    dth = w * dt
    if abs(dth) < 1e-9:
        return (x + v * dt * math.cos(th), y + v * dt * math.sin(th), th)
    radius = v / w
    return (x + radius * (math.sin(th + dth) - math.sin(th)),
            y - radius * (math.cos(th + dth) - math.cos(th)),
            wrap_angle(th + dth))


def _never() -> bool:
    return False


class ControlLoop:
    """Fixed-rate tracking loop over an ``ArcosClient``-shaped client.

    Args:
        clock: the loop's clock (``now``, ``sleep_until``); the client must stamp states on
            the same time axis (give both the same clock).
        client: ``poll(timeout_s)``, ``state``, ``set_velocity(v, w)``, ``stop()``; optional
            ``config`` (for the SIP cycle) and ``params`` (for the limits).
        controller: ``reset(t_s, pose, wheel_rates)`` and
            ``update(t_s, dt_s, pose, wheel_rates, ref) -> (v, w)``; optional
            ``controlled_point(pose) -> (px, py)`` (else ``output(pose)``, the linearizing
            controller's P; else ``lookahead_m``/``ell`` ahead of the axle; else the axle).
        reference: ``sample(t) -> RefSample`` and ``duration_s`` (None or inf: endless).
        velocity_source: ``update(state) -> (w_r, w_l)`` and ``reset()``.
        period_s: tick period T; None → the SIP cycle from the client's CONFIG, else 0.1 s.
        limits: safety limits; None → the robot's current ones (``client.limits``).
            Given limits are capped to the robot's absolute ones (``Limits.tightened``; a
            warning names the fields that were higher) and sent to the firmware at the start
            of ``run`` (SETV/SETRV/SETA/SETRA through ``client.set_velocity_limits`` and
            ``client.set_accel_limits``), so the firmware's own clamps and ramps agree.
            Give the same limits to a controller that integrates its command (the
            linearizing controller's dynamic extension), so it back-calculates on a clamp.
        on_record: called with each ``TickRecord``, after the command is sent.
        align_to_sip: put the grid ``sip_phase_s`` after a SIP's receipt.
        sip_phase_s: see ``align_to_sip``, s.
        sip_wait_s: longest extra wait past a deadline for a due SIP, s; None → T/4.
        extrapolate_after_s: extrapolate the pose of states older than this, s; None: never.
        convergence_s: the summary's tracking error uses ticks with ``t >= convergence_s``.
        first_state_timeout_s: how long ``run`` waits for the first SIP, s.
        wheel_radius_m: for the measured wheel rates in records; None → the velocity source's
            ``wheel_radius_m`` (every source has one).
        stop_on_fault: end the run (reason ``fault``) on a non-finite command.
        rate_limit: let the safety gate bound accelerations (speed bounds always apply).
        supervisor: a ``control.supervisor.SafetySupervisor``: checked with each tick's state
            before the controller runs and with its tracking error after; a trip ends the run
            at once (reason ``safety``, robot stopped, the trip kept as ``self.trip``).
        stale_stop_s: the stale-pose policy: while the SIP a tick uses is older than this,
            command (0, 0) (the safety gate ramps it down at the decel limit) instead of
            steering on a frozen pose; when SIPs return, reset the controller from the fresh
            state before using it again. None: never.
        on_stale: ``on_stale(holding, age_s)`` when such a hold begins (True) and ends.
    """

    def __init__(self, clock: Clock, client: RobotLink, controller: Controller,
                 reference: Reference, velocity_source: VelocitySource, *,
                 period_s: float | None = None,
                 limits: Limits | None = None,
                 on_record: Callable[[TickRecord], None] | None = None,
                 align_to_sip: bool = True, sip_phase_s: float = 0.002,
                 sip_wait_s: float | None = None, extrapolate_after_s: float | None = None,
                 convergence_s: float = 10.0, first_state_timeout_s: float = 2.0,
                 wheel_radius_m: float | None = None, stop_on_fault: bool = True,
                 rate_limit: bool = True,
                 supervisor: SafetySupervisor | None = None,
                 stale_stop_s: float | None = None,
                 on_stale: Callable[[bool, float], None] | None = None) -> None:
        self.clock = clock
        self.stale_stop_s = stale_stop_s
        self.on_stale = on_stale
        #: a stale-pose hold is on (``stale_stop_s``); ``stale_holds`` counts them
        self.stale_holding = False
        self.stale_holds = 0
        self.supervisor = supervisor
        self.trip: Trip | None = None
        self.client = client
        self.controller = controller
        #: the controller, when it reports its own request and clamps (asked once: a
        #: runtime Protocol check costs some 10 us, too much for every tick)
        self._reports = controller if isinstance(controller, ReportsClamps) else None
        self.reference = reference
        self.velocity_source = velocity_source
        self.on_record = on_record
        self.sip_cycle_s = sip_cycle_from_config(client.config) or DEFAULT_SIP_CYCLE_S
        self.period_s = float(period_s) if period_s is not None else self.sip_cycle_s
        if not (math.isfinite(self.period_s) and self.period_s > 0):
            raise LoopError(f"period_s: expected a finite number > 0, found {period_s!r}")
        self.align_to_sip = align_to_sip
        self.sip_phase_s = float(sip_phase_s)
        self.sip_wait_s = self.period_s / 4 if sip_wait_s is None else float(sip_wait_s)
        self.extrapolate_after_s = extrapolate_after_s
        self.convergence_s = float(convergence_s)
        self.first_state_timeout_s = float(first_state_timeout_s)
        self.stop_on_fault = stop_on_fault
        robot = client.limits if client.limits is not None else Limits()
        if limits is None:
            eff = robot
        else:
            wanted = limits.current()
            high = robot.above_top(**wanted)
            if high:
                log.warning("limits_capped", fields=high, requested=wanted,
                            robot=robot.to_dict())
            eff = robot.tightened(**wanted)
        self.limits = eff
        self._push_limits = limits is not None
        self.gate = SafetyGate(eff, rate_limit=rate_limit)
        self.wheel_radius_m = float(wheel_radius_m if wheel_radius_m is not None
                                    else velocity_source.wheel_radius_m)
        if not (math.isfinite(self.wheel_radius_m) and self.wheel_radius_m > 0):
            raise LoopError(f"wheel_radius_m: expected a finite number > 0, found "
                            f"{self.wheel_radius_m!r}")
        self.summary: LoopSummary | None = None
        self.last_record: TickRecord | None = None
        self._reset_stats()

    # ------------------------------------------------------------------ setup helpers
    def _reset_stats(self) -> None:
        self.ticks = 0
        self.overruns = 0
        self.skipped = 0
        self.stale_ticks = 0
        self.extrapolated_ticks = 0
        # constant memory however long the run (control.streamstats)
        self._jitter = StreamingQuantiles()
        self._late = StreamingQuantiles()
        self._age = StreamingQuantiles()
        self._latency = StreamingQuantiles()
        self._compute = StreamingQuantiles()
        self._track_all = RunningMoments()
        self._track_conv = RunningMoments()
        self._first_start: float | None = None
        self._last_start: float | None = None
        #: states decoded since the last tick (``_received``), oldest first
        self._backlog: list[RobotState] = []

    # ------------------------------------------------------------------ waiting
    def _poll_until(self, t: float, should_stop: Callable[[], bool]) -> bool:
        """Poll the client until ``now >= t``; False if ``should_stop()`` turned true."""
        clock, client = self.clock, self.client
        while True:
            remaining = t - clock.now()
            if remaining <= 0.0:
                return True
            self._received(client.poll(min(remaining, self.period_s)))
            if should_stop():
                return False

    def _received(self, states: list[RobotState]) -> None:
        """Keep the states a poll decoded (oldest first) for the velocity source."""
        self._backlog.extend(states)
        del self._backlog[:-_BACKLOG]

    def _wait_fresh(self, newer_than: float | None, until: float) -> RobotState | None:
        """Poll until a state newer than ``newer_than`` arrives or ``until`` passes."""
        clock, client = self.clock, self.client
        while True:
            state = client.state
            if state is not None and (newer_than is None or state.t_s > newer_than):
                return state
            remaining = until - clock.now()
            if remaining <= 0.0:
                return state
            self._received(client.poll(remaining))

    def _start_time(self) -> float:
        """Wait for the robot's state and choose ``t0``."""
        now = self.clock.now()
        have = self.client.state
        state = self._wait_fresh(None, now + self.first_state_timeout_s)
        if state is None:
            raise LoopError(f"no SIP from the robot within {self.first_state_timeout_s} s "
                            f"(expected a RobotState from client.poll, found none)")
        if not self.align_to_sip:
            return self.clock.now()
        # align on a SIP received now, not one that has been waiting in client.state
        if have is not None and state is have:
            state = self._wait_fresh(have.t_s, self.clock.now() + 2.0 * self.sip_cycle_s)
            assert state is not None  # _wait_fresh returns client.state, set since `have`
        t0 = state.t_s + self.sip_phase_s
        now = self.clock.now()
        return max(t0, now)  # no fresh SIP (or slow to see it): start now

    # ------------------------------------------------------------------ run
    def run(self, duration_s: float | None = None,
            should_stop: Callable[[], bool] = _never) -> LoopSummary:
        """Run ticks until the reference ends, ``duration_s`` passes or ``should_stop()``.

        Args:
            duration_s: loop time limit, s (None: until the reference ends).
            should_stop: polled before each tick and while waiting.

        Returns:
            The run's summary (also kept as ``self.summary``).

        Raises:
            LinkLost: the link went away (the robot has been sent a stop, best effort).
            LoopError: no state to start from.
            Exception: anything the controller, reference or velocity source raised.
        """
        self._reset_stats()
        self.summary = None
        self.last_record = None
        self.trip = None
        self.gate.reset()
        self.velocity_source.reset()
        reason = "exception"
        error: str | None = None
        T = self.period_s
        ref_end = self.reference.duration_s
        if ref_end is not None and not math.isfinite(ref_end):
            ref_end = None
        try:
            if self._push_limits:
                self._send_limits()
            t0 = self._start_time()
            self._backlog.clear()
            if self.supervisor is not None:
                self.supervisor.reset(self.clock.now())
            k = 0
            last_used_t: float | None = None
            while True:
                deadline = t0 + k * T
                end = self._grid_end(k * T, duration_s, ref_end)
                if end is None and (should_stop() or not self._poll_until(deadline,
                                                                          should_stop)):
                    end = "should_stop"
                if end is None:
                    end, last_used_t = self._step(k, t0, deadline, last_used_t)
                if end is not None:
                    reason = end
                    break
                k = self._next_slot(k, t0, deadline)
        except LinkLost as exc:
            reason, error = "link_lost", repr(exc)
            raise
        except BaseException as exc:
            reason, error = "exception", repr(exc)
            raise
        finally:
            self._stop_robot(reason)
            self.summary = self._summarise(reason, error)
            log.info("loop_end", reason=reason, ticks=self.ticks, overruns=self.overruns)
        return self.summary

    @staticmethod
    def _grid_end(t_nominal: float, duration_s: float | None, ref_end: float | None
                  ) -> str | None:
        """``duration`` or ``reference_end`` when the slot at ``t_nominal`` is past them."""
        if duration_s is not None and t_nominal >= duration_s - 1e-9:
            return "duration"
        if ref_end is not None and t_nominal > ref_end + 1e-9:
            return "reference_end"
        return None

    def _state_for(self, deadline: float, last_used_t: float | None
                   ) -> tuple[RobotState, bool, float]:
        """The state for the tick due at ``deadline``, whether it is fresh (newer than the
        last tick's), and the time it was taken: a due SIP is waited for up to
        ``sip_wait_s`` past the deadline (module docstring); a stale tick is counted."""
        state = self.client.state
        # a link keeps its last state once it had one (_start_time waited for it)
        assert state is not None
        now = self.clock.now()
        fresh = last_used_t is None or state.t_s > last_used_t
        if not fresh and self.sip_wait_s > 0 and now - state.t_s >= 0.9 * self.sip_cycle_s:
            state = self._wait_fresh(last_used_t, deadline + self.sip_wait_s)
            assert state is not None  # client.state, which was set
            fresh = state.t_s > (last_used_t if last_used_t is not None else -math.inf)
        if not fresh:
            self.stale_ticks += 1
        return state, fresh, now

    def _step(self, k: int, t0: float, deadline: float, last_used_t: float | None
              ) -> tuple[str | None, float | None]:
        """Tick ``k``: the supervisor on the robot's own bits ahead of the controller, the
        tick, the supervisor on its tracking error after. A reason to end the run (``safety``,
        ``fault``) or None, and the receive time of the SIP the tick used."""
        state, fresh, now = self._state_for(deadline, last_used_t)
        sup = self.supervisor
        if sup is not None:
            self.trip = sup.check(state, now)
            if self.trip is not None:
                return "safety", last_used_t
        fault = self._tick(k, t0, deadline, state, fresh)
        if fault and self.stop_on_fault:
            return "fault", state.t_s
        rec = self.last_record
        if sup is not None and rec is not None:
            self.trip = sup.track(state, self.clock.now(), rec.e_track)
            if self.trip is not None:
                return "safety", state.t_s
        return None, state.t_s

    def _next_slot(self, k: int, t0: float, deadline: float) -> int:
        """The next grid slot after tick ``k``: ``k + 1``, or after an overrun the first
        slot still ahead (the ones passed are skipped, counted and logged)."""
        T = self.period_s
        end = self.clock.now()
        nxt = k + 1
        if end > t0 + nxt * T:
            nxt = math.floor((end - t0) / T) + 1
            self.overruns += 1
            self.skipped += nxt - k - 1
            log.warning("overrun", tick=k, ran_s=end - deadline, period_s=T,
                        skipped=nxt - k - 1)
        return nxt

    def _send_limits(self) -> None:
        lim, client = self.limits, self.client
        client.set_velocity_limits(lim.v_max_m_s, lim.w_max_rad_s)
        client.set_accel_limits(lim.accel_m_s2, lim.decel_m_s2, lim.rot_accel_rad_s2,
                                lim.rot_decel_rad_s2)
        log.info("limits_sent", **lim.current())

    def _stop_robot(self, reason: str) -> None:
        try:
            self.client.stop()
        except Exception as exc:  # noqa: BLE001 -- link may be gone; never mask the cause
            log.error("stop_failed", reason=reason, error=repr(exc))
        self.gate.reset()

    # ------------------------------------------------------------------ one tick
    def _tick(self, k: int, t0: float, deadline: float, state: RobotState, fresh: bool
              ) -> bool:
        """Run tick ``k``; returns True if the command was a fault (non-finite)."""
        clock = self.clock
        start = clock.now()
        t = start - t0
        T = self.period_s
        dt = T if self._last_start is None else start - self._last_start
        if self._last_start is not None:
            steps = max(1, round((start - self._last_start) / T))
            self._jitter.add(abs(dt - steps * T))
        first = self._last_start is None
        if first:
            self._first_start = start
        self._last_start = start
        age = start - state.t_s
        # (1) the state, extrapolated if stale
        x, y, th = state.x_m, state.y_m, state.th_rad
        extrapolated = False
        if self.extrapolate_after_s is not None and age > self.extrapolate_after_s:
            x, y, th = extrapolate_pose(x, y, th, state.v_m_s, state.w_rad_s, age)
            extrapolated = True
            self.extrapolated_ticks += 1
        pose = (x, y, th)
        # (2) the velocity estimate, given every SIP received since the last tick: after a
        # host stall they arrive in a bunch, and an estimator given only the newest would
        # differentiate over the whole stall
        missed = [s for s in self._backlog if s is not state and s.t_s <= state.t_s]
        self._backlog.clear()
        w_r, w_l = self.velocity_source.update(state, missed)
        rates = (float(w_r), float(w_l))
        # (3) the control
        ref = self.reference.sample(t)
        if first:
            self.stale_holding = False
            self.controller.reset(t, pose, rates)
        held = self._stale_hold(age, t, pose, rates)
        v_out, w_out = (0.0, 0.0) if held else self.controller.update(t, dt, pose, rates, ref)
        # (4) clamp and send; the record keeps the request from before any clamp (the
        # controller's own, with the limits it was given, and the gate's)
        gated = self.gate.apply(float(v_out), float(w_out), dt)
        reports = self._reports
        if not held and reports is not None:
            v_req, w_req = reports.last_request
            ctl = reports.last_clamps
            clamps = ctl + tuple(k for k in gated.clamps if k not in ctl)
        else:
            v_req, w_req, clamps = v_out, w_out, gated.clamps
        self.client.set_velocity(gated.v, gated.w)
        sent = clock.now()
        # (5) the record
        px, py = self._controlled_point(pose)
        e_track = math.hypot(px - ref.x_m, py - ref.y_m)
        r = self.wheel_radius_m
        late = start - deadline
        compute = sent - start
        latency = sent - state.t_s
        rec = TickRecord(
            tick=k, t=t, x=x, y=y, th=th, px=px, py=py,
            px_ref=ref.x_m, py_ref=ref.y_m, th_ref=ref.th_rad, e_track=e_track,
            v_cmd=gated.v, w_cmd=gated.w, v_req=float(v_req), w_req=float(w_req),
            wr_meas=state.right_m_s / r, wl_meas=state.left_m_s / r,
            wr_est=rates[0], wl_est=rates[1], dt=dt, late=late, state_age=age,
            latency=latency, compute_s=compute, extrapolated=extrapolated, fresh=fresh,
            clamps=clamps, clock_s=start,
        )
        self.ticks += 1
        self._late.add(late)
        self._age.add(age)
        self._latency.add(latency)
        self._compute.add(compute)
        self._track_all.add(e_track)
        if t >= self.convergence_s - 1e-9:
            self._track_conv.add(e_track)
        self.last_record = rec
        if self.on_record is not None:
            self.on_record(rec)
        return gated.fault

    def _stale_hold(self, age: float, t: float, pose: Pose, rates: tuple[float, float]
                    ) -> bool:
        """The stale-pose policy (``stale_stop_s``): True to command (0, 0) this tick."""
        if self.stale_stop_s is None:
            return False
        if age > self.stale_stop_s:
            if not self.stale_holding:
                self.stale_holding = True
                self.stale_holds += 1
                if self.on_stale is not None:
                    self.on_stale(True, age)
            return True
        if self.stale_holding:
            self.stale_holding = False
            if self.on_stale is not None:
                self.on_stale(False, age)
            self.controller.reset(t, pose, rates)
        return False

    def _controlled_point(self, pose: Pose) -> tuple[float, float]:
        px, py = self.controller.controlled_point(pose)
        return float(px), float(py)

    # ------------------------------------------------------------------ summary
    def _summarise(self, reason: str, error: str | None) -> LoopSummary:
        conv, every = self._track_conv, self._track_all
        duration = (self._last_start - self._first_start) \
            if self._first_start is not None and self._last_start is not None else 0.0
        return LoopSummary(
            reason=reason, ticks=self.ticks, overruns=self.overruns, skipped=self.skipped,
            stale_ticks=self.stale_ticks, extrapolated_ticks=self.extrapolated_ticks,
            clamps={k: self.gate.counts[k] for k in CLAMP_KINDS},
            period_s=self.period_s, duration_s=duration, convergence_s=self.convergence_s,
            rmse_track=conv.rms, max_track=conv.max,
            rmse_track_all=every.rms, max_track_all=every.max,
            jitter=self._jitter.stats(), late=self._late.stats(),
            state_age=self._age.stats(), latency=self._latency.stats(),
            compute=self._compute.stats(), error=error,
        )
