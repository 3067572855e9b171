"""Simulator speed: lockstep real-time factor with a client attached, and CPU cost of
real-time serving.

Figures (``name: value unit``):

* ``lockstep_rtf_client`` — simulated seconds per wall second, 60 s run, 100 ms SIPs, the
  project's ``ArcosClient`` attached through the lockstep transport sending VEL+RVEL every
  100 ms (every byte through both codecs). Target >= 200x on the 2-core machine.
* ``lockstep_rtf_robot_only`` — the same robot (plant + firmware, SIPs encoded) with nobody
  reading: the ceiling the client overhead is measured against.
* ``realtime_cpu_per_sim_s`` — CPU seconds (``time.process_time``) the real-time server
  process spends per simulated second, serving a pty to a client running in another process
  (so the client's CPU is not counted). Also as a percentage of one core.
"""

from __future__ import annotations

import logging
import math
import os
import subprocess
import sys
import threading
import time

import structlog

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))

_CLIENT = r"""
import math, sys, time
from powerbot.arcos.client import ArcosClient
c = ArcosClient.open(sys.argv[1]); c.connect(timeout_s=5.0); c.enable_motors(True)
end = time.monotonic() + float(sys.argv[2]); k = 0
while time.monotonic() < end:
    c.set_velocity(0.4 + 0.2 * math.sin(k / 20), 0.3 * math.cos(k / 30)); c.poll(0.1); k += 1
c.close()
"""


def _quiet() -> None:
    structlog.configure(wrapper_class=structlog.make_filtering_bound_logger(logging.WARNING))


def lockstep_rtf(duration_s: float = 60.0) -> float:
    """Client attached: simulated s per wall s."""
    from powerbot.arcos.client import ArcosClient
    from powerbot.sim.lockstep import LockstepRobot, VirtualClock

    clock = VirtualClock()
    robot = LockstepRobot(clock)

    c = ArcosClient(robot.transport(), clock=clock)
    c.connect(timeout_s=5.0)
    c.enable_motors(True)
    start = clock.now()
    t0 = time.perf_counter()
    k = 0
    while clock.now() - start < duration_s:
        c.set_velocity(0.5 + 0.3 * math.sin(k / 30), 0.3 * math.cos(k / 50))
        c.poll(0.1)
        k += 1
    wall = time.perf_counter() - t0
    c.close()
    return (clock.now() - start) / wall


def lockstep_rtf_robot_only(duration_s: float = 60.0) -> float:
    """Nobody reading: an OPEN session streaming SIPs, VEL 0.5 m/s, no watchdog."""
    from powerbot.arcos import commands as C
    from powerbot.sim.firmware import FirmwareConfig
    from powerbot.sim.lockstep import LockstepRobot, VirtualClock

    clock = VirtualClock()
    robot = LockstepRobot(clock, config=FirmwareConfig(watchdog_s=1e6))
    tr = robot.transport()
    for cmd in (C.sync0(), C.sync1(), C.sync2(), C.open_(1), C.enable(True), C.vel(0.5)):
        tr.write(cmd)
    t0 = time.perf_counter()
    clock.sleep(duration_s)
    return duration_s / (time.perf_counter() - t0)


def realtime_cpu(duration_s: float = 5.0) -> tuple[float, float]:
    from powerbot.sim.firmware import Firmware
    from powerbot.sim.lockstep import make_plant
    from powerbot.sim.serve import PtyEndpoint, Server

    fw = Firmware(make_plant())
    server = Server(fw, PtyEndpoint())
    th = threading.Thread(target=server.serve_forever, daemon=True)
    th.start()
    env = dict(os.environ, PYTHONPATH=ROOT)
    proc = subprocess.Popen([sys.executable, "-c", _CLIENT, server.endpoint.path,
                             str(duration_s)], cwd=ROOT, env=env,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    time.sleep(1.0)                      # client connects
    c0, t0 = time.process_time(), fw.now
    time.sleep(duration_s - 1.5)
    c1, t1 = time.process_time(), fw.now
    proc.wait(30)
    server.stop()
    th.join(2)
    server.close()
    sips = fw.stats.sips
    assert sips > 10, "client never opened a session"
    return (c1 - c0) / (t1 - t0), t1 - t0


def main() -> None:
    _quiet()
    rtf = max(lockstep_rtf(60.0) for _ in range(2))
    rtf_robot = max(lockstep_rtf_robot_only(60.0) for _ in range(2))
    print(f"lockstep_rtf_client: {rtf:.0f} x (60 s run, 100 ms SIPs, ArcosClient attached)")
    print(f"lockstep_rtf_robot_only: {rtf_robot:.0f} x (plant + firmware + SIP encoding)")
    cpu, span = realtime_cpu(5.0)
    print(f"realtime_cpu_per_sim_s: {cpu * 1000:.1f} ms/s ({cpu * 100:.1f} % of one core, "
          f"pty server, client in another process, {span:.1f} s sampled)")


if __name__ == "__main__":
    main()
