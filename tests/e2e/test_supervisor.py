"""The safety supervisor end to end (issue 10, §1): a wall, a stalled wheel, the robot's e-stop,
a low battery and a diverging run each stop the robot, judged from the simulator's truth.

Lockstep runs are in-process (the daemon over the lockstep simulator, as ``powerbot run
--lockstep`` builds it), so that after the daemon has closed the session the robot can be
left alone for a few more simulated seconds to check it *stays* at rest. One run is in real
time over a pty, against the child ``powerbot sim``."""

from __future__ import annotations

import errno
import itertools
import json
import math
import os
import subprocess
import sys
from typing import Any

import pytest

from powerbot.app.config import load_config
from powerbot.app.daemon import Daemon
from powerbot.app.exits import EXIT_OK, EXIT_SAFETY
from powerbot.app.fieldlog import FieldLog, read_log, validate_log
from powerbot.app.run import (
    build_reference,
    controller_factory,
    lockstep_connector,
    velocity_source_factory,
)
from powerbot.sim.truthlog import truth_snapshot

PY = sys.executable
DECEL_M_S2 = 0.3                 # the simulated PowerBot's session decel (FirmwareConfig)
ROT_DECEL_RAD_S2 = math.radians(100)
DETECT_S = 0.3                   # one SIP cycle + one tick to see it, + a firmware tick
REST_V, REST_W = 0.005, 0.01


class TruthRecorder:
    """The firmware's tick hook: one truth snapshot per firmware tick (10 ms)."""

    def __init__(self) -> None:
        self.snaps: list[dict[str, Any]] = []

    def on_tick(self, _t_s: float, firmware: Any) -> None:
        self.snaps.append(truth_snapshot(firmware))


def run_lockstep(tmp_path, *, faults=(), walls=(), trajectory="seed000-circle-compact",
                 duration=None, resume=None, after_s=3.0, config_text=None, log_hook=None,
                 **overrides):
    """Run the daemon in lockstep; returns (outcome, log, truth snapshots, robot)."""
    path = tmp_path / "r.jsonl"
    ov = {"run.trajectory": trajectory, "run.duration_s": duration, "log.path": str(path),
          "sim.lockstep": True, **overrides}
    cfg_path = None
    if config_text is not None:
        cfg_path = tmp_path / "c.yaml"
        cfg_path.write_text(config_text)
    cfg = load_config(cfg_path, ov)
    truth = TruthRecorder()
    clock, connect = lockstep_connector(cfg, list(faults), truth, walls=list(walls))
    flog = FieldLog(str(path), force=True)
    if log_hook is not None:
        log_hook(flog)
    resume_fn = (lambda: resume(clock.now())) if resume is not None else (lambda: False)
    daemon = Daemon(cfg, clock=clock, connect=connect, reference=build_reference(trajectory),
                    make_controller=controller_factory(cfg),
                    make_velocity_source=velocity_source_factory(cfg), fieldlog=flog,
                    resume_requested=resume_fn)
    outcome = daemon.run()
    flog.close()
    robot = connect.robot
    robot.run_for(after_s)         # nobody attached any more: the robot must stay put
    c = read_log(path)
    if log_hook is None:
        assert validate_log(c) == [], validate_log(c)[:3]
    return outcome, c, truth.snaps, robot


def rest_time(snaps, t_from, rest_v=REST_V, rest_w=REST_W):
    """First truth time >= t_from after which the robot never moves again."""
    t_rest = None
    for s in snaps:
        if s["t_s"] < t_from:
            continue
        moving = abs(s["v_m_s"]) >= rest_v or abs(s["w_rad_s"]) >= rest_w
        if moving:
            t_rest = None
        elif t_rest is None:
            t_rest = s["t_s"]
    return t_rest


def speed_at(snaps, t):
    s = min(snaps, key=lambda s: abs(s["t_s"] - t))
    return abs(s["v_m_s"]), abs(s["w_rad_s"])


