"""`powerbot run` end to end: lockstep and real-time pty runs against the simulated PowerBot,
the log checked against docs/log-format.md, and config errors that leave the robot untouched."""

from __future__ import annotations

import json
import os
import select
import signal
import subprocess

import pytest

from powerbot.app.fieldlog import read_log, validate_log

from ..support import PY, open_pty, powerbot

pytestmark = pytest.mark.slow  # real-time pty runs and `powerbot` subprocesses

RMS_BOUND_M = 0.02  # issue 4: < 2 cm RMS on the circle after 10 s (linearizing controller)




def _check_log(path, *, exit_kind):
    c = read_log(path)
    assert c.torn is None
    assert validate_log(c) == []
    s = c.summary
    assert s["exit"] == exit_kind
    sess = c.session
    assert sess["identity"]["subclass"] == "powerbot" and sess["robot_config"] is not None
    assert sess["config"]["run"]["trajectory"] == "seed000-circle-compact"
    tx = {r["type"] for r in c.of("tx")}
    assert {"VEL+RVEL", "ENABLE", "SYNC0/PULSE", "SYNC1/OPEN", "CONFIG"} <= tx
    assert any(r["type"].startswith("SIP_") for r in c.of("rx"))
    return c


@pytest.mark.parametrize("controller, source", [
    ("linearizing", "enn"), ("linearizing", "sip"), ("kanayama", "kalman"),
])
def test_lockstep_circle_completes_and_tracks(tmp_path, controller, source):
    p = powerbot("run", "--lockstep", "--trajectory", "seed000-circle-compact",
                 "--controller", controller, "--velocity-source", source,
                 "--log", "run.jsonl", cwd=tmp_path)
    assert p.returncode == 0, p.stderr
    assert "reference completed" in p.stderr
    c = _check_log(tmp_path / "run.jsonl", exit_kind="completed")
    s = c.summary
    assert s["ticks"] == len(c.of("tick")) >= 600  # the 60 s reference at 10 Hz
    assert s["window_ticks"] >= 500 and s["settle_s"] == 10.0
    assert s["rmse_track"] < RMS_BOUND_M, s
    assert s["reconnects"] == 0 and s["time_without_link_s"] == 0.0
    # the run ends stopped: the last command is zero and motors were disabled on close
    last_vel = [r for r in c.of("tx") if r["type"] == "VEL+RVEL"][-1]
    assert last_vel["hex"] == "fafb060b3b00000b3b" + "fafb06153b0000153b"
    enable = [r["hex"] for r in c.of("tx") if r["type"] == "ENABLE"]
    assert enable[0] == "fafb06043b0100053b" and enable[-1] == "fafb06043b0000043b"
    # ground truth beside the log, on the same clock
    truth = (tmp_path / "run.truth.jsonl").read_text().splitlines()
    assert json.loads(truth[0])["schema"] == "powerbot.truth/1" and len(truth) > 2000
    assert c.session["truth_t0_s"] == 0.0


def test_realtime_run_over_a_pty_with_the_child_simulator(tmp_path):
    """No URL, no --lockstep: a child `powerbot sim` on a pty, reached like a real robot."""
    p = powerbot("run", "--trajectory", "seed000-circle-compact", "--duration", "11.5",
                 "--log", "rt.jsonl", cwd=tmp_path, timeout=60)
    assert p.returncode == 0, p.stderr
    c = _check_log(tmp_path / "rt.jsonl", exit_kind="duration")
    s = c.summary
    assert c.session["url"].endswith("/robot")  # the child sim's symlink to its pty
    assert 110 <= s["ticks"] <= 117 and s["window_ticks"] >= 10
    assert s["rmse_track"] < RMS_BOUND_M, s
    assert s["overruns"] <= 2
    assert 11.0 < s["duration_s"] < 15.0
    assert (tmp_path / "rt.truth.jsonl").stat().st_size > 10000


# ------------------------------------------------------------------------ refusals



def _bytes_sent(master, wait_s=0.3):
    r, _, _ = select.select([master], [], [], wait_s)
    return os.read(master, 4096) if r else b""


@pytest.mark.parametrize("yaml_text, key", [
    ("run:\n  controler: kanayama\n", "run.controler"),
    ("reconnect:\n  max_failures: many\n", "reconnect.max_failures"),
    ("link:\n  link_timeout_s: 0.0\n", "link.link_timeout_s"),
    ("run:\n  trajectory: no-such-preset\n", "run.trajectory"),
    ("controller:\n  kanayama:\n    kx: -1\n", "controller.kanayama.kx"),
])
def test_bad_config_exits_2_and_sends_nothing(tmp_path, yaml_text, key):
    cfg = tmp_path / "bad.yaml"
    cfg.write_text(yaml_text)
    master, slave, path = open_pty()  # the slave is the 'robot': writes show on master
    try:
        p = powerbot("run", path, "--config", cfg, "--log", "x.jsonl", cwd=tmp_path)
        assert p.returncode == 2
        assert key in p.stderr and "config error" in p.stderr
        if key != "run.trajectory":
            assert str(cfg) in p.stderr
        assert "Traceback" not in p.stderr
        assert _bytes_sent(master) == b""            # the robot was never touched
        assert not (tmp_path / "x.jsonl").exists()   # nothing started, not even the log
    finally:
        os.close(master)
        os.close(slave)


