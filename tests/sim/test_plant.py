"""Tests of sim.plant: step response, stability, turning on the spot, stall, odometry, modes."""

from __future__ import annotations

import math

import pytest

from powerbot.model.robot import DynamicModel, PhysicalParams, preset
from powerbot.sim.plant import (
    Plant,
    PlantConfig,
    PlantError,
    _wrap32,
    load_sim_config,
    plant_from_config,
)


def _run(p: Plant, seconds: float, dt: float = 0.01):
    out = []
    for _ in range(round(seconds / dt)):
        p.advance(dt)
        out.append(p.truth())
    return out


@pytest.mark.parametrize("accel", [0.3, 0.6, 1.0])
def test_step_response_takes_the_time_seta_implies(accel):
    p = Plant()
    if accel != 0.3:
        p.set_limits(accel_m_s2=accel)
    p.set_velocity(1.0, 0.0)
    log = _run(p, 10.0)
    t95 = next(tr.t_s for tr in log if tr.v_m_s >= 0.95)
    expected = 0.95 * 1.0 / accel
    assert abs(t95 - expected) <= 0.2 * expected
    # reached speed is stable: no overshoot or oscillation beyond a few %
    assert max(tr.v_m_s for tr in log) < 1.03
    late = [tr.v_m_s for tr in log if tr.t_s > expected + 2.0]
    assert max(late) - min(late) < 0.02
    assert sum(late) / len(late) == pytest.approx(1.0, abs=0.005)
    # straight: no yaw
    assert abs(log[-1].phi_rad) < 1e-9


def test_default_accel_is_arcos_like_and_decel_profiled():
    p = Plant()
    assert p.limits["accel_m_s2"] == 0.3
    p.set_velocity(1.0, 0.0)
    _run(p, 5.0)
    p.stop()
    log = _run(p, 3.0)
    t_stop = next(tr.t_s for tr in log if tr.v_m_s < 0.05) - 5.0
    assert t_stop == pytest.approx(0.95 / 0.6, rel=0.2)      # decel 0.6 m/s²
    assert p.at_rest() and abs(log[-1].v_m_s) < 0.005


def test_turn_on_the_spot_conserves_position():
    p = Plant(initial_pose=(1.0, 2.0, 0.5))
    p.set_velocity(0.0, 1.0)
    log = _run(p, 10.0)
    worst = max(math.hypot(tr.x_a_m - 1.0, tr.y_a_m - 2.0) for tr in log)
    assert worst < 0.003
    late = [tr.w_rad_s for tr in log if tr.t_s > 2.0]
    assert min(late) > 0.97 and max(late) < 1.03
    # G circles the axle at radius d
    tr = log[-1]
    assert math.hypot(tr.x_g_m - tr.x_a_m, tr.y_g_m - tr.y_a_m) == pytest.approx(0.0717)


def test_rotational_limits_apply():
    p = Plant()
    p.set_limits(max_w_rad_s=0.5, rot_accel_rad_s2=0.5)
    p.set_velocity(0.0, 3.0)
    log = _run(p, 4.0)
    t95 = next(tr.t_s for tr in log if tr.w_rad_s >= 0.95 * 0.5)
    assert t95 == pytest.approx(0.95, rel=0.2)
    assert max(tr.w_rad_s for tr in log) < 0.52


def test_stall_flag_under_a_blocked_wheel():
    p = Plant()
    p.stall_wheel("left", True)
    p.set_velocity(0.5, 0.0)
    log = _run(p, 1.5)
    assert p.stall_flags == (True, False)
    s = p.sense()
    assert s.stall_left and not s.stall_right and s.enc_left == 0 and s.enc_right > 0
    assert log[-1].saturated_l and abs(log[-1].tau_l_nm) == pytest.approx(2.0 * 22.3)
    assert log[-1].w_l_rad_s == 0.0
    # the robot pivots about the blocked left wheel: the left contact point stays put
    tr = log[-1]
    b = 0.313
    xl = tr.x_a_m - b * math.sin(tr.phi_rad)
    yl = tr.y_a_m + b * math.cos(tr.phi_rad)
    assert (xl, yl) == pytest.approx((0.0, b), abs=1e-9)
    p.stall_wheel("left", False)
    _run(p, 3.0)
    assert p.stall_flags == (False, False)
    assert p.truth().v_m_s == pytest.approx(0.5, abs=0.02)


