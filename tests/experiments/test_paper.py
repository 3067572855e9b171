"""Paper mode (in-process closed loop, no protocol): every criterion of model.md §7.2
(items 7-12, IO-linearization with true velocities) plus the run_paper API.

Parameters: ``PhysicalParams()`` (model.md §1.4 default) unless a test says otherwise;
T_s = 10 ms, RK4, control held constant over each step.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from powerbot.control.kanayama import ControllerError
from powerbot.control.references import (
    FigureEightReference,
    LineReference,
    seed000_circle,
    seed000_circle_compact,
    seed000_line,
)
from powerbot.experiments.paper import run_paper
from powerbot.model.robot import PhysicalParams, preset
from powerbot.observer import EnnObserver, FiniteDifferenceEstimator

P = PhysicalParams()
S1, S2 = -0.458619, -6.541381  # roots of s^2 + 7 s + 3
DIAG = np.array([math.cos(math.pi / 4), math.sin(math.pi / 4)])


def _analytic_error(t, u):
    """Solution of e'' + 7e' + 3e = 0, e(0) = (0, L_r), e'(0) = -U (cos 45, sin 45)."""
    out = []
    for e0, ed0 in ((0.0, -u * DIAG[0]), (0.3583, -u * DIAG[1])):
        b = (ed0 - S1 * e0) / (S2 - S1)
        a = e0 - b
        out.append(a * np.exp(S1 * t) + b * np.exp(S2 * t))
    return np.stack(out, axis=1)


def _line_run(u=0.3, duration=20.0, **kw):
    # run to just before the reference's end, so no sample holds the stop command
    return run_paper(seed000_line(u, duration + 1.0), duration_s=duration, **kw)


# ------------------------------------------------------------------ item 7

def test_item7_line_error_follows_linear_ode_at_10ms():
    run = _line_run()
    assert run.error[0] == pytest.approx((0.0, 0.3583))
    dev = np.abs(run.error - _analytic_error(run.t, 0.3)).max()
    assert dev <= 2e-3  # [9.3e-4]
    assert dev > 1e-5   # the 10 ms hold does leave a visible trace


def test_item7_line_error_at_1ms():
    run = run_paper(seed000_line(0.3, 20.0), duration_s=10.0, dt_s=0.001)
    assert np.abs(run.error - _analytic_error(run.t, 0.3)).max() <= 2e-4  # [9.3e-5]


def test_item7_envelope_and_settling_times():
    run = _line_run()
    m = run.t >= 2.0
    ratio = run.error_norm[m] / (0.3522 * np.exp(-0.4586 * run.t[m]))
    assert ratio == pytest.approx(1.0, abs=0.01)
    assert run.settling_time(0.01) < 8.0   # [7.77 s]
    assert run.settling_time(0.01) > 7.5
    assert run.settling_time(0.001) < 13.0  # [12.79 s]


@pytest.mark.parametrize("u, t1cm, t1mm", [(0.1, 7.90, 12.92), (1.0, 7.37, 12.39)])
def test_item7_other_speeds(u, t1cm, t1mm):
    run = _line_run(u)
    assert run.settling_time(0.01) == pytest.approx(t1cm, abs=0.03)
    assert run.settling_time(0.001) == pytest.approx(t1mm, abs=0.03)


# ------------------------------------------------------------------ item 8

def _within_2deg_after(run):
    h = np.degrees(run.heading)
    bad = np.nonzero(np.abs(h - 45.0) >= 2.0)[0]
    return float(run.t[bad[-1] + 1])


def test_item8_heading_settles_at_45deg():
    run = run_paper(seed000_line(0.3, 41.0), duration_s=40.0)
    h = np.degrees(run.heading)
    assert _within_2deg_after(run) <= 8.0  # [6.65 s]
    assert h.min() >= 40.0                 # [42.2 deg]
    assert h[-1] == pytest.approx(45.0, abs=0.005)
    slow = _line_run(0.1)
    hs = np.degrees(slow.heading)
    assert _within_2deg_after(slow) <= 9.0  # [8.50 s]
    assert np.all(np.diff(hs) <= 1e-9)      # monotone from 90 deg
    assert hs[0] == pytest.approx(90.0)


# ------------------------------------------------------------------ item 9

@pytest.mark.parametrize("ref, t1cm", [(seed000_circle(duration_s=60.0), 7.50),
                                       (seed000_circle_compact(60.0), 7.80)])
def test_item9_circle_converges_to_steady_state(ref, t1cm):
    run = run_paper(ref, duration_s=50.0)
    assert run.settling_time(0.01) < 8.0
    assert run.settling_time(0.01) == pytest.approx(t1cm, abs=0.05)
    R, ell, d, b, r = ref.radius_m, P.lookahead_m, P.com_offset_m, P.half_track_m, \
        P.wheel_radius_m
    ra = math.sqrt(R * R - ell * ell)
    gamma = math.atan(ell / ra)
    om = ref.angular_rate_rad_s
    m = run.window(40.0)
    th_ref = ref.phase_rad + om * run.t[m]
    dh = np.angle(np.exp(1j * (run.heading[m] - (th_ref + math.pi / 2 - gamma))))
    assert np.degrees(np.abs(dh)).max() < 0.1
    g_radius = np.hypot(run.pose_g[m, 0], run.pose_g[m, 1])
    assert np.abs(g_radius - math.sqrt(ra * ra + d * d)).max() < 1e-3
    assert run.wheel_rates[m, 0] == pytest.approx(om * (ra + b) / r, rel=5e-3)
    assert run.wheel_rates[m, 1] == pytest.approx(om * (ra - b) / r, rel=5e-3)
    assert run.w[m] == pytest.approx(om, rel=1e-3)
    assert np.all(run.v[run.window(10.0)] > 0)  # forward motion


def test_section6_steady_circle_numbers():
    """The [D] numbers of model.md §6 for R = 3.1 and R = 31 (r = 0.135)."""
    ell, b, r = P.lookahead_m, P.half_track_m, P.wheel_radius_m
    ra = math.sqrt(3.1 ** 2 - ell ** 2)
    assert ra == pytest.approx(3.0700, abs=1e-4)
    assert math.hypot(ra, P.com_offset_m) == pytest.approx(3.0709, abs=1e-4)
    assert math.degrees(math.atan(ell / ra)) == pytest.approx(7.973, abs=1e-3)
    om = 0.3 / 3.1
    assert (om * (ra + b) / r, om * (ra - b) / r) == pytest.approx((2.4251, 1.9764), abs=1e-4)
    ra = math.sqrt(31 ** 2 - ell ** 2)
    om = 1 / 31
    assert (om * (ra + b) / r, om * (ra - b) / r) == pytest.approx((7.4815, 7.3319), abs=1e-4)


# ------------------------------------------------------------------ item 10

def test_item10_reverse_reference_turns_the_robot_round():
    ref = LineReference((0.0, 0.0), math.radians(45), -0.2, 61.0)
    th0 = math.radians(50)
    # P starts on the reference's start point, robot heading 50 deg
    start = (-P.lookahead_m * math.cos(th0), -P.lookahead_m * math.sin(th0), th0)
    run = run_paper(ref, initial_pose=start, duration_s=60.0)
    assert run.settling_time(0.01) <= 10.0
    assert run.error_norm[-1] < 1e-9  # [1e-13 m at 60 s]
    h = np.degrees(run.heading)
    assert np.abs(h[run.window(30.0)] - 225.0).max() < 1.0
    assert h[run.window(10.0)][0] == pytest.approx(200.0, abs=2.0)  # [50 -> 200 deg at 10 s]
    # after turning round, the robot drives forwards
    assert np.all(run.v[run.window(30.0)] > 0)


# ------------------------------------------------------------------ item 11

def test_item11_torque_and_wheel_speed_peaks():
    run = _line_run()
    assert np.abs(run.torques).max() < 20.0  # [14.5 N m]
    assert np.abs(run.torques).max() == pytest.approx(14.5, abs=0.1)
    assert np.abs(run.wheel_rates).max() == pytest.approx(2.32, abs=0.01)


def test_item11_output_invariant_to_wheel_radius():
    base = _line_run()
    # r doubled with H scaled consistently (I_w x 4): identical output to rounding
    big = _line_run(plant_params=PhysicalParams(wheel_radius_m=0.27,
                                                wheel_inertia_kg_m2=4 * 0.0947))
    assert np.abs(big.p - base.p).max() < 1e-9
    assert np.abs(big.wheel_rates * 2 - base.wheel_rates).max() < 1e-9
    # r doubled alone (and the seed-literal preset): the continuous-time closed loop is
    # still invariant; what remains is the 10 ms zero-order hold, below 0.01 mm
    alone = _line_run(plant_params=PhysicalParams(wheel_radius_m=0.27))
    literal = _line_run(plant_params=preset("seed-literal"))
    assert np.abs(alone.p - base.p).max() < 1e-5
    assert np.abs(literal.p - base.p).max() < 1e-4


# ------------------------------------------------------------------ item 12

@pytest.mark.parametrize("factor", [1.1, 0.9])
def test_item12_inertial_errors_no_steady_state_error(factor):
    run = _line_run(model_params=P.perturbed(factor, "inertial"))
    assert run.settling_time(0.01) < 9.0  # [7.67-7.84 s]
    assert run.error_norm[-1] < 2e-4


@pytest.mark.parametrize("factor", [1.1, 0.9])
@pytest.mark.parametrize("fields", ["kinematic", "all"])
def test_item12_kinematic_errors_give_along_track_lag(factor, fields):
    model = P.perturbed(factor, fields)
    run = _line_run(model_params=model, duration=30.0)
    eps = factor - 1.0
    lag_expected = 7.0 * abs(eps) * 0.3 / 3.0  # K_v eps U / K_p = 0.070 m
    # the lag of the point the controller controls (its own ell)
    along = float(run.error_model[-1] @ DIAG)
    assert -math.copysign(1, eps) * along == pytest.approx(lag_expected, abs=2e-3)
    lateral = float(run.error_model[-1] @ np.array([-DIAG[1], DIAG[0]]))
    assert abs(lateral) < 1e-3
    # the true P trails by a further (ell_model - ell_true) along the heading
    extra = model.lookahead_m - P.lookahead_m
    assert float(run.error[-1] @ DIAG) == pytest.approx(along - extra, abs=1e-4)


# ------------------------------------------------------------------ API and other references

def test_run_paper_api_shapes_and_determinism():
    ref = seed000_line(0.3, 5.0)
    run = run_paper(ref, duration_s=2.0, pose_noise_m=1e-3, pose_noise_rad=1e-3, seed=7)
    n = 201
    assert run.t.shape == (n,) and run.t[-1] == pytest.approx(2.0)
    for name in ("pose_g", "pose_axle", "posture_error"):
        assert getattr(run, name).shape == (n, 3)
    for name in ("p", "p_ref", "error", "wheel_rates", "wheel_rates_est", "torques",
                 "p_model", "error_model"):
        assert getattr(run, name).shape == (n, 2)
    assert run.controller == "linearizing" and run.tracked_point == "lookahead"
    again = run_paper(ref, duration_s=2.0, pose_noise_m=1e-3, pose_noise_rad=1e-3, seed=7)
    assert np.array_equal(run.torques, again.torques)
    other = run_paper(ref, duration_s=2.0, pose_noise_m=1e-3, pose_noise_rad=1e-3, seed=8)
    assert not np.array_equal(run.torques, other.torques)
    # axle and G are d apart along the heading
    d = np.hypot(*(run.pose_g[:, :2] - run.pose_axle[:, :2]).T)
    assert d == pytest.approx(P.com_offset_m)
    with pytest.raises(ControllerError, match="controller"):
        run_paper(ref, controller="pid")
    with pytest.raises(ControllerError, match="velocity_source"):
        run_paper(ref, velocity_source="sip")


def test_reference_end_stops_the_robot():
    ref = seed000_line(0.3, 10.0)
    run = run_paper(ref, duration_s=14.0)
    assert run.finished
    assert np.abs(run.wheel_rates[-1]).max() < 0.05
    assert np.abs(run.wheel_rates[run.window(9.0, 10.0)]).min() > 1.0


def test_estimator_velocity_source():
    """An observer estimator (finite differences of the measured pose) in the loop."""
    est = FiniteDifferenceEstimator(P.wheel_radius_m, P.half_track_m)
    run = _line_run(velocity_source=est)
    assert not np.array_equal(run.wheel_rates_est, run.wheel_rates)
    assert run.settling_time(0.01) < 9.0
    m = run.window(5.0)
    assert np.abs(run.wheel_rates_est[m] - run.wheel_rates[m]).max() < 0.05


def test_enn_observer_velocity_source():
    """The seed's scenario: ENN-estimated wheel rates, exact parameters (model.md §7.3 13)."""
    enn = EnnObserver(P.wheel_radius_m, P.half_track_m, seed=1)
    run = _line_run(velocity_source=enn)
    assert run.settling_time(0.01) < 8.5  # [7.83 s]
    assert np.degrees(run.heading[-1]) == pytest.approx(45.0, abs=0.2)


