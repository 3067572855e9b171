"""Velocity sources: where the controller's wheel rates come from, each tick.

Owns the adapter between ``arcos.units.RobotState`` (what the loop takes from the client) and
the wheel rates ``(w_r, w_l)`` in rad/s the controllers need. Kinds:

- ``sip``: the firmware's measured wheel speeds in the SIP (left/right m/s ÷ wheel radius);
- ``enn``, ``kalman``, ``finite-difference``: ``observer.make_estimator(kind, ...)`` fed the
  SIP's odometry pose and its receive time ``t_s``.

An estimator is fed each SIP once: calling ``update`` again with the same state (a tick with
no fresh SIP) returns the previous estimate instead of feeding a zero-length step.

Receive times jitter (serial buffering, scheduling, a busy host), and an estimator that
differentiates poses turns 10 ms of jitter at 0.3 m/s into 3 mm of apparent motion. With
``sip_cycle_s`` given, :class:`SipTimestamps` puts each SIP back on the robot's own grid: the
firmware sends a SIP every cycle, so the receive time is ``t0 + n T + latency + jitter`` with
jitter >= 0; the estimate is ``t0 + n T +`` the least ``latency + jitter`` seen over the last
``window`` SIPs (never later than the receipt; restarted after a gap of more than
``restart_cycles`` T). ``n`` is the slot at or before the receipt, not the nearest one: a host
stall makes the daemon read a SIP up to a cycle late (several in a bunch), and rounding put
it in the next slot, dated it at its receipt and, as the new least offset, every later SIP
almost a cycle early (tests/control/test_host_stalls.py).

Imports: ``observer`` (lazily, so ``sip`` works without it), stdlib.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import TYPE_CHECKING, Protocol

from powerbot.control.errors import ControlError

if TYPE_CHECKING:
    from powerbot.arcos.units import RobotState
    from powerbot.observer.base import VelocityEstimator

__all__ = [
    "VELOCITY_KINDS",
    "EstimatorVelocitySource",
    "SipTimestamps",
    "SipVelocitySource",
    "VelocitySource",
    "VelocitySourceError",
    "make_velocity_source",
]

VELOCITY_KINDS = ("enn", "enn-sg", "kalman", "finite-difference", "sip")


class VelocitySourceError(ControlError, ValueError):
    """An unknown velocity-source kind or bad construction argument."""


class VelocitySource(Protocol):
    """What the loop calls each tick.

    Every source knows the drive geometry it converts with, so the loop (and its records'
    measured wheel rates) takes the wheel radius from the source it was given, for every
    controller (the radius used to be probed on the controller, and was NaN for Kanayama).
    """

    wheel_radius_m: float
    half_track_m: float

    def update(self, state: RobotState, missed: Sequence[RobotState] = ()
               ) -> tuple[float, float]:
        """Wheel rates ``(w_r, w_l)`` in rad/s for the latest ``RobotState``; ``missed`` are
        the SIPs received since the previous call and before ``state``, oldest first (after
        a host stall several arrive in one read, with one receive time)."""
        ...

    def reset(self) -> None:
        """Forget history (after a stop, a reconnect or a jump in odometry)."""
        ...


def _check_geometry(wheel_radius_m: float, half_track_m: float) -> None:
    for name, value in (("wheel_radius_m", wheel_radius_m), ("half_track_m", half_track_m)):
        if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
            raise VelocitySourceError(f"{name}: expected a finite number > 0, found {value!r}")


class SipVelocitySource:
    """Wheel rates from the SIP's measured wheel speeds (``right_m_s``, ``left_m_s``) / r."""

    kind = "sip"

    def __init__(self, *, wheel_radius_m: float, half_track_m: float) -> None:
        _check_geometry(wheel_radius_m, half_track_m)
        self.wheel_radius_m = float(wheel_radius_m)
        self.half_track_m = float(half_track_m)

    def update(self, state: RobotState, missed: Sequence[RobotState] = ()
               ) -> tuple[float, float]:
        r = self.wheel_radius_m
        return (float(state.right_m_s) / r, float(state.left_m_s) / r)

    def reset(self) -> None:
        pass


class SipTimestamps:
    """De-jittered SIP times on the robot's SIP grid (see the module docstring).

    ``correct(t)`` is idempotent for the same ``t`` (several users may ask for one SIP).
    """

    #: a receipt up to this fraction of a cycle ahead of the grid's phase is taken as early
    EARLY = 0.02
    #: this many SIPs in a row more than T/2 after the phase move the phase one slot on
    REANCHOR = 3

    def __init__(self, sip_cycle_s: float, *, window: int = 50,
                 restart_cycles: float = 10.0) -> None:
        if not (math.isfinite(sip_cycle_s) and sip_cycle_s > 0):
            raise VelocitySourceError(f"sip_cycle_s: expected a finite number > 0, found "
                                      f"{sip_cycle_s!r}")
        self.period_s = float(sip_cycle_s)
        self.window = int(window)
        self.restart_cycles = float(restart_cycles)
        self.reset()

    def reset(self) -> None:
        self._t0: float | None = None
        self._offsets: list[float] = []
        self._last_in: float | None = None
        self._last_out = -math.inf
        self._out = 0.0

    def correct(self, t: float) -> float:
        if t == self._last_in:
            return self._out
        T = self.period_s
        if self._t0 is None or (self._last_in is not None and
                                t - self._last_in > self.restart_cycles * T):
            self._t0, self._offsets = t, []
        self._last_in = t
        # the slot at or before the receipt on the grid seen so far: receive jitter is >= 0,
        # so a SIP read late (after a host stall, up to a whole cycle) belongs to the slot
        # before it, not to the nearest one (rounding put it in the next slot, dated it at its
        # receipt and, as the new minimum offset, every later SIP early for the whole window)
        # (the grid's first few SIPs still take the nearest slot: the first may be the late one)
        phase = min(self._offsets) if self._offsets else 0.0
        x = (t - self._t0 - phase) / T
        n = math.floor(x + self.EARLY) if len(self._offsets) >= self.REANCHOR else round(x)
        self._offsets.append(t - self._t0 - n * T)
        if len(self._offsets) > self.window:
            del self._offsets[0]
        recent = self._offsets[-self.REANCHOR:]
        if len(recent) == self.REANCHOR and all(o - phase > 0.5 * T for o in recent):
            # SIPs keep arriving more than T/2 after the phase: it was taken from a late SIP
            # (the grid's first); move the late-phase offsets one slot on
            self._offsets = [o - T if o - phase > 0.5 * T else o for o in self._offsets]
            n += 1
        out = self._t0 + n * T + min(self._offsets)
        out = min(t, max(out, self._last_out + 1e-6))
        self._last_out = self._out = out
        return out