def test_bad_flags_and_existing_log_exit_2_before_connecting(tmp_path):
    master, slave, path = open_pty()  # the slave is the 'robot': writes show on master
    try:
        p = powerbot("run", path, "--duration", "-3", "--log", "x.jsonl", cwd=tmp_path)
        assert p.returncode == 2 and "<command line>" in p.stderr and "run.duration_s" in p.stderr
        p = powerbot("run", path, "--sim-fault", "hangup@1", "--log", "x.jsonl", cwd=tmp_path)
        assert p.returncode == 2 and "--sim-fault" in p.stderr
        log = tmp_path / "old.jsonl"
        log.write_text("precious\n")
        p = powerbot("run", path, "--log", log, cwd=tmp_path)
        assert p.returncode == 2 and "--force" in p.stderr
        assert log.read_text() == "precious\n"       # never silently truncated
        assert _bytes_sent(master) == b""
    finally:
        os.close(master)
        os.close(slave)


def test_no_robot_answering_is_a_clear_error(tmp_path):
    cfg = tmp_path / "fast.yaml"
    cfg.write_text("link:\n  connect_timeout_s: 1.0\n")
    master, slave, path = open_pty()  # the slave is the 'robot': writes show on master
    try:
        p = powerbot("run", path, "--config", cfg, "--log", "n.jsonl", cwd=tmp_path)
        assert p.returncode == 3, p.stderr
        assert "could not connect" in p.stderr and path in p.stderr
        assert "Traceback" not in p.stderr and "rmse_track" not in p.stderr  # nothing ran
        sent = _bytes_sent(master, 0.1)
        assert b"\xfa\xfb\x06\x04\x3b\x01" not in sent  # never ENABLE 1
        c = read_log(tmp_path / "n.jsonl")
        assert validate_log(c) == [] and c.summary["exit"] == "connect_failed"
    finally:
        os.close(master)
        os.close(slave)


def test_progress_line_only_on_a_tty(tmp_path):
    master, slave = os.openpty()
    try:
        p = subprocess.Popen([PY, "-m", "powerbot.app.cli", "--log-level", "error", "run",
                              "--lockstep", "--trajectory", "seed000-line", "--duration", "5",
                              "--log", "p.jsonl"], cwd=tmp_path, stderr=slave,
                             stdout=subprocess.DEVNULL)
        os.close(slave)
        slave = None
        out = b""
        while True:
            r, _, _ = select.select([master], [], [], 10)
            try:
                chunk = os.read(master, 65536) if r else b""
            except OSError:  # EIO: the child closed the pty
                chunk = b""
            if not chunk:
                break
            out += chunk
        assert p.wait(30) == 0
    finally:
        os.close(master)
        if slave is not None:
            os.close(slave)
    text = out.decode()
    updates = text.split("\r\x1b[K")[1:]
    assert len(updates) >= 8
    assert "/5.0 s" in updates[-1] and "e_track" in updates[-1] and "link up" in updates[-1]
    # not a TTY: only the final line
    q = powerbot("run", "--lockstep", "--trajectory", "seed000-line", "--duration", "2",
                 "--log", "q.jsonl", cwd=tmp_path)
    assert "\r" not in q.stderr and q.stderr.count("\n") == 1


def test_bad_packets_are_counted_and_warned(tmp_path):
    p = powerbot("run", "--lockstep", "--trajectory", "seed000-line", "--duration", "12",
                 "--sim-fault", "corrupt:0.05", "--log", "c.jsonl", cwd=tmp_path)
    assert p.returncode == 0, p.stderr
    c = read_log(tmp_path / "c.jsonl")
    assert validate_log(c) == []
    rej = c.summary["rx_rejected"]
    assert rej.get("bad_checksum", 0) > 0
    warned = sum(sum(r["rejected"].values()) for r in c.of("warning")
                 if r["kind"] == "bad_packet")
    assert 0 < warned <= sum(rej.values())


def test_existing_truth_log_is_refused_too(tmp_path):
    (tmp_path / "t.truth.jsonl").write_text("old truth\n")
    p = powerbot("run", "--lockstep", "--log", "t.jsonl", cwd=tmp_path)
    assert p.returncode == 2 and "truth log" in p.stderr
    assert not (tmp_path / "t.jsonl").exists()
    assert (tmp_path / "t.truth.jsonl").read_text() == "old truth\n"


