"""Latency compensation: identify the command-to-response delay online, predict over it.

Owns :class:`DelayIdentifier` (the delay, from the SIP stream) and :class:`LatencyCompensator`
(a controller wrapper, Smith-predictor style). A robot whose commands act later than the
model's (a MobileSim-like simulator shows a command in the 3rd SIP, ours in the 1st) makes a
controller steer on a pose that is already old when its command acts; a feedback law tuned on
the model then loses a factor of ten in accuracy or diverges.

**Forward model.** The commands the loop sent, each held until the next, pass through the
firmware's trapezoidal speed profile (the loop's acceleration limits, speed maxima) on a
10 ms grid: ``R(tau) = (v, w)`` is the profiled speed a command sent at ``tau`` would give
with no delay. A robot with delay ``D`` moves at ``R(tau - D)``.

**Identification** (:class:`DelayIdentifier`). For each candidate ``D_j`` (0 to
``max_delay_s`` in ``step_s`` steps) the motion between two SIPs predicted by the forward
model, ``(ds_j, dth_j) = integral of R over [t_prev - D_j, t_s - D_j]``, is compared with the
motion the SIP's odometry shows (``ds`` along the heading, ``dth``), on the SIP's receive
times. Squared errors (``dth`` weighted by the half track) are averaged with a forgetting time
``memory_s``; the delay is the candidate with the least error, refined by a parabola through
its neighbours, once the commands have moved the robot enough to tell (``min_excitation``),
leaving an identified delay only for a candidate whose error is ``switch_margin`` lower;
until then it is ``prior_s``. It uses the pose, not the SIP's speed fields: the firmware's
speed is an observer estimate with its own lag, the odometry is the counts themselves.

**Prediction** (:class:`LatencyCompensator`). Each tick the command about to be computed acts
from ``now + D`` on, so the wrapped controller is given the state at ``t_pred = now + D +
lead * T``: the pose moved from the SIP's along the arc the forward model drives over
``[t_s, t_pred]`` (speeds ``R(tau - D)``), the wheel rates of the velocity source plus the
model's change of speed over that span (the Smith form: the measured part stays in the loop,
the model supplies only what the delay hides), and the reference sampled at the same ``t_pred``.
The command it returns is recorded for the forward model. ``delay_s`` is the identified delay
(the daemon logs it in every tick and in the summary).

Imports: ``control.safety`` (``Limits``), ``control.velocity`` (``SipTimestamps``), stdlib.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Callable
from typing import TYPE_CHECKING, cast

from powerbot.arcos.angles import wrap_angle
from powerbot.control.errors import ControlError
from powerbot.control.safety import Limits, ReportsClamps
from powerbot.control.velocity import SipTimestamps

if TYPE_CHECKING:
    from powerbot.arcos.clock import Clock
    from powerbot.arcos.units import RobotState
    from powerbot.control.loop import Controller, Reference, RobotLink
    from powerbot.control.references import RefSample

Pose = tuple[float, float, float]

__all__ = ["COMPENSATION_MODES", "DelayIdentifier", "LatencyCompensator", "LatencyError",
           "ProfileModel"]

#: ``controller.latency.compensation``: auto (identify and predict), off, or a fixed delay
COMPENSATION_MODES = ("auto", "off", "fixed")


class LatencyError(ControlError, ValueError):
    """Bad latency-compensation settings."""


def _ramp(cur: float, target: float, up: float, down: float, dt: float) -> float:
    """The firmware's trapezoidal profile for one step (as ``sim.plant``'s)."""
    if cur == target:
        return cur
    if cur * target < 0:
        nxt = cur - math.copysign(down * dt, cur)
        return 0.0 if nxt * cur <= 0 else nxt
    step = (up if abs(target) > abs(cur) else down) * dt
    return min(target, cur + step) if target > cur else max(target, cur - step)


class ProfileModel:
    """The forward model: commanded (v, w), held, through the speed profile on a fixed grid.

    ``velocity(tau)`` and ``integral(tau)`` answer for any ``tau`` in the kept history
    (``horizon_s`` back); before the first command the robot is taken at rest; after the
    last grid point the profile is extended on the fly.
    """

    def __init__(self, limits: Limits, *, step_s: float = 0.01, horizon_s: float = 3.0) -> None:
        self.limits = limits
        self.step_s = float(step_s)
        self.horizon_s = float(horizon_s)
        self.reset()

    def reset(self) -> None:
        self._t0: float | None = None       # time of grid point 0
        self._v: deque[float] = deque()     # profiled speed at each grid point
        self._w: deque[float] = deque()
        self._cv: deque[float] = deque()    # integral of v up to the grid point
        self._cw: deque[float] = deque()
        self._cmd = (0.0, 0.0)

    def command(self, t: float, v: float, w: float) -> None:
        """A command sent at ``t`` (held until the next)."""
        self.extend(t)
        lim = self.limits
        self._cmd = (max(-lim.v_max_m_s, min(lim.v_max_m_s, v)),
                     max(-lim.w_max_rad_s, min(lim.w_max_rad_s, w)))

    def extend(self, t: float) -> None:
        """Profile the current command up to ``t``."""
        h = self.step_s
        if self._t0 is None:
            self._t0 = t
            for q in (self._v, self._w, self._cv, self._cw):
                q.append(0.0)
            return
        lim = self.limits
        n_target = math.floor((t - self._t0) / h + 1e-9)
        while len(self._v) - 1 < n_target:
            v0, w0 = self._v[-1], self._w[-1]
            v1 = _ramp(v0, self._cmd[0], lim.accel_m_s2, lim.decel_m_s2, h)
            w1 = _ramp(w0, self._cmd[1], lim.rot_accel_rad_s2, lim.rot_decel_rad_s2, h)
            self._cv.append(self._cv[-1] + 0.5 * (v0 + v1) * h)
            self._cw.append(self._cw[-1] + 0.5 * (w0 + w1) * h)
            self._v.append(v1)
            self._w.append(w1)
        keep = int(self.horizon_s / h) + 2
        while len(self._v) > keep:
            for q in (self._v, self._w, self._cv, self._cw):
                q.popleft()
            self._t0 += h

    def _at(self, q: deque[float], tau: float, integral: bool) -> float:
        if self._t0 is None or not q:
            return 0.0
        x = (tau - self._t0) / self.step_s
        n = len(q) - 1
        if x <= 0 or x >= n:
            # outside the grid: the end speed held (before the first command: at rest)
            k = 0 if x <= 0 else n
            if not integral:
                return q[k]
            rate = (self._v if q is self._cv else self._w)[k]
            return q[k] + rate * (x - k) * self.step_s
        i = int(x)
        f = x - i
        return q[i] + f * (q[i + 1] - q[i])

    def integrals(self, taus: list[float]) -> list[tuple[float, float]]:
        """``integral(tau)`` for every ``tau``: the same values, in one pass over lists (the
        identifier asks for two per delay candidate per SIP; issue 14)."""
        if self._t0 is None or not self._cv:
            return [(0.0, 0.0)] * len(taus)
        t0, h = self._t0, self.step_s
        cv, cw, v, w = list(self._cv), list(self._cw), self._v, self._w
        n = len(cv) - 1
        out = []
        for tau in taus:
            x = (tau - t0) / h
            if x <= 0 or x >= n:
                # outside the grid: the end speed held (before the first command: at rest)
                k = 0 if x <= 0 else n
                out.append((cv[k] + v[k] * (x - k) * h, cw[k] + w[k] * (x - k) * h))
            else:
                i = int(x)
                f = x - i
                out.append((cv[i] + f * (cv[i + 1] - cv[i]), cw[i] + f * (cw[i + 1] - cw[i])))
        return out

    def integral_deltas(self, t1: float, t0: float, offsets: list[float]
                        ) -> tuple[list[float], list[float]]:
        """For each offset d: ``integral(t1 - d) - integral(t0 - d)`` (v and w parts), the same
        values as :meth:`integral` gives (the delay identifier's inner loop)."""
        n = len(offsets)
        at = self.integrals([t1 - d for d in offsets] + [t0 - d for d in offsets])
        ends, starts = at[:n], at[n:]
        return ([a[0] - b[0] for a, b in zip(ends, starts, strict=True)],
                [a[1] - b[1] for a, b in zip(ends, starts, strict=True)])

    def velocity(self, tau: float) -> tuple[float, float]:
        return self._at(self._v, tau, False), self._at(self._w, tau, False)

    def integral(self, tau: float) -> tuple[float, float]:
        return self._at(self._cv, tau, True), self._at(self._cw, tau, True)


class DelayIdentifier:
    """Online command-to-response delay from the SIP odometry (see the module docstring)."""

    def __init__(self, *, max_delay_s: float = 0.5, step_s: float = 0.01, prior_s: float = 0.0,
                 memory_s: float = 8.0, min_excitation: float = 0.5,
                 half_track_m: float = 0.313, switch_margin: float = 0.25) -> None:
        if not (0 < step_s <= max_delay_s <= 2.0):
            raise LatencyError(f"DelayIdentifier: expected 0 < step_s <= max_delay_s <= 2 s, "
                               f"found step_s={step_s!r}, max_delay_s={max_delay_s!r}")
        self.candidates = [i * step_s for i in range(round(max_delay_s / step_s) + 1)]
        self.step_s = float(step_s)
        self.prior_s = float(prior_s)
        self.memory_s = float(memory_s)
        self.min_excitation = float(min_excitation)
        self.b = float(half_track_m)
        self.switch_margin = float(switch_margin)
        self.reset()

    def reset(self) -> None:
        self._err = [0.0] * len(self.candidates)
        self._excitation = 0.0
        self._last: tuple[float, float, float, float] | None = None   # t, x, y, th
        self.delay_s = self.prior_s
        self.identified = False
        self.samples = 0

    def observe(self, model: ProfileModel, t_s: float, x: float, y: float, th: float) -> None:
        """One SIP (receive time ``t_s``, odometry pose); ``model`` holds the commands."""
        last = self._last
        self._last = (t_s, x, y, th)
        if last is None or t_s <= last[0]:
            return
        t0, x0, y0, th0 = last
        dt = t_s - t0
        mid = th0 + 0.5 * wrap_angle(th - th0)
        ds = (x - x0) * math.cos(mid) + (y - y0) * math.sin(mid)
        dth = wrap_angle(th - th0)
        lam = math.exp(-dt / self.memory_s)
        b = self.b
        moved = abs(ds) + b * abs(dth)
        err = self._err
        dv, dw = model.integral_deltas(t_s, t0, self.candidates)
        for j, (sv, sw) in enumerate(zip(dv, dw, strict=True)):
            ev = ds - sv
            ew = b * (dth - sw)
            err[j] = lam * err[j] + ev * ev + ew * ew
        # excitation: how much the *changes* of speed say about the delay (steady motion
        # fits every candidate alike); measured as the spread of the candidates' errors
        self._excitation = lam * self._excitation + moved
        self.samples += 1
        self._choose()

    def _choose(self) -> None:
        err = self._err
        j = min(range(len(err)), key=err.__getitem__)
        lo, hi = min(err), max(err)
        if hi <= 0 or (hi - lo) < 1e-12 or (hi - lo) / hi < 0.05:
            return      # nothing to tell the candidates apart yet (e.g. at rest)
        if self._excitation < self.min_excitation * 0.01:
            return
        if self.identified:
            # hysteresis: leave the identified delay only for a candidate that explains the
            # motion clearly better. In steady motion every candidate predicts nearly the same
            # motion (the errors lie within a few per cent) and the least one is noise: a host
            # stall's sample then threw the delay from 0 to max_delay_s in one SIP, and the
            # prediction over it (tests/control/test_host_stalls.py)
            cur = min(len(err) - 1, round(self.delay_s / self.step_s))   # nearest candidate
            if abs(j - cur) > 1 and err[cur] <= (1.0 + self.switch_margin) * lo:
                return
        d = self.candidates[j]
        if 0 < j < len(err) - 1:
            a, b, c = err[j - 1], err[j], err[j + 1]
            den = a - 2 * b + c
            if den > 0:
                d += 0.5 * (a - c) / den * self.step_s
        self.delay_s = max(0.0, d)
        self.identified = True


class LatencyCompensator:
    """Wraps a controller: identify the delay, predict the state over it (module docstring).

    Args:
        inner: the controller (``reset``/``update``; ``controlled_point``, and
            ``last_request``/``last_clamps`` when it reports its clamps, forwarded).
        client: ``state`` (the latest ``RobotState``: ``t_s``, pose).
        clock: ``now()``.
        reference: ``sample(t)`` on the loop's time axis (the framed reference).
        limits: the loop's limits (the forward model's profile).
        period_s: the loop period T.
        mode: ``auto`` (identify), ``fixed`` (``fixed_delay_s``), ``off`` (pass through,
            identification still runs and is logged).
        lead_periods: predict ``lead_periods`` x T beyond the delay (the zero-order hold of
            one command over the period acts on average half a period late).
        min_delay_s: below this identified delay ``auto`` predicts only the zero-order hold's
            lead (``lead_periods`` x T from the SIP's receipt), not over the delay and the SIP's
            age on the SIP grid (docs/robustness.md: under SIP jitter that prediction fed the
            jitter into the command). 0: always the full prediction.
        wheel_radius_m, half_track_m: the controller's geometry (rates <-> (v, w)).
        on_delay: called with the new delay when the identified value moves by > 5 ms.
        identifier: a :class:`DelayIdentifier` to use (e.g. one kept across reconnections).
        timestamps: a ``control.velocity.SipTimestamps``: the SIP times are taken on the
            robot's SIP grid (receive jitter removed), as the estimators take them.
    """

    def __init__(self, inner: Controller, client: RobotLink, clock: Clock,
                 reference: Reference, limits: Limits,
                 *, period_s: float, mode: str = "auto", fixed_delay_s: float = 0.0,
                 lead_periods: float = 0.5, max_delay_s: float = 0.5,
                 min_delay_s: float = 0.0, wheel_radius_m: float = 0.135,
                 half_track_m: float = 0.313,
                 on_delay: Callable[[float], None] | None = None,
                 identifier: DelayIdentifier | None = None,
                 timestamps: SipTimestamps | None = None) -> None:
        if mode not in COMPENSATION_MODES:
            raise LatencyError(f"latency compensation: expected one of "
                               f"{', '.join(COMPENSATION_MODES)}, found {mode!r}")
        self._inner = inner
        self._client = client
        self._clock = clock
        self._reference = reference
        self.mode = mode
        self.fixed_delay_s = float(fixed_delay_s)
        self.lead_periods = float(lead_periods)
        self.min_delay_s = float(min_delay_s)
        self.period_s = float(period_s)
        self.r = float(wheel_radius_m)
        self.b = float(half_track_m)
        self.model = ProfileModel(limits)
        self.identifier = identifier if identifier is not None else DelayIdentifier(
            max_delay_s=max_delay_s, half_track_m=half_track_m)
        self._on_delay = on_delay
        self.timestamps = timestamps
        self._reported = math.nan
        self._last_sip_t: float | None = None
        self.horizon_s = 0.0
        #: age of the pose the controller is given, on the robot's SIP grid: now - the SIP's
        #: de-jittered time (the loop's ``state_age`` is from the receipt)
        self.sip_age_s = 0.0
        self._reports = isinstance(inner, ReportsClamps)
        self._last_command = (0.0, 0.0)

    @property
    def inner(self) -> Controller:
        return self._inner

    # ReportsClamps, for the loop's records: the inner controller's, when it reports them;
    # else its command as it returned it, unclamped
    @property
    def last_request(self) -> tuple[float, float]:
        if self._reports:
            return cast("ReportsClamps", self._inner).last_request
        return self._last_command

    @property
    def last_clamps(self) -> tuple[str, ...]:
        return cast("ReportsClamps", self._inner).last_clamps if self._reports else ()

    def controlled_point(self, pose: Pose) -> tuple[float, float]:
        return self._inner.controlled_point(pose)

    @property
    def delay_s(self) -> float:
        """The delay the prediction uses (identified, fixed, or identified but unused)."""
        return self.fixed_delay_s if self.mode == "fixed" else self.identifier.delay_s

    @property
    def identified_delay_s(self) -> float:
        return self.identifier.delay_s

    def set_limits(self, limits: Limits) -> None:
        self.model.limits = limits

    def reset(self, t_s: float, pose: Pose, wheel_rates: tuple[float, float]) -> None:
        self.model.reset()
        if self.timestamps is not None:
            self.timestamps.reset()
        self._last_sip_t = None
        self.identifier._last = None    # keep what was learnt, forget the pose pair
        self._inner.reset(t_s, pose, wheel_rates)

    def _observe(self, now: float) -> RobotState | None:
        st = self._client.state
        self.model.extend(now)
        if st is not None and (self._last_sip_t is None or st.t_s > self._last_sip_t):
            self._last_sip_t = st.t_s
            self.identifier.observe(self.model, self._sip_time(st.t_s), st.x_m, st.y_m,
                                    st.th_rad)
            d = self.identifier.delay_s
            if self._on_delay is not None and not abs(d - self._reported) <= 0.005:
                self._reported = d
                self._on_delay(d)
        return st

    def _sip_time(self, t_s: float) -> float:
        return self.timestamps.correct(t_s) if self.timestamps is not None else t_s

    def update(self, t_s: float, dt_s: float, pose: Pose, wheel_rates: tuple[float, float],
               ref: RefSample) -> tuple[float, float]:
        now = self._clock.now()
        st = self._observe(now)
        t_meas = math.nan if st is None else self._sip_time(float(st.t_s))
        self.sip_age_s = 0.0 if st is None else now - t_meas
        if self.mode == "off" or st is None:
            self.horizon_s = 0.0
            v, w = self._last_command = self._inner.update(t_s, dt_s, pose, wheel_rates, ref)
            self.model.command(now, float(v), float(w))
            return v, w
        d = self.delay_s
        if self.mode == "auto" and d < self.min_delay_s:
            # no significant delay: only the zero-order hold's lead, from the SIP's receipt
            # (predicting over the receive jitter as well fed the jitter into the command)
            d = 0.0
            t_meas = float(st.t_s)
        t_pred = now + d + self.lead_periods * self.period_s
        horizon = t_pred - t_meas
        self.horizon_s = horizon
        # the pose along the model's arc over [t_meas, t_pred], speeds R(tau - d)
        x, y, th = float(pose[0]), float(pose[1]), float(pose[2])
        h = self.model.step_s
        n = max(1, math.ceil(horizon / h - 1e-9))
        step = horizon / n
        tau = t_meas - d
        taus = [tau]
        for _ in range(n):
            tau += step
            taus.append(tau)
        sums = self.model.integrals(taus)
        sv0, sw0 = sums[0]
        for sv1, sw1 in sums[1:]:
            ds, dth = sv1 - sv0, sw1 - sw0
            mid = th + 0.5 * dth
            x += ds * math.cos(mid)
            y += ds * math.sin(mid)
            th += dth
            sv0, sw0 = sv1, sw1
        th = wrap_angle(th)
        # wheel rates: the source's (at t_meas) + the model's change of speed since then
        v_then, w_then = self.model.velocity(t_meas - d)
        v_pred, w_pred = self.model.velocity(t_pred - d)
        dv, dw = v_pred - v_then, w_pred - w_then
        r, b = self.r, self.b
        rates = (float(wheel_rates[0]) + (dv + b * dw) / r,
                 float(wheel_rates[1]) + (dv - b * dw) / r)
        ref_pred = ref if ref.finished else self._reference.sample(t_s + (t_pred - now))
        v, w = self._last_command = self._inner.update(t_s, dt_s, (x, y, th), rates, ref_pred)
        self.model.command(now, float(v), float(w))
        return v, w
