"""Robot variants (sim.variants): parsing, what each does to the one model and the plant, the
command latency and the kinematic plant, SIP jitter (issue 15)."""

from __future__ import annotations

import itertools
import math
import subprocess
import sys

import pytest

from powerbot.model.robot import PhysicalParams
from powerbot.sim.faults import FaultInjector
from powerbot.sim.lockstep import LockstepRobot, VirtualClock, make_plant, variant_faults
from powerbot.sim.plant import Plant, PlantConfig
from powerbot.sim.variants import MATRIX, VariantError, apply_variants, parse_variants

P, C = PhysicalParams(), PlantConfig()


@pytest.mark.parametrize("spec, expected", [
    ("latency:5", "in \\[0, 3\\]"), ("latency:1.5", "whole number"), ("bogus", "one of"),
    ("kinematic:1", "takes no value"), ("payload:x", "a number"), ("payload:40", "-30"),
])
def test_bad_specs_say_what_was_wrong(spec, expected):
    with pytest.raises(VariantError, match=expected):
        parse_variants(spec)


def test_every_matrix_variant_parses_and_composes():
    for specs in MATRIX.values():
        apply_variants(specs, P, C)
    v = parse_variants(["latency:1,payload:-30", "kinematic"])
    assert [str(x) for x in v] == ["latency:1", "payload:-30", "kinematic"]


def test_what_the_variants_change():
    b = apply_variants(["payload:30", "wheel-radius:-5", "track:5", "torque-limit:1.5",
                        "slow-pid:4", "latency:2", "reaction:0.03", "sip-jitter:0.01"], P, C)
    assert b.physical.mass_kg == pytest.approx(130 * 1.3)
    assert b.physical.yaw_inertia_kg_m2 == pytest.approx(12.6 * 1.3)
    assert b.physical.wheel_radius_m == pytest.approx(0.135 * 0.95)
    assert b.physical.half_track_m == pytest.approx(0.313 * 1.05)
    # the firmware keeps the nominal geometry for its odometry (a calibration error)
    assert b.physical.wheel_radius_m * b.plant.odometry_radius_scale == pytest.approx(0.135)
    assert b.physical.half_track_m * b.plant.odometry_track_scale == pytest.approx(0.313)
    assert b.plant.motor_torque_limit_nm == 1.5 and b.plant.pid_pole_rad_s == 4
    assert b.plant.command_delay_s == pytest.approx(2 * 0.1 + 0.03)
    assert b.faults == ("jitter:0.01",)
    m = apply_variants(["mobilesim"], P, C).plant
    assert m.kinematic and m.command_delay_s == pytest.approx(0.2)
    assert apply_variants([], P, C).plant == C


def _first_motion_tick(plant: Plant) -> int:
    plant.set_velocity(0.3, 0.0)
    for k in range(1, 100):
        plant.advance(0.01)
        if plant.truth().v_m_s > 1e-4:
            return k
    return -1


def test_command_latency_delays_the_response_by_whole_cycles():
    base = _first_motion_tick(Plant(P, C))
    late = _first_motion_tick(Plant(P, PlantConfig(command_delay_s=0.2)))
    assert base == 1 and late == base + 20


def test_estop_is_never_delayed():
    plant = Plant(P, PlantConfig(command_delay_s=0.3))
    plant.set_velocity(0.3, 0.0)
    plant.advance(2.0)
    assert plant.truth().v_m_s > 0.25
    plant.set_velocity(0.5, 0.0)       # still in the pipeline ...
    plant.emergency_stop()             # ... and dropped by the e-stop
    plant.advance(3.0)
    assert abs(plant.truth().v_m_s) < 1e-3


def test_kinematic_plant_follows_the_profile_exactly():
    plant = Plant(P, PlantConfig(kinematic=True))
    plant.set_velocity(0.3, 0.2)
    plant.advance(0.5)
    tr = plant.truth()
    assert tr.v_m_s == pytest.approx(0.15, abs=1e-9)        # 0.3 m/s^2 for 0.5 s
    assert tr.tau_r_nm == 0.0 and not tr.saturated_r
    plant.advance(5.0)
    tr = plant.truth()
    assert tr.v_m_s == pytest.approx(0.3) and tr.w_rad_s == pytest.approx(0.2)
    # the pose is the model's kinematics: a circle of radius v/w about the start
    dyn = Plant(P, C)
    dyn.set_velocity(0.3, 0.2)
    dyn.advance(5.5)
    assert math.dist(plant.true_pose()[:2], dyn.true_pose()[:2]) < 0.05


def test_sip_jitter_delays_packets_without_reordering():
    inj = FaultInjector(["jitter:0.02"], seed=3, t0=0.0)
    dues = []
    for k in range(200):
        dues += [d for d, _ in inj.outgoing([bytes([k])], 0.1 * k)]
    late = [d - 0.1 * k for k, d in enumerate(dues)]
    assert all(b >= a for a, b in itertools.pairwise(dues))
    assert 0.0 <= min(late) and max(late) <= 0.02 + 1e-12 and max(late) > 0.015
    assert variant_faults(["sip-jitter:0.02"]) == ["jitter:0.02"]


def test_lockstep_robot_takes_variants():
    robot = LockstepRobot(VirtualClock(), variants=["payload:30", "sip-jitter:0.01"])
    assert robot.plant.params.mass_kg == pytest.approx(169.0)
    assert any(s.kind == "jitter" for s in robot.faults.specs)
    assert make_plant("default", variants=["mobilesim"]).config.kinematic


def test_sim_cli_rejects_a_bad_variant_with_one_line():
    p = subprocess.run([sys.executable, "-m", "powerbot.app.cli", "sim", "--tcp",
                        "127.0.0.1:0", "--robot-variant", "latency:9"],
                       check=False, capture_output=True, text=True, timeout=30)
    assert p.returncode == 2
    assert "latency:9" in p.stderr and "Traceback" not in p.stderr


def test_run_cli_rejects_a_bad_variant_and_a_variant_with_a_url(tmp_path):
    base = [sys.executable, "-m", "powerbot.app.cli", "run", "--log",
            str(tmp_path / "r.jsonl")]
    p = subprocess.run([*base, "--lockstep", "--robot-variant", "payload:99"],
                       check=False, capture_output=True, text=True, timeout=30)
    assert p.returncode == 2 and "--robot-variant" in p.stderr and "Traceback" not in p.stderr
    p = subprocess.run([*base, "tcp://127.0.0.1:9", "--robot-variant", "mobilesim"],
                       check=False, capture_output=True, text=True, timeout=30)
    assert p.returncode == 2 and "embedded simulator" in p.stderr
