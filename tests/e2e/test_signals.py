"""Signals: SIGTERM, SIGINT and a double SIGINT in the middle of a real-time run over a pty
leave the robot stopped (the simulator's ground truth shows zero wheel speed within the
deceleration time) and a valid log; a SIGKILL leaves a log the reader accepts."""

from __future__ import annotations

import contextlib
import json
import signal
import subprocess
import sys
import time

import pytest

from powerbot.app.fieldlog import read_log, validate_log
from powerbot.app.report import summarize

pytestmark = pytest.mark.slow  # signals to real-time `powerbot` subprocesses

PY = sys.executable
STOPPED_RAD_S = 0.05      # |wheel rate| below this counts as stopped (7 mm/s at the rim;
                          # the PID settles with a small overshoot, cruise is ~2 rad/s)
HANDLING_S = 0.35         # signal to the stop command: one loop period plus slack


class Sim:
    """`powerbot sim` on a pty with a truth log, started by the test itself, so the ground
    truth keeps coming after the daemon has exited."""

    def __init__(self, tmp_path):
        self.truth = tmp_path / "truth.jsonl"
        self.proc = subprocess.Popen(
            [PY, "-m", "powerbot.app.cli", "--log-level", "error", "sim", "--truth-log",
             str(self.truth), "--truth-period", "0.02"],
            stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
        line = self.proc.stdout.readline()
        self.t0 = time.monotonic()          # ~ the simulator's time 0 (its ready line)
        self.path = json.loads(line)["pty"]

    def truth_records(self):
        out = []
        for line in self.truth.read_text().splitlines():
            with contextlib.suppress(ValueError):
                out.append(json.loads(line))
        return out

    def close(self):
        self.proc.send_signal(signal.SIGTERM)
        self.proc.wait(10)


@pytest.fixture
def sim(tmp_path):
    s = Sim(tmp_path)
    yield s
    if s.proc.poll() is None:
        s.close()


def _start_run(sim, tmp_path, *extra):
    log = tmp_path / "run.jsonl"
    proc = subprocess.Popen(
        [PY, "-m", "powerbot.app.cli", "--log-level", "error", "run", sim.path, "--trajectory",
         "seed000-circle-compact", "--duration", "30", "--log", str(log), *extra],
        stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    return proc, log


def _wait_moving(log, proc, t_ref=1.3, timeout=20.0):
    """Until the log shows a tick past ``t_ref`` (the robot is then driving)."""
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        assert proc.poll() is None, proc.stderr.read()
        if log.exists():
            for line in reversed(log.read_text().splitlines()[-30:]):
                if '"event":"tick"' in line:
                    try:
                        if json.loads(line)["t_ref"] >= t_ref:
                            return
                    except ValueError:
                        pass
                    break
        time.sleep(0.05)
    raise AssertionError("the run never got going")


def _decel_time(log_contents, v):
    rc = log_contents.session["robot_config"]
    decel = rc["trans_decel"] * 1e-3  # mm/s^2 -> m/s^2
    return abs(v) / decel


def _assert_stopped_after(sim, t_signal_mono, decel_s):
    """Truth: the wheels are still turning at the signal and stopped within decel time."""
    # let the simulator run past the stop (the daemon itself exits once the robot is at rest)
    time.sleep(max(0.0, t_signal_mono + HANDLING_S + decel_s + 0.4 - time.monotonic()))
    truth = sim.truth_records()
    # the simulator's clock starts before it prints its ready line and serves from then on:
    # its first truth record's time is (about) its clock when we read that line
    t_sig = t_signal_mono - sim.t0 + truth[0]["t_s"]
    before = [r for r in truth if "w_r_rad_s" in r and t_sig - 0.3 <= r["t_s"] <= t_sig]
    assert before and max(abs(r["w_r_rad_s"]) for r in before) > 0.5  # it was driving
    t_stop = t_sig + HANDLING_S + decel_s
    after = [r for r in truth if "w_r_rad_s" in r and r["t_s"] >= t_stop]
    if len(after) < 10:
        # the simulator stops ticking (and writing truth) once nothing is connected and the
        # robot rests with its motors off (issue 14): then its last records are the rest it
        # came to, and they must lie past the signal
        wheels = [r for r in truth if "w_r_rad_s" in r]
        assert wheels[-1]["t_s"] > t_sig + HANDLING_S, "truth log ends before the stop"
        after = wheels[-10:]
    worst = max(max(abs(r["w_r_rad_s"]), abs(r["w_l_rad_s"])) for r in after)
    assert worst < STOPPED_RAD_S, f"wheels at {worst:.3f} rad/s {t_stop - t_sig:.2f} s after"
    return truth


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT])
def test_signal_mid_run_stops_the_robot_and_exits_0(sim, tmp_path, sig):
    proc, log = _start_run(sim, tmp_path)
    _wait_moving(log, proc)
    t_sig = time.monotonic()
    proc.send_signal(sig)
    rc = proc.wait(15)
    err = proc.stderr.read()
    assert rc == 0, err
    assert signal.Signals(sig).name in err
    c = read_log(log)
    assert validate_log(c) == [] and c.torn is None
    assert c.summary["exit"] == "signal"
    v = c.of("tick")[-1]["v_cmd"]
    _assert_stopped_after(sim, t_sig, _decel_time(c, v))
    hexes = [r["hex"] for r in c.of("tx")]
    assert "fafb06043b0000043b" in hexes           # ENABLE 0 on the way out
    assert hexes[-1].startswith("fafb06023b01")    # CLOSE(1) last


@pytest.mark.parametrize("gap_s", [0.0, 0.3])  # second one in the loop / while braking
def test_second_sigint_still_stops_the_robot(sim, tmp_path, gap_s):
    proc, log = _start_run(sim, tmp_path)
    _wait_moving(log, proc)
    t_sig = time.monotonic()
    proc.send_signal(signal.SIGINT)
    time.sleep(gap_s)
    proc.send_signal(signal.SIGINT)
    rc = proc.wait(15)
    assert rc in (0, 130), proc.stderr.read()
    c = read_log(log)
    assert validate_log(c) == []
    assert c.summary["exit"] == "signal"
    _assert_stopped_after(sim, t_sig, _decel_time(c, c.of("tick")[-1]["v_cmd"]))


def test_sigkill_leaves_a_log_the_reader_accepts(sim, tmp_path):
    proc, log = _start_run(sim, tmp_path)
    _wait_moving(log, proc, t_ref=1.0)
    proc.kill()
    proc.wait(10)
    c = read_log(log)                               # at most one torn line, skipped
    assert validate_log(c, require_summary=False) == []
    assert c.summary is None and len(c.of("tick")) >= 10
    # the report still reads it, with the summary recomputed from the ticks
    s = summarize(c)
    assert s["complete"] is False and s["ticks"] == len(c.of("tick"))
