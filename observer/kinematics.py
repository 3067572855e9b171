"""Differential-drive kinematics shared by every estimator (model.md §0, §2.1, §3.1, §5.2).

Owns the small pure functions that map between wheel rates and body rates, the body-frame
finite difference of two measured poses (the least-squares "finite-difference teacher" of
model.md §5.3) and the look-ahead point velocity. Floats only, no state, numpy-free.

Measured point: ARCOS reports the axle pose A; a pose sensor may sit anywhere on the body
x axis, ``point_offset_m`` ahead of A (e.g. the mass centre G, offset d).
"""

from __future__ import annotations

import math

from powerbot.arcos.angles import wrap_angle  # the project's one wrap, (-pi, pi]

__all__ = [
    "body_finite_difference",
    "body_rates",
    "lookahead_velocity",
    "wheel_rates",
    "wrap_angle",
]



def wheel_rates(
    v_m_s: float, w_rad_s: float, wheel_radius_m: float, half_track_m: float
) -> tuple[float, float]:
    """(v, omega) -> (omega_R, omega_L) in rad/s (model.md §0)."""
    return (
        (v_m_s + half_track_m * w_rad_s) / wheel_radius_m,
        (v_m_s - half_track_m * w_rad_s) / wheel_radius_m,
    )


def body_rates(
    w_r: float, w_l: float, wheel_radius_m: float, half_track_m: float
) -> tuple[float, float]:
    """(omega_R, omega_L) -> (v in m/s, omega in rad/s) (model.md §0)."""
    return (
        0.5 * wheel_radius_m * (w_r + w_l),
        0.5 * wheel_radius_m * (w_r - w_l) / half_track_m,
    )


def lookahead_velocity(
    th_rad: float, v_m_s: float, w_rad_s: float, lookahead_m: float
) -> tuple[float, float]:
    """World velocity of the point ``lookahead_m`` ahead of the axle: R(phi) [v; l*omega].

    This is y_dot = Phi(phi) eta of model.md §3.1.
    """
    c = math.cos(th_rad)
    s = math.sin(th_rad)
    lw = lookahead_m * w_rad_s
    return (c * v_m_s - s * lw, s * v_m_s + c * lw)


def _sinc_half(dth: float) -> float:
    """sin(dth/2) / (dth/2), with its series near zero."""
    h = 0.5 * dth
    if abs(h) < 1e-4:
        return 1.0 - h * h / 6.0
    return math.sin(h) / h


def body_finite_difference(
    dx_m: float,
    dy_m: float,
    dth_rad: float,
    th_rad: float,
    dt_s: float,
    half_track_m: float,
    point_offset_m: float = 0.0,
) -> tuple[float, float]:
    """Body rates (v, omega) that explain the measured pose step exactly for constant rates.

    The pose step (dx, dy, dth) of the measured point is resolved in the body frame at the
    mid-interval heading phi_bar = th - dth/2 (``th`` is the heading at the *end* of the step,
    ``dth`` already wrapped). For constant (v, omega) over the step the chord of the axle
    arc points along phi_bar and has length v*dt*sinc(dth/2), and a point ``d`` ahead of the
    axle adds a lateral chord d*dth*sinc(dth/2); dividing by the sinc factor makes the result
    exact (the arc update of model.md §4.4) instead of first order. The lateral component and
    the heading step are combined by the weighted least squares of model.md §5.3 with
    W = diag(1, 1, b^2), so with d = 0 this is omega = dth/dt.

    Args:
        dx_m, dy_m: displacement of the measured point over the step, m.
        dth_rad: wrapped heading change over the step, rad.
        th_rad: heading at the end of the step, rad.
        dt_s: step duration, s (> 0).
        half_track_m: b, m.
        point_offset_m: distance of the measured point ahead of the axle, m.

    Returns:
        (v in m/s, omega in rad/s).
    """
    phi_bar = th_rad - 0.5 * dth_rad
    c = math.cos(phi_bar)
    s = math.sin(phi_bar)
    k = 1.0 / (_sinc_half(dth_rad) * dt_s)
    fwd = (dx_m * c + dy_m * s) * k
    if point_offset_m == 0.0:
        return fwd, dth_rad / dt_s
    lat = (-dx_m * s + dy_m * c) * k
    d = point_offset_m
    b2 = half_track_m * half_track_m
    w = (d * lat + b2 * dth_rad / dt_s) / (d * d + b2)
    return fwd, w
