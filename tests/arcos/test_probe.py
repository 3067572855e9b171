"""``powerbot probe`` against the test peer on a pty, against nothing, and with bad URLs."""

from __future__ import annotations

import json
import re
import select
import signal
import socket
import subprocess
import sys

import pytest
import structlog

from powerbot.app.cli import main

from .scripted_peer import PeerRunner, PeerScript, ScriptedPeer


@pytest.fixture(autouse=True)
def _restore_structlog():
    # control.cli.main configures structlog for the process; put it back for other tests
    saved = structlog.get_config()
    yield
    structlog.configure(**saved)


@pytest.mark.slow
def test_probe_json_against_the_peer_on_a_pty(pty_pair, capsys):
    master, path = pty_pair
    peer = ScriptedPeer()
    with PeerRunner(peer, fd=master) as runner:
        rc = main(["probe", path, "--seconds", "1", "--json"])
    out, err = capsys.readouterr()
    assert rc == 0, err
    assert runner.error is None
    lines = [json.loads(line) for line in out.splitlines()]
    kinds = [d["type"] for d in lines]
    assert kinds[:3] == ["identity", "params", "config"]
    assert kinds[-1] == "summary"
    sips = [d for d in lines if d["type"] == "sip"]
    assert 8 <= len(sips) <= 12
    assert lines[0]["subclass"] == "powerbot" and lines[0]["url"] == path
    assert lines[2]["present"] and lines[2]["trans_vel_top"] == 2000
    assert sips[0]["battery_v"] == pytest.approx(13.0)
    assert {"x_m", "y_m", "th_rad", "v_m_s", "w_rad_s", "t_s"} <= set(sips[0])
    assert lines[-1]["sips"] == len(sips)
    # disconnected cleanly: stop, ENABLE 0, CLOSE(1); never enabled the motors
    cmds = [(c, v) for _, c, v in peer.commands()]
    assert cmds[-4:] == [(11, 0), (21, 0), (4, 0), (2, 1)]
    assert (4, 1) not in cmds


@pytest.mark.slow
def test_probe_text_output(pty_pair, capsys):
    master, path = pty_pair
    with PeerRunner(ScriptedPeer(), fd=master):
        rc = main(["probe", path, "--seconds", "0.5"])
    out, _ = capsys.readouterr()
    assert rc == 0
    assert out.startswith(f"connected to {path} at 9600 baud\nidentity: name=PeerBot")
    assert "config:" in out and "trans_vel_top=2000" in out
    assert sum(line.startswith("sip +") for line in out.splitlines()) >= 3
    assert out.splitlines()[-1].startswith("summary: ")


@pytest.mark.slow
def test_probe_against_nothing_says_what_it_tried_and_heard(pty_pair, capsys):
    _, path = pty_pair
    rc = main(["probe", path, "--seconds", "1", "--timeout", "1.5"])
    out, err = capsys.readouterr()
    assert rc == 1
    assert out == ""
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert path in lines[0]
    assert re.search(r"tried SYNC0 ×[12]\b", lines[0]) and "heard nothing" in lines[0]


@pytest.mark.slow
def test_probe_against_a_tcp_port_that_never_answers(capsys):
    srv = socket.socket()
    srv.bind(("127.0.0.1", 0))
    srv.listen(1)
    try:
        port = srv.getsockname()[1]
        rc = main(["probe", f"tcp://127.0.0.1:{port}", "--timeout", "1.2"])
    finally:
        srv.close()
    _, err = capsys.readouterr()
    assert rc == 1 and len(err.strip().splitlines()) == 1
    assert f"tcp://127.0.0.1:{port}" in err and "heard nothing" in err


@pytest.mark.parametrize("url, fragment", [
    ("/dev/ttyDOES_NOT_EXIST9", "no such device"),
    ("tcp://127.0.0.1:0", "bad TCP URL"),
    ("serial+weird://x", "unknown URL scheme"),
])
def test_probe_bad_url_is_one_line_exit_2(url, fragment, capsys):
    rc = main(["probe", url])
    out, err = capsys.readouterr()
    assert rc == 2
    assert err.count("\n") == 1 and fragment in err and "Traceback" not in err


@pytest.mark.slow
def test_probe_connection_refused_from_the_real_command_line():
    s = socket.socket()
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    proc = subprocess.run([sys.executable, "-m", "powerbot.app.cli", "probe",
                           f"tcp://127.0.0.1:{port}"], capture_output=True, text=True,
                          timeout=60)
    assert proc.returncode == 2
    assert proc.stderr.count("\n") == 1 and "connection refused" in proc.stderr
    assert "Traceback" not in proc.stderr


@pytest.mark.slow
def test_probe_link_lost_mid_stream_exit_3(pty_pair, capsys):
    master, path = pty_pair
    with PeerRunner(ScriptedPeer(PeerScript(hangup_at_s=1.0)), fd=master):
        rc = main(["probe", path, "--seconds", "5", "--json"])
    out, err = capsys.readouterr()
    assert rc == 3
    assert "link lost" in err and len(err.strip().splitlines()) == 1
    assert all(json.loads(line) for line in out.splitlines())


# --- against the simulated PowerBot (powerbot sim, issue 3) -----------------------------------
@pytest.fixture
def sim_pty():
    proc = subprocess.Popen([sys.executable, "-m", "powerbot.app.cli", "sim"],
                            stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
    try:
        r, _, _ = select.select([proc.stdout], [], [], 20)
        assert r, "powerbot sim printed no ready line"
        ready = json.loads(proc.stdout.readline())
        assert ready["event"] == "ready"
        yield ready["pty"]
    finally:
        proc.send_signal(signal.SIGTERM)
        try:
            proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            proc.kill()


@pytest.mark.slow
def test_probe_reads_powerbot_sim_over_a_pty(sim_pty, capsys):
    rc = main(["probe", sim_pty, "--seconds", "1", "--json"])
    out, err = capsys.readouterr()
    assert rc == 0, err
    lines = [json.loads(line) for line in out.splitlines()]
    assert lines[0]["type"] == "identity" and lines[0]["subclass"] == "powerbot"
    assert lines[2]["type"] == "config" and lines[2]["present"]
    sips = [d for d in lines if d["type"] == "sip"]
    assert 7 <= len(sips) <= 13
    assert all(abs(d["v_m_s"]) < 1e-6 for d in sips)  # probe never moves the robot
    assert lines[-1]["type"] == "summary" and lines[-1]["rx_rejected"] == {}


@pytest.mark.slow
def test_probe_piped_into_head_exits_cleanly(pty_pair):
    master, path = pty_pair
    with PeerRunner(ScriptedPeer(), fd=master) as runner:
        cmd = (f"{sys.executable} -m powerbot.app.cli probe {path} --seconds 3 --json | head -2")
        proc = subprocess.run(["sh", "-c", cmd], capture_output=True, text=True, timeout=60,
                              check=False)
    assert [json.loads(line)["type"] for line in proc.stdout.splitlines()] == ["identity",
                                                                                "params"]
    assert "Traceback" not in proc.stderr and "BrokenPipe" not in proc.stderr
    assert runner.error is None
    peer = runner.peer
    assert [(c, v) for _, c, v in peer.commands()][-4:] == [(11, 0), (21, 0), (4, 0), (2, 1)]