def assert_stopped(c, snaps, robot, kind, rest_v=REST_V, slack_s=0.0, off_v=0.02):
    """The fault record names ``kind``; truth reaches rest within 1 s (or what the decel
    needs from the speed at the fault) and stays there; ENABLE 0 went out at rest; the
    session is closed with the motors off. Returns (time to rest, speed at the fault)."""
    faults = [r for r in c.of("fault") if r["kind"] == kind]
    assert len(faults) == 1, [r["kind"] for r in c.of("fault")]
    t_fault = faults[0]["t"]
    v0, w0 = speed_at(snaps, t_fault)
    bound = max(1.0, v0 / DECEL_M_S2, w0 / ROT_DECEL_RAD_S2) + DETECT_S + slack_s
    t_rest = rest_time(snaps, t_fault, rest_v)
    assert t_rest is not None and t_rest - t_fault <= bound, (t_fault, t_rest, v0, w0)
    assert snaps[-1]["t_s"] > t_rest + 2.5            # ... and stays there, unattended
    # never ENABLE 0 while moving; the session ends closed with the motors off
    off = [r["t"] for r in c.of("tx") if r["hex"] == "fafb06043b0000043b"]
    assert off, "no ENABLE 0"
    v_off, w_off = speed_at(snaps, off[-1])
    assert v_off < off_v and w_off < 0.05, (v_off, w_off)
    assert not robot.firmware.motors_enabled and not robot.firmware.is_open
    # no command after the fault is a motion
    moves = [r for r in c.of("tx") if r["t"] > t_fault and r["type"] == "VEL+RVEL"
             and r["hex"] != "fafb060b3b00000b3b" "fafb06153b0000153b"]
    assert moves == []
    return t_rest - t_fault, v0


def test_wall_contact_stops_the_run(tmp_path):
    out, c, snaps, robot = run_lockstep(tmp_path, trajectory="seed000-line",
                                        walls=["3,-5,3,5"])
    assert out.code == EXIT_SAFETY and c.summary["exit"] == "safety"
    f = c.of("fault")[0]
    assert f["bumpers_front"] != 0 and f["action"] == "stop" and f["policy"] == "stop"
    # the simulated wall contact (sim/contact.py) lets the braking robot slide along the wall
    # and then pushes it back out, about 1.5 s more than the brake alone needs; that push-out
    # (not the wheels) may still move it at ~2.5 cm/s when the SIPs show rest and ENABLE 0 goes
    assert_stopped(c, snaps, robot, "bumper", slack_s=1.7, off_v=0.04)


@pytest.mark.parametrize("side", ["left", "right"])
def test_a_stalled_wheel_stops_the_run(tmp_path, side):
    out, c, snaps, robot = run_lockstep(tmp_path, faults=[f"stall-{side}@5"])
    assert out.code == EXIT_SAFETY
    f = next(r for r in c.of("fault") if r["kind"] == "stall")
    assert f[f"stall_{side}"] is True and f"{side} wheel" in f["message"]
    assert 5.0 < f["t"] < 5.6                         # seen within a few SIPs of the stall
    assert_stopped(c, snaps, robot, "stall")


def test_the_robots_estop_stops_the_run_and_nothing_re_enables(tmp_path):
    out, c, snaps, robot = run_lockstep(tmp_path, faults=["estop@5"])
    assert out.code == EXIT_SAFETY
    f = next(r for r in c.of("fault") if r["kind"] == "estop")
    assert f["estop"] is True
    # the simulated e-stop brakes at the torque limit, then cuts motor power below the
    # plant's at-rest speed, and the wheels' rolling resistance stops the coasting robot
    assert_stopped(c, snaps, robot, "estop")
    enable1 = [r for r in c.of("tx") if r["hex"] == "fafb06043b0100053b"]
    assert len(enable1) == 1 and enable1[0]["t"] < 5.0   # only the start's ENABLE 1


