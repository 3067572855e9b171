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

from ..support import lockstep_session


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
@pytest.mark.slow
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
    c = lockstep_session(settle_s=0.3).client
    assert c.state is not None and c.line_load is None   # in-process link: no line speed
    c.close()


class _AsSerialLine:
    """The lockstep link presented as a 9600-baud serial line, so the client runs the HOSTBAUD
    switch (the lockstep link itself has no baud and the client skips the switch on it)."""

    is_serial = True
    url = "lockstep-as-serial"

    def __init__(self, inner) -> None:
        self.inner = inner
        self.baud = 9600

    def write(self, data: bytes) -> None:
        self.inner.write(data)

    def read(self, timeout_s: float) -> bytes:
        return self.inner.read(timeout_s)

    def set_baud(self, baud: int) -> None:
        self.baud = baud
        self.inner.set_baud(baud)

    def close(self) -> None:
        self.inner.close()


def _handshake_over_serial_lockstep(start_s: float):
    """Connect over a lockstep 'serial' link with the clock starting at ``start_s``; returns
    (client, virtual time HOSTBAUD went out, SIPs that arrived while the switch was under way)."""
    from powerbot.arcos import commands as cmds
    from powerbot.arcos.connection import State
    from powerbot.sim.lockstep import LockstepRobot, VirtualClock

    clock = VirtualClock(start=start_s)
    robot = LockstepRobot(clock)
    t_hostbaud: list[float] = []
    during_switch: list[float] = []
    hostbaud = cmds.hostbaud(38400)
    c: ArcosClient

    def on_tx(data: bytes, t: float, what: str) -> None:
        if data == hostbaud:
            t_hostbaud.append(t)

    def on_rx(pkt, t: float) -> None:
        if pkt.type in (0x32, 0x33) and c.connection.state is State.BAUD:
            during_switch.append(t)

    c = ArcosClient(_AsSerialLine(robot.transport()), clock=clock, on_tx=on_tx, on_rx=on_rx)
    c.connect(timeout_s=5.0)
    return c, t_hostbaud, during_switch


def test_a_sip_during_the_baud_switch_is_not_judged_at_the_old_baud():
    """Lockstep, deterministic: the clock is phased so that a 137-byte SIP arrives 5 ms after
    HOSTBAUD, before the client moves the line to 38400. At 9600 that SIP would be 143 % of the
    line; the client must judge the load at the final baud only, and not warn."""
    probe, t_h, _ = _handshake_over_serial_lockstep(0.0)
    probe.close()
    assert len(t_h) == 1, "the client did not attempt the HOSTBAUD switch"
    handshake_s = t_h[0]
    cycle_s = FirmwareConfig().sip_cycle_s
    # SIPs go out on the k x cycle grid; put HOSTBAUD 5 ms before a grid point (switch: +10 ms)
    start = (cycle_s - 0.005 - handshake_s) % cycle_s
    with capture_logs() as logs:
        c, t_h, during_switch = _handshake_over_serial_lockstep(start)
        try:
            assert during_switch, (f"setup: no SIP arrived during the switch (HOSTBAUD at "
                                   f"{t_h[0]:.4f} s)")
            assert during_switch[0] - t_h[0] < 0.01
            c.poll(0.5)
            assert c.baud == 38400
            load = c.line_load
            assert load is not None and load < LINE_LOAD_WARN
        finally:
            c.close()
    assert [e for e in logs if "line saturated" in e["event"]] == []
