"""Input-output linearizing controller: model.md §3.1-3.3 algebra, the dynamic extension
(loop interface), limits and the end of the reference. The closed-loop criteria of §7.2
live in test_paper.py."""

from __future__ import annotations

import math

import numpy as np
import pytest
from structlog.testing import capture_logs

from powerbot.arcos.limits import Limits
from powerbot.control.kanayama import ControllerError, arc_update
from powerbot.control.linearizing import (
    LinearizingController,
    LinearizingGains,
    decoupling_matrix,
    decoupling_matrix_inverse,
    drift_term,
    output_point,
)
from powerbot.control.references import RefSample, seed000_circle_compact, seed000_line
from powerbot.model.robot import DynamicModel, PhysicalParams

P = PhysicalParams()
C = P.wheel_radius_m / (2 * P.half_track_m)
ALPHA = C * P.lookahead_m
BETA = C * P.half_track_m


def _mat(m):
    return np.array(m, dtype=float)


# ------------------------------------------------------------------ §3.3 numeric sanity values

def test_constants_of_section_3_3():
    assert C == pytest.approx(0.2156550, abs=1e-7)
    assert ALPHA == pytest.approx(0.0927316, abs=1e-7)
    assert BETA == pytest.approx(0.0675, abs=1e-12)
    for phi in np.linspace(-4, 4, 9):
        assert np.linalg.det(_mat(decoupling_matrix(phi, ALPHA, BETA))) == pytest.approx(
            -0.01251877, abs=1e-8)


def test_section_3_3_phi_zero():
    phi_m = _mat(decoupling_matrix(0.0, ALPHA, BETA))
    assert phi_m == pytest.approx(_mat([[0.0675, 0.0675], [0.0927316, -0.0927316]]), abs=1e-7)
    ctrl = LinearizingController(P)
    assert ctrl.output_rate((0, 0, 0), (1.0, 1.0)) == pytest.approx((0.135, 0.0))
    assert drift_term(0.0, (1.0, 1.0), ALPHA, BETA, C) == (0.0, 0.0)


def test_section_3_3_phi_60_eta_2_1():
    phi, eta = math.radians(60), (2.0, 1.0)
    phi_m = _mat(decoupling_matrix(phi, ALPHA, BETA))
    assert phi_m == pytest.approx(_mat([[-0.046558, 0.114058], [0.104823, 0.012091]]),
                                  abs=1e-6)
    assert phi_m @ np.array(eta) == pytest.approx([0.020942, 0.221736], abs=1e-6)
    drift = drift_term(phi, eta, ALPHA, BETA, C)
    assert drift == pytest.approx((-0.047818, 0.004516), abs=1e-6)
    inv = _mat(decoupling_matrix_inverse(phi, ALPHA, BETA))
    u = inv @ (-np.array(drift))  # u(w = 0)
    assert u == pytest.approx([-0.087332, 0.383599], abs=1e-6)
    model = DynamicModel(P)
    tau = model.computed_torque(eta, C * (eta[0] - eta[1]), tuple(u))
    assert tau == pytest.approx((-0.064863, 0.385364), abs=1e-6)


def test_inverse_and_body_frame_form():
    rng = np.random.default_rng(3)
    for _ in range(20):
        phi = rng.uniform(-7, 7)
        eta = tuple(rng.uniform(-5, 5, 2))
        m = _mat(decoupling_matrix(phi, ALPHA, BETA))
        assert m @ _mat(decoupling_matrix_inverse(phi, ALPHA, BETA)) == pytest.approx(
            np.eye(2), abs=1e-12)
        # y' = R(phi) [v, ell w];  L_f^2 h = (-v w s - ell w^2 c, v w c - ell w^2 s)
        v = P.wheel_radius_m * (eta[0] + eta[1]) / 2
        w = C * (eta[0] - eta[1])
        cs, sn = math.cos(phi), math.sin(phi)
        ell = P.lookahead_m
        assert m @ np.array(eta) == pytest.approx([v * cs - ell * w * sn,
                                                   v * sn + ell * w * cs], abs=1e-12)
        assert drift_term(phi, eta, ALPHA, BETA, C) == pytest.approx(
            (-v * w * sn - ell * w * w * cs, v * w * cs - ell * w * w * sn), abs=1e-12)


