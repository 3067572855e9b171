"""Baseline velocity estimators a user would pick instead of the ENN.

Owns ``FiniteDifferenceEstimator`` and ``KalmanEstimator``. Both take the same measured
pose stream as ``EnnObserver`` and return wheel rates.

``FiniteDifferenceEstimator``: the body-frame finite difference of two consecutive poses
(``kinematics.body_finite_difference``, the same formula that teaches the ENN), mapped to
wheel rates. It is the mean rate over the last interval, i.e. the rate dt/2 ago, and it
amplifies pose noise by about sqrt(2)/dt.

``KalmanEstimator``: an extended Kalman filter on the kinematic unicycle.

* State X = (x_A, y_A, phi, v, omega): axle pose and body rates.
* Process model (constant twist over the step, midpoint heading m = phi + omega dt/2)::

      x_A += v dt cos m,   y_A += v dt sin m,   phi += omega dt,   v, omega constant

  driven by white forward acceleration (PSD ``accel_psd``, m^2/s^3) and white yaw
  acceleration (PSD ``yaw_accel_psd``, rad^2/s^3), discretised as for a constant-velocity
  model: Q = q [[dt^3/3, dt^2/2], [dt^2/2, dt]] on (along-track position, v) and on
  (phi, omega); plus a small lateral position noise (``lateral_psd``, m^2/s) that absorbs
  slip and model mismatch.
* Measurement: the measured point ``point_offset_m`` ahead of the axle and the heading,
  z = (x_A + d cos phi, y_A + d sin phi, phi), noise std (``meas_std_m``, ``meas_std_rad``);
  the heading innovation is wrapped.
* Output: wheel rates from (v, omega).

Tuning: larger PSDs follow manoeuvres faster and pass more noise; the measurement std
should match the sensor (ARCOS odometry is quantised to 1 mm and 2 pi / 4096 rad).
"""

from __future__ import annotations

import math

import numpy as np

from powerbot.observer.base import PoseStreamEstimator
from powerbot.observer.errors import ObserverConfigError
from powerbot.observer.kinematics import body_finite_difference, wheel_rates, wrap_angle

__all__ = ["FiniteDifferenceEstimator", "KalmanEstimator"]


class FiniteDifferenceEstimator(PoseStreamEstimator):
    """Wheel rates from the body-frame finite difference of the last two poses.

    Args: as ``PoseStreamEstimator`` (``wheel_radius_m``, ``half_track_m``,
    ``point_offset_m``, ``max_dt_s``).
    """

    kind = "finite-difference"

    def __init__(
        self,
        wheel_radius_m: float,
        half_track_m: float,
        *,
        point_offset_m: float = 0.0,
        max_dt_s: float = 1.0,
    ) -> None:
        super().__init__(
            wheel_radius_m, half_track_m, point_offset_m=point_offset_m, max_dt_s=max_dt_s
        )
        self.reset()

    def _start(self, t_s: float, x_m: float, y_m: float, th_rad: float) -> None:
        pass

    def _step(
        self, t_s: float, dt_s: float, x_m: float, y_m: float, th_rad: float, dth_rad: float
    ) -> tuple[float, float]:
        v, w = body_finite_difference(
            x_m - self._x, y_m - self._y, dth_rad, th_rad, dt_s,
            self.half_track_m, self.point_offset_m,
        )
        return wheel_rates(v, w, self.wheel_radius_m, self.half_track_m)


def _positive(name: str, value: float) -> float:
    if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0.0):
        raise ObserverConfigError(name, "a finite value > 0", value)
    return float(value)


def _inv3(m: list[list[float]]) -> np.ndarray:
    """Inverse of a 3x3 matrix by cofactors (the innovation covariance: symmetric positive
    definite). ``np.linalg.solve`` on a 3x3 costs more in call overhead than the arithmetic:
    this keeps the filter's step about 15 us cheaper, with the same result to rounding."""
    (a, b, c), (d, e, f), (g, h, i) = m
    A = e * i - f * h
    B = f * g - d * i
    C = d * h - e * g
    det = a * A + b * B + c * C
    k = 1.0 / det
    return np.array([[A * k, (c * h - b * i) * k, (b * f - c * e) * k],
                     [B * k, (a * i - c * g) * k, (c * d - a * f) * k],
                     [C * k, (b * g - a * h) * k, (a * e - b * d) * k]])


