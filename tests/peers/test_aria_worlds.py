"""Real ARIA (AriaCoda examples) in ``powerbot sim`` worlds: ``wander`` drives around the
shipped map for 60 s without touching a wall (judged from the truth log), and ``lasers``
reads the simulated laser (spec §9.5) with ``--name MobileSim`` (spec §4.6).

Skipped unless ``$POWERBOT_ARIA`` names an ARIA build directory with its example programs
(``examples/wander``, ``examples/lasers``, ``params/powerbot.p``, ``lib/``). The 60 s wander
runs only with ``POWERBOT_PEER_SLOW=1``. Nothing of ARIA is part of this repository.
"""

from __future__ import annotations

import itertools
import json
import math
import os
import pathlib
import re
import signal
import subprocess
import sys

import pytest

ROOT = pathlib.Path(__file__).resolve().parents[2]
MAP = ROOT / "etc" / "maps" / "corridor-rooms.map"


def _find_aria() -> pathlib.Path | None:
    c = os.environ.get("POWERBOT_ARIA")
    if c and (pathlib.Path(c) / "params" / "powerbot.p").is_file():
        return pathlib.Path(c)
    return None


ARIA = _find_aria()
# the examples run for 60 s and more: past pytest-timeout's 60 s default
pytestmark = [pytest.mark.peer, pytest.mark.slow, pytest.mark.timeout(300),
              pytest.mark.skipif(ARIA is None, reason="no ARIA build ($POWERBOT_ARIA) found")]


def _example(name: str) -> pathlib.Path:
    assert ARIA is not None
    p = ARIA / "examples" / name
    if not p.is_file():
        pytest.skip(f"this ARIA build has no examples/{name}")
    return p


