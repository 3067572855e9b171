"""The wire budget (a peer-survey recommendation): a SIP stream that does not fit the serial line is
warned about. Over a real pty to the simulated PowerBot: staying at 9600 baud (no HOSTBAUD
switch) the 10 Hz PowerBot SIPs need more than the line carries; at 38400 they fit."""

from __future__ import annotations

import threading

import pytest
from structlog.testing import capture_logs

from powerbot.arcos.client import LINE_LOAD_WARN, ArcosClient
from powerbot.arcos.units import line_load
from powerbot.sim.faults import FaultInjector
from powerbot.sim.firmware import Firmware, FirmwareConfig
from powerbot.sim.lockstep import make_plant
from powerbot.sim.serve import PtyEndpoint, Server


def test_line_load_figures():
    # the peer survey: 115200 baud carries about 84 full 137-byte PowerBot SIPs per second
    assert 1.0 / line_load(115200, 137, 1.0) == pytest.approx(84.1, abs=0.1)
    assert line_load(9600, 137, 0.1) == pytest.approx(1.427, abs=1e-3)
    assert line_load(38400, 137, 0.1) == pytest.approx(0.357, abs=1e-3)
    with pytest.raises(ValueError, match="baud > 0"):
        line_load(0, 137, 0.1)


@pytest.fixture
def pty_robot():
    fw = Firmware(make_plant(), FirmwareConfig())
    server = Server(fw, PtyEndpoint(None), faults=FaultInjector([]))
    th = threading.Thread(target=server.serve_forever, daemon=True)
    th.start()
    yield server.endpoint.path
    server.stop()
    th.join(2)
    server.close()


@pytest.mark.parametrize("switch, baud, warned", [(False, 9600, True), (True, 38400, False)])
def test_saturated_line_is_warned_once(pty_robot, switch, baud, warned):
    with capture_logs() as logs:
        sizes = []
        c = ArcosClient.open(pty_robot, switch_baud=switch, on_rx=lambda pkt, _t: sizes.append(
            len(pkt.raw)) if pkt.type in (0x32, 0x33) else None)
        try:
            c.connect(timeout_s=5.0)
            c.poll(0.5)
            assert c.baud == baud
            load = c.line_load
            assert load is not None
            assert (load > LINE_LOAD_WARN) is warned
            assert load == pytest.approx(line_load(baud, max(sizes), 0.1))
        finally:
            c.close()
    hits = [e for e in logs if "line saturated" in e["event"]]
    assert len(hits) == (1 if warned else 0)
    if warned:
        assert "9600 baud" in hits[0]["found"]


def test_no_baud_no_load():
    from powerbot.sim.lockstep import LockstepRobot, VirtualClock

    clock = VirtualClock(start=0.0)
    robot = LockstepRobot(clock)
    c = ArcosClient(robot.transport(), clock=clock)
    c.connect(timeout_s=5.0)
    c.poll(0.3)
    assert c.state is not None and c.line_load is None   # in-process link: no line speed
    c.close()
