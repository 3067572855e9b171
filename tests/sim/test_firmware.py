"""Sans-IO tests of sim.firmware: handshake, sessions, SIP/CONFIG/ENCODER, commands, watchdog.

The firmware is driven directly (no I/O) on a manual time base; replies are decoded with the
project's own ``arcos.codec``/``arcos.packets``, so every assertion is on real wire bytes.
"""

from __future__ import annotations

import itertools
import math

import pytest

from powerbot.arcos import commands as C
from powerbot.arcos.codec import encode_packet
from powerbot.arcos.packets import (
    ConfigPacket,
    EncoderPacket,
    Identity,
    Sip,
    SyncReply,
    decode_packet,
)
from powerbot.arcos.params import load_robot_params
from powerbot.sim.firmware import FirmwareConfig, SessionState
from powerbot.sim.handshake import HandshakeRules
from powerbot.sim.lockstep import make_plant
from powerbot.sim.world import Wall, World

from ._harness import Harness

POWERBOT = load_robot_params("powerbot")


def test_handshake_identity_defaults():
    h = Harness()
    assert h.send(b"WMS2\r") == []
    assert h.send(C.sync0()) == [SyncReply(0)]
    assert h.send(C.sync1()) == [SyncReply(1)]
    assert h.send(C.sync2()) == [Identity("PowerBotSim", "Pioneer", "powerbot")]
    assert h.fw.state is SessionState.SYNCED


def test_identity_configurable():
    h = Harness(FirmwareConfig(name="MobileSim", robot_class="Pioneer", subclass="p3dx"))
    h.send(C.sync0()), h.send(C.sync1())
    assert h.send(C.sync2()) == [Identity("MobileSim", "Pioneer", "p3dx")]


def test_lenient_handshake_rules_adopt_client_number_and_ignore_others():
    """MobileSim's reading (HandshakeRules(strict=False), kept for a quirk option); the
    default strict rules are tested in test_handshake.py."""
    h = Harness(FirmwareConfig(watchdog_s=1e6, handshake=HandshakeRules(strict=False)))
    assert h.send(C.sync1()) == [SyncReply(1)]          # out of order: adopted
    assert h.send(C.sync1()) == [SyncReply(1)]
    assert h.send(C.close(1)) == []                     # CLOSE(1) while closed: ignored
    assert h.send(C.vel(0.3)) == []                     # motion while unsynced: ignored
    assert h.fw.stats.ignored["unsynced"] == 2
    assert isinstance(h.send(C.sync2())[0], Identity)


@pytest.mark.parametrize("open_cmd", [C.open_(1), C.open_(None)], ids=["OPEN(1)", "bare"])
def test_sips_start_after_open_with_or_without_argument(open_cmd):
    h = Harness()
    h.handshake()
    assert h.sips(0.5) == []                            # synced but not open: silence
    h.send(open_cmd)
    sips = h.sips(1.0)
    assert 9 <= len(sips) <= 11
    assert all(s.type == 0x32 for s in sips)
    assert not sips[-1].flags & 0x01                   # motors disabled until ENABLE 1
    assert sips[-1].flags & 0x1E == 0x1E               # sonar on at session start


def test_sip_cadence_is_exactly_the_cycle():
    h = Harness(FirmwareConfig(sip_cycle_s=0.05, watchdog_s=1e6))
    h.open()
    h.run(0.2)
    h.log.clear()
    h.run(3.0, step=0.001)
    times = [t for t, p in h.log if isinstance(p, Sip)]
    gaps = [b - a for a, b in itertools.pairwise(times)]
    assert len(times) == 60
    assert max(gaps) == pytest.approx(0.05, abs=1.5e-3)
    assert min(gaps) == pytest.approx(0.05, abs=1.5e-3)


@pytest.mark.parametrize("close_cmd", [C.close(1), C.close(None)], ids=["CLOSE(1)", "bare"])
def test_close_at_any_time_returns_to_sync_wait(close_cmd):
    h = Harness()
    h.open()
    h.send(C.vel(0.5))
    h.run(1.0)
    h.send(close_cmd)
    assert h.fw.state is SessionState.WAIT_SYNC
    assert h.sips(0.5) == []
    assert not h.fw.motors_enabled
    h.open()
    assert len(h.sips(0.5)) >= 4


