"""Real-time serving over a real pty and a real TCP socket, driven by this project's client.

The simulator runs in a thread (``sim.serve.Server``); the client is ``arcos.client.
ArcosClient`` over ``arcos.transport`` (pyserial), exactly as a user would run it. Sockets bind
ephemeral ports on 127.0.0.1.
"""

from __future__ import annotations

import itertools
import os
import statistics
import threading
import time

import pytest
import serial

from powerbot.arcos.client import ArcosClient
from powerbot.arcos.errors import LinkLost
from powerbot.sim.faults import FaultInjector
from powerbot.sim.firmware import Firmware, FirmwareConfig
from powerbot.sim.lockstep import make_plant
from powerbot.sim.serve import PtyEndpoint, Server, TcpEndpoint

pytestmark = pytest.mark.slow  # real-time serving over ptys and TCP


class Sim:
    def __init__(self, kind: str, *, faults=(), link=None, config=None) -> None:
        self.firmware = Firmware(make_plant(), config or FirmwareConfig())
        ep = TcpEndpoint("127.0.0.1", 0) if kind == "tcp" else PtyEndpoint(link)
        self.endpoint = ep
        self.server = Server(self.firmware, ep, faults=FaultInjector(list(faults)))
        self.thread = threading.Thread(target=self.server.serve_forever, daemon=True)
        self.thread.start()

    @property
    def url(self) -> str:
        ep = self.endpoint
        if isinstance(ep, TcpEndpoint):
            return f"tcp://127.0.0.1:{ep.port}"
        return ep.link or ep.path

    def client(self, **kw) -> ArcosClient:
        c = ArcosClient.open(self.url, **kw)
        c.connect(timeout_s=5.0)
        return c

    def close(self) -> None:
        self.server.stop()
        self.thread.join(2)
        self.server.close()


@pytest.fixture(params=["pty", "tcp"])
def sim(request):
    s = Sim(request.param)
    yield s
    s.close()


def test_handshake_identity_config_and_sip_cadence(sim):
    with sim.client() as c:
        assert (c.identity.name, c.identity.robot_class, c.identity.subclass) == (
            "PowerBotSim", "Pioneer", "powerbot")
        assert c.config.trans_vel_top > 0 and c.config.watchdog_ms == 2000
        assert c.params.subclass == "powerbot"
        times = []
        end = time.monotonic() + 1.5
        while time.monotonic() < end:
            times += [s.t_s for s in c.poll(0.2)]
    gaps = [b - a for a, b in itertools.pairwise(times)]
    assert 13 <= len(times) <= 17
    assert statistics.mean(gaps) == pytest.approx(0.1, abs=0.01)
    assert max(gaps) < 0.2          # ARIA's "no SIP within 2 cycles" warning never fires


def test_drive_estop_and_watchdog():
    sim = Sim("pty", config=FirmwareConfig(watchdog_s=1.0))
    fw = sim.firmware
    c = sim.client()
    try:
        c.enable_motors(True)
        c.set_accel_limits(1.0, 1.0)

        def run(dt):
            end = time.monotonic() + dt
            while time.monotonic() < end:
                c.poll(0.1)

        c.set_velocity(0.5, 0.0)
        run(1.0)
        assert c.state.v_m_s > 0.4 and c.state.motors_enabled
        c.estop()
        run(0.5)
        assert abs(c.state.v_m_s) < 0.05
        c.set_velocity(0.3, 0.0)
        run(0.7)
        assert c.state.v_m_s > 0.2
        # the client hangs (no packets at all) for longer than the 1 s watchdog; the robot
        # then decelerates at the session decel (1 m/s^2)
        time.sleep(1.8)
        assert fw.watchdog_tripped
        assert abs(fw.plant.sense().left_m_s) < 0.03
    finally:
        c.close()
        sim.close()


# pty only: TCP sessions one after another are covered by test_sim_cli,
# test_tcp_reset_fault and tests/peers/test_aria.py; kept short for the suite budget
@pytest.mark.parametrize("sim", ["pty"], indirect=True)
def test_reconnects_after_close_and_after_vanishing(sim):
    fw = sim.firmware
    for _ in range(1):             # polite: CLOSE, then a new session
        with sim.client() as c:
            assert len(c.poll(0.3)) >= 1
    for _ in range(2):             # rude: the client disappears without CLOSE
        c = sim.client()
        c.enable_motors(True)
        assert len(c.poll(0.3)) >= 1
        c.transport.close()        # robot stays open and keeps streaming
    with sim.client() as c:        # sees SIPs in the sync loop, CLOSEs, resyncs
        assert c.poll(0.3)
    assert fw.stats.sessions == 4


def test_bad_packets_are_ignored(sim):
    fw = sim.firmware
    with sim.client() as c:
        c.send_raw(b"\xfa\xfb\x06\x0b\x3b\x2c\x01\x00\x00", "bad checksum VEL")
        c.send_raw(b"WMS2\r garbage \xfa\xfa", "junk")
        c.send_raw(bytes.fromhex("FAFB03FD00FD"), "command 253")
        assert len(c.poll(0.5)) >= 1
        assert c.is_connected
        assert fw.decoder.rejected["bad_checksum"] >= 1
        assert fw.stats.ignored.get("unknown_command", 0) >= 1


def test_pty_link_survives_client_reopen_and_follows_hangup(tmp_path):
    link = str(tmp_path / "robot")
    s = Sim("pty", link=link, faults=["hangup@1.5"])
    try:
        assert os.path.realpath(link) == s.endpoint.path
        for _ in range(3):         # open and close the slave without speaking
            serial.Serial(link, 9600, timeout=0.05).close()
        first = os.path.realpath(link)
        c = s.client()
        with pytest.raises(LinkLost):
            end = time.monotonic() + 4.0
            while time.monotonic() < end:
                c.poll(0.1)
        c.transport.close()
        assert os.path.realpath(link) != first          # a new pty behind the same link
        assert s.server.faults.counts["hangups"] == 1
        with s.client() as c2:
            assert c2.poll(0.5)
    finally:
        s.close()
    assert not os.path.lexists(link)


def test_tcp_reset_fault():
    s = Sim("tcp", faults=["hangup@1.0"])
    try:
        c = s.client()
        with pytest.raises(LinkLost):
            end = time.monotonic() + 3.0
            while time.monotonic() < end:
                c.poll(0.1)
        c.transport.close()
        with s.client() as c2:         # next connection accepted; robot was still open
            assert c2.poll(0.5)
    finally:
        s.close()