def test_no_stall_flag_when_accelerating_hard_but_free():
    p = Plant()
    p.set_limits(accel_m_s2=5.0)
    p.set_velocity(2.0, 0.0)
    _run(p, 3.0)
    assert p.stall_flags == (False, False)


def test_odometry_matches_truth_within_quantisation_on_a_straight_run():
    p = Plant(initial_pose=(0.5, -1.0, math.radians(30)))
    assert p.odometry() == pytest.approx((0.5, -1.0, math.radians(30)))
    p.set_velocity(1.0, 0.0)
    _run(p, 12.0)
    x, y, th = p.odometry()
    tx, ty, tth = p.true_pose()
    assert math.hypot(x - tx, y - ty) < 2 * 0.5813e-3
    assert abs(th - tth) < 1e-9
    assert math.hypot(tx - 0.5, ty + 1.0) > 9.0
    # counts agree with the wheel travel
    left, _right = p.encoder_counts()
    travel = p.truth().th_l_rad * 0.135
    assert abs(left * 0.5813e-3 - travel) <= 0.5813e-3


def test_odometry_drifts_with_a_calibration_mismatch():
    p = Plant(config=PlantConfig(odometry_radius_scale=1.02))
    p.set_velocity(0.5, 0.0)
    _run(p, 10.0)
    x_odo = p.odometry()[0]
    x_true = p.true_pose()[0]
    # the firmware believes its wheels are 2 % bigger: it commands 2 % less rotation
    assert x_odo / x_true == pytest.approx(1.02, rel=2e-3)
    p2 = Plant(config=PlantConfig(odometry_track_scale=1.05))
    p2.set_velocity(0.0, 0.5)
    _run(p2, 4.0)
    assert p2.odometry()[2] / p2.true_pose()[2] == pytest.approx(1 / 1.05, rel=5e-3)


def test_noise_is_seeded_and_deterministic():
    def run(seed):
        p = Plant(config=PlantConfig(speed_noise_std_m_s=0.01, encoder_noise_std_counts=0.5,
                                     seed=seed))
        p.set_velocity(0.4, 0.2)
        _run(p, 3.0)
        return p.odometry(), p.sense()

    assert run(1) == run(1)
    assert run(1) != run(2)
    quiet = Plant()
    quiet.set_velocity(0.4, 0.2)
    _run(quiet, 3.0)
    assert quiet.odometry() != run(1)[0]


def test_encoder_counter_wraps_like_32_bits():
    assert _wrap32(2**31 - 1) == 2**31 - 1
    assert _wrap32(2**31) == -(2**31)
    assert _wrap32(-(2**31) - 1) == 2**31 - 1
    assert _wrap32(5 * 2**32 + 7) == 7


def test_paper_mode_is_the_model_itself():
    params = preset("default")
    p = Plant(params, PlantConfig(physics_dt_s=0.001), initial_pose=(0.0, 0.0, 1.0),
              pose_point="com")
    m = DynamicModel(params)
    state = (0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0)
    for k in range(200):
        tau = (3.0 * math.sin(0.05 * k), 2.0 * math.cos(0.03 * k))
        p.set_torques(*tau)
        p.advance(0.01)
        for _ in range(10):
            state = m.rk4_step(state, tau, 0.001)
    assert p.state == pytest.approx(state, abs=1e-12)
    assert p.truth().tau_r_nm == pytest.approx(3.0 * math.sin(0.05 * 199))


def test_paper_mode_saturates_only_at_the_physical_motor_limit():
    p = Plant(PhysicalParams(motor_torque_max_nm=1.0))
    p.set_torques(100.0, -100.0)
    p.advance(0.01)
    tr = p.truth()
    assert (tr.tau_r_nm, tr.tau_l_nm) == pytest.approx((22.3, -22.3))
    assert tr.saturated_r and tr.saturated_l
    # a velocity command hands control back to the wheel controller, from the current motion
    p.set_velocity(0.0, 0.0)
    _run(p, 3.0)
    assert abs(p.truth().w_rad_s) < 0.01