def test_config_reply_has_nonzero_limits_and_watchdog():
    h = Harness(FirmwareConfig())
    h.open(enable=False)
    rep = [p for p in h.send(C.config_request(1)) if isinstance(p, ConfigPacket)]
    assert len(rep) == 1
    cfg = rep[0]
    assert (cfg.robot_class, cfg.subclass, cfg.name) == ("Pioneer", "powerbot", "PowerBotSim")
    assert cfg.serial != "SIM"
    for f in ("rot_vel_top", "trans_vel_top", "rot_accel_top", "trans_accel_top",
              "rot_vel_max", "trans_vel_max", "rot_accel", "rot_decel", "trans_accel",
              "trans_decel"):
        assert getattr(cfg, f) > 0, f
    assert cfg.watchdog_ms == 2000 and cfg.sip_cycle_ms == 100 and cfg.auto_baud == 2
    assert cfg.trans_vel_max <= cfg.trans_vel_top and cfg.rot_vel_max <= cfg.rot_vel_top


def test_config_reports_session_values_after_setv():
    h = Harness()
    h.open()
    h.send(C.setv(0.6))
    h.send(C.int_command(5, -500))   # SETA -500: decel
    cfg = next(p for p in h.send(C.config_request(1)) if isinstance(p, ConfigPacket))
    assert cfg.trans_vel_max == 600 and cfg.trans_decel == 500 and cfg.trans_accel == 300


def test_motion_needs_enable_and_sip_type_follows_motion():
    h = Harness()
    h.open(enable=False)
    h.send(C.vel(0.5))
    s = h.sips(1.0)[-1]
    assert abs(s.left_vel) < 20 and abs(s.right_vel) < 20 and s.type == 0x32
    h.send(C.enable(True))
    h.send(C.vel(0.5))
    s = h.sips(3.0)[-1]
    assert s.flags & 0x01 and s.type == 0x32    # default: always 0x32 (MobileSim, §5.1)
    assert s.left_vel == pytest.approx(500, abs=15) and s.right_vel == pytest.approx(500, abs=15)
    h.send(C.enable(False))
    s = h.sips(0.3)[-1]
    assert not s.flags & 0x01


@pytest.mark.parametrize("before", [
    C.vel(0.5), C.rvel(math.radians(30)), bytes.fromhex("FAFB06201BF604161F"),  # VEL2
    C.head(math.radians(90)), C.move(1.0)], ids=["VEL", "RVEL", "VEL2", "HEAD", "MOVE"])
def test_enable_does_not_apply_a_setpoint_sent_before_it(before):
    # motors off: a setpoint then is dropped; ENABLE 1 starts from rest, nothing resumes
    h = Harness()
    h.open(enable=False)
    h.send(before)
    h.run(0.3)
    h.send(C.enable(True))
    s = h.sips(1.5)[-1]
    assert s.flags & 0x01
    assert abs(s.left_vel) < 5 and abs(s.right_vel) < 5 and abs(s.rotvel_ddeg_s) < 5
    x, y, th = h.fw.odometry()
    assert math.hypot(x, y) < 0.005 and abs(th) < math.radians(0.5)


def test_setv_caps_vel():
    h = Harness()
    h.open()
    h.send(C.setv(0.4))
    h.send(C.vel(1.0))
    s = h.sips(5.0)[-1]
    assert (s.left_vel + s.right_vel) / 2 == pytest.approx(400, abs=15)


def test_xpos_counts_use_distconv_and_thpos_the_aria_angle_factor():
    h = Harness()
    h.open()
    h.send(C.move(1.0))
    s = h.sips(8.0)[-1]
    # spec §10: with powerbot (DistConv 0.5813) a 1 m move shows ~1720 counts
    assert s.xpos == pytest.approx(1000 / 0.5813, abs=10)
    h.send(C.head(math.radians(90)))
    s = h.sips(6.0)[-1]
    assert s.th_counts * 0.00153 == pytest.approx(math.pi / 2, abs=math.radians(1))
    assert s.th_counts == pytest.approx(round(h.fw.odometry()[2] / 0.00153), abs=1)


def test_rotvel_and_wheel_speeds_are_consistent():
    h = Harness()
    h.open()
    h.send(C.rvel(math.radians(30)))
    s = h.sips(4.0)[-1]
    assert s.rotvel_ddeg_s == pytest.approx(300, abs=10)
    assert s.right_vel > 0 > s.left_vel