def test_gains_and_poles():
    g = LinearizingGains()
    assert (g.k_p, g.k_v) == (3.0, 7.0)
    assert g.poles == pytest.approx((-0.458619, -6.541381), abs=1e-6)
    with pytest.raises(ControllerError, match="k_v"):
        LinearizingGains(k_v=0.0)
    with pytest.raises(ControllerError, match="ell"):
        LinearizingController(PhysicalParams(com_offset_m=0.1, lookahead_from_com_m=-0.1))
    with pytest.raises(ControllerError, match="velocity_feedback"):
        LinearizingController(velocity_feedback="guess")


def test_accelerations_give_the_commanded_output_acceleration():
    """With u from the law, y'' = L_f^2 h + Phi u equals the outer-loop w (decoupling)."""
    ctrl = LinearizingController(P)
    pose, eta = (0.3, -0.2, 1.1), (1.7, 2.3)
    ref = RefSample(0.0, 1.0, 0.5, 0.2, 0.1, 0.05, -0.02, 0.46, 0.2236, 0.0)
    u = ctrl.accelerations(pose, eta, ref)
    w = ctrl.outer_loop(pose, eta, ref)
    ydd = np.array(drift_term(pose[2], eta, ALPHA, BETA, C)) + _mat(
        decoupling_matrix(pose[2], ALPHA, BETA)) @ np.array(u)
    assert ydd == pytest.approx(w, abs=1e-12)
    y = output_point(pose, P.lookahead_m)
    assert ctrl.last_output_error == pytest.approx((y[0] - 1.0, y[1] - 0.5))


# ------------------------------------------------------------------ loop interface

def _kinematic_loop(ctrl, ref, dt, duration, lag_s=0.0):
    """Closed loop over a kinematic robot whose wheels follow the setpoints with a
    first-order lag (1 ms steps, exact arc update); measured rates = true rates."""
    model = DynamicModel(P)
    pose = ref.initial_pose.axle(P.com_offset_m)
    eta = (0.0, 0.0)
    ctrl.reset(0.0, pose, eta)
    errs, ts = [], []
    for k in range(round(duration / dt)):
        t = k * dt
        v, w = ctrl.update(t, dt, pose, eta, ref.sample(t))
        target = model.wheel_rates(v, w)
        for _ in range(round(dt / 1e-3)):
            eta = target if lag_s == 0 else tuple(
                e + (g - e) * 1e-3 / lag_s for e, g in zip(eta, target, strict=True))
            pose = arc_update(pose, *model.body_rates(*eta), 1e-3)
        s = ref.sample(t + dt)
        y = output_point(pose, P.lookahead_m)
        errs.append(math.hypot(y[0] - s.x_m, y[1] - s.y_m))
        ts.append(t + dt)
    return np.array(ts), np.array(errs)


@pytest.mark.parametrize("feedback", ["measured", "extension"])
@pytest.mark.parametrize("dt, lag", [(0.1, 0.0), (0.1, 0.1), (0.02, 0.05)])
def test_dynamic_extension_tracks_line_and_circle(feedback, dt, lag):
    for ref in (seed000_line(0.3, 30.0), seed000_circle_compact(30.0)):
        ctrl = LinearizingController(P, velocity_feedback=feedback)
        t, e = _kinematic_loop(ctrl, ref, dt, 16.0, lag)
        assert e[0] > 0.2
        assert e[t >= 9.0].max() < 0.01
        assert e[-1] < 0.002


def test_update_integrates_u_into_setpoints():
    ctrl = LinearizingController(P)
    pose, eta = (0.0, -0.0717, math.pi / 2), (0.0, 0.0)
    ctrl.reset(0.0, pose, eta)
    ref = seed000_line().sample(0.0)
    u = ctrl.accelerations(pose, eta, ref)
    v, w = ctrl.update(0.0, 0.1, pose, eta, ref)
    assert ctrl.setpoints == pytest.approx((0.1 * u[0], 0.1 * u[1]))
    assert (v, w) == pytest.approx(DynamicModel(P).body_rates(0.1 * u[0], 0.1 * u[1]))
    v_r, v_l = ctrl.wheel_speed_setpoints()
    assert (v_r, v_l) == pytest.approx((P.wheel_radius_m * 0.1 * u[1],
                                    P.wheel_radius_m * 0.1 * u[0]))


