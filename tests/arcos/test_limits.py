"""arcos.limits: the one Limits class and ARIA's policy for filling it (§6.1)."""

from __future__ import annotations

import dataclasses
import math

import pytest

from powerbot.arcos.limits import Limits, compute_limits
from powerbot.arcos.packets import ConfigPacket
from powerbot.arcos.params import load_robot_params

CFG = ConfigPacket(rot_vel_top=360, trans_vel_top=2000, rot_accel_top=300,
                   trans_accel_top=2000, rot_vel_max=100, trans_vel_max=1000, rot_accel=100,
                   rot_decel=90, trans_accel=300, trans_decel=500, sip_cycle_ms=100)
POWERBOT = load_robot_params("powerbot")


def test_tops_and_current_come_from_config():
    lim = compute_limits(CFG, POWERBOT)
    assert (lim.v_top_m_s, lim.accel_top_m_s2) == pytest.approx((2.0, 2.0))
    assert lim.w_top_rad_s == pytest.approx(math.radians(360))
    assert lim.rot_accel_top_rad_s2 == pytest.approx(math.radians(300))
    assert (lim.v_max_m_s, lim.accel_m_s2, lim.decel_m_s2) == pytest.approx((1.0, 0.3, 0.5))
    assert lim.w_max_rad_s == pytest.approx(math.radians(100))
    assert lim.rot_decel_rad_s2 == pytest.approx(math.radians(90))


def test_a_nonzero_param_file_value_overrides_config_as_aria_does():
    assert POWERBOT.trans_vel_max_m_s == 0  # the shipped file leaves it to the firmware
    p = dataclasses.replace(POWERBOT, trans_vel_max_m_s=0.7, trans_accel_m_s2=0.2)
    lim = compute_limits(CFG, p)
    assert lim.v_max_m_s == pytest.approx(0.7) and lim.accel_m_s2 == pytest.approx(0.2)
    assert lim.decel_m_s2 == pytest.approx(0.5)  # CONFIG's where the file says 0


def test_without_config_the_param_file_maxima_and_aria_defaults():
    p3 = load_robot_params("p3dx")
    lim = compute_limits(None, p3)
    assert lim.v_top_m_s == pytest.approx(2.2) and lim.v_max_m_s == pytest.approx(2.2)
    assert lim.w_top_rad_s == pytest.approx(math.radians(500))
    assert lim.accel_top_m_s2 == pytest.approx(1.0)
    assert lim.rot_accel_top_rad_s2 == pytest.approx(math.radians(100))


def test_user_settings_override_and_are_capped_at_the_tops():
    lim = compute_limits(CFG, POWERBOT, user={"v_max_m_s": 1.5, "accel_m_s2": 9.0})
    assert lim.v_max_m_s == pytest.approx(1.5) and lim.accel_m_s2 == pytest.approx(2.0)


def test_current_never_above_top_and_wheel_bound_follows_v_max():
    cfg = dataclasses.replace(CFG, trans_vel_max=5000)
    lim = compute_limits(cfg, POWERBOT)
    assert lim.v_max_m_s == pytest.approx(2.0)
    assert lim.wheel_max_m_s <= lim.v_max_m_s


def test_tightened_caps_at_tops_and_rejects_unknown_fields():
    lim = compute_limits(CFG, POWERBOT)
    t = lim.tightened(v_max_m_s=5.0, w_max_rad_s=0.5)
    assert t.v_max_m_s == pytest.approx(2.0) and t.w_max_rad_s == 0.5
    assert lim.above_top(v_max_m_s=5.0, w_max_rad_s=0.5) == ["v_max_m_s"]
    assert t.v_top_m_s == lim.v_top_m_s  # tops never move
    assert lim.tightened(v_max_m_s=0.1).wheel_max_m_s == pytest.approx(0.1)
    with pytest.raises(ValueError, match="v_top_m_s"):
        lim.tightened(v_top_m_s=9.0)
    tops = lim.at_tops()
    assert (tops.v_max_m_s, tops.accel_m_s2) == pytest.approx((2.0, 2.0))


def test_validation_names_the_field():
    with pytest.raises(ValueError, match="v_max_m_s"):
        Limits(v_max_m_s=0.0)
    with pytest.raises(ValueError, match="accel_m_s2"):
        Limits(accel_m_s2=math.nan)


def test_the_client_and_control_share_the_one_class():
    from powerbot.arcos import client
    from powerbot.control import safety

    assert client.Limits is Limits and safety.Limits is Limits