def _sim(*args: str) -> tuple[subprocess.Popen, dict]:
    proc = subprocess.Popen([sys.executable, "-m", "powerbot.app.cli", "sim", *args],
                            cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    return proc, json.loads(proc.stdout.readline())


def _aria(program: pathlib.Path, *args: str, run_s: float) -> str:
    """Run an ARIA example that loops forever for ``run_s``, then SIGINT it; its output."""
    assert ARIA is not None
    env = dict(os.environ, ARIA=str(ARIA),
               LD_LIBRARY_PATH=f"{ARIA / 'lib'}:{os.environ.get('LD_LIBRARY_PATH', '')}")
    proc = subprocess.Popen([str(program), *args], cwd=program.parent, env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        out, _ = proc.communicate(timeout=run_s)
    except subprocess.TimeoutExpired:
        proc.send_signal(signal.SIGINT)
        try:
            out, _ = proc.communicate(timeout=10)
        except subprocess.TimeoutExpired:
            proc.kill()
            out, _ = proc.communicate()
    return out


def _stop(proc: subprocess.Popen) -> None:
    proc.send_signal(signal.SIGTERM)
    proc.wait(10)


@pytest.mark.skipif(os.environ.get("POWERBOT_PEER_SLOW") != "1",
                    reason="60 s run with POWERBOT_PEER_SLOW=1 (suite time budget)")
def test_aria_wander_60_s_in_the_map_without_touching_a_wall(tmp_path):
    from powerbot.sim.firmware import load_firmware_params
    from powerbot.sim.mapfile import load_map
    from powerbot.sim.world import Bumpers, World

    truth = tmp_path / "truth.jsonl"
    proc, ready = _sim("--tcp", "127.0.0.1:0", "--map", str(MAP), "--truth-log", str(truth),
                       "--truth-period", "0.05")
    try:
        port = ready["tcp"].rsplit(":", 1)[1]
        out = _aria(_example("wander"), "-rh", "127.0.0.1", "-rrtp", port, run_s=60.0)
    finally:
        _stop(proc)
    assert "Connected to robot" in out, out
    rows = [json.loads(x) for x in truth.read_text().splitlines()]
    world = World(walls=tuple(load_map(MAP).walls()),
                  bumpers=Bumpers.from_params(load_firmware_params("powerbot")))
    moving = [r for r in rows if r.get("session") == "open"]
    assert moving and moving[-1]["t_s"] - moving[0]["t_s"] > 55.0
    assert not any(r.get("wall_blocked") for r in rows)
    assert not any(world.body_overlaps_wall(r["x_a_m"], r["y_a_m"], r["phi_rad"]) for r in rows)
    travelled = sum(math.hypot(b["x_a_m"] - a["x_a_m"], b["y_a_m"] - a["y_a_m"])
                    for a, b in itertools.pairwise(rows))
    assert travelled > 5.0, "wander did not drive"


#: ARIA's ``lasers`` prints, every 3 s, the sizes of its buffers and the closest reading
_LASERS_LINE = re.compile(r"Have (\d+) 'current' readings\.\s+Have (\d+) 'raw' readings\.\s+"
                          r"Closest reading is at\s+(-?\d+) degrees and is (\d+\.\d+) meters away")


def _truth_scan(start_deg: float, end_deg: float, increment_deg: float):
    """Our own cast from the map's RobotHome, as ARIA places the readings: each reading's
    point (laser position + range along its ray) seen from the robot centre, whose pose
    ARIA's odometry starts at (MobileSim's convention): (distances m, angles deg, ranges m)."""
    import numpy as np

    from powerbot.sim.firmware import load_firmware_params
    from powerbot.sim.laser import LaserConfig, SimLaser
    from powerbot.sim.mapfile import load_map
    from powerbot.sim.world import World

    m = load_map(MAP)
    laser = SimLaser(LaserConfig.from_params(load_firmware_params("powerbot"),
                                             start_deg=start_deg, end_deg=end_deg,
                                             increment_deg=increment_deg))
    x, y, th = m.start_pose()
    (lx, ly, lth), rel, ranges = laser.cast(World(walls=tuple(m.walls())), x, y, th)
    px, py = lx + ranges * np.cos(lth + rel) - x, ly + ranges * np.sin(lth + rel) - y
    return (np.hypot(px, py), np.degrees(np.arctan2(py, px) - th), ranges)


def test_aria_lasers_reads_the_simulated_laser_matching_the_truth(tmp_path):
    """ARIA's ``lasers`` example against ``powerbot sim --map --name MobileSim`` with the robot
    standing at the map's home in the corridor.

    * The parameter file's laser (``LaserType lms2xx``, 180 deg at 1 deg): ARIA connects to the
      simulated laser and assembles 181 raw readings, every one a current reading (all
      within its 32 m). Its "closest reading" line is no test of the ranges for this type:
      an LMS2xx *chooses* its field of view ("180") instead of setting start and end angles,
      so ``getStartDegrees() == getEndDegrees() == 0`` and the example's
      ``currentReadingPolar(0, 0)`` looks into an empty slice and prints the maximum range
      whatever the data (as against MobileSim).
    * The same with ``-laserType lms1XX -laserDegreesStart -90 -laserDegreesEnd 90
      -laserIncrement half``: ARIA asks for -90..90 at 0.5 deg (commands 36/37/38/35), gets
      361 readings, and every closest reading it prints is the truth's (the nearest wall point
      from the robot centre, within the 3 mm range noise and the mm rounding), at the angle
      of one of the nearest truth readings.
    """
    proc, ready = _sim("--tcp", "127.0.0.1:0", "--map", str(MAP), "--name", "MobileSim",
                       "--laser-noise", "0.003")
    try:
        port = ready["tcp"].rsplit(":", 1)[1]
        lasers = _example("lasers")
        out_2xx = _aria(lasers, "-rh", "127.0.0.1", "-rrtp", port, "-cl", run_s=7.0)
        out_1xx = _aria(lasers, "-rh", "127.0.0.1", "-rrtp", port, "-cl", "-laserType",
                        "lms1XX", "-laserDegreesStart", "-90", "-laserDegreesEnd", "90",
                        "-laserIncrement", "half", run_s=7.0)
    finally:
        _stop(proc)
    assert ready["pose"] == list(load_home())

    assert "sim_lms2xx_1: Connected to simulated laser" in out_2xx, out_2xx
    rows = _LASERS_LINE.findall(out_2xx)
    assert rows, out_2xx
    assert all((int(cur), int(raw)) == (181, 181) for cur, raw, _, _ in rows), rows

    assert "sim_lms1xx_1: Connected to simulated laser" in out_1xx, out_1xx
    rows = _LASERS_LINE.findall(out_1xx)
    assert len(rows) >= 2, out_1xx
    dist, ang, ranges = _truth_scan(-90.0, 90.0, 0.5)
    assert len(ranges) == 361
    within = ranges <= 20.0                  # the LMS1xx's 20 m: farther readings are ignored
    assert not (abs(ranges - 20.0) < 0.05).any()
    want = float(dist[within].min())
    tol_m = 4 * 0.003 + 0.002
    nearest_angles = ang[within & (dist <= want + 2 * tol_m)]
    for cur, raw, a_deg, d_m in rows:
        assert int(raw) == 361 and int(cur) == int(within.sum())
        assert abs(float(d_m) - want) <= tol_m, (d_m, want)
        assert min(abs(float(a_deg) - nearest_angles)) <= 1.0, (a_deg, nearest_angles)


def load_home() -> tuple[float, float, float]:
    from powerbot.sim.mapfile import load_map

    return load_map(MAP).start_pose()
