"""The simulated laser (sim/laser.py) as ARIA's ArSimulatedLaser asks for it (spec §9.5):
golden bytes of the 0x60/0x61 layout, then our packets decoded with our own codec and checked
against ranges cast independently (brute force over every wall) from the TRUE pose."""

from __future__ import annotations

import math
import pathlib
import struct

import pytest

from powerbot.arcos import commands as C
from powerbot.arcos.checksum import checksum
from powerbot.arcos.codec import Decoder
from powerbot.arcos.commands import encode_command
from powerbot.arcos.packets import SimLaserPacket, decode_packet, encode_sim_laser
from powerbot.sim.firmware import FirmwareConfig, load_firmware_params
from powerbot.sim.laser import LaserConfig, SimLaser
from powerbot.sim.lockstep import LockstepRobot, VirtualClock
from powerbot.sim.mapfile import load_map
from powerbot.sim.world import Bumpers, World, sonar_units

from ._raycast import ray_segment as _ray_segment

ROOT = pathlib.Path(__file__).resolve().parents[2]
EXAMPLE = ROOT / "etc" / "maps" / "corridor-rooms.map"


def _frame(body: bytes) -> bytes:
    ck = checksum(body)
    return bytes((0xFA, 0xFB, len(body) + 2)) + body + bytes((ck >> 8, ck & 0xFF))


def test_golden_extended_packet_layout():
    # 0x61: u16 total, u16 first, u8 count, count x (u16 range, u8 refl, u8 0, u8 0),
    # u8 laser index, u8 flags (spec §9.5)
    body = (b"\x61" + struct.pack("<HHB", 181, 32, 2) + struct.pack("<HBBB", 1500, 0, 0, 0)
            + struct.pack("<HBBB", 65535, 7, 0, 0) + b"\x00\x01")
    pkt = SimLaserPacket(True, 181, 32, (1500, 65535), (0, 7), laser_index=0, flags=1)
    assert encode_sim_laser(pkt) == _frame(body)
    dec = decode_packet(Decoder().feed(_frame(body))[0])
    assert dec == pkt


def test_golden_basic_packet_layout_and_truncation():
    # 0x60: i16 x, i16 y, i16 th, u16 total, u16 first, u8 count, count x u16 range
    body = b"\x60" + struct.pack("<hhhHHB", -1200, 3400, -90, 361, 0, 3) + struct.pack(
        "<HHH", 10, 20, 30)
    pkt = SimLaserPacket(False, 361, 0, (10, 20, 30), x=-1200, y=3400, th=-90)
    assert encode_sim_laser(pkt) == _frame(body)
    assert decode_packet(Decoder().feed(_frame(body))[0]) == pkt
    cut = decode_packet(Decoder().feed(_frame(body[:-3]))[0])   # 1.5 readings lost
    assert cut.ranges_mm == (10,) and cut.total == 361           # a cut reading is dropped


def _robot(laser: SimLaser | None, pose=(2.0, 6.25, 0.3)) -> tuple[LockstepRobot, World]:
    params = load_firmware_params("powerbot")
    m = load_map(EXAMPLE)
    world = World(walls=tuple(m.walls()), sonar=sonar_units(params, "powerbot"),
                  bumpers=Bumpers.from_params(params))
    clock = VirtualClock()
    robot = LockstepRobot(clock, config=FirmwareConfig(watchdog_s=1e6), world=world,
                          initial_pose=pose, laser=laser)
    return robot, world


def _session(robot: LockstepRobot, *extra: bytes):
    tr = robot.transport()
    for cmd in (C.sync0(), C.sync1(), C.sync2(), C.open_(1), *extra):
        tr.write(cmd)
    return tr


def _read_packets(tr, duration_s: float) -> list:
    dec = Decoder()
    out = []
    end = tr._robot.clock.now() + duration_s
    while tr._robot.clock.now() < end:
        out += [decode_packet(p) for p in dec.feed(tr.read(end - tr._robot.clock.now()))]
    return out


def _aria_laser_commands(start: int, end: int, inc_x100: int, mode: int) -> list[bytes]:
    return [encode_command(36, start), encode_command(37, end), encode_command(38, inc_x100),
            encode_command(35, mode)]


