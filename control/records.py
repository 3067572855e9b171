"""What the control loop reports: one ``TickRecord`` per tick and a ``LoopSummary`` per run.

Owns the record shapes only (no I/O). The daemon's field log (issue 6, ``tick`` and
``summary`` events) writes ``TickRecord.to_dict()`` and ``LoopSummary.to_dict()``; field
names match that issue's list. All values are SI: m, rad, s, m/s, rad/s.

Imports: stdlib only.
"""

from __future__ import annotations

import math
import operator
from collections.abc import Iterable
from dataclasses import dataclass, field, fields

__all__ = ["LoopSummary", "TickRecord", "TickValue", "TimingStats", "percentile"]


@dataclass(frozen=True, slots=True)
class TickRecord:
    """One control tick, in the order the tick did things.

    Attributes:
        tick: grid index k of this tick (deadline ``t0 + k*period``); gaps mean skipped slots.
        t: start of the tick, s since the loop's start (``t0``), on the loop's clock.
        x, y, th: axle pose given to the controller (odometry frame; m, m, rad). This is the
            SIP's pose, moved forward to ``t`` when ``extrapolated`` is true.
        px, py: controlled point (linearizing: look-ahead point; Kanayama: axle), m.
        px_ref, py_ref, th_ref: the reference for the controlled point at ``t`` (m, m, rad).
        e_track: distance from the controlled point to its reference, m.
        v_cmd, w_cmd: command actually sent, after the safety gate (m/s, rad/s).
        v_req, w_req: command the control law asked for, before any clamp (the controller's
            own and the gate's; m/s, rad/s).
        wr_meas, wl_meas: wheel rates from the SIP's measured wheel speeds, rad/s.
        wr_est, wl_est: wheel rates from the velocity source (what the controller used), rad/s.
        dt: time since the previous tick's start, s (the period for the first tick).
        late: start of the tick minus its deadline, s (>= 0 up to clock granularity).
        state_age: age of the SIP used, at the start of the tick, s.
        latency: from the SIP's receipt to the command's write, s.
        compute_s: from the start of the tick to the command's write, s.
        extrapolated: the pose was moved forward from the SIP's receive time to ``t``.
        fresh: a SIP newer than the previous tick's arrived for this tick.
        clamps: kinds of clamp applied between ``*_req`` and ``*_cmd`` (empty: none).
        clock_s: start of the tick on the loop's clock (``t0 + t``), s: where a caller puts
            the tick on its own time axis (the daemon's log time). Not part of
            :meth:`to_dict` (the log's ``t`` is the daemon's).
    """

    tick: int
    t: float
    x: float
    y: float
    th: float
    px: float
    py: float
    px_ref: float
    py_ref: float
    th_ref: float
    e_track: float
    v_cmd: float
    w_cmd: float
    v_req: float
    w_req: float
    wr_meas: float
    wl_meas: float
    wr_est: float
    wl_est: float
    dt: float
    late: float
    state_age: float
    latency: float
    compute_s: float
    extrapolated: bool = False
    fresh: bool = True
    clamps: tuple[str, ...] = ()
    clock_s: float = math.nan

    @property
    def clamped(self) -> bool:
        """Whether the safety gate changed this command."""
        return bool(self.clamps)

    def to_dict(self) -> dict[str, TickValue]:
        """Plain dict in field order (``clamps`` as a list, ``clock_s`` left out); every field
        is a scalar, so no deep copy (``dataclasses.asdict``) is needed."""
        d: dict[str, TickValue] = dict(zip(_TICK_FIELDS, _tick_values(self), strict=True))
        d["clamps"] = list(self.clamps)
        return d

    def json_fields(self) -> dict[str, TickValue]:
        """:meth:`to_dict` ready for JSON in one pass: a non-finite float is ``None`` (the
        log's ``null``), so the encoder never meets a NaN and never runs twice."""
        d: dict[str, TickValue] = {
            k: (v if type(v) is not float or v - v == 0.0 else None)
            for k, v in zip(_TICK_FIELDS, _tick_values(self), strict=True)}
        d["clamps"] = list(self.clamps)
        return d