def test_emergency_stop_brakes_harder_than_stop():
    def stop_distance(estop: bool) -> float:
        p = Plant()
        p.set_velocity(1.0, 0.0)
        _run(p, 5.0)
        x0 = p.true_pose()[0]
        p.emergency_stop() if estop else p.stop()
        _run(p, 3.0)
        assert abs(p.truth().v_m_s) < 0.005
        return p.true_pose()[0] - x0

    d_estop, d_stop = stop_distance(True), stop_distance(False)
    assert d_estop < 0.2    # ~0.11 m at the torque limit
    assert d_stop > 0.6     # 1/(2·0.6) = 0.83 m at the profile decel


def test_motors_disabled_no_drive_torque_and_coast_to_rest():
    p = Plant()
    p.set_velocity(1.0, 0.0)
    _run(p, 5.0)
    p.set_motors_enabled(False)
    log = _run(p, 1.0)
    # only the light dynamic brake (0.5 N m s/rad per wheel: time constant ≈ 2.6 s) and the
    # rolling resistance (0.5 N m per wheel), nowhere near the profile decel
    assert 0.6 < log[-1].v_m_s < 0.72
    assert log[0].tau_r_nm == pytest.approx(-0.5 * log[0].w_r_rad_s - 0.5, rel=1e-2)
    _run(p, 6.0)
    # the rolling resistance stops it: no creep at a few mm/s (the viscous brake alone left
    # the robot at 3 mm/s seconds after an e-stop or a stall stop)
    assert abs(p.truth().v_m_s) < 1e-6 and abs(p.truth().w_rad_s) < 1e-6
    p.set_velocity(0.5, 0.0)           # commands while disabled are not acted upon ...
    _run(p, 1.0)
    assert abs(p.truth().v_m_s) < 0.01
    p.set_motors_enabled(True)         # ... and enabling never lurches
    _run(p, 1.0)
    assert abs(p.truth().v_m_s) < 0.01


def test_vel2_wheel_mode_and_back():
    p = Plant()
    p.set_wheel_velocities(0.3, 0.5)
    log = _run(p, 5.0)
    late = [tr for tr in log if tr.t_s > 3.0]
    w_avg = sum(tr.w_rad_s for tr in late) / len(late)
    v_avg = sum(tr.v_m_s for tr in late) / len(late)
    assert v_avg == pytest.approx(0.4, abs=0.005)
    assert w_avg == pytest.approx(0.2 / 0.626, abs=0.01)
    p.set_velocity(0.0, 0.0)
    _run(p, 3.0)
    assert abs(p.truth().v_m_s) < 0.005 and abs(p.truth().w_rad_s) < 0.01


def test_heading_and_move_targets():
    p = Plant()
    p.set_heading_target(math.pi / 2)
    _run(p, 5.0)
    assert p.motion_done
    assert p.odometry()[2] == pytest.approx(math.pi / 2, abs=math.radians(1))
    assert math.hypot(*p.true_pose()[:2]) < 0.005
    p.set_move_target(1.0)
    _run(p, 8.0)
    assert p.motion_done
    x, y, _th = p.odometry()
    assert (x, y) == pytest.approx((0.0, 1.0), abs=0.01)
    p.set_delta_heading(-math.pi / 2)
    _run(p, 5.0)
    assert p.odometry()[2] == pytest.approx(0.0, abs=math.radians(1))


def test_sense_reports_the_measured_motion():
    p = Plant()
    p.set_velocity(0.6, 0.4)
    _run(p, 6.0)
    s = p.sense()
    assert s.left_m_s == pytest.approx(0.6 - 0.313 * 0.4, abs=0.01)
    assert s.right_m_s == pytest.approx(0.6 + 0.313 * 0.4, abs=0.01)
    assert s.w_rad_s == pytest.approx(0.4, abs=0.02)
    assert p.is_moving
    assert p.measured_wheel_speeds() == (s.left_m_s, s.right_m_s)


