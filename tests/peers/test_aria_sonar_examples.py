"""ARIA's sonar-driven examples in a walled room, judged from the simulator's truth log.

Skipped unless ``$POWERBOT_ARIA`` names an ARIA build directory with its example programs
(``examples/wander``, ``examples/gotoActionExample``, ``params/powerbot.p``); with
``POWERBOT_PEER_SLOW=1`` only (wander is watched for 60 s; gotoActionExample ends by itself
after its 30 s square). Nothing of ARIA is part of this
repository.

The room is four solid walls (``powerbot sim --wall``). ARIA drives on our sonar alone; the
test never reads what ARIA prints about obstacles, only the ground truth the simulator logs:
the footprint (computed here from the param file's RobotLengthFront/Rear and RobotWidth)
keeps at least 2 cm from every wall at every logged instant, the plant never reports a wall
contact, and the robot really moved.
"""

from __future__ import annotations

import itertools
import json
import math
import os
import pathlib
import signal
import subprocess
import sys

import pytest

ROOT = pathlib.Path(__file__).resolve().parents[2]
_FRONT, _REAR, _HALF_W = 0.369, -0.542, 0.34          # powerbot.p footprint (m)
ROOM = (-2.5, -2.5, 5.0, 5.0)                          # x_min, y_min, x_max, y_max (m)
#: program -> (seconds it is watched, whether it ends by itself by then): wander runs until
#: interrupted; gotoActionExample drives its 2.5 m square for 30 s, cancels the goal and exits
PROGRAMS = {"wander": (60.0, False), "gotoActionExample": (45.0, True)}


def _find(program: str) -> pathlib.Path | None:
    c = os.environ.get("POWERBOT_ARIA")
    if c and (pathlib.Path(c) / "examples" / program).is_file() and (
            pathlib.Path(c) / "params" / "powerbot.p").is_file():
        return pathlib.Path(c)
    return None


# the examples run for 60 s and more: past pytest-timeout's 60 s default
pytestmark = [pytest.mark.peer, pytest.mark.slow, pytest.mark.timeout(300),
              pytest.mark.skipif(_find("wander") is None,
                                 reason="no ARIA build with examples ($POWERBOT_ARIA)"),
              pytest.mark.skipif(os.environ.get("POWERBOT_PEER_SLOW") != "1",
                                 reason="60 s per example; set POWERBOT_PEER_SLOW=1")]


def _walls() -> list[str]:
    x0, y0, x1, y1 = ROOM
    return [f"--wall={x0},{y0},{x1},{y0}", f"--wall={x1},{y0},{x1},{y1}",
            f"--wall={x1},{y1},{x0},{y1}", f"--wall={x0},{y1},{x0},{y0}"]


def _clearance_m(row: dict) -> float:
    """Smallest distance from a footprint corner to the room's walls (negative = inside one)."""
    x, y, th = row["x_a_m"], row["y_a_m"], row["phi_rad"]
    c, s = math.cos(th), math.sin(th)
    x0, y0, x1, y1 = ROOM
    best = math.inf
    for lx in (_FRONT, _REAR):
        for ly in (_HALF_W, -_HALF_W):
            px, py = x + c * lx - s * ly, y + s * lx + c * ly
            best = min(best, px - x0, x1 - px, py - y0, y1 - py)
    return best


@pytest.mark.parametrize("program", sorted(PROGRAMS))
def test_aria_sonar_example_drives_the_room_without_touching_a_wall(program, tmp_path):
    aria = _find(program)
    if aria is None:
        pytest.skip(f"no examples/{program} in $POWERBOT_ARIA")
    run_s, exits = PROGRAMS[program]
    link = str(tmp_path / "robot")
    truth = tmp_path / "truth.jsonl"
    sim = subprocess.Popen([sys.executable, "-m", "powerbot.app.cli", "sim", "--link", link,
                            "--truth-log", str(truth), "--truth-period", "0.05", *_walls()],
                           cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        json.loads(sim.stdout.readline())                        # ready
        env = dict(os.environ, ARIA=str(aria),
                   LD_LIBRARY_PATH=f"{aria / 'lib'}:{os.environ.get('LD_LIBRARY_PATH', '')}")
        peer = subprocess.Popen([str(aria / "examples" / program), "-rp", link],
                                cwd=aria / "examples", env=env, stdout=subprocess.PIPE,
                                stderr=subprocess.STDOUT, text=True)
        try:
            peer.wait(run_s)
            out = peer.stdout.read() if peer.stdout else ""
            if not exits or peer.returncode != 0:
                pytest.fail(f"{program} exited ({peer.returncode}): {out[-2000:]}")
        except subprocess.TimeoutExpired:
            peer.send_signal(signal.SIGINT)
            try:
                peer.wait(5)
            except subprocess.TimeoutExpired:
                peer.kill()
                peer.wait(5)
            if exits:
                pytest.fail(f"{program} did not finish within {run_s:.0f} s")
    finally:
        sim.send_signal(signal.SIGTERM)
        sim.wait(10)
    rows = [json.loads(line) for line in truth.read_text().splitlines()]
    driving = [r for r in rows if r.get("session") == "open"]
    min_s = 25.0 if exits else 0.8 * run_s
    assert len(driving) > min_s / 0.05, "ARIA held a session for the whole run"
    path = sum(math.hypot(b["x_a_m"] - a["x_a_m"], b["y_a_m"] - a["y_a_m"])
               for a, b in itertools.pairwise(driving))
    assert path > 3.0, f"{program} drove only {path:.2f} m"
    worst = min(_clearance_m(r) for r in driving)
    assert worst >= 0.02, f"{program} came within {worst * 1000:.0f} mm of a wall"
    assert not any(r.get("wall_blocked") for r in rows), "the plant reported a wall contact"
