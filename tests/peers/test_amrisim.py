"""Our ``ArcosClient`` connects to AMRISim (MobileSim's successor), drives it and closes; and
``powerbot conform`` judges AMRISim over the one TCP connection it serves (the README's and
docs/conform.md's AMRISim table comes from ``test_conform_against_amrisim``).

Peer test: it needs a local AMRISim build, named by ``POWERBOT_AMRISIM`` (the directory
holding the ``AMRISim`` binary and its ``PioneerRobotModels.world.inc``). AMRISim wants an X
display even with ``--no-gui``, so ``xvfb-run`` must be on PATH. Without either the test
skips; CI never needs it. Nothing of AMRISim is part of this repository.

    POWERBOT_AMRISIM=/path/to/AMRISim .venv/bin/python -m pytest tests/peers -q
"""

from __future__ import annotations

import math
import os
import pathlib
import shutil
import signal
import socket
import subprocess
import time

import pytest

from powerbot.arcos.client import ArcosClient

AMRISIM = os.environ.get("POWERBOT_AMRISIM")
pytestmark = [
    pytest.mark.peer,
    pytest.mark.slow,
    pytest.mark.timeout(300),  # AMRISim start-up and a whole conform run
    pytest.mark.skipif(
        not AMRISIM or not pathlib.Path(AMRISIM, "AMRISim").exists()
        or shutil.which("xvfb-run") is None,
        reason="set POWERBOT_AMRISIM to an AMRISim build directory (and install xvfb) to run",
    ),
]


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture
def amrisim(tmp_path):
    port = _free_port()
    log = tmp_path / "amrisim.log"
    proc = subprocess.Popen(
        ["xvfb-run", "-a", str(pathlib.Path(AMRISIM, "AMRISim")), "--no-gui", "--nomap",
         "-r", "powerbot:pb1", "-p", str(port), "--log-file", str(log)],
        env=dict(os.environ, AMRISIM=AMRISIM), stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL, start_new_session=True,
    )
    # wait for its "ready" log line; a test connection would occupy its one session
    deadline = time.monotonic() + 20
    while time.monotonic() < deadline:
        if log.exists() and "ready for a client to connect" in log.read_text(errors="replace"):
            break
        time.sleep(0.2)
    else:
        os.killpg(proc.pid, signal.SIGKILL)
        pytest.fail(f"AMRISim never got ready: {log.read_text() if log.exists() else ''}")
    yield f"tcp://127.0.0.1:{port}", log
    os.killpg(proc.pid, signal.SIGTERM)
    try:
        proc.wait(timeout=10)
    except subprocess.TimeoutExpired:
        # AriaCoda's ArThread::create() leaves SIGTERM blocked in the thread that starts a
        # thread, so a headless AMRISim can ignore it; never leave one running
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait(timeout=10)


def test_client_drives_amrisim(amrisim):
    url, log = amrisim
    with ArcosClient.open(url) as client:
        client.connect(timeout_s=10)
        assert client.identity.name == "AMRISim"
        assert client.identity.subclass == "powerbot"
        assert client.config is not None and client.config.serial == "SIM"
        client.enable_motors(True)
        start = client.poll(0.5)[-1]
        t_end = time.monotonic() + 3.0
        while time.monotonic() < t_end:
            client.set_velocity(0.3, 0.0)
            client.poll(0.1)
        client.stop()
        t_end = time.monotonic() + 2.0
        while time.monotonic() < t_end:
            client.poll(0.1)
        end = client.state
        assert client.stats.to_dict()  # counters are there for the summary
    travelled = math.hypot(end.x_m - start.x_m, end.y_m - start.y_m)
    # 3 s at 0.3 m/s after AMRISim's 0.3 m/s^2 ramp: between 0.5 and 0.95 m
    assert 0.5 < travelled < 0.95, travelled
    assert abs(end.v_m_s) < 0.02
    text = log.read_text()
    assert "Starting new session" in text
    assert "Got CLOSE command" in text  # our close() ended the session the ARCOS way
    assert "watchdog" not in text.lower()  # keep-alive kept AMRISim's watchdog quiet


