"""Bytes from a connection that has closed never start anything (issue 10, §2).

Real sockets and a real pty. The reproduction: with one client in session, a second client
connects, writes a whole handshake, ENABLE 1 and VEL 1000, and disconnects; when the first
then closes its session, the second's queued bytes must not run. On a pty, the equivalent is
a process that opens the slave, writes the same and closes it."""

from __future__ import annotations

import contextlib
import os
import socket
import threading
import time

import pytest
from structlog.testing import capture_logs

from powerbot.arcos import commands as cmds
from powerbot.arcos.client import ArcosClient
from powerbot.sim.firmware import Firmware, FirmwareConfig
from powerbot.sim.lockstep import make_plant
from powerbot.sim.serve import PtyEndpoint, Server, TcpEndpoint, stopping_only

ROGUE = (cmds.sync0() + cmds.sync1() + cmds.sync2() + cmds.open_() + cmds.enable(True)
         + cmds.vel(1.0))


def _make(kind):
    fw = Firmware(make_plant(), FirmwareConfig())
    ep = TcpEndpoint("127.0.0.1", 0) if kind == "tcp" else PtyEndpoint()
    return fw, ep, Server(fw, ep)


def _serve(server, seconds):
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        server.step(wait=False)  # the server blocks while idle (no session): poll it
        time.sleep(0.005)


def _rogue_pty(path):
    fd = os.open(path, os.O_RDWR | os.O_NOCTTY)
    os.write(fd, ROGUE)
    os.close(fd)


def _rogue_tcp(port):
    s = socket.create_connection(("127.0.0.1", port))
    # refused (reset) before it could write: as intended
    with contextlib.suppress(ConnectionResetError):
        s.sendall(ROGUE)
    s.close()


def _max_speed(fw, server, seconds):
    top = 0.0
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        server.step(wait=False)  # the server blocks while idle (no session): poll it
        time.sleep(0.005)
        st = fw.plant.sense()
        top = max(top, abs(st.left_m_s), abs(st.right_m_s))
    return top


def test_stopping_only_keeps_stops_and_closes():
    stops = cmds.stop() + cmds.enable(False) + cmds.vel(0.0) + cmds.rvel(0.0) + cmds.close()
    kept, dropped = stopping_only(ROGUE + stops)
    assert kept == cmds.sync0() + cmds.sync2() + stops
    assert dropped == 4                       # SYNC1/OPEN x2, ENABLE 1, VEL 1000
    assert stopping_only(b"\xfa\xfb\x09")[0] == b""
    assert stopping_only(cmds.rvel(0.5) + cmds.estop()) == (cmds.estop(), 1)


@pytest.mark.parametrize("kind", ["tcp", "pty"])
def test_a_connection_that_wrote_and_closed_before_being_served_starts_nothing(kind):
    """Nobody in session; the rogue connects, writes and leaves before the server has read a
    byte: its handshake must not open a session, its VEL must not move the robot."""
    fw, ep, server = _make(kind)
    try:
        with capture_logs() as logs:
            if kind == "tcp":
                _rogue_tcp(ep.port)
            else:
                _rogue_pty(ep.path)
            time.sleep(0.05)
            top = _max_speed(fw, server, 1.0)
        assert not fw.is_open and not fw.motors_enabled, fw.state
        assert top < 1e-3
        assert any(e["event"] == "closed_client_bytes" for e in logs), logs
    finally:
        server.close()


@pytest.mark.slow
def test_tcp_second_connection_is_refused_and_its_bytes_never_run():
    fw, ep, server = _make("tcp")
    t = threading.Thread(target=_serve, args=(server, 4.0), daemon=True)
    t.start()
    try:
        with capture_logs() as logs:
            c = ArcosClient.open(f"tcp://127.0.0.1:{ep.port}")
            c.connect(timeout_s=5.0)
            c.enable_motors(True)
            c.poll(0.3)
            _rogue_tcp(ep.port)                 # while the first is in session
            c.poll(0.3)
            c.close()                           # stop, ENABLE 0, CLOSE
            time.sleep(0.2)
            assert not fw.is_open
            top = 0.0
            end = time.monotonic() + 1.5
            while time.monotonic() < end:
                st = fw.plant.sense()
                top = max(top, abs(st.left_m_s), abs(st.right_m_s))
                time.sleep(0.01)
        assert top < 1e-3 and not fw.is_open and not fw.motors_enabled
        assert ep.refused == 1
        assert any(e["event"] == "tcp_refused" for e in logs)
    finally:
        t.join(5)
        server.close()


@pytest.mark.slow
def test_pty_second_opener_cannot_drive_the_session():
    """A client in session; a second process opens the pty, writes ENABLE 1 + VEL 1000 and
    closes: the robot does not move, and the second opener is logged."""
    fw, ep, server = _make("pty")
    t = threading.Thread(target=_serve, args=(server, 3.0), daemon=True)
    t.start()
    try:
        with capture_logs() as logs:
            c = ArcosClient.open(ep.path)
            c.connect(timeout_s=5.0)
            c.poll(0.3)                          # in session, motors off, robot still
            fd = os.open(ep.path, os.O_RDWR | os.O_NOCTTY)
            time.sleep(0.1)
            os.write(fd, cmds.enable(True) + cmds.vel(1.0))
            time.sleep(0.3)
            os.close(fd)
            c.poll(0.5)
            top = 0.0
            end = time.monotonic() + 0.5
            while time.monotonic() < end:
                c.poll(0.05)
                st = fw.plant.sense()
                top = max(top, abs(st.left_m_s), abs(st.right_m_s))
            assert fw.is_open                    # the first client's session goes on
            c.close()
        assert top < 1e-3 and not fw.motors_enabled
        assert any(e["event"] == "pty_second_client" for e in logs)
    finally:
        t.join(5)
        server.close()