def test_advance_to_runs_whole_control_periods():
    p = Plant(start_s=10.0)
    p.advance_to(10.055)
    assert p.time_s == pytest.approx(10.05)
    p.advance(0.005)
    assert p.time_s == pytest.approx(10.06)
    p.advance_to(11.0)
    assert p.time_s == pytest.approx(11.0)


def test_config_validation_and_yaml(tmp_path):
    with pytest.raises(PlantError, match="physics_dt_s"):
        PlantConfig(control_period_s=0.01, physics_dt_s=0.003)
    with pytest.raises(PlantError, match="side"):
        Plant().stall_wheel("middle", True)
    cfg = load_sim_config("default")
    assert cfg.plant.physics_dt_s == 0.01 and cfg.physical == preset("default")
    lit = load_sim_config("seed-literal")
    assert lit.physical.wheel_radius_m == 0.27
    hw = plant_from_config("powerbot-hw")
    assert hw.params.half_track_m == 0.268
    bad = tmp_path / "bad.yaml"
    bad.write_text("plant:\n  accel: 0.5\n")
    with pytest.raises(PlantError, match=r"bad\.yaml.*plant\.accel"):
        load_sim_config(bad)
    bad.write_text("physical:\n  radius: 0.2\n")
    with pytest.raises(Exception, match=r"bad\.yaml.*'radius'"):
        load_sim_config(bad)
    bad.write_text("plant:\n  accel_m_s2: -1\n")
    with pytest.raises(PlantError, match=r"bad\.yaml.*plant\.accel_m_s2"):
        load_sim_config(bad)
    bad.write_text("physics: {}\n")
    with pytest.raises(PlantError, match=r"bad\.yaml.*'physics'"):
        load_sim_config(bad)


def test_seed_literal_preset_also_follows_the_profile():
    p = plant_from_config("seed-literal")
    p.set_velocity(1.0, 0.0)
    log = _run(p, 8.0)
    t95 = next(tr.t_s for tr in log if tr.v_m_s >= 0.95)
    assert t95 == pytest.approx(0.95 / 0.3, rel=0.2)
    assert max(tr.v_m_s for tr in log) < 1.03


def test_slip_when_saturating_makes_odometry_drift():
    def odo_minus_truth(ratio: float) -> float:
        p = Plant(config=PlantConfig(saturation_slip_ratio=ratio))
        p.set_velocity(1.0, 0.0)
        _run(p, 5.0)
        p.emergency_stop()            # brakes at the torque limit: saturated for ~0.2 s
        log = _run(p, 2.0)
        assert any(tr.saturated_r for tr in log)
        return p.odometry()[0] - p.true_pose()[0]

    assert abs(odo_minus_truth(0.0)) < 2 * 0.5813e-3
    # braking wheels lag the ground: odometry under-reads by ≈ ratio × braking distance
    assert odo_minus_truth(0.1) == pytest.approx(-0.1 * 0.105, rel=0.35)


# --------------------------------------------------------------------------- quiet at rest
# A real ARCOS robot standing still reports 0 mm/s. Bounds used below:
# * measured rim speed < 5e-5 m/s: a tenth of the SIP's 1 mm/s unit, so every SIP reads 0;
# * no encoder count changes at all (the old hold hunted across a count edge ~20 times/s,
#   reading ±11 mm/s with the true wheel moving at ±0.01 rad/s ≈ 1.4 mm/s at the rim);
# * true wheel rate < 2e-3 rad/s while the last sub-count motion decays, travel < half a
#   count, and < 1e-6 rad/s (no creep) at the end of the 5 s window.
_COUNT_RAD = 0.5813e-3 / 0.135


def _quiet_window(p: Plant, seconds: float) -> dict[str, float]:
    counts0 = p.encoder_counts()
    tr0 = p.truth()
    worst = {"meas": 0.0, "w_true": 0.0, "count_changes": 0.0}
    prev = counts0
    for _ in range(round(seconds / 0.01)):
        p.advance(0.01)
        left, right = p.measured_wheel_speeds()
        tr = p.truth()
        worst["meas"] = max(worst["meas"], abs(left), abs(right))
        worst["w_true"] = max(worst["w_true"], abs(tr.w_r_rad_s), abs(tr.w_l_rad_s))
        c = p.encoder_counts()
        worst["count_changes"] += (c[0] != prev[0]) + (c[1] != prev[1])
        prev = c
    tr = p.truth()
    worst["travel"] = max(abs(tr.th_r_rad - tr0.th_r_rad), abs(tr.th_l_rad - tr0.th_l_rad))
    return worst


