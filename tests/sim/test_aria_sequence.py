"""Replay of real ARIA's connection byte sequence at the simulator (spec §4.2, §4.3, §10).

The client side here is a script of the exact bytes ARIA writes (spec §1.6 worked examples),
with ARIA's timings, not this project's client: WMS2 junk, SYNC0/1/2 (bare), OPEN(1),
CONFIG(1) retried every 200 ms, BATTERYINFO(1), SETV/SETA/SETRV/SETRA, ENABLE 1, VEL/RVEL,
PULSEs, ENABLE 0, CLOSE(1). Every reply is checked. It runs on the lockstep link (virtual
time, both codecs) and over a real pty served in real time.
"""

from __future__ import annotations

import math
import threading
import time

import pytest
import serial

from powerbot.arcos.codec import Decoder
from powerbot.arcos.packets import ConfigPacket, Identity, Sip, decode_packet
from powerbot.sim.firmware import Firmware, FirmwareConfig, SessionState
from powerbot.sim.lockstep import LockstepRobot, VirtualClock, make_plant
from powerbot.sim.serve import PtyEndpoint, Server

H = bytes.fromhex
WMS2 = H("574D53320D")
SYNC0, SYNC1, SYNC2 = H("FAFB03000000"), H("FAFB03010001"), H("FAFB03020002")
PULSE = SYNC0
OPEN_1 = H("FAFB06013B0100023B")
CLOSE_1 = H("FAFB06023B0100033B")
CONFIG_1 = H("FAFB06123B0100133B")
BATTERYINFO_1 = H("FAFB063E3B01003F3B")
ENABLE_1, ENABLE_0 = H("FAFB06043B0100053B"), H("FAFB06043B0000043B")
SETV_1500 = H("FAFB06063BDC05E240")
SETA_NEG_300 = H("FAFB06051B2C01311C")
VEL_300 = H("FAFB060B3B2C01373C")
RVEL_30 = H("FAFB06153B1E00333B")
HOSTBAUD_2 = H("FAFB06323B0200343B")
SYNC2_REPLY_MOBILESIM_POWERBOT = H(
    "FAFB1E024D6F62696C6553696D0050696F6E65657200706F776572626F740093 39".replace(" ", ""))


def _int_cmd(cmd: int, value: int) -> bytes:
    from powerbot.arcos.commands import encode_command
    return encode_command(cmd, value)


class LockstepLink:
    """ARIA-side view of the lockstep transport (virtual time)."""

    def __init__(self, config: FirmwareConfig) -> None:
        self.clock = VirtualClock()
        self.robot = LockstepRobot(self.clock, config=config)
        self.tr = self.robot.transport()
        self.dec = Decoder()

    @property
    def firmware(self) -> Firmware:
        return self.robot.firmware

    def now(self) -> float:
        return self.clock.now()

    def write(self, data: bytes) -> None:
        self.tr.write(data)

    def read(self, timeout_s: float) -> list:
        return [(self.now(), p) for p in self.dec.feed(self.tr.read(timeout_s))]

    def sleep(self, dt: float) -> list:
        return self.read_for(dt)

    def read_for(self, dt: float) -> list:
        end = self.now() + dt
        out = []
        while self.now() < end - 1e-9:
            out += self.read(end - self.now())
        return out

    def close(self) -> None:
        self.tr.close()


class PtyLink:
    """ARIA-side view of a real pty served in real time by sim.serve in a thread."""

    def __init__(self, config: FirmwareConfig) -> None:
        fw = Firmware(make_plant(), config)
        self.firmware = fw
        self.server = Server(fw, PtyEndpoint())
        self.thread = threading.Thread(target=self.server.serve_forever, daemon=True)
        self.thread.start()
        self.port = serial.Serial(self.server.endpoint.path, 9600, timeout=0)
        self.dec = Decoder()
        self.t0 = time.monotonic()

    def now(self) -> float:
        return time.monotonic() - self.t0

    def write(self, data: bytes) -> None:
        self.port.write(data)

    def read(self, timeout_s: float) -> list:
        end = time.monotonic() + timeout_s
        while True:
            self.port.timeout = max(0.0, min(0.05, end - time.monotonic()))
            data = self.port.read(4096)
            pk = self.dec.feed(data, time.monotonic()) if data else []
            if pk or time.monotonic() >= end:
                return [(self.now(), p) for p in pk]

    def read_for(self, dt: float) -> list:
        end = time.monotonic() + dt
        out = []
        while time.monotonic() < end:
            out += self.read(end - time.monotonic())
        return out

    def sleep(self, dt: float) -> list:
        return self.read_for(dt)

    def close(self) -> None:
        self.port.close()
        self.server.stop()
        self.thread.join(2)
        self.server.close()