@pytest.mark.parametrize("mode", ["servo", "kinematic"])
def test_kanayama_paper_mode_tracks(mode):
    ref = seed000_circle_compact(40.0)
    run = run_paper(ref, controller="kanayama", kanayama_mode=mode, duration_s=39.0)
    assert run.tracked_point == "axle"
    assert np.all(np.isfinite(run.v_cmd))
    assert run.rms_error(20.0) < 2e-3
    assert run.max_error(20.0) < 5e-3
    if mode == "kinematic":
        assert np.abs(run.torques).max() == 0.0
        # the wheel rates at t_k are those commanded at t_(k-1)
        assert run.v[1:] == pytest.approx(run.v_cmd[:-1], abs=1e-9)


@pytest.mark.parametrize("controller", ["linearizing", "kanayama"])
def test_figure_eight_tracked(controller):
    ref = FigureEightReference((0.0, 0.0), 2.0, 40.0)
    run = run_paper(ref, controller=controller, duration_s=39.9)
    assert run.rms_error(10.0) < (1e-3 if controller == "linearizing" else 1e-2)


def test_physics_substeps_and_initial_wheel_rates():
    base = _line_run(duration=10.0)
    fine = _line_run(duration=10.0, substeps=10)
    dev = np.abs(fine.error - _analytic_error(fine.t, 0.3)).max()
    assert dev <= 2e-3
    assert 0 < np.abs(fine.p - base.p).max() < 1e-4
    moving = run_paper(seed000_line(0.3, 5.0), duration_s=1.0,
                       initial_wheel_rates=(1.0, 1.0))
    assert moving.wheel_rates[0] == pytest.approx((1.0, 1.0))
    with pytest.raises(ControllerError, match="kanayama_mode"):
        run_paper(seed000_line(), controller="kanayama", kanayama_mode="dynamic")


