"""A third-party ARCOS client program against ``powerbot sim``, 20 connections in a row.

Skipped unless ``$POWERBOT_PEER_CLIENT`` holds a command line for such a client, with
``{url}`` where the robot's port goes (a pty path, or ``tcp://127.0.0.1:PORT`` -- the
client's own spelling can be given with ``{host}``/``{port}``/``{path}``), e.g.
``POWERBOT_PEER_CLIENT='python -m someclient --port {path} --drive 0.3 --seconds 3'``. The
command is expected to connect, enable the motors, drive forward briefly and exit. Nothing of
the client is part of this repository; at the time of writing no ARCOS client library was
found on PyPI, so this test has not been run against one (see docs/sim.md).

Each run is judged from the simulator, not from what the client prints: the session was opened
(the firmware's ``session_open`` event) and the ground truth shows the robot moved >= 2 cm.
``$POWERBOT_PEER_CLIENT_KIND`` = ``pty`` (default) or ``tcp``.
"""

from __future__ import annotations

import json
import math
import os
import pathlib
import shlex
import signal
import subprocess
import sys

import pytest

ROOT = pathlib.Path(__file__).resolve().parents[2]
COMMAND = os.environ.get("POWERBOT_PEER_CLIENT", "")
KIND = os.environ.get("POWERBOT_PEER_CLIENT_KIND", "pty")
RUNS = int(os.environ.get("POWERBOT_PEER_CLIENT_RUNS", "20"))

pytestmark = [pytest.mark.peer, pytest.mark.slow,
              pytest.mark.skipif(not COMMAND, reason="no third-party client "
                                 "($POWERBOT_PEER_CLIENT)")]


def _last(truth: pathlib.Path) -> dict[str, float]:
    lines = truth.read_text().splitlines() if truth.exists() else []
    return json.loads(lines[-1]) if lines else {}


def test_thirdparty_client_connects_20_of_20(tmp_path):
    truth = tmp_path / "truth.jsonl"
    where = ["--tcp", "127.0.0.1:0"] if KIND == "tcp" else ["--link", str(tmp_path / "robot")]
    sim = subprocess.Popen([sys.executable, "-m", "powerbot.app.cli", "--log-level", "info",
                            "sim", *where, "--truth-log", str(truth), "--truth-period", "0.1"],
                           cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    ok = 0
    outputs = []
    try:
        ready = json.loads(sim.stdout.readline())
        if KIND == "tcp":
            host, port = ready["tcp"].rsplit(":", 1)
            fields = {"url": f"tcp://{host}:{port}", "host": host, "port": port, "path": ""}
        else:
            fields = {"url": ready["link"], "path": ready["link"], "host": "", "port": ""}
        for _ in range(RUNS):
            before = _last(truth)
            r = subprocess.run(shlex.split(COMMAND.format(**fields)), capture_output=True,
                               text=True, timeout=60, check=False)
            a, b = before, _last(truth)
            moved = math.hypot(b.get("x_a_m", 0.0) - a.get("x_a_m", 0.0),
                               b.get("y_a_m", 0.0) - a.get("y_a_m", 0.0))
            outputs.append((r.returncode, moved, (r.stdout + r.stderr)[-300:]))
            ok += r.returncode == 0 and moved >= 0.02
    finally:
        sim.send_signal(signal.SIGTERM)
        sim.wait(10)
    log = sim.stderr.read() if sim.stderr else ""
    assert log.count("session_open") >= ok
    assert ok == RUNS, f"{ok}/{RUNS} connections drove the robot: {outputs[:3]}"
