"""Simulator speed: lockstep real-time factor with a client attached, and CPU cost of
real-time serving.

Figures (``name: value unit``):

* ``lockstep_rtf_client`` — simulated seconds per wall second, 60 s run, 100 ms SIPs, the
  project's ``ArcosClient`` attached through the lockstep transport sending VEL+RVEL every
  100 ms (every byte through both codecs). Goal >= 400x on the 2-core machine.
* ``lockstep_rtf_robot_only`` — the same robot (plant + firmware, SIPs encoded) with nobody
  reading: the ceiling the client overhead is measured against. Goal >= 800x.
* ``run_lockstep_rtf_full_log`` — ``powerbot run --lockstep`` of a 600 s circle (the compact
  seed-000 circle, lengthened) with the full field log and the truth log: simulated seconds
  per wall second of the whole command, and per CPU second (``cpu_s`` of its summary; on a
  shared machine the CPU figure is the one that does not depend on the neighbours).
  Goal >= 200x.
* ``*_cpu`` variants — the same factors per CPU second of this process.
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
from collections.abc import Callable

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


def _cpu_rtf(fn: Callable[[float], float], duration_s: float) -> tuple[float, float]:
    """(wall real-time factor, CPU real-time factor) of one run of ``fn``."""
    c0 = time.process_time()
    wall = fn(duration_s)
    return wall, duration_s / (time.process_time() - c0)


def run_lockstep_rtf(duration_s: float = 600.0) -> tuple[float, float]:
    """``powerbot run --lockstep`` with the full log: (wall, CPU) real-time factors."""
    import json
    import pathlib
    import tempfile

    src = pathlib.Path(ROOT, "etc", "trajectories", "seed000-circle-compact.yaml").read_text()
    with tempfile.TemporaryDirectory() as d:
        traj = pathlib.Path(d, "circle.yaml")
        traj.write_text(src.replace("duration_s: 60.0", f"duration_s: {duration_s}")
                        .replace("name: seed000-circle-compact", "name: bench-circle"))
        log = pathlib.Path(d, "run.jsonl")
        t0 = time.perf_counter()
        subprocess.run([sys.executable, "-m", "powerbot.app.cli", "--log-level", "error",
                        "run", "--lockstep", "--trajectory", str(traj), "--duration",
                        str(duration_s), "--log", str(log), "--force"], cwd=ROOT, check=True,
                       stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        wall = time.perf_counter() - t0
        last = json.loads(log.read_text().splitlines()[-1])
    return duration_s / wall, duration_s / float(last["cpu_s"])


def main() -> None:
    _quiet()
    client = [_cpu_rtf(lockstep_rtf, 60.0) for _ in range(2)]
    robot = [_cpu_rtf(lockstep_rtf_robot_only, 60.0) for _ in range(2)]
    print(f"lockstep_rtf_client: {max(w for w, _ in client):.0f} x (60 s run, 100 ms SIPs, "
          "ArcosClient attached; best of 2; goal 400)")
    print(f"lockstep_rtf_client_cpu: {max(c for _, c in client):.0f} x (per CPU second)")
    print(f"lockstep_rtf_robot_only: {max(w for w, _ in robot):.0f} x (plant + firmware + SIP "
          "encoding; best of 2; goal 800)")
    print(f"lockstep_rtf_robot_only_cpu: {max(c for _, c in robot):.0f} x (per CPU second)")
    runs = [run_lockstep_rtf(600.0) for _ in range(2)]
    print(f"run_lockstep_rtf_full_log: {max(w for w, _ in runs):.0f} x (powerbot run --lockstep, "
          "600 s circle, field log + truth log, whole command incl. start-up; best of 2; "
          "goal 200)")
    print(f"run_lockstep_rtf_full_log_cpu: {max(c for _, c in runs):.0f} x (600 s / the run's "
          "cpu_s)")
    cpu, span = realtime_cpu(5.0)
    print(f"realtime_cpu_per_sim_s: {cpu * 1000:.1f} ms/s ({cpu * 100:.1f} % of one core, "
          f"pty server, client in another process, {span:.1f} s sampled)")


if __name__ == "__main__":
    main()