def _decoded(items: list) -> list:
    return [(t, decode_packet(p)) for t, p in items]


def _wait_for(link, pred, timeout_s: float = 1.0):
    """ARIA's 'wait up to timeout for one valid packet' loop: first packet matching pred."""
    end = link.now() + timeout_s
    while link.now() < end:
        for t, p in link.read(end - link.now()):
            if pred(p):
                return t, p
    return None


def aria_connect(link, *, serial_link: bool, name: str) -> ConfigPacket:
    """Steps 1-7 of spec §4.2 with ARIA's bytes and timings; asserts each reply."""
    if serial_link:
        link.write(WMS2)
    assert link.read_for(0.2) == []  # drain window: a closed robot says nothing
    for n, pkt in enumerate((SYNC0, SYNC1)):
        t0 = link.now()
        link.write(pkt)
        got = _wait_for(link, lambda p: True)
        assert got is not None, f"no reply to SYNC{n}"
        t, p = got
        assert p.raw == pkt, f"SYNC{n} must be echoed verbatim"
        assert t - t0 < 1.0
        link.sleep(0.08)
    link.write(SYNC2)
    got = _wait_for(link, lambda p: True)
    assert got is not None and got[1].type == 2
    ident = decode_packet(got[1])
    assert isinstance(ident, Identity) and ident.name == name
    assert ident.robot_class == "Pioneer" and ident.subclass == "powerbot"
    link.sleep(0.1)
    link.write(OPEN_1)
    # CONFIG(1), re-sent every >= 200 ms until a 0x20 arrives, give up 1 s after OPEN
    t_open = link.now()
    link.write(CONFIG_1)
    cfg = None
    sips = 0
    while cfg is None and link.now() - t_open < 1.0:
        for _, p in link.read(0.2):
            if p.type == 0x20:
                cfg = decode_packet(p)
            elif p.type in (0x32, 0x33):
                sips += 1
        if cfg is None:
            link.write(CONFIG_1)
    assert isinstance(cfg, ConfigPacket), "no CONFIG within 1 s of OPEN"
    assert cfg.trans_vel_top > 0 and cfg.rot_vel_top > 0 and cfg.trans_vel_max > 0
    assert cfg.rot_vel_max > 0 and cfg.trans_accel_top > 0 and cfg.rot_accel_top > 0
    if serial_link and cfg.auto_baud == 2:
        link.write(HOSTBAUD_2)
        link.sleep(0.01)
        link.write(PULSE)  # after its own baud switch ARIA wants any valid packet in 900 ms
        assert _wait_for(link, lambda p: True, 0.9) is not None
    link.write(BATTERYINFO_1)  # finishedConnection's connect callback
    return cfg


@pytest.fixture(params=["lockstep", pytest.param("pty", marks=pytest.mark.slow)])
def link(request):
    cfg = FirmwareConfig(name="MobileSim")  # exercise the byte-exact §1.6 SYNC2 reply
    lk = LockstepLink(cfg) if request.param == "lockstep" else PtyLink(cfg)
    lk.kind = request.param
    yield lk
    lk.close()


