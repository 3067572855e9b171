"""``powerbot sim`` as a user runs it: a subprocess, one ready JSON line, a real client over
the reported pty/port, truth log, SIGTERM/SIGINT -> exit 0."""

from __future__ import annotations

import itertools
import json
import os
import signal
import subprocess
import sys
import time

import pytest

from powerbot.arcos.client import ArcosClient

pytestmark = pytest.mark.slow  # `powerbot sim` subprocesses

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))


def _start(*args: str) -> tuple[subprocess.Popen, dict]:
    proc = subprocess.Popen(
        [sys.executable, "-m", "powerbot.app.cli", "sim", *args], cwd=ROOT,
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    line = proc.stdout.readline()
    assert line, proc.stderr.read()
    return proc, json.loads(line)


def _stop(proc: subprocess.Popen, sig: int = signal.SIGTERM) -> int:
    proc.send_signal(sig)
    try:
        rc = proc.wait(5)
    except subprocess.TimeoutExpired:  # pragma: no cover
        proc.kill()
        raise
    rest = proc.stdout.read()
    assert rest == "", f"only one line on stdout, found more: {rest!r}"
    return rc


def test_tcp_ephemeral_port_ready_line_client_and_sigterm(tmp_path):
    truth = tmp_path / "truth.jsonl"
    proc, ready = _start("--tcp", "127.0.0.1:0", "--truth-log", str(truth),
                         "--truth-period", "0.1", "--subclass", "powerbot")
    try:
        assert ready["event"] == "ready"
        host, port = ready["tcp"].rsplit(":", 1)
        assert host == "127.0.0.1" and int(port) > 0
        with ArcosClient.open(f"tcp://127.0.0.1:{port}") as c:
            c.connect(timeout_s=5.0)
            assert c.identity.subclass == "powerbot"
            c.enable_motors(True)
            c.set_velocity(0.3, 0.0)
            end = time.monotonic() + 1.0
            while time.monotonic() < end:
                c.poll(0.1)
            assert c.state.v_m_s > 0.1
    finally:
        rc = _stop(proc)
    assert rc == 0
    lines = [json.loads(x) for x in truth.read_text().splitlines()]
    assert lines[0]["schema"] == "powerbot.truth/1"
    assert len(lines) >= 10
    assert {"t_s", "x_a_m", "y_a_m", "phi_rad", "w_r_rad_s", "w_l_rad_s", "tau_r_nm",
            "tau_l_nm"} <= set(lines[-1])
    assert max(x["v_m_s"] for x in lines) > 0.1


def test_pty_with_link_and_sigint(tmp_path):
    link = tmp_path / "robot"
    proc, ready = _start("--link", str(link), "--pose", "1.0,2.0,90", "--sip-cycle", "0.05",
                         "--fault", "battery-low:11@0", "--wall=-5,4,5,4")
    try:
        assert ready["event"] == "ready" and ready["link"] == str(link)
        assert os.path.realpath(link) == ready["pty"]
        with ArcosClient.open(str(link)) as c:
            c.connect(timeout_s=5.0)
            states = []
            end = time.monotonic() + 0.6
            while time.monotonic() < end:
                states += c.poll(0.1)
            assert len(states) >= 9            # 50 ms SIP cycle
            assert states[-1].battery_v == pytest.approx(11.0, abs=0.1)
            # facing +y at y=2 with a wall at y=4: the straight-ahead front sonar (#6, 0.332 m
            # ahead of the axle, 5 deg) sees it ~1.67 m away; the rear ring sees nothing
            sonar = {}
            for s in states:
                sonar.update(s.sonar_m)
            assert sonar[6] == pytest.approx(2.0 - 0.332, abs=0.05)
            assert sonar[19] == pytest.approx(5.0, abs=0.01)
    finally:
        rc = _stop(proc, signal.SIGINT)
    assert rc == 0
    assert not os.path.lexists(link)


def test_bad_fault_spec_exits_2():
    r = subprocess.run([sys.executable, "-m", "powerbot.app.cli", "sim", "--fault", "explode@1"],
                       cwd=ROOT, capture_output=True, text=True, timeout=20)
    assert r.returncode == 2
    assert "expected one of" in r.stderr and r.stdout == ""


def test_speed_factor_and_initial_pose(tmp_path):
    truth = tmp_path / "truth.jsonl"
    proc, ready = _start("--tcp", "127.0.0.1:0", "--speed", "4", "--pose", "1.0,2.0,90",
                         "--truth-log", str(truth), "--truth-period", "0.5")
    try:
        assert ready["speed"] == 4.0
        port = ready["tcp"].rsplit(":", 1)[1]
        with ArcosClient.open(f"tcp://127.0.0.1:{port}") as c:
            c.connect(timeout_s=5.0)
            wall = []
            end = time.monotonic() + 0.8
            while time.monotonic() < end:
                wall += [time.monotonic() for _ in c.poll(0.05)]
    finally:
        assert _stop(proc) == 0
    gaps = [b - a for a, b in itertools.pairwise(wall)]
    assert len(wall) >= 20
    assert sorted(gaps)[len(gaps) // 2] == pytest.approx(0.025, abs=0.01)   # 100 ms / 4
    first = json.loads(truth.read_text().splitlines()[0])
    assert (first["x_a_m"], first["y_a_m"]) == pytest.approx((1.0, 2.0), abs=1e-9)
    assert first["phi_rad"] == pytest.approx(1.5707963, abs=1e-6)