def test_update_saturations_counted_logged_and_no_windup():
    lim = Limits(v_max_m_s=0.2, w_max_rad_s=0.3, accel_m_s2=0.2, decel_m_s2=0.2,
                 rot_accel_rad_s2=0.5, rot_decel_rad_s2=0.5)
    ctrl = LinearizingController(P, limits=lim)
    ref = seed000_line(1.0, 30.0)  # asks for 1 m/s, above v_max
    pose, eta = ref.initial_pose.axle(P.com_offset_m), (0.0, 0.0)
    ctrl.reset(0.0, pose, eta)
    model = DynamicModel(P)
    dt = 0.1
    with capture_logs() as logs:
        for k in range(100):
            v, w = ctrl.update(k * dt, dt, pose, eta, ref.sample(k * dt))
            assert abs(v) <= 0.2 + 1e-12 and abs(w) <= 0.3 + 1e-12
            eta = model.wheel_rates(v, w)
            pose = arc_update(pose, v, w, dt)
            # back-calculation: the extension never runs ahead of what was sent
            assert model.body_rates(*ctrl.setpoints) == pytest.approx((v, w), abs=1e-12)
    assert ctrl.saturations > 0
    assert ctrl.saturation_counts["v_max"] > 0
    assert any(e["event"] == "clamp" for e in logs)


def test_torque_mode_acceleration_clamp():
    lim = Limits(v_max_m_s=0.5, w_max_rad_s=1.0, accel_m_s2=0.1, decel_m_s2=0.2,
                 rot_accel_rad_s2=0.3, rot_decel_rad_s2=0.3)
    ctrl = LinearizingController(P, limits=lim)
    ref = seed000_line(0.3).sample(0.0)
    pose = (0.0, -0.0717, math.pi / 2)
    u = ctrl.accelerations(pose, (0.0, 0.0), ref)
    vd = P.wheel_radius_m * (u[0] + u[1]) / 2
    wd = P.wheel_radius_m * (u[0] - u[1]) / (2 * P.half_track_m)
    assert abs(vd) <= 0.1 + 1e-12 and abs(wd) <= 0.3 + 1e-12
    assert ctrl.saturations >= 1
    # at the speed bound, no further push outwards
    eta = DynamicModel(P).wheel_rates(0.5, 0.0)
    far = RefSample(0.0, 0.0, 10.0, 0.0, 2.0, 0.0, 0.0, math.pi / 2, 2.0, 0.0)
    u = ctrl.accelerations(pose, eta, far)
    assert P.wheel_radius_m * (u[0] + u[1]) / 2 <= 1e-12
    assert ctrl.accel_clamps["v_max"] == 1


def test_finished_reference_stops():
    ctrl = LinearizingController(P)
    ref = seed000_line(0.3, 5.0)
    pose, eta = (0.0, 0.0, 0.0), (1.0, 1.2)
    ctrl.reset(0.0, pose, eta)
    ctrl.update(0.0, 0.1, pose, eta, ref.sample(0.0))
    with capture_logs() as logs:
        assert ctrl.update(5.0, 0.1, pose, eta, ref.sample(5.0)) == (0.0, 0.0)
    assert ctrl.finished and ctrl.setpoints == (0.0, 0.0)
    assert [e["event"] for e in logs].count("reference_finished") == 1
    # torque mode brakes the wheels: u opposes eta
    u = ctrl.accelerations(pose, eta, ref.sample(6.0))
    assert u == pytest.approx((-7.0 * 1.0, -7.0 * 1.2))
    # reset clears the flag
    ctrl.reset(0.0, pose, (0.0, 0.0))
    assert not ctrl.finished


def test_command_sent_resets_the_extension_and_controlled_point():
    ctrl = LinearizingController(P)
    pose, eta = (0.0, -0.0717, math.pi / 2), (0.0, 0.0)
    ctrl.reset(0.0, pose, eta)
    ctrl.update(0.0, 0.1, pose, eta, seed000_line(1.0).sample(0.0))
    assert ctrl.setpoints != (0.0, 0.0)
    ctrl.command_sent(0.05, 0.0)
    assert DynamicModel(P).body_rates(*ctrl.setpoints) == pytest.approx((0.05, 0.0))
    assert ctrl.controlled_point(pose) == pytest.approx((0.0, -0.0717 + P.lookahead_m))