def test_limits_in_paper_mode_bound_the_plant():
    from powerbot.arcos.limits import Limits

    lim = Limits(v_max_m_s=0.25, w_max_rad_s=0.4, accel_m_s2=0.1, decel_m_s2=0.1,
                 rot_accel_rad_s2=0.3, rot_decel_rad_s2=0.3)
    run = _line_run(0.2, duration=30.0, limits=lim)
    assert run.saturations > 0
    dv = np.diff(run.v) / run.dt_s
    dw = np.diff(run.w) / run.dt_s
    assert np.abs(dv).max() <= 0.1 * 1.02
    assert np.abs(dw).max() <= 0.3 * 1.02
    assert run.v.max() <= 0.25 + 0.1 * run.dt_s
    unlimited = _line_run(0.2, duration=30.0)
    assert np.abs(np.diff(unlimited.w)).max() / unlimited.dt_s > 0.3 * 1.5  # limits did bite
    # the reference (0.2 m/s) is inside the limits: it still converges, later
    assert run.settling_time(0.01) > unlimited.settling_time(0.01)
    assert run.error_norm[-1] < 0.01


def test_figures_table():
    from powerbot.experiments.paper import figures

    rows = figures(t_from=10.0, duration_s=15.0, with_enn=False)
    assert len(rows) == 4 * 2 * 3
    for r in rows:
        if r["params"] == "exact":
            assert r["rms_m"] < 0.01 and r["max_m"] < 0.015
        elif r["controller"] == "linearizing":
            assert r["rms_m"] > 0.05  # the lag of kinematic parameter errors