#: what AMRISim 26e07b9 does that ARCOS does not (README and docs/conform.md explain each):
#: its watchdog only warns (EmulatePioneer.cc, processSession), SETV sets the default speed of
#: MOVE/HEAD instead of capping VEL (StageInterface::setDefaultVel), and an FA FB FF header
#: wedges its packet parser for good (ClientPacketReceiver::readData)
AMRISIM_FAILS = {"safety.watchdog-stops", "cmd.setv", "robust.overlong"}


def test_conform_against_amrisim(amrisim, tmp_path):
    """``powerbot conform`` judges AMRISim over the one TCP connection it serves; the JSON,
    ``report.md`` and the packets go to ``$POWERBOT_CONFORM_OUT`` (for the README) when set.
    Unlike MobileSim (spec §9.3) AMRISim gates motion on ENABLE (StageInterface::transVel), so
    ``session.motors-gated`` passes; its three deviations fail, and the checks after the
    over-long header cannot run (AMRISim leaves the port), so the exit status is 1."""
    import json
    import sys

    url, _log = amrisim
    rep = pathlib.Path(os.environ.get("POWERBOT_CONFORM_OUT") or tmp_path / "conform")
    p = subprocess.run([sys.executable, "-m", "powerbot.app.cli", "conform", url,
                        "--allow-motion", "--json", "--report", str(rep)],
                       capture_output=True, text=True, timeout=300, check=False)
    assert p.stdout, p.stderr
    doc = json.loads(p.stdout)
    assert doc["server"]["name"] == "AMRISim" and doc["server"]["serial"] == "SIM"
    results = {c["id"]: c["result"] for c in doc["checks"]}
    # one link for the run, and one more after the wedge: AMRISim takes that connection on its
    # abandoned port but never serves it
    assert len(results) == len(doc["checks"]) and doc["link"]["opened"] == 2
    assert {i for i, r in results.items() if r == "fail"} >= AMRISIM_FAILS
    for cid in ("handshake.sync-echo", "handshake.identity", "handshake.open-int",
                "handshake.config", "sip.period", "sip.layout", "session.motors-gated",
                "robust.garbage", "robust.bad-checksum-vel"):
        assert results[cid] == "pass", (cid, doc["checks"])
    assert doc["link"]["wedged_by"] == ["robust.overlong"]
    assert p.returncode == 1
    assert (rep / "report.md").exists() and (rep / "packets.jsonl").exists()


def test_conform_closes_the_amrisim_session_and_skips_second_sessions(amrisim):
    """Without the over-long header: after CLOSE(1) AMRISim stops the SIPs but neither
    echoes SYNC0 nor closes the socket (AriaCoda's ArSocket::close() leaves the descriptor
    open: ``myDoClose`` defaults to false), so ``session.close-stops-sips`` fails, and as its
    port never serves a second client every check that needs a second session is a skip."""
    import json
    import sys

    url, _log = amrisim
    second = ("handshake.sync-retry,handshake.open-bare,handshake.stale-session,"
              "session.motors-off-after-open,session.second-after-close,"
              "session.second-after-vanish")
    p = subprocess.run([sys.executable, "-m", "powerbot.app.cli", "conform", url, "--json",
                        "--only", "session.close-stops-sips," + second],
                       capture_output=True, text=True, timeout=120, check=False)
    doc = json.loads(p.stdout)
    res = {c["id"]: c for c in doc["checks"]}
    assert res["session.close-stops-sips"]["result"] == "fail"
    assert res["session.close-stops-sips"]["figures"]["hung_up"] is False
    for cid in second.split(","):
        assert res[cid]["result"] == "skip" and "silent on CLOSE" in res[cid]["detail"], cid
    assert p.returncode == 1