def test_battery_low_warns_then_a_lower_level_stops(tmp_path):
    # 20.0 V: below CONFIG's LowBattery (20.4 V) but above the stop level (0.95 x): warn only
    out, c, _, _ = run_lockstep(tmp_path, faults=["battery-low:20.0@3"], duration=6.0)
    assert out.code == EXIT_OK
    warn = [r for r in c.of("warning") if r["kind"] == "battery_low"]
    assert len(warn) == 1 and warn[0]["warn_v"] == pytest.approx(20.4)
    assert c.of("fault") == []
    # the default battery-low fault (0.8 x 24 V = 19.2 V) is below the stop level
    out, c, snaps, robot = run_lockstep(tmp_path, faults=["battery-low@3"])
    assert out.code == EXIT_SAFETY
    f = next(r for r in c.of("fault") if r["kind"] == "battery")
    assert f["battery_v"] == pytest.approx(19.2) and 4.0 <= f["t"] < 4.3  # 1 s debounce
    assert_stopped(c, snaps, robot, "battery")


def test_battery_stop_level_is_configurable(tmp_path):
    out, c, _, _ = run_lockstep(tmp_path, faults=["battery-low:20.0@3"],
                                **{"safety.battery_stop_v": 20.2})
    assert out.code == EXIT_SAFETY and c.of("fault")[0]["kind"] == "battery"


def test_divergence_stops_the_run(tmp_path):
    """Seed 000's R 31 m circle at the default 1 m/s speed limit trails its reference by
    more than a metre: the guard stops it."""
    out, c, snaps, robot = run_lockstep(tmp_path, trajectory="seed000-circle", duration=40.0)
    assert out.code == EXIT_SAFETY
    f = next(r for r in c.of("fault") if r["kind"] == "divergence")
    assert f["e_track_m"] > 0.5
    ticks = c.of("tick")
    over = [r["t"] for r in ticks if r["e_track"] > 0.5]
    assert f["t"] - over[0] >= 8.0                     # the bound held for divergence_s
    assert_stopped(c, snaps, robot, "divergence")
    # with the guard off the same run carries on to the end
    out, c, _, _ = run_lockstep(tmp_path, trajectory="seed000-circle", duration=20.0,
                                config_text="safety:\n  divergence_m: null\n")
    assert out.code == EXIT_OK and c.of("fault") == []


def test_hold_waits_for_the_contact_to_clear_and_a_resume(tmp_path):
    """policy hold: a 2 s stall brakes the robot; a resume while still stalled is refused;
    a resume after it cleared continues the reference, which waited meanwhile."""
    asked = {"early": False, "late": False}

    def resume(now):
        if 6.5 < now and not asked["early"]:
            asked["early"] = True
            return True
        if 8.0 < now and not asked["late"]:
            asked["late"] = True
            return True
        return False
    out, c, snaps, _ = run_lockstep(tmp_path, faults=["stall-left:2@5"], duration=15.0,
                                    resume=resume, **{"safety.policy": "hold"})
    assert out.code == EXIT_OK, out.message
    kinds = [r["kind"] for r in c.records if r["event"] in ("warning", "fault")]
    i = kinds.index("stall")
    assert kinds[i + 1:i + 4] == ["safety_hold", "resume_refused", "safety_resume"], kinds
    f = c.of("fault")[0]
    assert f["action"] == "hold"
    t_fault = f["t"]
    t_resume = next(r["t"] for r in c.of("warning") if r["kind"] == "safety_resume")
    # held at rest with the motors off (ENABLE 0 at rest), ENABLE 1 again on the resume
    enables = [(r["t"], r["hex"]) for r in c.of("tx") if r["type"] == "ENABLE"]
    assert [h for _, h in enables[:3]] == ["fafb06043b0100053b", "fafb06043b0000043b",
                                           "fafb06043b0100053b"]
    t_off, t_on = enables[1][0], enables[2][0]
    assert 8.0 < t_on < t_resume
    assert speed_at(snaps, t_off)[0] < 0.01
    t_rest = rest_time([s for s in snaps if s["t_s"] < t_on], t_fault)
    assert t_rest is not None and t_rest - t_fault < 1.5
    # nothing moved the robot between the rest and the resume
    assert all(abs(s["v_m_s"]) < REST_V for s in snaps if t_rest <= s["t_s"] < t_on)
    ticks = c.of("tick")
    assert not [r for r in ticks if t_fault < r["t"] < t_resume]
    assert ticks[-1]["t_ref"] > 14.0                    # the reference ran on afterwards


