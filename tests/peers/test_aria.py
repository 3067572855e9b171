"""The real ARIA client connects to our simulator, drives it and disconnects cleanly.

Peer test: it needs a local ARIA/AriaCoda build with its example programs, named by the
environment variable ``POWERBOT_ARIA`` (the ARIA directory: ``$POWERBOT_ARIA/examples/
simpleMotionCommands``, ``$POWERBOT_ARIA/lib``, ``$POWERBOT_ARIA/params``). Without it the
test skips; CI never needs it. Nothing of ARIA is part of this repository.

    POWERBOT_ARIA=/path/to/AriaCoda .venv/bin/python -m pytest tests/peers -q
"""

from __future__ import annotations

import json
import math
import os
import pathlib
import re
import subprocess
import sys
import time

import pytest

ARIA = os.environ.get("POWERBOT_ARIA")
pytestmark = [
    pytest.mark.peer,
    pytest.mark.skipif(
        not ARIA or not pathlib.Path(ARIA, "examples", "simpleMotionCommands").exists(),
        reason="set POWERBOT_ARIA to an ARIA build directory with examples/ to run",
    ),
]


def _start_sim(tmp_path: pathlib.Path, *args: str) -> tuple[subprocess.Popen, dict]:
    truth = tmp_path / "truth.jsonl"
    proc = subprocess.Popen(
        [sys.executable, "-m", "control.cli", "sim", *args, "--truth-log", str(truth)],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )
    line = proc.stdout.readline()
    assert line, proc.stderr.read()
    return proc, json.loads(line)


def _run_aria(example: str, *args: str, timeout: float = 90) -> str:
    env = dict(os.environ, ARIA=ARIA, LD_LIBRARY_PATH=str(pathlib.Path(ARIA, "lib")))
    out = subprocess.run(
        [str(pathlib.Path(ARIA, "examples", example)), *args],
        env=env, capture_output=True, text=True, timeout=timeout,
    )
    text = out.stdout + out.stderr
    assert out.returncode == 0, text
    return text


def _stop(proc: subprocess.Popen) -> None:
    proc.terminate()
    try:
        assert proc.wait(timeout=10) == 0
    finally:
        if proc.poll() is None:
            proc.kill()


def _last_truth(path: pathlib.Path) -> dict:
    lines = [json.loads(x) for x in path.read_text().splitlines() if x.strip()]
    return lines[-1]


def test_aria_simple_motion_commands_over_tcp(tmp_path):
    proc, ready = _start_sim(tmp_path, "--tcp", "127.0.0.1:0")
    try:
        port = ready["tcp"].rsplit(":", 1)[1]
        text = _run_aria("simpleMotionCommands", "-rh", "127.0.0.1", "-rrtp", port)
    finally:
        _stop(proc)
    assert "Connected to robot." in text
    assert re.search(r"Loaded robot parameters from .*powerbot\.p", text)
    assert "Losing connection" not in text and "Could not connect" not in text
    assert "Disconnecting from robot." in text
    # ARIA's final pose report agrees with where the simulator says the robot is.
    m = re.findall(r"Pose=\((-?[\d.]+),(-?[\d.]+),(-?[\d.]+)\)", text)
    x_mm, y_mm, th_deg = map(float, m[-1])
    # 250 mm/s 5 s, +10 deg/s 5 s, -10 deg/s 10 s, 150 mm/s 5 s: about (1.73, -0.57) m, -50 deg
    assert 1500 < x_mm < 1900 and -750 < y_mm < -400 and -55 < th_deg < -44
    truth = _last_truth(tmp_path / "truth.jsonl")
    # ARIA's odometry (from our SIPs) matches the simulator's ground-truth axle pose
    assert abs(truth["x_a_m"] * 1000 - x_mm) < 10 and abs(truth["y_a_m"] * 1000 - y_mm) < 10
    assert abs(math.degrees(truth["phi_rad"]) - th_deg) < 1.0
    assert abs(truth["w_r_rad_s"]) < 0.05 and abs(truth["w_l_rad_s"]) < 0.05  # left stopped
    assert truth["motors_enabled"] is False  # ARIA's disconnect sent ENABLE 0 + CLOSE


def test_aria_connects_over_pty(tmp_path):
    link = tmp_path / "robot"
    proc, ready = _start_sim(tmp_path, "--link", str(link))
    try:
        deadline = time.monotonic() + 5
        while not link.exists() and time.monotonic() < deadline:
            time.sleep(0.05)
        # with no -rh, ARIA tries localhost:8101 first (nothing of ours listens there), then serial
        text = _run_aria("simpleConnect", "-rp", str(link))
    finally:
        _stop(proc)
    assert "through serial port" in text or "Syncing 0" in text
    assert "Connected to robot." in text and "Subtype: powerbot" in text
    assert "Disconnecting from robot." in text
