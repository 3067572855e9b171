"""Real ARIA (AriaCoda) against ``powerbot sim``, over TCP and over a pty (spec §10 last item).

Skipped unless ``$POWERBOT_ARIA`` names an ARIA build directory with its example programs
(``examples/simpleConnect``, ``params/powerbot.p``, ``lib/``); CI never needs it, and nothing
of ARIA is part of this repository. ``simpleConnect`` over a pty runs by default
(about 5 s: the serial path, including the HOSTBAUD switch); the TCP variant and the 30 s
``simpleMotionCommands`` drive only with ``POWERBOT_PEER_SLOW=1``.
"""

from __future__ import annotations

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


def _find_aria() -> pathlib.Path | None:
    # only where the user points: a peer is never picked up by accident (suite time, CI)
    cands = [os.environ.get("POWERBOT_ARIA")]
    for c in cands:
        if c and (pathlib.Path(c) / "examples" / "simpleConnect").is_file() and (
                pathlib.Path(c) / "params" / "powerbot.p").is_file():
            return pathlib.Path(c)
    return None


ARIA = _find_aria()
# the examples run for 60 s and more: past pytest-timeout's 60 s default
pytestmark = [pytest.mark.peer, pytest.mark.slow, pytest.mark.timeout(300),
              pytest.mark.skipif(ARIA is None, reason="no ARIA build with examples found")]


def _sim(*args: str):
    proc = subprocess.Popen([sys.executable, "-m", "powerbot.app.cli", "--log-level", "info",
                             "sim", *args], cwd=ROOT,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    return proc, json.loads(proc.stdout.readline())


def _aria(program: str, *args: str, timeout: float) -> subprocess.CompletedProcess:
    assert ARIA is not None
    env = dict(os.environ, ARIA=str(ARIA),
               LD_LIBRARY_PATH=f"{ARIA / 'lib'}:{os.environ.get('LD_LIBRARY_PATH', '')}")
    return subprocess.run([str(ARIA / "examples" / program), *args], cwd=ARIA / "examples",
                          env=env, capture_output=True, text=True, timeout=timeout)


def _finish(proc) -> str:
    proc.send_signal(signal.SIGTERM)
    proc.wait(5)
    assert proc.returncode == 0
    return proc.stderr.read()


def _check_connected(out: str) -> None:
    assert "Connected to robot." in out, out
    assert "Subtype: powerbot" in out
    assert re.search(r"Loaded robot parameters from .*powerbot\.p", out), out
    assert "Losing connection" not in out and "Could not connect" not in out.rsplit(
        "serial port", maxsplit=1)[-1]


@pytest.mark.parametrize("kind", ["pty", "tcp"])
def test_aria_simple_connect(kind, tmp_path):
    if kind == "tcp" and os.environ.get("POWERBOT_PEER_SLOW") != "1":
        pytest.skip("TCP variant with POWERBOT_PEER_SLOW=1 (suite time budget)")
    if kind == "tcp":
        proc, ready = _sim("--tcp", "127.0.0.1:0")
        port = ready["tcp"].rsplit(":", 1)[1]
        args = ("-rh", "127.0.0.1", "-rrtp", port)
    else:
        link = str(tmp_path / "robot")
        proc, ready = _sim("--link", link)
        args = ("-rp", link)
    try:
        r = _aria("simpleConnect", *args, timeout=30)
    finally:
        log = _finish(proc)
    out = r.stdout + r.stderr
    assert r.returncode == 0, out
    _check_connected(out)
    assert "Disconnecting from robot." in out
    assert "session_open" in log and "session_closed" in log   # ARIA sent OPEN and CLOSE(1)
    if kind == "pty":
        assert "hostbaud" in log                                   # and switched to 38400


@pytest.mark.skipif(os.environ.get("POWERBOT_PEER_SLOW") != "1",
                    reason="30 s drive; set POWERBOT_PEER_SLOW=1")
def test_aria_simple_motion_commands_pose_matches_truth(tmp_path):
    link = str(tmp_path / "robot")
    truth = tmp_path / "truth.jsonl"
    proc, _ = _sim("--link", link, "--truth-log", str(truth), "--truth-period", "0.1")
    try:
        r = _aria("simpleMotionCommands", "-rp", link, timeout=90)
    finally:
        _finish(proc)
    out = r.stdout + r.stderr
    _check_connected(out)
    m = re.findall(r"Pose=\(([-\d.]+),([-\d.]+),([-\d.]+)\)", out)
    x_mm, y_mm, th_deg = (float(v) for v in m[-1])
    assert math.hypot(x_mm, y_mm) > 1000            # it drove
    rows = [json.loads(line) for line in truth.read_text().splitlines()]
    # ARIA's final pose equals our ground truth (odometry = truth with default calibration)
    end = [row for row in rows if row["session"] == "open"][-1]
    assert x_mm == pytest.approx(end["x_a_m"] * 1000, abs=15)
    assert y_mm == pytest.approx(end["y_a_m"] * 1000, abs=15)
    assert th_deg == pytest.approx(math.degrees(end["phi_rad"]), abs=0.5)


@pytest.mark.skipif(os.environ.get("POWERBOT_PEER_SLOW") != "1",
                    reason="12 s; set POWERBOT_PEER_SLOW=1")
def test_aria_killed_mid_drive_then_new_aria_connects(tmp_path):
    """ARIA dies (SIGKILL, no CLOSE) while driving; the robot stays open and streaming; a new
    ARIA sees SIPs in its sync loop, sends CLOSE(1) and connects (spec §4.2 step 2, §4.4)."""
    import time

    assert ARIA is not None
    link = str(tmp_path / "robot")
    proc, _ = _sim("--link", link)
    env = dict(os.environ, ARIA=str(ARIA),
               LD_LIBRARY_PATH=f"{ARIA / 'lib'}:{os.environ.get('LD_LIBRARY_PATH', '')}")
    try:
        first = subprocess.Popen([str(ARIA / "examples" / "simpleMotionCommands"), "-rp", link],
                                 cwd=ARIA / "examples", env=env, stdout=subprocess.DEVNULL,
                                 stderr=subprocess.DEVNULL)
        time.sleep(6.0)                  # connected, driving forward at 250 mm/s
        first.kill()
        first.wait(5)
        r = _aria("simpleConnect", "-rp", link, timeout=30)
    finally:
        log = _finish(proc)
    out = r.stdout + r.stderr
    assert r.returncode == 0, out
    _check_connected(out)
    assert log.count("session_open") == 2 and log.count("session_closed") == 2