@pytest.mark.slow
def test_realtime_stall_over_a_pty(tmp_path):
    """Real time, the child simulator on a pty: a stalled right wheel at 2 s stops the run
    (exit 6); its truth log shows the robot at rest within 1 s."""
    p = subprocess.run([PY, "-m", "powerbot.app.cli", "--log-level", "error", "run",
                        "--trajectory", "seed000-circle-compact", "--duration", "8",
                        "--sim-fault", "stall-right@2", "--log", "rt.jsonl"],
                       cwd=tmp_path, capture_output=True, text=True, timeout=60)
    assert p.returncode == EXIT_SAFETY, p.stderr
    assert "safety stop (stall)" in p.stderr
    c = read_log(tmp_path / "rt.jsonl")
    assert validate_log(c) == []
    f = next(r for r in c.of("fault") if r["kind"] == "stall")
    t0 = c.session["truth_t0_s"]
    snaps = [json.loads(line) for line in (tmp_path / "rt.truth.jsonl").read_text().splitlines()]
    t_fault = f["t"] - t0
    # the child simulator is stopped right after CLOSE, so the truth log ends about when the
    # daemon saw rest in the SIPs (their 5 mm/s resolution): judge rest at 1 cm/s here
    t_rest = rest_time(snaps, t_fault, rest_v=0.01, rest_w=0.03)
    assert t_rest is not None and t_rest - t_fault <= 1.0 + DETECT_S, (t_fault, t_rest)
    assert [r for r in c.of("tx") if r["hex"] == "fafb06043b0000043b"]   # ENABLE 0 sent
    # the truth's own motor flag (no clock mapping): they went off only at rest
    offs = _motor_offs(snaps, t_fault)
    assert offs and all(v < 0.02 and w < 0.05 for _, v, w in offs), offs


# ------------------------------------------------------------------ the log disk fills up

class FullDisk:
    """A file handle that takes ``room`` bytes, then fails like a full disk (ENOSPC)."""

    def __init__(self, fh, room):
        self.fh, self.room = fh, room

    def write(self, data):
        if len(data) > self.room:
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
        self.room -= len(data)
        return self.fh.write(data)

    def flush(self):
        self.fh.flush()

    def fileno(self):
        return self.fh.fileno()

    def close(self):
        self.fh.close()


def test_log_disk_full_stops_the_robot_normally(tmp_path, capfd):
    """The field log fails mid-run (ENOSPC): one fault line on stderr, then the normal stop:
    brake to rest, ENABLE 0, CLOSE; exit 7; nothing raised out of the daemon."""
    def fill_after_200k(flog):
        flog._sink._fh = FullDisk(flog._sink._fh, 200_000)
    out, c, snaps, robot = run_lockstep(tmp_path, log_hook=fill_after_200k)
    err = capfd.readouterr().err
    assert out.code == 7 and out.exit == "log_failed", out
    assert err.count("powerbot: fault: field log") == 1 and "No space left" in err
    assert "Traceback" not in err
    fw = robot.firmware
    assert not fw.is_open and not fw.motors_enabled
    assert fw.stats.commands.get("ENABLE", 0) == 2     # ENABLE 1 at the start, ENABLE 0 at the end
    t_full = c.records[-1].get("t") or c.of("tick")[-1]["t"]   # the last line that fitted
    t_rest = rest_time(snaps, t_full)
    assert t_rest is not None and t_rest - t_full <= 1.0 + DETECT_S
    assert snaps[-1]["t_s"] > t_rest + 2.5


def _tmpfs(path, size="64k"):
    path.mkdir()
    r = subprocess.run(["mount", "-t", "tmpfs", "-o", f"size={size}", "tmpfs", str(path)],
                       capture_output=True, text=True)
    if r.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs here: {r.stderr.strip()}")