class EstimatorVelocitySource:
    """Wheel rates from an ``observer`` estimator fed with the SIP's pose and receive time.

    Args:
        estimator: an object with ``update(t_s, x_m, y_m, th_rad) -> WheelRates`` and
            ``reset()`` (see ``docs/interfaces.md``, observer).
        wheel_radius_m, half_track_m: the geometry the estimator was built with, m.
        kind: its name, for logs.
        timestamps: a :class:`SipTimestamps` to de-jitter the receive times (None: as
            received).
    """

    def __init__(self, estimator: VelocityEstimator, *, wheel_radius_m: float,
                 half_track_m: float, kind: str = "estimator",
                 timestamps: SipTimestamps | None = None) -> None:
        _check_geometry(wheel_radius_m, half_track_m)
        self.estimator = estimator
        self.wheel_radius_m = float(wheel_radius_m)
        self.half_track_m = float(half_track_m)
        self.kind = kind
        self.timestamps = timestamps
        self._last_t: float | None = None
        self._last_est: float | None = None
        self._last: tuple[float, float] = (0.0, 0.0)

    def update(self, state: RobotState, missed: Sequence[RobotState] = ()
               ) -> tuple[float, float]:
        t = float(state.t_s)
        if self._last_t is not None and t <= self._last_t:
            return self._last  # same SIP as last tick (or out of order): no new information
        seq = [s for s in missed if self._last_t is None or s.t_s > self._last_t]
        seq.append(state)
        if self.timestamps is None:
            times = [float(s.t_s) for s in seq]
        else:
            # the SIPs since the last call are consecutive: with the newest on its grid slot,
            # the k-th before it is k cycles older, whatever time a stalled host read it at
            # (a bunch arrives in one read, or in a few within a millisecond)
            newest = self.timestamps.correct(t)
            T = self.timestamps.period_s
            times = [newest - (len(seq) - 1 - i) * T for i in range(len(seq))]
        for st, t_est in zip(seq, times, strict=True):
            if self._last_est is not None and t_est <= self._last_est:
                continue
            est = self.estimator.update(t_est, float(st.x_m), float(st.y_m), float(st.th_rad))
            self._last = (float(est.w_r), float(est.w_l))
            self._last_est = t_est
        self._last_t = t
        return self._last

    def reset(self) -> None:
        self.estimator.reset()
        if self.timestamps is not None:
            self.timestamps.reset()
        self._last_t = None
        self._last_est = None
        self._last = (0.0, 0.0)


def make_velocity_source(kind: str, *, wheel_radius_m: float, half_track_m: float,
                         sip_cycle_s: float | None = None, **kw: object) -> VelocitySource:
    """Build a velocity source by name.

    Args:
        kind: one of ``enn``, ``kalman``, ``finite-difference``, ``sip``.
        wheel_radius_m: drive-wheel radius r, m.
        half_track_m: half the wheel separation b, m.
        sip_cycle_s: the robot's SIP cycle: estimator kinds then de-jitter the receive times
            (:class:`SipTimestamps`); None feeds them as received.
        **kw: passed to ``observer.make_estimator`` (estimator kinds only).

    Raises:
        VelocitySourceError: unknown kind, bad geometry, or options given to ``sip``.
    """
    _check_geometry(wheel_radius_m, half_track_m)
    if kind == "sip":
        if kw:
            raise VelocitySourceError(
                f"velocity source 'sip' takes no options, found {sorted(kw)}")
        return SipVelocitySource(wheel_radius_m=wheel_radius_m, half_track_m=half_track_m)
    if kind not in VELOCITY_KINDS:
        raise VelocitySourceError(
            f"velocity source: expected one of {', '.join(VELOCITY_KINDS)}, found {kind!r}")
    from powerbot.observer import make_estimator  # lazy: observer is optional for the 'sip' source

    est = make_estimator(kind, wheel_radius_m=wheel_radius_m, half_track_m=half_track_m, **kw)
    stamps = SipTimestamps(sip_cycle_s) if sip_cycle_s is not None else None
    return EstimatorVelocitySource(est, wheel_radius_m=wheel_radius_m,
                                   half_track_m=half_track_m, kind=kind, timestamps=stamps)
