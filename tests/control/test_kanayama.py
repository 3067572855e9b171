"""Kanayama controller: model.md §4 and every criterion of §7.4 (items 17-23).

§7.4 setting: seed 001's cm units, v_r = 31.415 cm/s, exact arc integration at 10 ms.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from structlog.testing import capture_logs

from powerbot.arcos.limits import Limits
from powerbot.control.kanayama import (
    ControllerError,
    KanayamaController,
    KanayamaGains,
    arc_update,
    damping_ratio,
    kanayama_law,
    linearization_poles,
    lyapunov,
    natural_frequency,
    rmse,
    simulate_kinematic,
    tracking_error,
)
from powerbot.control.references import CircleReference, LineReference, RefSample, seed001_line

V_R_CM = 31.415
CM_GAINS = KanayamaGains(0.27, 0.003, 0.06)  # seed 001's values, lengths in cm
DT = 0.01


def _line_cm(duration_s=20.0):
    return LineReference((0.0, 0.0), 0.0, V_R_CM, duration_s)


def _first_time_below(t, x, tol):
    """First t after which |x| stays < tol."""
    above = np.nonzero(np.abs(x) >= tol)[0]
    return float(t[above[-1] + 1]) if above.size else float(t[0])


# ------------------------------------------------------------------ §4 building blocks

def test_gain_conversion_and_stability_conditions():
    g = KanayamaGains()
    assert (g.k_x, g.k_y, g.k_theta) == (0.27, 30.0, 6.0)
    assert KanayamaGains.from_cm() == g
    cm = g.in_length_unit(0.01)
    assert (cm.k_x, cm.k_y, cm.k_theta) == pytest.approx((0.27, 0.003, 0.06))
    for bad in ({"k_x": 0.0}, {"k_y": -1.0}, {"k_theta": float("nan")}):
        with pytest.raises(ControllerError, match="stability"):
            KanayamaGains(**bad)


def test_tracking_error_convention():
    # reference 1 m ahead and 0.5 m to the left of a robot heading +y
    e = tracking_error((-0.5, 1.0, math.pi / 2 + 0.1), (0.0, 0.0, math.pi / 2))
    assert e == pytest.approx((1.0, 0.5, 0.1))
    assert tracking_error((0, 0, math.pi - 0.1), (0, 0, -math.pi + 0.1))[2] == pytest.approx(
        -0.2)
    v, w = kanayama_law((1.0, 0.5, 0.1), 2.0, 0.3, KanayamaGains(1.0, 2.0, 3.0))
    assert v == pytest.approx(2 * math.cos(0.1) + 1.0)
    assert w == pytest.approx(0.3 + 2 * (2 * 0.5 + 3 * math.sin(0.1)))


def test_arc_update_is_exact():
    """§4.4 against a fine Euler integration, and the straight-line limit."""
    pose = (1.0, -2.0, 0.3)
    v, w, dt = 0.7, 0.9, 0.5
    p = pose
    n = 200000
    for _ in range(n):
        x, y, th = p
        p = (x + v * math.cos(th + 0.5 * w * dt / n) * dt / n,
             y + v * math.sin(th + 0.5 * w * dt / n) * dt / n, th + w * dt / n)
    assert arc_update(pose, v, w, dt) == pytest.approx(p, abs=1e-9)
    assert arc_update(pose, v, 0.0, dt) == pytest.approx(
        (1 + 0.35 * math.cos(0.3), -2 + 0.35 * math.sin(0.3), 0.3))
    # continuity across the series branch of sinc (|w dt / 2| = 1e-4)
    w_edge = 2e-4 / dt
    assert arc_update(pose, v, w_edge * (1 - 1e-9), dt) == pytest.approx(
        arc_update(pose, v, w_edge * (1 + 1e-9), dt), abs=1e-12)
    # and the R-form of model.md §4.4 where it is well conditioned
    r = v / w
    assert arc_update(pose, v, w, dt) == pytest.approx(
        (1 + r * (math.sin(0.3 + w * dt) - math.sin(0.3)),
         -2 - r * (math.cos(0.3 + w * dt) - math.cos(0.3)), 0.3 + w * dt), abs=1e-12)


# ------------------------------------------------------------------ §7.4 items 17-23

def test_item17_zero_error_stays_zero_and_wheel_rate_is_2pi():
    run = simulate_kinematic(_line_cm(), (0.0, 0.0, 0.0), CM_GAINS, dt_s=DT, duration_s=15.9)
    assert np.abs(run.error).max() < 1e-9
    ctrl = KanayamaController(CM_GAINS, wheel_radius_m=5.0, half_track_m=15.0)  # cm units
    w_r, w_l = ctrl.wheel_setpoints(run.v[-1], run.w[-1])
    assert w_r == pytest.approx(2 * math.pi, rel=1e-4) and w_l == pytest.approx(w_r)
    # 80 pulses/rev encoder: 1 rev/s = 80 pulses/s
    assert w_r / (2 * math.pi) * 80 == pytest.approx(80.0, rel=1e-4)


def test_item18_longitudinal_error_decays_as_exp_minus_kx_t():
    run = simulate_kinematic(_line_cm(), (-10.0, 0.0, 0.0), CM_GAINS, dt_s=DT,
                             duration_s=12.0)
    x_e = run.error[:, 0]
    k = np.arange(len(run.t))
    # with the command held over each step, the sampled solution is exactly geometric ...
    assert x_e == pytest.approx(10.0 * (1 - 0.27 * DT) ** k, rel=1e-9)
    # ... and follows 10 e^{-0.27 t} to the discretisation error (< 0.5 % over 12 s)
    assert x_e == pytest.approx(10.0 * np.exp(-0.27 * run.t), rel=5e-3)
    assert np.abs(run.error[:, 1:]).max() < 1e-12
    assert _first_time_below(run.t, x_e, 1.0) == pytest.approx(8.53, abs=0.02)


def test_item19_lateral_offset_response():
    run = simulate_kinematic(_line_cm(), (0.0, -10.0, 0.0), CM_GAINS, dt_s=DT,
                             duration_s=15.0)
    y_e, th_e = run.error[:, 1], run.error[:, 2]
    assert y_e[0] == pytest.approx(10.0)
    assert _first_time_below(run.t, y_e, 1.0) <= 2.6  # [2.39 s]
    overshoot = -y_e.min()
    assert 0.8 <= overshoot <= 1.3  # [1.05 cm]
    assert _first_time_below(run.t, th_e, math.radians(1.0)) <= 3.8  # [3.59 s]
    # critical damping K_y = K_th^2/4: no overshoot, slower [4.13 s to 1 cm]
    crit = KanayamaGains(0.27, 0.06 ** 2 / 4, 0.06)
    assert damping_ratio(crit) == pytest.approx(1.0)
    run_c = simulate_kinematic(_line_cm(), (0.0, -10.0, 0.0), crit, dt_s=DT, duration_s=15.0)
    assert run_c.error[:, 1].min() > -1e-3
    assert _first_time_below(run_c.t, run_c.error[:, 1], 1.0) == pytest.approx(4.13, abs=0.05)


@pytest.mark.parametrize("case", range(8))
def test_item20_lyapunov_non_increasing(case):
    rng = np.random.default_rng(100 + case)
    if case % 2:
        ref = CircleReference((0.0, 0.0), 200.0, V_R_CM, ccw=bool(case % 4 == 1),
                              duration_s=30.0)
    else:
        ref = _line_cm(30.0)
    s0 = ref.sample(0.0)
    pose0 = (s0.x_m + rng.uniform(-30, 30), s0.y_m + rng.uniform(-30, 30),
             s0.th_rad + rng.uniform(-1.0, 1.0))
    run = simulate_kinematic(ref, pose0, CM_GAINS, dt_s=DT, duration_s=29.0)
    v = run.lyapunov
    assert v[0] > 0
    assert np.max(np.diff(v)) <= 1e-7 * v[0]  # [worst +2e-8 V_0]
    assert v[-1] < 0.05 * v[0]


def test_item20_lyapunov_formula():
    assert lyapunov((3.0, 4.0, math.pi / 3), 0.5) == pytest.approx(12.5 + 0.5 / 0.5)


def test_item21_poles_and_damping():
    for gains, v_r in ((CM_GAINS, V_R_CM), (KanayamaGains(), V_R_CM / 100)):
        p = linearization_poles(gains, v_r)
        assert p[0] == pytest.approx(-0.27)
        assert p[1] == pytest.approx(complex(-0.9425, 1.4396), abs=1e-4)
        assert p[2] == pytest.approx(complex(-0.9425, -1.4396), abs=1e-4)
        assert natural_frequency(gains, v_r) == pytest.approx(1.7207, abs=1e-4)
    assert damping_ratio(CM_GAINS) == pytest.approx(0.5477, abs=1e-4)
    assert damping_ratio(KanayamaGains()) == pytest.approx(0.5477, abs=1e-4)


def test_item21_poles_match_simulated_decay():
    """The lateral response decays with the real part of the complex pair."""
    run = simulate_kinematic(_line_cm(), (0.0, -1.0, 0.0), CM_GAINS, dt_s=DT, duration_s=12)
    env = np.hypot(run.error[:, 1], run.error[:, 2] * 20)
    ratio = env[run.t >= 6].max() / env[(run.t >= 2) & (run.t < 4)].max()
    assert ratio == pytest.approx(math.exp(-0.9425 * 4), rel=0.3)


def test_item22_rmse():
    assert rmse([[1.0, -1.0], [2.0, 2.0]]) == pytest.approx(math.sqrt(2.5))
    assert rmse([[1.0, -1.0], [2.0, 2.0]]) == pytest.approx(1.5811, abs=1e-4)
    assert rmse([[3.0]]) == 3.0
    with pytest.raises(ValueError):
        rmse([])
    with pytest.raises(ValueError, match="run 1"):
        rmse([[1.0], []])


def test_item23_si_gains_equal_cm_gains():
    ref_m = LineReference((0.0, 0.0), 0.2, 0.31415, 20.0)
    ref_cm = LineReference((0.0, 0.0), 0.2, 31.415, 20.0)
    pose_m = (-0.1, 0.12, 0.3)
    pose_cm = (-10.0, 12.0, 0.3)
    run_m = simulate_kinematic(ref_m, pose_m, KanayamaGains(), dt_s=DT, duration_s=15.0)
    run_cm = simulate_kinematic(ref_cm, pose_cm, KanayamaGains.from_cm().in_length_unit(0.01),
                                dt_s=DT, duration_s=15.0)
    assert run_cm.pose[:, :2] == pytest.approx(100 * run_m.pose[:, :2], rel=1e-9, abs=1e-9)
    assert run_cm.pose[:, 2] == pytest.approx(run_m.pose[:, 2], rel=1e-9, abs=1e-12)
    assert run_cm.v == pytest.approx(100 * run_m.v, rel=1e-9)
    assert run_cm.w == pytest.approx(run_m.w, rel=1e-9, abs=1e-12)


# ------------------------------------------------------------------ the loop-facing object

def _sample(x=0.0, y=0.0, th=0.0, v=0.3, w=0.0, finished=False, t=0.0):
    return RefSample(t, x, y, v * math.cos(th), v * math.sin(th), 0.0, 0.0, th, v, w,
                     finished)


def test_controller_update_matches_law_and_stops_when_finished():
    ctrl = KanayamaController()
    ctrl.reset(0.0, (0.0, 0.0, 0.0), (0.0, 0.0))
    ref = _sample(0.1, 0.05, 0.2, 0.3, 0.1)
    v, w = ctrl.update(0.0, 0.1, (0.0, 0.0, 0.0), (0.0, 0.0), ref)
    assert (v, w) == pytest.approx(kanayama_law(tracking_error((0.1, 0.05, 0.2), (0, 0, 0)),
                                                0.3, 0.1, KanayamaGains()))
    assert ctrl.saturations == 0 and not ctrl.finished
    with capture_logs() as logs:
        assert ctrl.update(1.0, 0.1, (0, 0, 0), (0, 0), _sample(finished=True)) == (0.0, 0.0)
    assert ctrl.finished
    assert any(e["event"] == "reference_finished" for e in logs)


def test_controller_counts_and_logs_saturations():
    lim = Limits(v_max_m_s=0.2, w_max_rad_s=0.5, accel_m_s2=0.3, decel_m_s2=0.3,
                 rot_accel_rad_s2=1.0, rot_decel_rad_s2=1.0)
    ctrl = KanayamaController(limits=lim)
    ctrl.reset(0.0, (0.0, 0.0, 0.0), (0.0, 0.0))
    with capture_logs() as logs:
        v, w = ctrl.update(0.0, 0.1, (0.0, 0.0, 0.0), (0.0, 0.0), _sample(1.0, 0.5, 0.0, 0.3))
    assert abs(v) <= 0.03 + 1e-12 and abs(w) <= 0.1 + 1e-12  # accel * dt, rot_accel * dt
    assert ctrl.saturations >= 2
    assert ctrl.saturation_counts["v_max"] == 1
    assert any(e["event"] == "clamp" for e in logs)
    for k in range(1, 60):
        v, w = ctrl.update(0.1 * k, 0.1, (0.0, 0.0, 0.0), (0.0, 0.0),
                           _sample(1.0, 0.5, 0.0, 0.3))
        assert abs(v) <= 0.2 + 1e-12 and abs(w) <= 0.5 + 1e-12


def test_controller_reverse_reference_policy():
    ref = RefSample(0.0, 1.0, 0.0, -0.2, 0.0, 0.0, 0.0, 0.0, -0.2, 0.0)
    with pytest.raises(ControllerError, match="v_r >= 0"):
        KanayamaController().update(0.0, 0.1, (0, 0, 0), (0, 0), ref)
    ctrl = KanayamaController(on_reverse="warn")
    with capture_logs() as logs:
        ctrl.update(0.0, 0.1, (0, 0, 0), (0, 0), ref)
    assert any(e["event"] == "kanayama_reverse_reference" for e in logs)


def test_controller_tracks_seed001_line_in_si():
    """The loop interface, closed on the exact arc update at 10 Hz (the ARCOS rate)."""
    ref = seed001_line()
    ctrl = KanayamaController()
    pose = (0.0, -0.1, 0.2)
    ctrl.reset(0.0, pose, (0.0, 0.0))
    dt = 0.1
    for k in range(int(ref.duration_s / dt) + 5):
        v, w = ctrl.update(k * dt, dt, pose, (0.0, 0.0), ref.sample(k * dt))
        pose = arc_update(pose, v, w, dt)
    assert ctrl.finished and (v, w) == (0.0, 0.0)
    assert math.hypot(pose[0] - 5.0, pose[1]) < 0.05
    assert abs(pose[1]) < 0.005
