"""Big ARIA maps: the simulator with a 10 000-line map, in lockstep and in real time.

Figures (``name: value unit``):

* ``map_load_s`` -- parse the 10 002-line map and build the world's grid index.
* ``map_lockstep_rtf_robot_only`` -- lockstep, plant + firmware + SIPs with sonar against the
  map, nobody reading (the robot drives 0.5 m/s through a row of doors). Target >= 100x.
  Each lockstep figure is given per wall second (what a user sees, load-dependent on a shared
  machine) and per CPU second of the process (the capacity, less sensitive to other jobs).
* ``map_lockstep_rtf_client`` -- the same with the project's ``ArcosClient`` attached.
* ``map_lockstep_rtf_laser`` -- as robot-only, with the simulated laser streaming (181 rays,
  1 deg, 0x61 packets after every SIP).
* ``map_realtime_*`` -- ``powerbot sim --map`` as a subprocess serving TCP, a client in this
  process driving it for a few seconds: SIP period and worst gap seen by the client, and the
  server's CPU per simulated second (from ``/proc``), without and with the laser streaming.

The map is generated (``office_map``): a 50 x 50 grid of 5 m rooms, each with a 1.8 m door in
its south and west walls, 4 segments per room, plus two outer walls.
"""

from __future__ import annotations

import json
import logging
import os
import pathlib
import subprocess
import sys
import tempfile
import time

import structlog

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
ROOM_M = 5.0
ROOMS = 50