def _brute_scan(world: World, pose, cfg: LaserConfig, start_deg: float, inc_deg: float,
                n: int) -> list[float]:
    x, y, th = pose
    lx = x + math.cos(th) * cfg.x_m - math.sin(th) * cfg.y_m
    ly = y + math.sin(th) * cfg.x_m + math.cos(th) * cfg.y_m
    out = []
    for i in range(n):
        a = th + cfg.th_rad + math.radians(start_deg + i * inc_deg)
        r = min([cfg.max_range_m] + [_ray_segment(lx, ly, math.cos(a), math.sin(a), w)
                                     for w in world.walls])
        out.append(r)
    return out


def _scans(packets: list) -> list[list[int]]:
    """Whole scans assembled from consecutive laser packets (first index 0 starts one)."""
    scans, cur = [], None
    for p in packets:
        if not isinstance(p, SimLaserPacket):
            continue
        assert len(p.ranges_mm) <= 32
        if p.first == 0:
            cur = []
            scans.append(cur)
        assert cur is not None and p.first == len(cur)
        cur += p.ranges_mm
    return [s for s in scans if len(s) == packets_total(packets)]


def packets_total(packets: list) -> int:
    return next(p.total for p in packets if isinstance(p, SimLaserPacket))


@pytest.mark.parametrize("inc_x100, total", [(100, 181), (50, 361)])
def test_laser_packets_decode_to_the_true_ranges(inc_x100, total):
    cfg = LaserConfig.from_params(load_firmware_params("powerbot"))
    assert cfg.x_m == pytest.approx(0.251)              # the param file's laser pose
    robot, world = _robot(SimLaser(cfg))
    tr = _session(robot, *_aria_laser_commands(-90, 90, inc_x100, 2))
    pkts = _read_packets(tr, 0.55)
    sips = [p for p in pkts if type(p).__name__ == "Sip"]
    lasers = [p for p in pkts if isinstance(p, SimLaserPacket)]
    assert len(sips) >= 4
    assert all(p.extended and p.total == total and p.laser_index == 0 for p in lasers)
    assert len(lasers) == len(sips) * math.ceil(total / 32)     # one whole scan per SIP
    scans = _scans(pkts)
    assert len(scans) == len(sips)
    truth = robot.truth()
    pose = (truth["x_a_m"], truth["y_a_m"], truth["phi_rad"])
    want = _brute_scan(world, pose, cfg, -90.0, inc_x100 / 100.0, total)
    for got, w in zip(scans[-1], want, strict=True):
        assert got == pytest.approx(w * 1000.0, abs=0.5 + 1e-6)
    # a real scene, not max range everywhere: the corridor walls are 1-3 m away
    assert min(scans[-1]) < 1500 and sorted(scans[-1])[total // 2] < 20000


def test_noise_stays_within_its_spread_and_the_basic_packet_carries_odometry():
    cfg = LaserConfig.from_params(load_firmware_params("powerbot"), noise_m=0.01)
    robot, world = _robot(SimLaser(cfg, seed=4), pose=(5.0, 6.0, math.radians(90)))
    tr = _session(robot, *_aria_laser_commands(-90, 90, 100, 1))
    pkts = _read_packets(tr, 0.25)
    lasers = [p for p in pkts if isinstance(p, SimLaserPacket)]
    assert lasers and not any(p.extended for p in lasers)
    ox, oy, oth = robot.firmware.odometry()                     # standing still
    assert {(p.x, p.y, p.th) for p in lasers} == {
        (round(ox * 1000), round(oy * 1000), round(math.degrees(oth)))}
    truth = robot.truth()
    want = _brute_scan(world, (truth["x_a_m"], truth["y_a_m"], truth["phi_rad"]), cfg, -90.0,
                       1.0, 181)
    got = _scans(pkts)[-1]
    err = [g - w * 1000.0 for g, w in zip(got, want, strict=True) if w < cfg.max_range_m]
    assert max(abs(e) for e in err) < 50.0                     # 5 sigma
    assert any(abs(e) > 1.0 for e in err)                      # the noise is really there


def test_sim_lrf_commands_close_and_no_laser():
    robot, _ = _robot(SimLaser())
    tr = _session(robot, encode_command(231, -45), encode_command(232, 45),
                  encode_command(233, 50), encode_command(230, 1))
    lasers = [p for p in _read_packets(tr, 0.25) if isinstance(p, SimLaserPacket)]
    assert lasers and {p.total for p in lasers} == {181} and not lasers[0].extended
    tr.write(C.close(1))
    assert not [p for p in _read_packets(tr, 0.3) if isinstance(p, SimLaserPacket)]
    tr.write(C.sync0())
    tr.write(C.sync1())
    tr.write(C.sync2())
    tr.write(C.open_(1))                      # a new session starts with the laser off
    assert not [p for p in _read_packets(tr, 0.3) if isinstance(p, SimLaserPacket)]
    bare, _ = _robot(None)
    tr = _session(bare, *_aria_laser_commands(-90, 90, 100, 2))
    assert not [p for p in _read_packets(tr, 0.3) if isinstance(p, SimLaserPacket)]


def test_default_identity_is_not_a_simulator():
    # ARIA takes its simulated-laser path only for the name MobileSim or serial SIM (§4.6):
    # that stays a choice of --name / --serial
    cfg = FirmwareConfig()
    assert cfg.name.lower() != "mobilesim" and cfg.serial != "SIM"


@pytest.mark.slow
def test_served_over_tcp_the_scan_matches_the_truth():
    """``powerbot sim --map --name MobileSim`` on a real socket: our own client asks as ARIA
    does, and the decoded 0.5 deg scan equals the ranges cast from the RobotHome."""
    import json
    import subprocess
    import sys
    import time

    from powerbot.arcos.client import ArcosClient
    from powerbot.arcos.commands import sim_laser_request

    proc = subprocess.Popen([sys.executable, "-m", "powerbot.app.cli", "sim", "--tcp",
                             "127.0.0.1:0", "--map", str(EXAMPLE), "--name", "MobileSim"],
                            cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL,
                            text=True)
    got: list = []
    try:
        ready = json.loads(proc.stdout.readline())
        with ArcosClient.open(f"tcp://{ready['tcp']}",
                              on_rx=lambda pkt, _t: got.append(decode_packet(pkt))) as c:
            c.connect(timeout_s=10.0)
            assert c.identity.name == "MobileSim"
            for data in sim_laser_request(-90, 90, 0.5):
                c.send_raw(data, "laser")
            end = time.monotonic() + 1.0
            while time.monotonic() < end:
                c.poll(0.1)
    finally:
        proc.terminate()
        proc.wait(10)
    lasers = [p for p in got if isinstance(p, SimLaserPacket)]
    assert lasers and all(p.total == 361 and len(p.ranges_mm) <= 32 for p in lasers)
    scan = _scans(got)[-1]
    m = load_map(EXAMPLE)
    world = World(walls=tuple(m.walls()))
    cfg = LaserConfig.from_params(load_firmware_params("powerbot"))
    want = _brute_scan(world, m.start_pose(), cfg, -90.0, 0.5, 361)
    assert scan == pytest.approx([w * 1000.0 for w in want], abs=0.5 + 1e-6)


@pytest.mark.parametrize("total", [1, 31, 32, 33, 181, 361])
@pytest.mark.parametrize("extended", [True, False])
def test_scan_encoder_makes_the_codecs_bytes(total, extended):
    """``sim.laser.encode_scan`` (the whole scan in one numpy conversion) writes, packet for
    packet, the bytes of the reference encoder ``arcos.packets.encode_sim_laser``."""
    import numpy as np

    from powerbot.sim.laser import encode_scan

    rng = np.random.default_rng(total)
    mm = rng.integers(0, 65536, total)
    mm[0], mm[-1] = 0, 65535
    odo = (-32768, 1234, -179)
    got = encode_scan(mm, extended, odo)
    want = []
    for first in range(0, total, 32):
        chunk = tuple(int(v) for v in mm[first:first + 32])
        if extended:
            pkt = SimLaserPacket(True, total, first, chunk, (0,) * len(chunk), laser_index=0,
                                 flags=0)
        else:
            pkt = SimLaserPacket(False, total, first, chunk, x=odo[0], y=odo[1], th=odo[2])
        want.append(encode_sim_laser(pkt))
    assert got == want


def test_a_robot_at_rest_is_cast_once_and_a_moving_one_every_scan():
    robot, _ = _robot(SimLaser(LaserConfig(noise_m=0.01)))
    tr = _session(robot, *_aria_laser_commands(-90, 90, 100, 2))
    scans = _scans(_read_packets(tr, 0.55))
    laser = robot.firmware.laser
    assert laser is not None and laser.scans >= 5 and laser.casts == 1
    assert scans[-1] != scans[-2]                    # the noise is drawn afresh each scan
    tr.write(C.enable(True))
    tr.write(C.vel(0.3))
    _read_packets(tr, 1.0)
    before = (laser.scans, laser.casts)
    _read_packets(tr, 0.5)
    assert laser.casts - before[1] == laser.scans - before[0] >= 4
