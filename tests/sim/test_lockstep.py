"""Lockstep runner with this project's real ArcosClient: speed, determinism, step response,
watchdog, hangup/reconnect. Every byte crosses both codecs; nothing sleeps.
"""

from __future__ import annotations

import hashlib
import itertools
import math
import statistics
import time

import pytest

from powerbot.arcos.client import ArcosClient
from powerbot.arcos.errors import LinkLost
from powerbot.sim.firmware import FirmwareConfig
from powerbot.sim.lockstep import LockstepRobot, VirtualClock


def _connected(clock=None, **kw):
    clock = clock or VirtualClock()
    robot = LockstepRobot(clock, **kw)
    rx = hashlib.sha256()
    client = ArcosClient(robot.transport(), clock=clock, on_rx=lambda p, t: rx.update(p.raw))
    client.connect(timeout_s=5.0)
    return clock, robot, client, rx


def test_virtual_clock_sleep_steps_the_robot():
    clock = VirtualClock(start=5.0)
    robot = LockstepRobot(clock)
    clock.sleep(1.25)
    assert clock.now() == 6.25
    assert robot.firmware.now == pytest.approx(6.25)
    clock.sleep_until(7.0)
    assert robot.truth()["t_s"] == pytest.approx(7.0)
    clock.sleep_until(6.0)           # never backwards
    assert clock.now() == 7.0


def _run_60s(seed: int = 0) -> tuple[str, dict, float]:
    t0 = time.perf_counter()
    clock, robot, client, rx = _connected(seed=seed)
    client.enable_motors(True)
    path = 0.0
    for k in range(600):
        t = k * 0.1
        client.set_velocity(0.5 + 0.3 * math.sin(t / 3), 0.4 * math.cos(t / 5))
        path += sum(abs(s.v_m_s) * 0.1 for s in client.poll(0.1))
    client.close()
    truth = robot.truth()
    truth["path_m"] = path
    return rx.hexdigest(), truth, time.perf_counter() - t0


def test_60s_run_is_fast_and_deterministic():
    h1, truth1, wall1 = _run_60s()
    h2, truth2, wall2 = _run_60s()
    assert h1 == h2
    assert truth1 == truth2
    assert truth1["t_s"] >= 60.0
    assert truth1["path_m"] > 20.0   # it really drove
    # generous bound (the figure is in benchmarks/bench_lockstep.py): a fraction of 60 s
    assert min(wall1, wall2) < 6.0


@pytest.mark.parametrize("accel", [0.3, 0.6])
def test_vel_step_reaches_95_percent_in_the_time_seta_implies(accel):
    clock, robot, client, _ = _connected()
    client.set_accel_limits(accel, accel)
    client.enable_motors(True)
    for _ in range(3):
        client.poll(0.1)
    t_cmd = clock.now()
    client.set_velocity(1.0, 0.0)
    t95 = None
    speeds = []
    while clock.now() < t_cmd + 12.0:
        for s in client.poll(0.1):
            if t95 is None and s.v_m_s >= 0.95:
                t95 = s.t_s
            if s.t_s > t_cmd + 8.0:
                speeds.append(s.v_m_s)
    expected = 0.95 / accel
    assert t95 is not None
    assert t95 - t_cmd == pytest.approx(expected, rel=0.2)
    # the reached speed is stable
    assert statistics.mean(speeds) == pytest.approx(1.0, abs=0.02)
    assert statistics.pstdev(speeds) < 0.01
    client.close()


def test_turn_on_the_spot_conserves_position():
    clock, robot, client, _ = _connected()
    client.enable_motors(True)
    client.set_velocity(0.0, math.radians(60))
    for _ in range(60):
        client.poll(0.1)
    tr = robot.truth()
    assert abs(tr["w_rad_s"]) > 0.9
    assert math.hypot(tr["x_a_m"], tr["y_a_m"]) < 0.01
    client.close()


def test_watchdog_stops_a_robot_whose_client_went_silent():
    clock, robot, client, _ = _connected(config=FirmwareConfig())
    client.enable_motors(True)
    client.set_velocity(0.6, 0.0)
    for _ in range(40):
        client.poll(0.1)
    assert robot.truth()["v_m_s"] > 0.55
    clock.sleep(6.0)                 # the client process hangs: nothing is sent
    assert robot.firmware.watchdog_tripped
    assert abs(robot.truth()["v_m_s"]) < 0.02


def test_hangup_fault_raises_linklost_and_reconnect_works_repeatedly():
    clock = VirtualClock()
    robot = LockstepRobot(clock, faults=["hangup@3", "hangup@6", "hangup@9"])
    for k in range(3):
        client = ArcosClient(robot.transport(), clock=clock)
        client.connect(timeout_s=5.0)
        client.enable_motors(True)
        with pytest.raises(LinkLost):
            while True:
                client.poll(0.1)
        assert clock.now() == pytest.approx(3.0 * (k + 1), abs=0.11)
    client = ArcosClient(robot.transport(), clock=clock)
    client.connect(timeout_s=5.0)   # the robot was still open: the client CLOSEs and resyncs
    assert len(client.poll(0.5)) >= 1
    client.close()
    assert robot.faults.counts["hangups"] == 3


def test_truth_hook_sees_every_tick():
    seen = []
    clock = VirtualClock()
    LockstepRobot(clock, on_truth=seen.append)
    clock.sleep(1.0)
    assert len(seen) == 100
    assert seen[-1]["t_s"] == pytest.approx(1.0)
    assert {"x_a_m", "w_r_rad_s", "tau_r_nm", "motors_enabled"} <= set(seen[-1])


def test_latency_delays_every_robot_packet():
    seen = []
    clock = VirtualClock()
    robot = LockstepRobot(clock, latency_s=0.03)
    client = ArcosClient(robot.transport(), clock=clock,
                         on_rx=lambda p, t: seen.append((round(t, 6), p.type)))
    client.connect(timeout_s=5.0)
    for _ in range(10):
        client.poll(0.1)
    sips = [t for t, typ in seen if typ == 0x32]
    assert sips and all(abs((t - 0.03) / 0.1 - round((t - 0.03) / 0.1)) < 1e-6 for t in sips)
    client.close()


def test_fast_drive_wraps_xpos_but_the_client_pose_stays_continuous():
    """Spec §10: at 2 m/s the 15-bit XPOS wraps every ~19 m; per-SIP motion stays far below
    4096 counts and the client's unwrapped pose follows the truth."""
    clock, robot, client, _ = _connected(config=FirmwareConfig(trans_vel_max_m_s=2.0,
                                                              trans_accel_m_s2=1.0))
    client.set_velocity_limits(2.0)
    client.enable_motors(True)
    client.set_velocity(2.0, 0.0)
    xs, raw = [], []
    while clock.now() < 30.0:
        for s in client.poll(0.1):
            xs.append(s.x_m)
            raw.append(s.sip.xpos)
    assert max(raw) > 30000 and min(raw) < 2000              # the counter wrapped
    steps = [b - a for a, b in itertools.pairwise(xs)]
    assert max(steps) < 0.25 and min(steps) > -1e-3          # continuous, monotonic
    assert xs[-1] > 50.0
    assert xs[-1] == pytest.approx(robot.truth()["x_a_m"], abs=0.25)   # <= one SIP of travel
    client.close()