#: a tick field's value: a number, a flag, the clamp kinds, or ``None`` (JSON ``null``)
TickValue = float | int | bool | list[str] | None

_TICK_FIELDS: tuple[str, ...] = tuple(f.name for f in fields(TickRecord) if f.name != "clock_s")
_tick_values = operator.attrgetter(*_TICK_FIELDS)


def percentile(sorted_values: list[float], q: float) -> float:
    """Linear-interpolated percentile ``q`` in [0, 100] of an already sorted list."""
    if not sorted_values:
        return math.nan
    pos = (len(sorted_values) - 1) * q / 100.0
    lo = math.floor(pos)
    hi = min(lo + 1, len(sorted_values) - 1)
    frac = pos - lo
    return sorted_values[lo] * (1.0 - frac) + sorted_values[hi] * frac


@dataclass(frozen=True, slots=True)
class TimingStats:
    """Median, 99th percentile and maximum of one timing quantity, s (NaN when empty)."""

    median: float
    p99: float
    max: float
    n: int

    @classmethod
    def of(cls, values: Iterable[float]) -> TimingStats:
        vals = sorted(v for v in values if not math.isnan(v))
        if not vals:
            return cls(math.nan, math.nan, math.nan, 0)
        return cls(percentile(vals, 50.0), percentile(vals, 99.0), vals[-1], len(vals))

    def scaled(self, k: float) -> TimingStats:
        """The same statistics multiplied by ``k`` (e.g. ``1/period`` for fractions)."""
        return TimingStats(self.median * k, self.p99 * k, self.max * k, self.n)

    def to_dict(self) -> dict[str, float | int]:
        return {"median": self.median, "p99": self.p99, "max": self.max, "n": self.n}


@dataclass(frozen=True, slots=True)
class LoopSummary:
    """What one ``ControlLoop.run`` did.

    Attributes:
        reason: why it ended: ``reference_end``, ``duration``, ``should_stop``, ``exception``
            or ``link_lost``.
        ticks: ticks executed.
        overruns: ticks that ended after the next deadline (the following slot(s) skipped).
        skipped: grid slots with no tick (always >= ``overruns``).
        stale_ticks: ticks that ran without a SIP newer than the previous tick's.
        extrapolated_ticks: ticks whose pose was extrapolated.
        clamps: safety clamps by kind (``v_max``, ``w_max``, ``accel``, ``decel``,
            ``rot_accel``, ``rot_decel``, ``nonfinite``).
        period_s: the loop period.
        duration_s: loop time from the first tick to the last tick, s.
        convergence_s: tracking statistics use ticks with ``t >= convergence_s``.
        rmse_track, max_track: RMS and maximum of ``e_track`` after convergence, m (NaN when
            no tick is in the window).
        rmse_track_all, max_track_all: the same over every tick, m.
        jitter: |actual period - nominal| per pair of consecutive ticks, s.
        late: tick start minus deadline, s.
        state_age: age of the SIP used, s.
        latency: SIP receipt to command write, s.
        compute: tick start to command write, s.
        error: ``repr`` of the exception that ended the run, if any.
    """

    reason: str
    ticks: int
    overruns: int
    skipped: int
    stale_ticks: int
    extrapolated_ticks: int
    clamps: dict[str, int]
    period_s: float
    duration_s: float
    convergence_s: float
    rmse_track: float
    max_track: float
    rmse_track_all: float
    max_track_all: float
    jitter: TimingStats
    late: TimingStats
    state_age: TimingStats
    latency: TimingStats
    compute: TimingStats
    error: str | None = None
    extra: dict[str, object] = field(default_factory=dict)

    @property
    def clamps_total(self) -> int:
        return sum(self.clamps.values())

    def to_dict(self) -> dict[str, object]:
        """Plain JSON-ready dict (timing statistics as nested dicts)."""
        out: dict[str, object] = {}
        for name in self.__dataclass_fields__:
            value = getattr(self, name)
            out[name] = value.to_dict() if isinstance(value, TimingStats) else value
        out["clamps"] = dict(self.clamps)
        out["clamps_total"] = self.clamps_total
        return out