def test_vel2_sign_rule_left_negative_high_byte():
    h = Harness()
    h.open()
    # left -100 mm/s, right +200 mm/s: word 0xFB0A -> sent as NINT 1270 (spec §1.6)
    raw = bytes.fromhex("FAFB06201BF604161F")
    h.send(raw)
    s = h.sips(4.0)[-1]
    assert s.left_vel == pytest.approx(-100, abs=10)
    assert s.right_vel == pytest.approx(200, abs=10)


def test_dhead_and_head_turn_in_place():
    h = Harness()
    h.open()
    h.send(C.dhead(math.radians(-45)))
    h.run(5.0)
    x, y, th = h.fw.odometry()
    assert th == pytest.approx(math.radians(-45), abs=math.radians(1))
    assert math.hypot(x, y) < 0.01


def test_stop_decelerates_to_rest():
    h = Harness()
    h.open()
    h.send(C.vel(0.5))
    h.run(3.0)
    h.send(C.stop())
    s = h.sips(3.0)[-1]
    assert abs(s.left_vel) < 20 and abs(s.right_vel) < 20 and s.type == 0x32


def test_watchdog_stops_robot_and_next_command_resumes():
    h = Harness(FirmwareConfig())
    h.open()
    h.send(C.vel(0.5))
    for _ in range(6):               # keep alive for 3 s with PULSEs
        h.run(0.5)
        h.send(C.pulse())
    assert (h.sips(0.2)[-1].left_vel) > 400
    h.run(2.5)                       # > 2 s silence
    assert h.fw.watchdog_tripped
    s = h.sips(3.0)[-1]
    assert abs(s.left_vel) < 20 and abs(s.right_vel) < 20
    assert s.flags & 0x01            # motors still enabled: only halted
    h.send(C.pulse())                # a PULSE feeds the watchdog but does not resume
    assert abs(h.sips(0.5)[-1].left_vel) < 20
    h.send(C.rvel(0.0))              # the next command resumes the stored VEL setpoint
    assert not h.fw.watchdog_tripped
    assert h.sips(1.0)[-1].left_vel > 100


def test_watchdog_time_is_configurable():
    h = Harness(FirmwareConfig(watchdog_s=0.5))
    h.open()
    h.run(0.45)
    assert not h.fw.watchdog_tripped
    h.run(0.1)
    assert h.fw.watchdog_tripped


@pytest.mark.parametrize("number", [55, 57])
def test_estop_command_stops_fast_and_blocks_motion_until_rest(number):
    h = Harness()
    h.open()
    h.send(C.vel(1.0))
    h.run(4.0)
    h.send(C.int_command(number, 1))
    h.send(C.vel(1.0))               # ignored while stopping
    h.run(0.3)
    assert abs(h.fw.plant.sense().left_m_s) < 0.5   # far faster than decel 0.3 m/s^2
    s = h.sips(2.0)[-1]
    assert abs(s.left_vel) < 20
    assert h.fw.stats.ignored.get("estop_active", 0) >= 1
    h.send(C.vel(0.3))               # accepted again once at rest
    assert h.sips(2.0)[-1].left_vel > 100


def test_estop_button_sets_flag_disables_motors_and_refuses_enable():
    h = Harness()
    h.open()
    h.send(C.vel(0.5))
    h.run(2.0)
    h.fw.set_estop_button(True)
    s = h.sips(2.0)[-1]
    assert s.flags & 0x20 and not s.flags & 0x01 and abs(s.left_vel) < 20
    h.send(C.enable(True))
    assert not h.sips(0.2)[-1].flags & 0x01
    h.fw.set_estop_button(False)
    s = h.sips(0.2)[-1]
    assert not s.flags & 0x20 and not s.flags & 0x01   # stays off until ENABLE 1
    h.send(C.enable(True))
    assert h.sips(0.2)[-1].flags & 0x01


def test_bad_checksums_and_garbage_ignored_and_counted():
    h = Harness()
    good = bytearray(C.sync0())
    good[-1] ^= 0xFF
    assert h.send(bytes(good)) == []
    assert h.send(b"\x00\xff\xfa\x13garbage") == []
    assert h.fw.decoder.rejected["bad_checksum"] == 1
    assert sum(h.fw.decoder.rejected.values()) >= 2
    assert h.send(C.sync0()) == [SyncReply(0)]