@pytest.mark.slow
def test_log_on_a_full_64k_tmpfs_over_the_cli(tmp_path):
    mnt = tmp_path / "small"
    _tmpfs(mnt)
    try:
        p = subprocess.run([PY, "-m", "powerbot.app.cli", "--log-level", "error", "run",
                            "--lockstep", "--trajectory", "seed000-circle-compact",
                            "--log", str(mnt / "r.jsonl")],
                           capture_output=True, text=True, timeout=60)
        assert p.returncode == 7, p.stderr
        assert "Traceback" not in p.stderr
        assert p.stderr.count("powerbot: fault: field log") == 1
        lines = p.stderr.strip().splitlines()
        assert len(lines) <= 3, lines          # the fault, the truth log's line, the summary
        truth = [json.loads(x) for x in (mnt / "r.truth.jsonl").read_text().splitlines()
                 if x.endswith("}")]
        # the truth log shares the full disk, so it stops early too; what it has ends still
        assert truth[-1]["session"] != "open" or abs(truth[-1]["v_m_s"]) < 0.5
    finally:
        subprocess.run(["umount", str(mnt)], capture_output=True)


# ------------------------------------------------------------------ reconnect to a moving robot

def _motor_offs(snaps, t_from):
    """(t, |v|, |w|) at every truth sample where the motors went from on to off."""
    out = []
    for a, b in itertools.pairwise(snaps):
        if b["t_s"] >= t_from and a["motors_enabled"] and not b["motors_enabled"]:
            out.append((b["t_s"], abs(a["v_m_s"]), abs(a["w_rad_s"])))
    return out


def test_a_reconnect_brakes_a_moving_robot_before_closing_its_session(tmp_path):
    """The link hangs up while driving; the robot keeps its last command (the firmware
    cannot notice). The reconnect's handshake finds the session open and the robot moving:
    it brakes it to rest first, and only then CLOSEs (which disables the motors)."""
    out, c, snaps, robot = run_lockstep(tmp_path, faults=["hangup@20"], duration=30.0)
    assert out.code == EXIT_OK and c.summary["reconnects"] == 1, out
    assert speed_at(snaps, 20.4)[0] > 0.2          # still driving after the hangup
    offs = _motor_offs(snaps, 20.0)
    assert offs, "the stale session was never closed"
    t_off, v_off, w_off = offs[0]
    assert t_off < 25.0 and v_off < 0.02 and w_off < 0.05, offs   # never off while moving
    # and at the end of the run, as always
    assert all(v < 0.02 and w < 0.05 for _, v, w in offs), offs


@pytest.mark.slow
def test_realtime_hold_resumes_on_sigusr1(tmp_path):
    """``--safety-policy hold`` in real time over a pty: a 1.5 s stall at 2 s holds the run;
    SIGUSR1 after it cleared resumes it, and the run ends normally (exit 0)."""
    import signal
    import time

    proc = subprocess.Popen([PY, "-m", "powerbot.app.cli", "--log-level", "error", "run",
                             "--trajectory", "seed000-circle-compact", "--duration", "6",
                             "--sim-fault", "stall-left:1.5@2", "--safety-policy", "hold",
                             "--log", "h.jsonl"], cwd=tmp_path, stderr=subprocess.PIPE,
                            text=True)
    log = tmp_path / "h.jsonl"
    try:
        # the operator: once the run is held, press "resume" every 0.5 s until it resumes
        # (a press while the wheel is still stalled is refused)
        end = time.monotonic() + 40.0
        while time.monotonic() < end and proc.poll() is None:
            text = log.read_text() if log.exists() else ""
            if '"safety_resume"' in text:
                break
            if '"safety_hold"' in text:
                proc.send_signal(signal.SIGUSR1)
            time.sleep(0.5)
        _, err = proc.communicate(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 0, err
    c = read_log(tmp_path / "h.jsonl")
    kinds = [r["kind"] for r in c.records if r["event"] in ("warning", "fault")]
    assert "stall" in kinds and kinds.index("safety_hold") < kinds.index("safety_resume")
    assert c.summary["t_ref_end"] > 5.9                 # the reference waited, then finished
