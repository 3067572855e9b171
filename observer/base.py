"""The estimator interface and the pose-stream bookkeeping the estimators share.

Owns ``WheelRates`` (the result type of every estimator, docs/interfaces.md "observer"),
the ``VelocityEstimator`` protocol (``update``/``reset``), and ``PoseStreamEstimator``, a
base class that turns a stream of measured poses into validated steps: actual dt from the
timestamps (irregular sampling, a missed SIP = a longer step), dt = 0 (duplicate timestamp:
no update, the last estimate is returned), a gap longer than ``max_dt_s`` (restart from
the new pose), and wrapped heading differences (unwrapped or wrapped headings both work).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Protocol, runtime_checkable

from powerbot.observer.errors import ObserverConfigError, ObserverInputError
from powerbot.observer.kinematics import body_rates, lookahead_velocity, wrap_angle

__all__ = ["PoseStreamEstimator", "VelocityEstimator", "WheelRates"]


@dataclass(frozen=True, slots=True)
class WheelRates:
    """Estimated wheel angular rates, rad/s (positive rolls the robot forward)."""

    w_r: float
    w_l: float


@runtime_checkable
class VelocityEstimator(Protocol):
    """What the control loop needs from an estimator."""

    def update(self, t_s: float, x_m: float, y_m: float, th_rad: float) -> WheelRates: ...

    def reset(self) -> None: ...


class PoseStreamEstimator:
    """Common part of the estimators: geometry, step validation and derived outputs.

    Subclasses implement ``_start(t, x, y, th)`` (first pose after a reset or gap) and
    ``_step(t, dt, x, y, th, dth) -> (w_r, w_l)`` (``dth`` wrapped to [-pi, pi)).

    Args:
        wheel_radius_m: r, m.
        half_track_m: b, m.
        point_offset_m: distance of the measured point ahead of the axle (0 for the ARCOS
            axle pose; the mass-centre offset d for a pose sensor at G), m.
        max_dt_s: a step longer than this is a gap: the estimator restarts from the new
            pose and keeps returning its last estimate until it has a fresh one.
    """

    kind = "base"

    def __init__(
        self,
        wheel_radius_m: float,
        half_track_m: float,
        *,
        point_offset_m: float = 0.0,
        max_dt_s: float = 1.0,
    ) -> None:
        for name, value in (("wheel_radius_m", wheel_radius_m), ("half_track_m", half_track_m)):
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0.0):
                raise ObserverConfigError(name, "a finite length > 0 in metres", value)
        if not (isinstance(point_offset_m, (int, float)) and math.isfinite(point_offset_m)):
            raise ObserverConfigError("point_offset_m", "a finite length in metres", point_offset_m)
        if not (isinstance(max_dt_s, (int, float)) and max_dt_s > 0.0):
            raise ObserverConfigError("max_dt_s", "a duration > 0 in seconds", max_dt_s)
        self.wheel_radius_m = float(wheel_radius_m)
        self.half_track_m = float(half_track_m)
        self.point_offset_m = float(point_offset_m)
        self.max_dt_s = float(max_dt_s)
        # subclasses finish their own set-up, then call self.reset()

    # -------------------------------------------------------------- interface
    def reset(self) -> None:
        """Forget the pose stream; the next ``update`` starts afresh (estimate 0)."""
        self._t: float | None = None
        self._x = self._y = self._th = 0.0
        self.last = WheelRates(0.0, 0.0)
        self.steps = 0
        self.skipped_duplicates = 0
        self.gaps = 0
        self._reset_model()

    def update(self, t_s: float, x_m: float, y_m: float, th_rad: float) -> WheelRates:
        """Consume one measured pose; return the current wheel-rate estimate.

        Args:
            t_s: measurement time, s (monotonic, non-decreasing).
            x_m, y_m: measured point, m (world frame).
            th_rad: heading, rad (wrapped or unwrapped).

        Raises:
            ObserverInputError: a non-finite value or time running backwards.
        """
        if not (
            math.isfinite(t_s) and math.isfinite(x_m) and math.isfinite(y_m)
            and math.isfinite(th_rad)
        ):
            raise ObserverInputError(
                f"expected finite (t, x, y, th), found ({t_s!r}, {x_m!r}, {y_m!r}, {th_rad!r})"
            )
        t_prev = self._t
        if t_prev is None:
            self._start(t_s, x_m, y_m, th_rad)
        else:
            dt = t_s - t_prev
            if dt < 0.0:
                raise ObserverInputError(
                    f"expected non-decreasing time, found t = {t_s!r} s after {t_prev!r} s"
                )
            if dt == 0.0:
                self.skipped_duplicates += 1
                return self.last
            if dt > self.max_dt_s:
                self.gaps += 1
                self._start(t_s, x_m, y_m, th_rad)
            else:
                dth = wrap_angle(th_rad - self._th)
                w_r, w_l = self._step(t_s, dt, x_m, y_m, th_rad, dth)
                self.last = WheelRates(w_r, w_l)
                self.steps += 1
        self._t = t_s
        self._x, self._y, self._th = x_m, y_m, th_rad
        return self.last

    # ---------------------------------------------------------- derived outputs
    def body_rates(self) -> tuple[float, float]:
        """(v in m/s, omega in rad/s) from the last estimate."""
        return body_rates(self.last.w_r, self.last.w_l, self.wheel_radius_m, self.half_track_m)

    def lookahead_velocity(self, lookahead_m: float,
                           th_rad: float | None = None) -> tuple[float, float]:
        """World velocity (m/s) of the point ``lookahead_m`` ahead of the axle.

        y_dot = R(phi) [v; l omega] (model.md §3.1), at the last measured heading unless
        ``th_rad`` is given.
        """
        v, w = self.body_rates()
        return lookahead_velocity(self._th if th_rad is None else th_rad, v, w, lookahead_m)

    # ------------------------------------------------------------- subclasses
    def _reset_model(self) -> None:
        """Clear the subclass's sequence state (called by ``reset``)."""

    def _start(self, t_s: float, x_m: float, y_m: float, th_rad: float) -> None:
        raise NotImplementedError

    def _step(
        self, t_s: float, dt_s: float, x_m: float, y_m: float, th_rad: float, dth_rad: float
    ) -> tuple[float, float]:
        raise NotImplementedError
