"""Raw → SI (spec §5.2-5.3, §7): ARIA's 15-bit unwrap across boundaries, heading unwrap,
sip_to_state field by field, SI → wire helpers."""

from __future__ import annotations

import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from powerbot.arcos.codec import Decoder
from powerbot.arcos.packets import Sip, decode_packet, encode_sip
from powerbot.arcos.params import load_robot_params
from powerbot.arcos.units import (
    OdometryUnwrapper,
    battery_to_dv,
    normalize_angle,
    rotvel_to_ddeg_s,
    sip_to_state,
    th_to_counts,
    vel_to_raw,
    xy_to_counts,
)

POWERBOT = load_robot_params("powerbot")
SIP_EX = bytes.fromhex(
    "FA FB 28 32 E8 03 0C FE 00 04 64 00 78 00 7D 00 00 00 00 1F 00 00 02 00 DC 05 01 C4 09 "
    "00 00 00 FF FF 7D 00 00 17 00 00 00 39 B1")


def test_first_sample_signed_15_bit() -> None:
    u = OdometryUnwrapper()
    assert u.update(0x7FFF, 0x4000, 0)[:2] == (-1, -0x4000)
    u.reset()
    assert u.update(0x3FFF, 0x8001, 0)[:2] == (0x3FFF, 1)  # bit 15 masked off


def test_wrap_forward_and_back() -> None:
    u = OdometryUnwrapper()
    u.update(0x7F00, 0, 0)  # first: -256
    assert u.update(0x0100, 0, 0)[0] == -256 + 0x200  # crossed 0x7FFF → 0
    assert u.update(0x7F00, 0, 0)[0] == -256
    # exactly at the ARIA threshold: +0x1000 is a forward move, +0x1001 is read as backwards
    u.reset()
    u.update(0, 0, 0)
    assert u.update(0x1000, 0, 0)[0] == 0x1000
    u.reset()
    u.update(0, 0, 0)
    assert u.update(0x1001, 0, 0)[0] == 0x1001 - 0x8000


@settings(derandomize=True, max_examples=300)
@given(st.integers(-20000, 20000),
       st.lists(st.integers(-0x1000, 0x1000), min_size=1, max_size=200))
def test_unwrap_tracks_true_counts(start: int, steps: list[int]) -> None:
    """The robot's true position (counts) is continuous; the wire carries it mod 2**15
    (and garbage in bit 15); the unwrapper recovers it exactly for steps within ±4096."""
    u = OdometryUnwrapper()
    true_x = start
    true_y = -start
    # first sample is read as signed 15-bit: only true positions in that range are recovered
    base_x = ((true_x + 0x4000) % 0x8000) - 0x4000
    base_y = ((true_y + 0x4000) % 0x8000) - 0x4000
    x, y, _ = u.update(true_x & 0xFFFF, (true_y & 0x7FFF) | 0x8000, 0)
    assert (x, y) == (base_x, base_y)
    for s in steps:
        true_x += s
        true_y -= s
        x, y, _ = u.update(true_x & 0xFFFF, true_y & 0xFFFF, 0)
        assert x - base_x == true_x - start
        assert y - base_y == true_y + start


@settings(derandomize=True, max_examples=200)
@given(st.floats(-math.pi, math.pi), st.lists(st.floats(-1.0, 1.0), max_size=200),
       st.sampled_from([0.00153, 0.001534, 2 * math.pi / 4096]))
def test_heading_unwrap(start: float, steps: list[float], conv: float) -> None:
    class P:
        angle_conv_rad = conv

    u = OdometryUnwrapper()
    th = start
    _, _, got0 = u.update(0, 0, th_to_counts(th, P), conv)
    assert abs(normalize_angle(got0 - th)) <= conv
    for s in steps:
        th += s
        _, _, got = u.update(0, 0, th_to_counts(th, P), conv)  # wire carries −π…π
        assert got - got0 == pytest.approx(th - start, abs=1.5 * conv)


def test_heading_with_0_4095_range() -> None:
    u = OdometryUnwrapper()
    conv = 2 * math.pi / 4096
    u.update(0, 0, 4090, conv)
    _, _, th = u.update(0, 0, 6, conv)  # wrapped 4095 → 0
    assert th == pytest.approx((4096 + 6) * conv)