def test_fresh_plant_is_quiet():
    p = Plant()
    w = _quiet_window(p, 10.0)
    assert w == {"meas": 0.0, "w_true": 0.0, "count_changes": 0.0, "travel": 0.0}
    assert p.sense().left_m_s == 0.0 and p.sense().right_m_s == 0.0
    assert not p.is_moving


@pytest.mark.parametrize("motion", ["straight", "reverse-arc", "spin", "slow", "vel2", "estop",
                                    "head"])
def test_at_rest_after_a_stop_is_quiet(motion):
    p = Plant()
    if motion == "vel2":
        p.set_wheel_velocities(0.3, 0.5)
    elif motion == "head":
        p.set_heading_target(1.0)
    else:
        v, w = {"straight": (1.0, 0.0), "reverse-arc": (-0.5, 0.3), "spin": (0.0, 1.0),
                "slow": (0.05, 0.0), "estop": (1.0, 0.0)}[motion]
        p.set_velocity(v, w)
    p.advance(5.0)
    p.emergency_stop() if motion == "estop" else p.stop()
    # the 1 m/s stop profile ends after 1/0.6 = 1.67 s; the hold settles within ~1 s
    p.advance(3.0)
    w = _quiet_window(p, 5.0)
    assert w["count_changes"] == 0
    assert w["meas"] < 5e-5
    assert w["w_true"] < 2e-3           # the last sub-count motion, decaying (back-EMF)
    assert w["travel"] < 0.5 * _COUNT_RAD
    tr = p.truth()
    assert max(abs(tr.w_r_rad_s), abs(tr.w_l_rad_s)) < 1e-6   # and no creep left
    assert not p.is_moving


def test_hold_is_quiet_on_other_presets():
    for name in ("powerbot-hw", "seed-literal"):
        p = plant_from_config(name)
        p.set_velocity(0.5, 0.2)
        p.advance(5.0)
        p.stop()
        p.advance(4.0)
        w = _quiet_window(p, 5.0)
        assert w["count_changes"] == 0 and w["meas"] < 5e-5, (name, w)


def test_sip_wheel_speeds_read_zero_on_a_stopped_robot():
    """Over the wire (real codecs, lockstep): every SIP after the stop settles reads 0 mm/s."""
    from powerbot.arcos.client import ArcosClient
    from powerbot.sim.lockstep import LockstepRobot, VirtualClock

    clock = VirtualClock()
    robot = LockstepRobot(clock)
    client = ArcosClient(robot.transport(), clock=clock)
    client.connect(timeout_s=5.0)
    fresh = list(client.stream(2.0))
    assert fresh and all(s.left_m_s == 0.0 and s.right_m_s == 0.0 for s in fresh)
    client.enable_motors(True)
    client.set_velocity(0.5, 0.3)
    moving = list(client.stream(3.0))
    assert max(abs(s.left_m_s) for s in moving[-5:]) > 0.3
    client.stop()
    list(client.stream(3.0))
    still = list(client.stream(5.0))
    assert len(still) >= 45
    assert all(s.left_m_s == 0.0 and s.right_m_s == 0.0 and s.v_m_s == 0.0 for s in still)
    client.close()


def test_back_emf_damping_is_configurable_and_validated(tmp_path):
    assert Plant()._b_emf == pytest.approx(3.0 * DynamicModel(preset("default")).h1)
    assert Plant(config=PlantConfig(back_emf_damping_nm_s=0.0))._b_emf == 0.0
    with pytest.raises(PlantError, match="back_emf_damping_nm_s"):
        PlantConfig(back_emf_damping_nm_s=-1.0)
    f = tmp_path / "s.yaml"
    f.write_text("plant:\n  back_emf_damping_nm_s: null\n")
    assert load_sim_config(f).plant.back_emf_damping_nm_s is None