class KalmanEstimator(PoseStreamEstimator):
    """Extended Kalman filter on the kinematic unicycle (see the module docstring).

    Args:
        wheel_radius_m, half_track_m, point_offset_m, max_dt_s: as ``PoseStreamEstimator``.
        accel_psd: forward-acceleration noise PSD, m^2/s^3.
        yaw_accel_psd: yaw-acceleration noise PSD, rad^2/s^3.
        lateral_psd: lateral position noise PSD, m^2/s.
        meas_std_m: position measurement std, m.
        meas_std_rad: heading measurement std, rad.
        init_rate_std: std of the initial (v, omega) = 0 guess, m/s and rad/s.
    """

    kind = "kalman"

    def __init__(
        self,
        wheel_radius_m: float,
        half_track_m: float,
        *,
        point_offset_m: float = 0.0,
        max_dt_s: float = 1.0,
        accel_psd: float = 2.0,
        yaw_accel_psd: float = 2.0,
        lateral_psd: float = 1e-6,
        meas_std_m: float = 1e-3,
        meas_std_rad: float = 1.5e-3,
        init_rate_std: float = 1.0,
    ) -> None:
        super().__init__(
            wheel_radius_m, half_track_m, point_offset_m=point_offset_m, max_dt_s=max_dt_s
        )
        self.accel_psd = _positive("accel_psd", accel_psd)
        self.yaw_accel_psd = _positive("yaw_accel_psd", yaw_accel_psd)
        self.lateral_psd = _positive("lateral_psd", lateral_psd)
        self.meas_std_m = _positive("meas_std_m", meas_std_m)
        self.meas_std_rad = _positive("meas_std_rad", meas_std_rad)
        self.init_rate_std = _positive("init_rate_std", init_rate_std)
        self.X = np.zeros(5)
        self.P = np.zeros((5, 5))
        self._R = np.diag([meas_std_m**2, meas_std_m**2, meas_std_rad**2])
        self._F = np.eye(5)
        self._Q = np.zeros((5, 5))
        self._H = np.zeros((3, 5))
        self._I = np.eye(5)
        self.reset()

    def _reset_model(self) -> None:
        self.X[...] = 0.0
        self.P[...] = 0.0

    def _start(self, t_s: float, x_m: float, y_m: float, th_rad: float) -> None:
        d = self.point_offset_m
        self.X[0] = x_m - d * math.cos(th_rad)
        self.X[1] = y_m - d * math.sin(th_rad)
        self.X[2] = th_rad
        self.X[3] = 0.0
        self.X[4] = 0.0
        P = self.P
        P[...] = 0.0
        sp2 = self.meas_std_m**2 * (1.0 + d * d)
        P[0, 0] = P[1, 1] = sp2
        P[2, 2] = self.meas_std_rad**2
        P[3, 3] = P[4, 4] = self.init_rate_std**2

    def _step(
        self, t_s: float, dt_s: float, x_m: float, y_m: float, th_rad: float, dth_rad: float
    ) -> tuple[float, float]:
        X, P, F, Q, H = self.X, self.P, self._F, self._Q, self._H
        dt = dt_s
        # --- predict
        v, w = X[3], X[4]
        m = X[2] + 0.5 * w * dt
        cm, sm = math.cos(m), math.sin(m)
        X[0] += v * dt * cm
        X[1] += v * dt * sm
        X[2] += w * dt
        F[0, 2] = -v * dt * sm
        F[0, 3] = dt * cm
        F[0, 4] = -0.5 * v * dt * dt * sm
        F[1, 2] = v * dt * cm
        F[1, 3] = dt * sm
        F[1, 4] = 0.5 * v * dt * dt * cm
        F[2, 4] = dt
        dt2 = dt * dt
        qv, qw, ql = self.accel_psd, self.yaw_accel_psd, self.lateral_psd
        a11, a12, a22 = dt2 * dt / 3.0, dt2 / 2.0, dt
        Q[...] = 0.0
        # along-track (cm, sm) and lateral (-sm, cm) position noise
        Q[0, 0] = qv * a11 * cm * cm + ql * dt * sm * sm
        Q[1, 1] = qv * a11 * sm * sm + ql * dt * cm * cm
        Q[0, 1] = Q[1, 0] = (qv * a11 - ql * dt) * cm * sm
        Q[0, 3] = Q[3, 0] = qv * a12 * cm
        Q[1, 3] = Q[3, 1] = qv * a12 * sm
        Q[3, 3] = qv * a22
        Q[2, 2] = qw * a11
        Q[2, 4] = Q[4, 2] = qw * a12
        Q[4, 4] = qw * a22
        P[...] = F @ P @ F.T + Q
        # --- update
        d = self.point_offset_m
        cp, sp = math.cos(X[2]), math.sin(X[2])
        H[0, 0] = 1.0
        H[1, 1] = 1.0
        H[2, 2] = 1.0
        H[0, 2] = -d * sp
        H[1, 2] = d * cp
        innov = np.array(
            [
                x_m - (X[0] + d * cp),
                y_m - (X[1] + d * sp),
                wrap_angle(th_rad - X[2]),
            ]
        )
        PHt = P @ H.T
        S = H @ PHt + self._R
        K = PHt @ _inv3(S.tolist())
        X += K @ innov
        IKH = self._I - K @ H
        P[...] = IKH @ P @ IKH.T + K @ self._R @ K.T
        return wheel_rates(float(X[3]), float(X[4]), self.wheel_radius_m, self.half_track_m)