def office_map(rooms: int = ROOMS, room_m: float = ROOM_M, door_m: float = 1.8) -> str:
    """A ``2D-Map`` text with ``4 * rooms**2 + 2`` lines and a RobotHome in the middle room."""
    mm = 1000.0
    lines = []
    half = door_m / 2
    for i in range(rooms):
        for j in range(rooms):
            x0, y0 = i * room_m, j * room_m
            xc, yc = x0 + room_m / 2, y0 + room_m / 2
            lines += [(x0, y0, xc - half, y0), (xc + half, y0, x0 + room_m, y0),
                      (x0, y0, x0, yc - half), (x0, yc + half, x0, y0 + room_m)]
    top = rooms * room_m
    lines += [(0.0, top, top, top), (top, 0.0, top, top)]
    home = (rooms // 2 + 0.5) * room_m
    out = ["2D-Map", "LineMinPos: 0 0", f"LineMaxPos: {top * mm:.0f} {top * mm:.0f}",
           f"NumLines: {len(lines)}", "Resolution: 100",
           f'Cairn: RobotHome {home * mm:.0f} {home * mm:.0f} 0 "" ICON "Home"', "LINES"]
    out += [f"{a * mm:.0f} {b * mm:.0f} {c * mm:.0f} {d * mm:.0f}" for a, b, c, d in lines]
    return "\n".join(out) + "\n"


def _quiet() -> None:
    structlog.configure(wrapper_class=structlog.make_filtering_bound_logger(logging.WARNING))


def _world(path: pathlib.Path):
    from powerbot.sim.firmware import load_firmware_params
    from powerbot.sim.mapfile import load_map
    from powerbot.sim.world import Bumpers, World, sonar_units

    params = load_firmware_params("powerbot")
    m = load_map(path)
    world = World(walls=tuple(m.walls()), sonar=sonar_units(params, "powerbot"),
                  bumpers=Bumpers.from_params(params))
    return m, world


def lockstep_robot_only(path: pathlib.Path, duration_s: float, laser: bool = False
                        ) -> tuple[float, float]:
    """(simulated s per wall s, simulated s per CPU s of this process)."""
    from powerbot.arcos import commands as C
    from powerbot.arcos.commands import encode_command
    from powerbot.sim.firmware import FirmwareConfig, load_firmware_params
    from powerbot.sim.laser import LaserConfig, SimLaser
    from powerbot.sim.lockstep import LockstepRobot, VirtualClock

    m, world = _world(path)
    clock = VirtualClock()
    las = SimLaser(LaserConfig.from_params(load_firmware_params("powerbot"))) if laser else None
    robot = LockstepRobot(clock, config=FirmwareConfig(watchdog_s=1e6), world=world,
                          initial_pose=m.start_pose(), laser=las)
    tr = robot.transport()
    for cmd in (C.sync0(), C.sync1(), C.sync2(), C.open_(1), C.enable(True), C.vel(0.5)):
        tr.write(cmd)
    if laser:
        for n, v in ((36, -90), (37, 90), (38, 100), (35, 2)):
            tr.write(encode_command(n, v))
    t0, c0 = time.perf_counter(), time.process_time()
    clock.sleep(duration_s)
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    if laser:
        assert las is not None and las.scans >= 10 * duration_s - 1, "laser not streaming"
    x = robot.truth()["x_a_m"]
    assert x > m.start_pose()[0] + 0.4 * duration_s * 0.5, "robot did not drive through doors"
    return duration_s / wall, duration_s / cpu


def lockstep_client(path: pathlib.Path, duration_s: float) -> tuple[float, float]:
    from powerbot.arcos.client import ArcosClient
    from powerbot.sim.lockstep import LockstepRobot, VirtualClock

    m, world = _world(path)
    clock = VirtualClock()
    robot = LockstepRobot(clock, world=world, initial_pose=m.start_pose())
    c = ArcosClient(robot.transport(), clock=clock)
    c.connect(timeout_s=5.0)
    c.enable_motors(True)
    start = clock.now()
    t0, c0 = time.perf_counter(), time.process_time()
    while clock.now() - start < duration_s:
        c.set_velocity(0.5, 0.0)
        c.poll(0.1)
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    c.close()
    return duration_s / wall, duration_s / cpu


def _cpu_s(pid: int) -> float:
    fields = pathlib.Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def realtime(path: pathlib.Path, duration_s: float, laser: bool = False
             ) -> tuple[float, float, float]:
    """(mean SIP period s, worst SIP gap s, server CPU s per simulated s)."""
    from powerbot.arcos.client import ArcosClient
    from powerbot.arcos.commands import encode_command

    proc = subprocess.Popen([sys.executable, "-m", "powerbot.app.cli", "sim", "--tcp",
                             "127.0.0.1:0", "--map", str(path)], cwd=ROOT,
                            stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
    try:
        ready = json.loads(proc.stdout.readline())
        port = ready["tcp"].rsplit(":", 1)[1]
        with ArcosClient.open(f"tcp://127.0.0.1:{port}") as c:
            c.connect(timeout_s=10.0)
            c.enable_motors(True)
            if laser:
                for n, v in ((36, -90), (37, 90), (38, 100), (35, 2)):
                    c.send_raw(encode_command(n, v), "laser")
            stamps: list[float] = []
            c.poll(1.0)
            cpu0, w0 = _cpu_s(proc.pid), time.monotonic()
            n0 = c.stats.sips
            end = w0 + duration_s
            last = None
            while time.monotonic() < end:
                c.set_velocity(0.5, 0.0)
                c.poll(0.05)
                if c.stats.sips != n0:
                    now = time.monotonic()
                    if last is not None:
                        stamps.append(now - last)
                    last, n0 = now, c.stats.sips
            cpu1, w1 = _cpu_s(proc.pid), time.monotonic()
        period = sum(stamps) / len(stamps)
        return period, max(stamps), (cpu1 - cpu0) / (w1 - w0)
    finally:
        proc.terminate()
        proc.wait(10)


def main() -> None:
    _quiet()
    with tempfile.TemporaryDirectory() as tmp:
        path = pathlib.Path(tmp) / "office.map"
        path.write_text(office_map())
        t0 = time.perf_counter()
        m, world = _world(path)
        load = time.perf_counter() - t0
        print(f"map_load_s: {load:.2f} s ({len(m.lines)} lines, grid "
              f"{len(world.index._cells)} cells of {world.index.cell_m:g} m)")
        for name, fn, what in (
                ("robot_only", lambda: lockstep_robot_only(path, 30.0), "sonar, nobody reading"),
                ("client", lambda: lockstep_client(path, 30.0), "sonar, ArcosClient attached"),
                ("laser", lambda: lockstep_robot_only(path, 30.0, laser=True),
                 "sonar + 181-ray laser streaming")):
            runs = [fn() for _ in range(3)]
            wall = max(r[0] for r in runs)
            cpu = max(r[1] for r in runs)
            print(f"map_lockstep_rtf_{name}: {wall:.0f} x wall, {cpu:.0f} x per CPU second "
                  f"(10 002 lines, {what}, 30 s, best of 3)")
        for laser in (False, True):
            period, gap, cpu = realtime(path, 8.0, laser=laser)
            tag = "_laser" if laser else ""
            print(f"map_realtime_sip_period{tag}: {period * 1000:.1f} ms (worst gap "
                  f"{gap * 1000:.0f} ms, 8 s, client in another process)")
            print(f"map_realtime_cpu_per_sim_s{tag}: {cpu * 1000:.0f} ms/s "
                  f"({cpu * 100:.1f} % of one core)")


if __name__ == "__main__":
    main()
