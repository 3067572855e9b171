"""Every controller x velocity source x robot writes complete tick records.

Regression for issue 11: with ``--controller kanayama`` and an estimator source the loop
found no wheel radius and every tick's ``wr_meas``/``wl_meas`` was ``null`` (NaN). The loop
now takes the radius from the velocity source it was given, for every controller.

Lockstep runs go through the whole CLI in-process on the virtual clock (fast); the pty cases
run ``powerbot run`` against a real ``powerbot sim`` child over a pty, for both robots.
"""

from __future__ import annotations

import json
import math
import os
import pathlib
import subprocess
import sys

import pytest

from powerbot.app.cli import main
from powerbot.app.fieldlog import read_log, validate_log
from powerbot.control.velocity import VELOCITY_KINDS

CONTROLLERS = ("linearizing", "kanayama")
#: tick fields that must be present and finite in every tick after the first
REQUIRED = ("t", "x", "y", "th", "px", "py", "px_ref", "py_ref", "th_ref", "e_track",
            "v_cmd", "w_cmd", "v_req", "w_req", "wr_meas", "wl_meas", "wr_est", "wl_est",
            "dt", "late", "state_age", "latency", "compute_s")


def _bad_fields(log_path: pathlib.Path) -> list[str]:
    contents = read_log(log_path)
    assert validate_log(contents) == []
    ticks = [r for r in contents.records if r.get("event") == "tick"]
    assert len(ticks) > 5
    bad = []
    for rec in ticks[1:]:
        for key in REQUIRED:
            value = rec.get(key)
            if not (isinstance(value, (int, float)) and math.isfinite(value)):
                bad.append(f"tick {rec.get('tick')}: {key}={value!r}")
    return bad


@pytest.mark.parametrize("source", VELOCITY_KINDS)
@pytest.mark.parametrize("controller", CONTROLLERS)
def test_lockstep_ticks_are_complete(tmp_path, controller, source):
    log = tmp_path / "run.jsonl"
    code = main(["--log-level", "error", "run", "--lockstep", "--controller", controller,
                 "--velocity-source", source, "--trajectory", "seed000-circle-compact",
                 "--duration", "3", "--log", str(log)])
    assert code == 0
    assert _bad_fields(log)[:5] == []


def _sim(args: list[str], link: pathlib.Path) -> subprocess.Popen[str]:
    proc = subprocess.Popen([sys.executable, "-m", "powerbot.app.cli", "--log-level",
                             "error", "sim", "--link", str(link), *args],
                            stdout=subprocess.PIPE, text=True)
    assert proc.stdout is not None
    ready = json.loads(proc.stdout.readline())
    assert ready.get("event") == "ready" or "pty" in ready or "link" in ready
    return proc


@pytest.mark.slow
@pytest.mark.parametrize("robot", [[], ["--subclass", "p3dx-sh", "--robot-class", "Pioneer"]],
                         ids=["powerbot", "p3dx"])
@pytest.mark.parametrize("controller", CONTROLLERS)
def test_pty_ticks_are_complete(tmp_path, robot, controller):
    link = tmp_path / "robot"
    sim = _sim(robot, link)
    try:
        for source in ("kalman", "sip"):
            log = tmp_path / f"{controller}-{source}.jsonl"
            p = subprocess.run([sys.executable, "-m", "powerbot.app.cli", "--log-level",
                                "error", "run", str(link), "--controller", controller,
                                "--velocity-source", source, "--trajectory",
                                "seed000-circle-compact", "--duration", "1.5", "--log",
                                str(log)], capture_output=True, text=True, timeout=60,
                               env={**os.environ})
            assert p.returncode == 0, p.stderr[-2000:]
            assert _bad_fields(log)[:5] == []
    finally:
        sim.terminate()
        sim.wait(timeout=10)
