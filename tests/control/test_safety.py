"""``control.safety``: speed and rate clamps, counting and logging, NaN refusal, limits."""

from __future__ import annotations

import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from structlog.testing import capture_logs

from powerbot.arcos.limits import Limits
from powerbot.control.safety import CLAMP_KINDS, SafetyGate

LIM = Limits(v_max_m_s=1.0, w_max_rad_s=2.0, accel_m_s2=0.5, decel_m_s2=1.0,
             rot_accel_rad_s2=1.0, rot_decel_rad_s2=2.0)


def test_speed_bounds_clamp_count_and_log():
    gate = SafetyGate(LIM, rate_limit=False)
    with capture_logs() as logs:
        res = gate.apply(3.0, -5.0, 0.1)
    assert (res.v, res.w) == (1.0, -2.0)
    assert res.clamps == ("v_max", "w_max") and not res.fault
    assert gate.counts["v_max"] == 1 and gate.counts["w_max"] == 1 and gate.total == 2
    assert [e["event"] for e in logs] == ["clamp"]
    # info: each clamp is logged, yet a saturated run must not flood a warning-level console
    assert logs[0]["log_level"] == "info" and logs[0]["kinds"] == ["v_max", "w_max"]
    assert logs[0]["v_req"] == 3.0 and logs[0]["v"] == 1.0


def test_within_limits_passes_unchanged_and_silent():
    gate = SafetyGate(LIM)
    with capture_logs() as logs:
        res = gate.apply(0.04, -0.05, 0.1)
    assert (res.v, res.w, res.clamps) == (0.04, -0.05, ())
    assert logs == [] and gate.total == 0


def test_acceleration_ramp_from_rest():
    gate = SafetyGate(LIM)
    vs = [gate.apply(1.0, 0.0, 0.1).v for _ in range(25)]
    assert vs[:3] == pytest.approx([0.05, 0.10, 0.15])
    assert vs[-1] == 1.0  # reached after 20 ticks of 0.05
    assert gate.counts["accel"] == 19


def test_deceleration_uses_decel_and_zero_crossing_splits_the_step():
    gate = SafetyGate(LIM)
    gate.reset(0.5, 0.0)
    r = gate.apply(0.0, 0.0, 0.1)
    assert r.v == pytest.approx(0.4) and r.clamps == ("decel",)
    gate.reset(0.05, 0.0)
    # 0.05 s to stop at 1 m/s^2, the remaining 0.05 s speeding up backwards at 0.5 m/s^2
    r = gate.apply(-1.0, 0.0, 0.1)
    assert r.v == pytest.approx(-0.025) and r.clamps == ("accel",)
    gate.reset(0.0, 1.0)
    r = gate.apply(0.0, -2.0, 0.1)
    assert r.w == pytest.approx(0.8) and r.clamps == ("rot_decel",)
    gate.reset(0.0, 0.0)
    r = gate.apply(0.0, 2.0, 0.1)
    assert r.w == pytest.approx(0.1) and r.clamps == ("rot_accel",)


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
def test_nonfinite_command_is_a_stop_and_a_fault(bad):
    gate = SafetyGate(LIM)
    gate.reset(0.5, 0.5)
    with capture_logs() as logs:
        res = gate.apply(bad, 0.1, 0.1)
        res2 = gate.apply(0.2, bad, 0.1)
    assert (res.v, res.w) == (0.0, 0.0) and res.fault and res.clamps == ("nonfinite",)
    assert (res2.v, res2.w) == (0.0, 0.0) and res2.fault
    assert gate.counts["nonfinite"] == 2
    assert [(e["event"], e["log_level"]) for e in logs] == [("fault", "error")] * 2


def test_after_a_nonfinite_fault_the_next_command_ramps_up_from_rest():
    # the fault sent a stop: the next good command must not jump back to the old speed
    gate = SafetyGate(LIM)
    gate.reset(0.8, 1.5)
    assert gate.apply(math.nan, 0.0, 0.1).fault
    r = gate.apply(0.8, 1.5, 0.1)
    assert r.v == pytest.approx(LIM.accel_m_s2 * 0.1)
    assert r.w == pytest.approx(LIM.rot_accel_rad_s2 * 0.1)
    assert r.clamps == ("accel", "rot_accel")


@pytest.mark.parametrize("dt", [-1.0, -1e-3])
def test_a_negative_dt_allows_no_change(dt):
    # a clock that stepped back gives no time to accelerate or brake in
    gate = SafetyGate(LIM)
    r = gate.apply(1.0, 2.0, dt)
    assert (r.v, r.w) == (0.0, 0.0) and r.clamps == ("accel", "rot_accel")
    gate.reset(0.5, -1.0)
    r = gate.apply(0.0, 0.0, dt)
    assert (r.v, r.w) == (0.5, -1.0) and r.clamps == ("decel", "rot_decel")


@settings(max_examples=300, deadline=None, derandomize=True)
@given(st.lists(st.tuples(st.floats(-10, 10), st.floats(-10, 10), st.floats(0.001, 0.5)),
                min_size=1, max_size=30))
