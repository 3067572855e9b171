"""The client zoo (tests/sim/_zoo.py): every client connects 20 times in a row, 20 successes.

Success = the client's own handshake, then SIPs flow and VEL after ENABLE moves the robot,
then the client's own way of leaving. Three ways to reach the robot:

* lockstep (in process, virtual time);
* the real ``sim.serve.Server`` over a real pty and over a real TCP socket, stepped on a
  virtual clock from the client's thread (real kernel bytes, no sleeping);
* the same server in real time in its own thread (``slow``; one connection per client over
  the pty, two clients over TCP; the CLOSE-first client's PULSEs come from a real second
  thread there).
"""

from __future__ import annotations

import os

import pytest

from powerbot.sim.firmware import FirmwareConfig, SessionState
from powerbot.sim.handshake import HandshakeRules

from . import _zoo
from ._zoo import LockstepLink, RealTimeLink, ServedLink, connect_n

CLIENTS = sorted(_zoo.ZOO)


def _check(link, name: str, n: int) -> None:
    results = connect_n(link, name, n)
    failures = [(i, r.why) for i, r in enumerate(results) if not r.ok]
    assert failures == [], f"{name} over {link.kind}: {n - len(failures)}/{n}: {failures[:3]}"
    assert all(r.sips >= 3 and r.moved_mm >= 20 for r in results)
    fw = link.firmware
    assert fw.stats.sessions == n, "one session per connection"
    assert fw.state is SessionState.WAIT_SYNC, "every client left the robot closed"


@pytest.mark.parametrize("name", CLIENTS)
def test_zoo_lockstep_20_of_20(name):
    link = LockstepLink()
    try:
        _check(link, name, 20)
    finally:
        link.close()


@pytest.mark.parametrize("kind", ["pty", "tcp"])
@pytest.mark.parametrize("name", CLIENTS)
@pytest.mark.slow  # real ptys and sockets, 20 connections each
def test_zoo_served_20_of_20(name, kind):
    link = ServedLink(kind)
    try:
        _check(link, name, 20)
    finally:
        link.close()


# POWERBOT_ZOO_REAL_TIME_N=20: every client 20 times over both real-time endpoints (~20 min)
_RT_N = int(os.environ.get("POWERBOT_ZOO_REAL_TIME_N", "1"))
_REAL_TIME = ([(name, kind) for kind in ("pty", "tcp") for name in CLIENTS] if _RT_N > 1 else
              [(name, "pty") for name in CLIENTS] + [("close_first", "tcp"), ("aria", "tcp")])


@pytest.mark.slow
@pytest.mark.parametrize(("name", "kind"), _REAL_TIME)
def test_zoo_real_time(name, kind):
    """Suite time: every client once over a real-time pty, two over real-time TCP (the served
    tests above run all of them 20 times over both)."""
    link = RealTimeLink(kind)
    try:
        _check(link, name, _RT_N)
    finally:
        link.close()


def test_zoo_catches_the_lenient_handshake():
    """The zoo is not vacuous: with MobileSim's lenient reading (the firmware before issue 12)
    the CLOSE-first client's bare CLOSE is answered with an identity, the late replies put it
    one phase out, its bare OPEN is echoed as a SYNC1 and no SIP ever comes."""
    link = LockstepLink(FirmwareConfig(handshake=HandshakeRules(strict=False)))
    try:
        results = connect_n(link, "close_first", 3)
    finally:
        link.close()
    assert [r.why for r in results] == ["Failed to receive SIPs"] * 3


@pytest.mark.parametrize("kind", ["pty", "tcp"])
@pytest.mark.parametrize("name", CLIENTS)
@pytest.mark.slow  # real ptys and sockets, 20 connections each
def test_zoo_client_after_a_client_that_vanished_leaving_the_robot_open(name, kind):
    """An ARIA dies mid-drive (no CLOSE): the robot stays open and streaming (spec §4.4);
    every zoo client still connects (ARIA and p2os by their CLOSE on a SIP reply, the
    CLOSE-first client by its first CLOSE, the others by ARIA's sync loop)."""
    link = ServedLink(kind)
    try:
        for _ in range(3):
            assert _zoo.aria(link, vanish=True).ok
            assert link.firmware.is_open
            results = connect_n(link, name, 1)
            assert results[0].ok, results[0].why
        assert link.firmware.stats.sessions == 6
    finally:
        link.close()


@pytest.mark.slow  # real ptys and sockets, 20 connections each
def test_pty_hangup_mid_handshake_then_reconnect(tmp_path):
    """The cable is pulled after SYNC1 (pty hangup fault: a new pty behind the same link):
    the half-done handshake is gone, a SYNC2 now is not answered, and a client that re-opens
    the link connects."""
    link = ServedLink("pty", link_path=str(tmp_path / "robot"))
    try:
        link.write(_zoo.bare(0))
        assert link.read_one(1.0).type == 0
        link.write(_zoo.bare(1))
        assert link.read_one(1.0).type == 1
        link.endpoint.hangup()              # what Server.step does on a hangup fault
        link.firmware.connection_lost()
        link.reopen(9600)
        link.write(_zoo.bare(2))
        assert link.read_one(1.0) is None   # no identity for a SYNC2 of a lost handshake
        assert _zoo.close_first(link).ok
        assert _zoo.aria(link).ok
    finally:
        link.close()


@pytest.mark.parametrize("kind", ["pty", "tcp"])
@pytest.mark.slow  # real ptys and sockets, 20 connections each
def test_port_closed_and_reopened_mid_handshake(kind):
    """The client closes the port before reading the echo of its SYNC0 and re-opens it (pty:
    the stale echo is still in the queue; TCP: a new connection)."""
    link = ServedLink(kind)
    try:
        for _ in range(5):
            link.write(_zoo.bare(0))
            link.reopen(115200)
            assert _zoo.close_first(link).ok
            link.write(_zoo.bare(0))
            link.write(_zoo.bare(1))
            link.reopen(9600)
            assert _zoo.aria(link).ok
        assert link.firmware.stats.sessions == 10
    finally:
        link.close()
