"""Lost links: a fault-injected hangup and a SIP blackout lead to a reconnect (fresh handshake,
motor enable, no stale command) and the run continues; exhausted reconnects exit non-zero."""

from __future__ import annotations

import itertools
import json
import math
import signal
import subprocess

import pytest

from powerbot.app.fieldlog import read_log, validate_log

from ..support import PY, powerbot

pytestmark = pytest.mark.slow  # `powerbot` subprocesses

ENABLE_1 = "fafb06043b0100053b"




def _run(tmp_path, *extra, realtime=False):
    args = ["run", "--trajectory", "seed000-circle-compact", "--log", "r.jsonl", *extra]
    if not realtime:
        args.insert(1, "--lockstep")
    p = powerbot(*args, cwd=tmp_path)
    c = read_log(tmp_path / "r.jsonl")
    assert validate_log(c) == [], validate_log(c)[:3]
    return p, c


def _rms_after(c, t_ref):
    es = [r["e_track"] for r in c.of("tick") if r["t_ref"] >= t_ref]
    return math.sqrt(sum(e * e for e in es) / len(es))


def _check_resumed_cleanly(c):
    """After the loss: a fresh handshake, ENABLE 1, and only then velocity commands."""
    recs = c.records
    i_lost = next(i for i, r in enumerate(recs) if r.get("kind") == "link_lost")
    i_back = next(i for i, r in enumerate(recs) if r.get("kind") == "reconnected")
    tx = [(i, r) for i, r in enumerate(recs) if r["event"] == "tx" and i > i_lost]
    first_sync = next(i for i, r in tx if r["type"] == "SYNC0/PULSE"
                      and r["hex"] == "fafb03000000")
    enable = next(i for i, r in tx if r["hex"] == ENABLE_1)
    first_vel = next(i for i, r in tx if r["type"] == "VEL+RVEL" and i > enable)
    assert i_lost < first_sync < enable < i_back < first_vel
    # no velocity command between the loss and the re-enable (nothing stale in flight);
    # what the closing of the dead link tries to send is a stop, never a motion
    for i, r in tx:
        if i_lost < i < enable and r["type"] == "VEL+RVEL":
            assert r["hex"] == "fafb060b3b00000b3b" "fafb06153b0000153b"
    ticks = c.of("tick")
    t_lost = recs[i_lost]["t"]
    assert all(not (t_lost < r["t"] < recs[i_back]["t"]) for r in ticks)  # no ticks offline


def test_hangup_reconnects_and_the_run_completes(tmp_path):
    p, c = _run(tmp_path, "--sim-fault", "hangup@20")
    assert p.returncode == 0, p.stderr
    s = c.summary
    assert s["exit"] == "completed" and s["reconnects"] == 1
    assert 0.4 < s["time_without_link_s"] < 3.0
    assert s["t_ref_end"] == pytest.approx(60.0, abs=0.15)   # the whole reference ran
    _check_resumed_cleanly(c)
    assert _rms_after(c, 35.0) < 0.02                           # and converged again


def test_sip_blackout_holds_then_reconnects(tmp_path):
    p, c = _run(tmp_path, "--sim-fault", "sip-blackout:3@20")
    assert p.returncode == 0, p.stderr
    s = c.summary
    assert s["exit"] == "completed" and s["reconnects"] == 1
    kinds = [r["kind"] for r in c.records if r["event"] in ("warning", "fault")]
    assert kinds.index("stale_state") < kinds.index("link_lost") < kinds.index("reconnected")
    # while the SIPs were missing the command was braked to zero, not steered blindly
    hold = [r for r in c.of("tick") if r["state_age"] > 0.5]
    assert len(hold) >= 10
    v = [abs(r["v_cmd"]) for r in hold]
    assert all(b <= a + 1e-9 for a, b in itertools.pairwise(v)) and v[-1] < 0.05
    _check_resumed_cleanly(c)
    assert _rms_after(c, 35.0) < 0.02


def test_short_blackout_rides_through_without_reconnect(tmp_path):
    p, c = _run(tmp_path, "--sim-fault", "sip-blackout:1@20")
    assert p.returncode == 0, p.stderr
    assert c.summary["reconnects"] == 0
    kinds = [r["kind"] for r in c.records if r["event"] == "warning"]
    assert "stale_state" in kinds and "fresh_state" in kinds
    assert _rms_after(c, 35.0) < 0.02


def test_exhausted_reconnects_exit_4_with_a_clear_message(tmp_path):
    p, c = _run(tmp_path, "--sim-fault", "sip-blackout:1000@5", "--max-failures", "2")
    assert p.returncode == 4, p.stderr
    assert "reconnect attempt(s) failed" in p.stderr and "max_failures = 2" in p.stderr
    s = c.summary
    assert s["exit"] == "link_failed" and s["reconnects"] == 0
    assert s["time_without_link_s"] > 2.0
    fails = [r for r in c.of("fault") if r["kind"] == "reconnect_failed"]
    assert [r["attempt"] for r in fails] == [1, 2]


def test_realtime_pty_hangup_reconnects(tmp_path):
    """The child simulator hangs its pty up; the daemon reconnects through the pty's link."""
    p, c = _run(tmp_path, "--sim-fault", "hangup@1.2", "--duration", "3.5", realtime=True)
    assert p.returncode == 0, p.stderr
    s = c.summary
    assert s["reconnects"] == 1 and s["exit"] == "duration"
    _check_resumed_cleanly(c)
    assert max(r["t"] for r in c.of("tick")) > s["time_without_link_s"] + 2.0


def test_realtime_tcp_reset_reconnects(tmp_path):
    """`powerbot sim --tcp` resets the daemon's TCP connection (3.5 s after the simulator
    starts, well after the daemon has connected); the daemon reconnects to the
    same tcp:// URL with a fresh handshake and the run goes on."""
    sim = subprocess.Popen([PY, "-m", "powerbot.app.cli", "--log-level", "error", "sim", "--tcp",
                            "127.0.0.1:0", "--fault", "hangup@3.5"],
                           stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
    try:
        url = "tcp://" + json.loads(sim.stdout.readline())["tcp"]
        p, c = _run(tmp_path, url, "--duration", "6", realtime=True)
    finally:
        sim.send_signal(signal.SIGTERM)
        sim.wait(10)
    assert p.returncode == 0, p.stderr
    s = c.summary
    assert s["reconnects"] == 1 and s["exit"] == "duration", s
    lost = [r for r in c.of("fault") if r["kind"] == "link_lost"]
    assert len(lost) == 1
    _check_resumed_cleanly(c)
    assert c.session["url"] == url