def test_sip_to_state_example_packet() -> None:
    (pkt,) = Decoder().feed(SIP_EX)
    sip = decode_packet(pkt)
    s = sip_to_state(sip, POWERBOT, OdometryUnwrapper(), t_s=12.5)
    assert s.t_s == 12.5
    assert s.x_m == pytest.approx(1000 * 0.5813 / 1000)
    assert s.y_m == pytest.approx(-500 * 0.5813 / 1000)
    assert s.th_rad == pytest.approx(1024 * 0.00153)
    assert (s.left_m_s, s.right_m_s, s.v_m_s) == pytest.approx((0.1, 0.12, 0.11))
    assert s.w_rad_s == pytest.approx(math.radians(2.3))  # ROTVEL present
    assert s.battery_v == pytest.approx(12.5)
    assert s.motors_enabled and not s.estop and s.sonar_enabled
    assert s.sonar_m == {0: pytest.approx(1.5), 1: pytest.approx(2.5)}
    assert s.sip is sip and s.flags == 0x1F


def test_w_from_diffconv_without_rotvel() -> None:
    s = sip_to_state(Sip(left_vel=-100, right_vel=100), POWERBOT, OdometryUnwrapper(), 0.0)
    assert s.w_rad_s == pytest.approx(100 * 0.00373)
    assert s.v_m_s == 0.0


def test_battery_prefers_x10() -> None:
    s = sip_to_state(Sip(battery_dv=120, grip_state=0, anport=0, analog=0, digin=0, digout=0,
                         battery_x10=1255), POWERBOT, OdometryUnwrapper(), 0.0)
    assert s.battery_v == pytest.approx(125.5)
    s = sip_to_state(Sip(battery_dv=120), POWERBOT, OdometryUnwrapper(), 0.0)
    assert s.battery_v == pytest.approx(12.0)


def test_stall_bumper_and_flag_bits() -> None:
    sb = 0x0001 | (0b101 << 1) | 0x0100 | (0b11 << 9)
    s = sip_to_state(Sip(stall_bumpers=sb, flags=0x0020), POWERBOT, OdometryUnwrapper(), 0.0)
    assert s.stall_left and s.stall_right
    assert s.bumpers_rear == 0b101 and s.bumpers_front == 0b11
    assert s.estop and not s.motors_enabled and not s.sonar_enabled
    s = sip_to_state(Sip(stall_bumpers=0x0100, flags=1), POWERBOT, OdometryUnwrapper(), 0.0)
    assert not s.stall_left and s.stall_right and s.bumpers_front == 0 and s.motors_enabled


def test_sonar_numbers_without_unit_are_ignored() -> None:
    s = sip_to_state(Sip(sonar=((30, 1000), (31, 2000))), POWERBOT, OdometryUnwrapper(), 0.0)
    assert s.sonar_m == {30: pytest.approx(1.0)}  # powerbot.p has no SonarUnit 31 (§7)


def test_long_drive_stays_continuous() -> None:
    """Drive 2 m/s for 60 s at 10 Hz: XPOS wraps several times, the pose stays continuous."""
    u = OdometryUnwrapper()
    d = Decoder()
    last = None
    for k in range(600):
        x_true = 2.0 * k * 0.1
        raw = encode_sip(Sip(xpos=xy_to_counts(x_true, POWERBOT), th_counts=0))
        (pkt,) = d.feed(raw)
        s = sip_to_state(decode_packet(pkt), POWERBOT, u, k * 0.1)
        assert s.x_m == pytest.approx(x_true, abs=1e-3)
        if last is not None:
            assert s.x_m - last == pytest.approx(0.2, abs=1e-3)
        last = s.x_m
    assert last == pytest.approx(119.8, abs=1e-3)  # > 6 wraps of 19.05 m


def test_si_to_wire_helpers() -> None:
    assert xy_to_counts(1.0, POWERBOT) == round(1000 / 0.5813)  # ≈ 1720 counts (§10)
    assert xy_to_counts(-0.001 * 0.5813, POWERBOT) == 0x7FFF
    assert th_to_counts(math.pi / 2, POWERBOT) == round((math.pi / 2) / 0.00153)
    assert vel_to_raw(-0.25, POWERBOT) == -250
    assert rotvel_to_ddeg_s(math.radians(2.3)) == 23
    assert battery_to_dv(12.96) == 130
    assert normalize_angle(math.pi) == pytest.approx(-math.pi)
    assert normalize_angle(-3 * math.pi / 2) == pytest.approx(math.pi / 2)