def test_aria_connection_sequence(link):
    fw = link.firmware
    cfg = aria_connect(link, serial_link=True, name="MobileSim")
    assert fw.state is SessionState.OPEN
    # SIP stream: every ~100 ms, type 0x32/0x33 only, motors off until ENABLE 1
    items = _decoded(link.read_for(1.0))
    sips = [(t, p) for t, p in items if isinstance(p, Sip)]
    assert 8 <= len(sips) <= 12
    assert all(p.type in (0x32, 0x33) for _, p in sips)
    assert not sips[-1][1].flags & 0x01
    # the state reflector's first cycles: SETV, SETA, SETA(-), SETRV, SETRA, SETRA(-)
    for pkt in (_int_cmd(6, cfg.trans_vel_max), _int_cmd(5, cfg.trans_accel),
                _int_cmd(5, -cfg.trans_decel), _int_cmd(10, cfg.rot_vel_max),
                _int_cmd(23, cfg.rot_accel), _int_cmd(23, -cfg.rot_decel)):
        link.write(pkt)
    link.write(ENABLE_1)
    items = _decoded(link.read_for(0.3))
    assert [p for _, p in items if isinstance(p, Sip)][-1].flags & 0x01
    link.write(SETV_1500)          # capped at the top value (2000), never refused
    link.write(SETA_NEG_300)
    link.write(VEL_300)
    link.write(RVEL_30)
    last = None
    for _ in range(5):             # ARIA refreshes VEL/RVEL every 500 ms
        items = _decoded(link.read_for(0.5))
        sips = [p for _, p in items if isinstance(p, Sip)]
        assert sips, "SIPs must keep flowing"
        last = sips[-1]
        link.write(VEL_300)
        link.write(RVEL_30)
    v = (last.left_vel + last.right_vel) / 2
    assert v == pytest.approx(300, abs=25)
    assert last.rotvel_ddeg_s == pytest.approx(300, abs=25)
    assert last.right_vel > last.left_vel
    # ARIA stop(): VEL 0 + RVEL 0, then disconnect: ENABLE 0, 100 ms, CLOSE(1)
    link.write(_int_cmd(11, 0))
    link.write(_int_cmd(21, 0))
    link.sleep(0.3)
    link.write(ENABLE_0)
    items = _decoded(link.read_for(0.3))
    assert not [p for _, p in items if isinstance(p, Sip)][-1].flags & 0x01
    link.write(CLOSE_1)
    link.read_for(0.25)            # in-flight bytes
    assert link.read_for(0.5) == []  # SIPs stopped
    assert fw.state is SessionState.WAIT_SYNC
    assert sum(fw.decoder.rejected.values()) >= 1     # the WMS2 junk was counted
    assert fw.stats.ignored.get("unknown_command", 0) == 0   # BATTERYINFO etc. are known


def test_sync2_reply_is_byte_exact(link):
    link.write(SYNC0), link.read(1.0)
    link.write(SYNC1), link.read(1.0)
    link.write(SYNC2)
    got = _wait_for(link, lambda p: True)
    assert got is not None and got[1].raw == SYNC2_REPLY_MOBILESIM_POWERBOT


@pytest.mark.parametrize("link", ["lockstep"], indirect=True)
def test_aria_reconnect_to_robot_left_open_three_times(link):
    """(Lockstep only; sim/test_serve.py reconnects over a real pty and TCP.)
    ARIA died without CLOSE; a new ARIA syncs: SIP (0x32) reply -> CLOSE(1) per SIP in the
    200 ms window -> restart at SYNC0 -> normal connection (spec §4.2 step 2, §4.4)."""
    aria_connect(link, serial_link=False, name="MobileSim")
    link.write(ENABLE_1)
    link.write(VEL_300)
    link.read_for(0.5)
    for _ in range(3):
        # the old client vanishes; the robot keeps streaming
        link.read_for(0.3)
        link.write(SYNC0)
        got = _wait_for(link, lambda p: True)
        assert got is not None and got[1].type == 0x32, "open robot answers SYNC0 with SIPs"
        link.write(CLOSE_1)
        end = link.now() + 0.2
        while link.now() < end:
            for _, p in link.read(end - link.now()):
                if p.type == 0x32:
                    link.write(CLOSE_1)
        link.read_for(0.3)
        aria_connect(link, serial_link=False, name="MobileSim")
    assert link.firmware.stats.sessions == 4


def test_aria_blind_close_burst_while_closed_is_harmless(link):
    """After two silent sync attempts ARIA sends CLOSE(1) at five bauds, later OPEN(1) to
    dislodge; a closed robot must ignore CLOSE(1) and still sync afterwards."""
    for _ in range(5):
        link.write(CLOSE_1)
    link.write(OPEN_1)   # 'dislodge' OPEN(1) while unsynced: not a SYNC1, ignored
    link.read_for(0.3)
    aria_connect(link, serial_link=True, name="MobileSim")
    assert link.firmware.state is SessionState.OPEN


def test_head_commands_in_thpos_frame():
    """ARIA sends HEAD in the frame THPOS reports; with AngleConv 0.00153 both agree."""
    lk = LockstepLink(FirmwareConfig())
    aria_connect(lk, serial_link=False, name="PowerBotSim")
    lk.write(ENABLE_1)
    lk.write(_int_cmd(12, 90))
    items = []
    for _ in range(10):
        items += _decoded(lk.read_for(0.5))
        lk.write(PULSE)
    sip = [p for _, p in items if isinstance(p, Sip)][-1]
    assert math.degrees(sip.th_counts * 0.00153) == pytest.approx(90, abs=1.0)
    lk.close()