def test_property_output_within_speed_and_rate_bounds(seq):
    gate = SafetyGate(LIM)
    pv = pw = 0.0
    for v, w, dt in seq:
        r = gate.apply(v, w, dt)
        assert abs(r.v) <= LIM.v_max_m_s + 1e-12 and abs(r.w) <= LIM.w_max_rad_s + 1e-12
        # never faster than the larger of the two rates allows
        assert abs(r.v - pv) <= max(LIM.accel_m_s2, LIM.decel_m_s2) * dt + 1e-9
        assert abs(r.w - pw) <= max(LIM.rot_accel_rad_s2, LIM.rot_decel_rad_s2) * dt + 1e-9
        assert (r.v != min(max(v, -1.0), 1.0)) <= any(k in r.clamps for k in ("accel", "decel"))
        pv, pw = r.v, r.w
    assert set(gate.counts) == set(CLAMP_KINDS)


def _robot_limits():
    from powerbot.arcos.limits import compute_limits
    from powerbot.arcos.packets import ConfigPacket
    from powerbot.arcos.params import load_robot_params

    cfg = ConfigPacket(trans_vel_top=2000, rot_vel_top=360, trans_accel_top=1000,
                       rot_accel_top=300, trans_vel_max=1000, rot_vel_max=100,
                       trans_accel=300, trans_decel=300, rot_accel=100, rot_decel=100)
    return compute_limits(cfg, load_robot_params("powerbot"))


def test_limits_for_unset_config_keeps_robot_limits():
    from powerbot.app.config import LimitsConfig
    from powerbot.control.safety import limits_for

    assert limits_for(LimitsConfig(), _robot_limits()) is None


def test_limits_for_overrides_and_caps_at_absolute():
    from powerbot.app.config import LimitsConfig
    from powerbot.control.safety import limits_for

    robot = _robot_limits()
    lim = limits_for(LimitsConfig(v_max_m_s=1.5, w_max_rad_s=50.0 / 57.3), robot)
    assert lim.v_max_m_s == 1.5 and math.isclose(lim.w_max_rad_s, 50.0 / 57.3)
    assert lim.accel_m_s2 == robot.accel_m_s2  # unset fields stay the robot's current ones
    # above the absolute (Top 2000 mm/s) is lowered to it
    assert limits_for(LimitsConfig(v_max_m_s=5.0), robot).v_max_m_s == 2.0
    assert limits_for(LimitsConfig(accel_m_s2=9.0), robot).accel_m_s2 == 1.0


@pytest.mark.parametrize("prev, target, dt, out, clamps", [
    (0.0, 0.05, 0.1, 0.05, ()),          # speed-up by exactly accel*dt: no clamp
    (0.5, 0.45, 0.1, 0.45, ()),          # slowing, within decel*dt: straight there
    (0.5, 0.25, 0.25, 0.25, ()),         # slowing by exactly decel*dt: no clamp
    (0.05, -0.025, 0.1, -0.025, ()),     # through zero, exactly what the rest of dt allows
    (0.05, -1.0, 0.1, -0.025, ("accel",)),
    # each branch on both signs, and at |v| = 1 (so no constant in a sign test can hide)
    (0.3, 0.5, 0.1, 0.35, ("accel",)), (-0.3, -0.5, 0.1, -0.35, ("accel",)),
    (-0.5, -0.45, 0.1, -0.45, ()),
    (1.0, 0.5, 0.1, 0.9, ("decel",)), (-1.0, -0.5, 0.1, -0.9, ("decel",)),
    (1.05, 1.0, 0.1, 1.0, ()), (-1.05, -1.0, 0.1, -1.0, ()),
])
def test_rate_limit_boundaries(prev, target, dt, out, clamps):
    gate = SafetyGate(LIM)
    gate.reset(prev, 0.0)
    r = gate.apply(target, 0.0, dt)
    assert r.v == pytest.approx(out, abs=1e-15) and r.clamps == clamps


def test_limits_for_starts_from_the_robot_and_warns_only_about_a_robot():
    # a robot unlike the Limits defaults (TransVelTop 1500, accel 0.5 / decel 0.4)
    from powerbot.app.config import LimitsConfig
    from powerbot.arcos.limits import compute_limits
    from powerbot.arcos.packets import ConfigPacket
    from powerbot.arcos.params import load_robot_params
    from powerbot.control.safety import limits_for

    cfg = ConfigPacket(trans_vel_top=1500, rot_vel_top=360, trans_accel_top=1000,
                       rot_accel_top=300, trans_vel_max=1000, rot_vel_max=100,
                       trans_accel=500, trans_decel=400, rot_accel=100, rot_decel=100)
    robot = compute_limits(cfg, load_robot_params("powerbot"))
    with capture_logs() as logs:
        lim = limits_for(LimitsConfig(v_max_m_s=5.0), robot)
    assert lim.v_max_m_s == pytest.approx(1.5)      # capped at this robot's top
    assert (lim.accel_m_s2, lim.decel_m_s2) == pytest.approx((0.5, 0.4))  # the robot's own
    assert [(e["event"], e["fields"]) for e in logs] == [("limits_capped", ["v_max_m_s"])]
    with capture_logs() as logs:
        assert limits_for(LimitsConfig(v_max_m_s=5.0), None).v_max_m_s == Limits().v_top_m_s
    assert logs == []  # not connected: nothing to warn about yet


def test_gate_result_is_frozen_and_slotted():
    import dataclasses

    r = SafetyGate(LIM).apply(0.0, 0.0, 0.1)
    with pytest.raises(dataclasses.FrozenInstanceError):
        r.v = 1.0  # type: ignore[misc]
    assert not hasattr(r, "__dict__")