def test_unknown_commands_ignored_without_harm():
    h = Harness()
    h.open()
    for n in (3, 16, 33, 99, 200, 253, 255):
        assert [p for p in h.send(encode_packet(bytes((n, 0x3B, 1, 0))))
                if not isinstance(p, Sip)] == []
    assert h.fw.stats.ignored["unknown_command"] == 7
    assert h.fw.is_open and len(h.sips(0.5)) >= 4


def test_sonar_toggle_and_flags():
    h = Harness()
    h.open()
    s = h.sips(0.2)[-1]
    # every transducer ARIA's powerbot.p declares (0..30, spec §7), no unknown numbers
    assert [n for n, _ in s.sonar] == [u.number for u in POWERBOT.sonar_units]
    assert s.flags & 0x1E == 0x1E
    h.send(C.sonar(False))
    s = h.sips(0.2)[-1]
    assert s.sonar == () and s.flags & 0x1E == 0


def test_sonar_sees_a_wall_and_sip_fits_200_bytes():
    world = World(walls=(Wall(2.0, -5.0, 2.0, 5.0),))
    h = Harness(world=world)
    h.open()
    h.t += 0.1
    raw = h.fw.poll(h.t)
    pkts = h.dec.feed(raw)
    assert len(pkts) == 1 and pkts[0].raw == raw and len(raw) <= 200
    sip = decode_packet(pkts[0])
    ranges = dict(sip.sonar)
    # nearest of the three rays of the 35-degree transducer is the one at 35 - 7.5 deg
    assert ranges[3] == pytest.approx((2000 - 274) / math.cos(math.radians(27.5)), abs=5)
    assert ranges[6] == pytest.approx(2000 - 332, rel=0.03)   # ~ straight ahead
    assert ranges[20] == 5000                                 # rear: max range
    assert ranges[7] == 5000                                  # placeholder


def test_sonar_per_sip_rotates_through_all_transducers():
    h = Harness(FirmwareConfig(sonar_per_sip=8, watchdog_s=1e6))
    h.open()
    seen = set()
    for s in h.sips(0.4):
        assert len(s.sonar) == 8
        seen |= {n for n, _ in s.sonar}
    assert seen == {u.number for u in POWERBOT.sonar_units}


def test_encoder_packets_one_shot_and_continuous():
    h = Harness()
    h.open()
    h.send(C.encoder(1))
    enc = [p for p in h.run(0.5) if isinstance(p, EncoderPacket)]
    assert len(enc) == 1
    h.send(C.encoder(2))
    h.send(C.vel(0.3))
    out = h.run(2.0)
    enc = [p for p in out if isinstance(p, EncoderPacket)]
    assert len(enc) == len([p for p in out if isinstance(p, Sip)]) >= 19
    assert enc[-1].left_counts > enc[0].left_counts > 0
    h.send(C.encoder(0))
    assert not [p for p in h.run(0.5) if isinstance(p, EncoderPacket)]


def test_battest_and_battery_fault():
    h = Harness()
    h.open()
    assert h.sips(0.2)[-1].battery_dv == 240
    h.send(C.battest(12.3))
    s = h.sips(0.2)[-1]
    assert s.battery_dv == 123 and s.battery_x10 == 123
    h.send(C.battest(0))
    h.fw.set_battery_override(19.0)
    assert h.sips(0.2)[-1].battery_dv == 190


def test_hostbaud_is_a_request_for_the_io_layer():
    h = Harness()
    h.open()
    h.send(C.hostbaud(38400))
    assert h.fw.take_baud_request() == 38400
    assert h.fw.take_baud_request() is None
    h.send(C.close(1))
    assert h.fw.take_baud_request() == 9600     # CLOSE: back to the default host baud


def test_seto_resets_reported_odometry():
    h = Harness()
    h.open()
    h.send(C.vel(0.5))
    h.run(2.0)
    h.send(C.stop())
    h.run(2.0)
    assert h.sips(0.2)[-1].xpos > 100
    h.send(C.seto())
    s = h.sips(0.1)[-1]
    assert abs(((s.xpos + 0x4000) & 0x7FFF) - 0x4000) <= 2 and s.th_counts == 0


def test_reconnect_while_open_aria_style_several_times():
    """A client that vanished leaves the robot open: SYNC0 (= PULSE) gets SIPs back, the
    client sends CLOSE(1) and re-syncs (spec §4.2 step 2, §4.4)."""
    h = Harness()
    h.open()
    for _ in range(4):
        h.fw.connection_lost()
        h.run(0.5)
        replies = h.send(C.sync0()) + h.run(0.2)
        assert any(isinstance(p, Sip) and p.type == 0x32 for p in replies)
        h.send(C.close(1))
        h.run(0.2)          # in-flight SIPs drain
        assert h.run(0.3) == []
        h.handshake()
        h.send(C.open_(1))
        assert len(h.sips(0.5)) >= 4
    assert h.fw.stats.sessions == 5


