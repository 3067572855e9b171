"""Fault injection: the spec syntax, and an observable effect of every fault kind (lockstep,
with this project's client, virtual time)."""

from __future__ import annotations

import pytest
from structlog.testing import capture_logs

from powerbot.arcos.client import ArcosClient
from powerbot.arcos.errors import LinkLost
from powerbot.sim.faults import FaultError, FaultInjector, FaultSpec, parse_fault
from powerbot.sim.lockstep import LockstepRobot, VirtualClock

from ..support import lockstep_session


@pytest.mark.parametrize("text,spec", [
    ("drop:0.05", FaultSpec("drop", 0.05, 0.0)),
    ("corrupt:0.01", FaultSpec("corrupt", 0.01, 0.0)),
    ("delay:0.2", FaultSpec("delay", 0.2, 0.0)),
    ("sip-blackout:5@10", FaultSpec("sip-blackout", 5.0, 10.0)),
    ("hangup@12", FaultSpec("hangup", None, 12.0)),
    ("stall-left@3", FaultSpec("stall-left", None, 3.0)),
    ("stall-right:2@3", FaultSpec("stall-right", 2.0, 3.0)),
    ("estop@4", FaultSpec("estop", None, 4.0)),
    ("battery-low@2", FaultSpec("battery-low", None, 2.0)),
    ("battery-low:11.5@2", FaultSpec("battery-low", 11.5, 2.0)),
])
def test_parse(text, spec):
    assert parse_fault(text) == spec


@pytest.mark.parametrize("bad", ["explode@1", "drop", "drop:1.5", "delay:-1", "estop@x",
                                 "stall-left:abc", "hangup@-3"])
def test_parse_errors_say_expected_and_found(bad):
    with pytest.raises(FaultError, match="expected"):
        parse_fault(bad)


def _session(faults, seed=0, **kw):
    s = lockstep_session(faults=faults, seed=seed, client_kw={"link_timeout_s": 3.0}, **kw)
    return s.clock, s.robot, s.client


def _run(client, clock, until):
    states = []
    while clock.now() < until:
        states += client.poll(0.1)
    return states


def test_drop_loses_packets_but_session_survives():
    clock, robot, client = _session(["drop:0.2@1"])
    states = _run(client, clock, 11.0)
    assert robot.faults.counts["dropped"] > 8
    # ~20 % fewer SIPs than the 100 expected after t=1 s
    assert 60 < len([s for s in states if s.t_s > 1.0]) < 95
    assert client.is_connected


def test_corrupt_is_rejected_by_the_checksum():
    clock, robot, client = _session(["corrupt:0.3@1"])
    _run(client, clock, 6.0)
    assert robot.faults.counts["corrupted"] > 5
    assert sum(client.stats.rx_rejected.values()) > 0
    assert client.is_connected


def test_delay_adds_latency():
    seen = []
    clock = VirtualClock()
    robot = LockstepRobot(clock, faults=["delay:0.25"])
    client = ArcosClient(robot.transport(), clock=clock,
                         on_rx=lambda p, t: seen.append((t, p.type)))
    client.connect(timeout_s=5.0)
    _run(client, clock, 3.0)
    sip_times = [t for t, typ in seen if typ == 0x32]
    # firmware emits SIPs on the 0.1 s grid; with 0.25 s latency they arrive at k*0.1 + 0.25
    assert all(abs((t - 0.25) / 0.1 - round((t - 0.25) / 0.1)) < 1e-6 for t in sip_times)
    assert robot.faults.counts["delayed"] > 20


def test_sip_blackout_stops_sips_for_its_duration():
    clock, robot, client = _session(["sip-blackout:1.5@2"], )
    states = _run(client, clock, 5.0)
    times = [s.t_s for s in states]
    assert not [t for t in times if 2.05 < t < 3.45]
    assert [t for t in times if t > 3.5]
    assert client.is_connected


def test_sip_blackout_longer_than_link_timeout_loses_the_link():
    clock, robot, client = _session(["sip-blackout:5@1"])
    with pytest.raises(LinkLost):
        _run(client, clock, 6.0)


def test_hangup_raises_linklost_at_its_time():
    clock, robot, client = _session(["hangup@2"])
    with pytest.raises(LinkLost):
        _run(client, clock, 4.0)
    assert clock.now() == pytest.approx(2.0, abs=0.11)


@pytest.mark.parametrize("side,bit", [("left", 0x0001), ("right", 0x0100)])
def test_stall_wheel(side, bit):
    clock, robot, client = _session([f"stall-{side}:2@1"])
    client.enable_motors(True)
    client.set_velocity(0.4, 0.0)
    states = _run(client, clock, 2.8)
    assert getattr(states[-1], f"stall_{side}")
    assert states[-1].sip.stall_bumpers & bit
    states = _run(client, clock, 5.0)       # fault over after 2 s
    assert not getattr(states[-1], f"stall_{side}")


def test_estop_button():
    clock, robot, client = _session(["estop:1@2"])
    client.enable_motors(True)
    client.set_velocity(0.4, 0.0)
    s = _run(client, clock, 2.5)[-1]
    assert s.estop and not s.motors_enabled
    s = _run(client, clock, 3.5)[-1]
    assert not s.estop and not s.motors_enabled   # released; motors stay off until ENABLE
    client.enable_motors(True)
    assert _run(client, clock, 3.8)[-1].motors_enabled


def test_battery_low():
    clock, robot, client = _session(["battery-low:11.0@1"])
    assert client.poll(0.2)[-1].battery_v == pytest.approx(24.0, abs=0.1)
    assert _run(client, clock, 1.5)[-1].battery_v == pytest.approx(11.0, abs=0.1)


def test_each_fault_is_logged_with_its_time():
    with capture_logs() as logs:
        clock, robot, client = _session(["estop:0.5@1", "battery-low@1.5"])
        _run(client, clock, 2.0)
    ev = [(e["fault"], e["action"], e["t_s"]) for e in logs if e.get("event") == "fault"]
    assert ("estop:0.5@1", "start", pytest.approx(1.0, abs=0.011)) in ev
    assert ("estop:0.5@1", "end", pytest.approx(1.5, abs=0.011)) in ev
    assert any(f.startswith("battery-low") and a == "start" for f, a, _ in ev)


def test_api_injection_and_determinism():
    def run(seed):
        inj = FaultInjector(["drop:0.3"], seed=seed)
        return [inj.incoming(bytes([i]), float(i)) for i in range(200)]
    assert run(1) == run(1)
    assert run(1) != run(2)
    clock, robot, client = _session([])
    robot.faults.inject_now("estop")
    s = _run(client, clock, 0.5)[-1]
    assert s.estop
