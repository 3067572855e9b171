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


def test_aria_lasers_reads_the_simulated_laser_matching_the_truth(tmp_path):
    """A robot standing still in the corridor; ARIA's closest laser reading must be the
    wall the simulator's own cast says (within the 1 deg step and the 10 mm noise)."""
    from powerbot.sim.firmware import load_firmware_params
    from powerbot.sim.laser import LaserConfig, SimLaser
    from powerbot.sim.mapfile import load_map
    from powerbot.sim.world import World

    pose = (2.0, 6.25, 0.0)      # RobotHome: corridor 5.0..7.5 m, walls 1.25 m either side
    proc, ready = _sim("--tcp", "127.0.0.1:0", "--map", str(MAP), "--name", "MobileSim",
                       "--laser-noise", "0.003")
    try:
        port = ready["tcp"].rsplit(":", 1)[1]
        out = _aria(_example("lasers"), "-rh", "127.0.0.1", "-rrtp", port, "-cl",
                    run_s=12.0)
    finally:
        _stop(proc)
    assert "Connected to simulated laser" in out, out
    m = re.findall(r"Have (\d+) 'raw' readings\.\s+Closest reading is at\s+(-?\d+) degrees "
                   r"and is (\d+\.\d+) meters away", out)
    assert m, out
    n_raw, ang, dist = int(m[-1][0]), float(m[-1][1]), float(m[-1][2])
    assert n_raw == 181
    laser = SimLaser(LaserConfig.from_params(load_firmware_params("powerbot")))
    world = World(walls=tuple(load_map(MAP).walls()))
    (lx, ly, lth), rel, ranges = laser.cast(world, *pose)
    k = int(ranges.argmin())
    # ARIA measures from the robot centre, the laser sits 0.251 m ahead: allow for both
    want_min = float(ranges[k])
    assert want_min - 0.02 <= dist <= math.hypot(want_min, 0.251) + 0.02
    assert abs(abs(ang) - abs(math.degrees(rel[k]))) <= 15.0