def test_stall_fault_sets_stall_bit():
    h = Harness()
    h.open()
    h.fw.set_wheel_stall("left", True)
    h.send(C.vel(0.5))
    s = h.sips(2.0)[-1]
    assert s.stall_bumpers & 0x0001


def test_sip_without_tail_option():
    h = Harness(FirmwareConfig(sip_tail=False, watchdog_s=1e6))
    h.open()
    s = h.sips(0.2)[-1]
    assert s.grip_state is None and s.battery_x10 is None and s.rotvel_ddeg_s is None


def test_bumpers_report_wall_contact_by_segment():
    # a wall across the path 1.0 m ahead of the axle; the front ring is 0.369 m ahead
    world = World(walls=(Wall(1.0, -2.0, 1.0, 2.0),))
    h = Harness(world=world)
    h.open()
    assert h.sips(0.2)[-1].stall_bumpers == 0
    h.send(C.move(0.64))
    s = h.sips(6.0)[-1]
    front = (s.stall_bumpers >> 9) & 0x7F
    assert front == 0x7F                    # all 7 front segments touch a straight wall
    assert s.stall_bumpers & 0x00FE == 0    # rear ring clear
    assert h.fw.world.bumper_bits(0.0, 0.0, math.radians(30)) == 0
    # turned 20 deg to the left, only the right-hand (high-numbered) segments touch
    bits = h.fw.world.bumper_bits(1.0 - 0.369 - 0.07, 0.0, math.radians(20))
    segs = [i for i in range(7) if bits >> (9 + i) & 1]
    assert segs and min(segs) > 3


def test_fuzz_never_crashes_and_recovers():
    """Seeded fuzz (spec §10): random bytes and random well-framed commands of every number
    with random arguments, in every state; afterwards a CLOSE and a clean handshake work."""
    import random

    rng = random.Random(1234)
    h = Harness()
    for i in range(3000):
        r = rng.random()
        if r < 0.3:
            data = bytes(rng.randrange(256) for _ in range(rng.randrange(1, 40)))
        elif r < 0.9:
            n = rng.randrange(256)
            kind = rng.choice((None, 0x3B, 0x1B, 0x2B, 0x00))
            arg = b"" if kind is None else bytes((kind,)) + bytes(
                rng.randrange(256) for _ in range(rng.randrange(0, 6)))
            data = encode_packet(bytes((n,)) + arg)
        else:
            data = rng.choice((C.sync0(), C.sync1(), C.sync2(), C.open_(1), C.enable(True)))
        h.send(data)
        if i % 50 == 0:
            h.run(0.05)
    h.run(1.0)
    h.send(C.close(1))
    h.run(0.3)
    h.dec = type(h.dec)()
    h.handshake()
    h.send(C.open_(1))
    assert len(h.sips(0.5)) >= 4


@pytest.mark.parametrize("subclass,counts_per_m", [("powerbot", 1000 / 0.5813),
                                                   ("powerbot-sh", 1000.0),
                                                   ("p3dx", 1000 / 0.485)])
def test_subclass_selects_conversion_factors(subclass, counts_per_m):
    """Spec §10: a 1 m move shows ~1720 counts as "powerbot", 1000 as "powerbot-sh"."""
    params = load_robot_params(subclass)
    plant = make_plant(dist_conv_mm=params.dist_conv_mm)
    h = Harness(FirmwareConfig(subclass=subclass, watchdog_s=1e6), plant=plant)
    h.handshake()
    h.send(C.open_(1))
    h.send(C.enable(True))
    h.send(C.move(1.0))
    s = h.sips(8.0)[-1]
    assert s.xpos == pytest.approx(counts_per_m, abs=10)
    assert {n for n, _ in s.sonar} == {u.number for u in params.sonar_units}


def test_optional_0x33_while_moving():
    h = Harness(FirmwareConfig(sip_moving_type=True, watchdog_s=1e6))
    h.open()
    assert h.sips(0.3)[-1].type == 0x32
    h.send(C.vel(0.4))
    assert h.sips(2.0)[-1].type == 0x33