def test_seed_circle_needs_a_higher_speed_limit_and_says_so(tmp_path):
    """Seed 000's R = 31 m circle runs at 1 m/s, exactly the simulated PowerBot's current
    CONFIG speed limit: the daemon warns that it cannot catch up. With --v-max 1.5 (within the
    robot's absolute 2 m/s) the limit is sent to the firmware and the circle is tracked."""
    slow = powerbot("run", "--lockstep", "--trajectory", "seed000-circle", "--duration", "30",
                    "--log", "slow.jsonl", cwd=tmp_path)
    assert slow.returncode == 6, slow.stderr   # it trails, and the divergence guard stops it
    warned = [r for r in read_log(tmp_path / "slow.jsonl").of("warning")
              if r.get("kind") == "reference_too_fast"]
    assert len(warned) == 1 and warned[0]["v_max_m_s"] == pytest.approx(1.0)
    faults = read_log(tmp_path / "slow.jsonl").of("fault")
    assert [f["kind"] for f in faults] == ["divergence"] and faults[0]["e_track_m"] > 0.5

    fast = powerbot("run", "--lockstep", "--trajectory", "seed000-circle", "--duration", "40",
                    "--v-max", "1.5", "--log", "fast.jsonl", cwd=tmp_path)
    assert fast.returncode == 0, fast.stderr
    c = read_log(tmp_path / "fast.jsonl")
    assert validate_log(c) == []
    assert not [r for r in c.of("warning") if r.get("kind") == "reference_too_fast"]
    assert c.session["config"]["limits"]["v_max_m_s"] == 1.5
    # SETV 1500 mm/s went to the firmware
    assert any(r["type"].startswith("SETV") and r["hex"].startswith("fafb06063bdc05e240")
               for r in c.of("tx"))
    assert c.summary["rmse_track"] < 0.05, c.summary


def _short_run_against_sim(log, *sim_args):
    """A 0.5 s real-time run against a `powerbot sim` on a pty started with ``sim_args``;
    returns the validated field log."""
    sim = subprocess.Popen([PY, "-m", "powerbot.app.cli", "--log-level", "error", "sim", *sim_args],
                           stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
    try:
        path = json.loads(sim.stdout.readline())["pty"]
        p = subprocess.run([PY, "-m", "powerbot.app.cli", "--log-level", "error", "run", path,
                            "--trajectory", "seed000-circle-compact", "--duration", "0.5",
                            "--log", str(log)], capture_output=True, text=True, timeout=30)
        assert p.returncode == 0, p.stderr
    finally:
        sim.send_signal(signal.SIGTERM)
        sim.wait(10)
    c = read_log(log)
    assert validate_log(c) == []
    return c


def _warnings(c, kind):
    return [r for r in c.of("warning") if r.get("kind") == kind]


def test_a_robot_the_model_does_not_describe_is_warned_about(tmp_path):
    """A P3-DX answers: the run goes ahead, but the log says that the controller's model and
    the estimators' geometry are the PowerBot's; a PowerBot gets no such warning."""
    runs = {}
    for sub in ("p3dx", "powerbot"):
        c = _short_run_against_sim(tmp_path / f"{sub}.jsonl", "--subclass", sub)
        assert c.session["identity"]["subclass"] == sub
        runs[sub] = _warnings(c, "model_mismatch")
    assert len(runs["p3dx"]) == 1 and runs["p3dx"][0]["subclass"] == "p3dx"
    assert "PowerBot" in runs["p3dx"][0]["message"]
    assert runs["powerbot"] == []


def test_a_sip_stream_too_big_for_the_line_is_warned_about(tmp_path):
    """SIPs every 30 ms at 38400 baud need about 119 % of the line: the run goes ahead, and
    the field log says once that SIPs will arrive late; the default 100 ms cycle does not."""
    warned = {cycle: _warnings(_short_run_against_sim(tmp_path / f"c{cycle}.jsonl",
                                                      "--sip-cycle", cycle), "line_saturated")
              for cycle in ("0.03", "0.1")}
    assert len(warned["0.03"]) == 1
    w = warned["0.03"][0]
    assert w["baud"] == 38400 and 1.0 < w["load"] < 1.3
    assert warned["0.1"] == []


def test_motors_go_off_at_once_after_a_stop_timeout(tmp_path):
    """SIPs stop while braking: after ``run.stop_timeout_s`` the daemon says it disables the
    motors anyway, and it does (ENABLE 0 then), not after the client's own stop wait too."""
    (tmp_path / "c.yaml").write_text("run:\n  stop_timeout_s: 0.5\n")
    p = powerbot("run", "--lockstep", "--config", "c.yaml", "--trajectory",
                 "seed000-circle-compact", "--duration", "5",
                 "--sim-fault", "sip-blackout:1.5@4.95", "--log", "run.jsonl", cwd=tmp_path)
    assert p.returncode == 0, p.stderr
    c = read_log(tmp_path / "run.jsonl")
    timeout = [r for r in c.of("warning") if r["kind"] == "stop_timeout"]
    assert len(timeout) == 1
    enable0 = [r for r in c.of("tx") if r["type"] == "ENABLE" and r["hex"].endswith("0000043b")]
    assert enable0 and enable0[-1]["t"] - timeout[0]["t"] < 0.05, (timeout, enable0)
    assert c.summary["duration_s"] < 6.2  # SIPs come back at 6.45
