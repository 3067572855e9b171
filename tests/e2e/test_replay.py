"""`powerbot replay`: the recorded robot (sans-IO core, then over a real pty with probe), and
`--estimate` over a lockstep field log."""

from __future__ import annotations

import itertools
import json
import signal
import subprocess

import pytest

from powerbot.app.fieldlog import FieldLog, read_log
from powerbot.app.replay import RecordedRobot, ReplayError, recording_from_log
from powerbot.arcos.codec import Decoder
from powerbot.arcos.commands import encode_command
from powerbot.arcos.constants import Command, PacketType
from powerbot.arcos.packets import (
    Identity,
    Sip,
    decode_packet,
    encode_identity,
    encode_sip,
    encode_sync_reply,
)

from ..support import PY
from ..support import powerbot as _powerbot


def _synthetic_log(path, n_sips=20):
    log = FieldLog(path)
    log.session(version="0", config={}, identity={"name": "rec", "robot_class": "Pioneer",
                                                  "subclass": "powerbot"}, robot_config=None)
    log.rx(0.01, encode_sync_reply(0), "SYNC0")
    log.rx(0.02, encode_sync_reply(1), "SYNC1")
    log.rx(0.03, encode_identity(Identity("rec", "Pioneer", "powerbot")), "SYNC2")
    for i in range(n_sips):
        log.rx(1.0 + 0.1 * i, encode_sip(Sip(type=PacketType.SIP_MOVING, xpos=10 * i)),
               "SIP_MOVING")
    log.summary(ticks=0, overruns=0, clamps=0, reconnects=0, time_without_link_s=0.0,
                rmse_track=None, max_track=None, settle_s=10.0, rx_rejected={},
                exit="completed")
    log.close()
    return read_log(path)


def _decode(data: bytes):
    return [decode_packet(p) for p in Decoder().feed(data)]


def test_recorded_robot_handshake_then_timed_stream(tmp_path):
    rec = recording_from_log(_synthetic_log(tmp_path / "a.jsonl"))
    robot = RecordedRobot(rec)
    assert robot.due(0.0) == b""                       # nothing before OPEN
    assert robot.receive(encode_command(Command.SYNC0), 5.0) == encode_sync_reply(0)
    assert robot.receive(encode_command(Command.SYNC1), 5.1) == encode_sync_reply(1)
    ident = _decode(robot.receive(encode_command(Command.SYNC2), 5.2))
    assert ident == [Identity("rec", "Pioneer", "powerbot")]
    assert robot.receive(encode_command(Command.OPEN, 1), 6.0) == b""
    assert robot.open
    first = _decode(robot.due(6.0))
    assert len(first) == 1 and first[0].xpos == 0       # the first SIP at once
    assert robot.due(6.05) == b""                       # original 100 ms spacing kept
    assert [s.xpos for s in _decode(robot.due(6.35))] == [10, 20, 30]
    # PULSE while open gets no sync echo; the stream continues
    assert robot.receive(encode_command(Command.PULSE), 6.4) == b""
    robot.receive(encode_command(Command.CLOSE, 1), 6.5)
    assert not robot.open and robot.sessions == 1 and robot.due(100.0) == b""
    # a second session starts the stream over
    for c in (Command.SYNC0, Command.SYNC1, Command.SYNC2):
        robot.receive(encode_command(c), 7.0)
    robot.receive(encode_command(Command.OPEN, 1), 7.0)
    assert _decode(robot.due(7.0))[0].xpos == 0


def test_speed_scales_the_stream(tmp_path):
    robot = RecordedRobot(recording_from_log(_synthetic_log(tmp_path / "a.jsonl")), speed=2.0)
    for c in (Command.SYNC0, Command.SYNC1, Command.SYNC2):
        robot.receive(encode_command(c), 0.0)
    robot.receive(encode_command(Command.OPEN, 1), 0.0)
    assert len(_decode(robot.due(0.5))) == 11           # 1 s of recording in 0.5 s


def test_log_without_handshake_is_refused(tmp_path):
    p = tmp_path / "b.jsonl"
    log = FieldLog(p)
    log.rx(1.0, encode_sip(Sip()), "SIP_STOPPED")
    log.close()
    with pytest.raises(ReplayError, match="SYNC0"):
        recording_from_log(read_log(p))
    p2 = tmp_path / "c.jsonl"
    FieldLog(p2).close()
    with pytest.raises(ReplayError, match="rx packet records"):
        recording_from_log(read_log(p2))


# ------------------------------------------------------------------ end to end


@pytest.fixture(scope="module")
def recorded(tmp_path_factory):
    """A real field log: 8 s of the seed 000 line in lockstep (truth log beside it)."""
    d = tmp_path_factory.mktemp("rec")
    p = _powerbot("run", "--lockstep", "--trajectory", "seed000-line", "--duration", "8",
                  "--log", "rec.jsonl", cwd=d)
    assert p.returncode == 0, p.stderr
    return d / "rec.jsonl"


def _serve(recorded, *where):
    proc = subprocess.Popen([PY, "-m", "powerbot.app.cli", "replay", str(recorded), "--as-robot",
                             *where], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True)
    ready = json.loads(proc.stdout.readline())
    return proc, ready


def _probe(url, cwd):
    p = _powerbot("probe", url, "--seconds", "1.0", "--json", cwd=cwd)
    assert p.returncode == 0, p.stderr
    lines = [json.loads(x) for x in p.stdout.splitlines()]
    return {k: [x for x in lines if x["type"] == k] for k in ("identity", "config", "sip")}


def _logged_poses(recorded):
    from powerbot.app.replay import states_from_log

    return [(round(s.x_m, 4), round(s.y_m, 4)) for s in states_from_log(read_log(recorded))]


@pytest.mark.slow  # `powerbot` subprocesses
def test_replay_as_robot_on_a_pty_serves_probe_twice(recorded, tmp_path):
    link = tmp_path / "robot"
    proc, ready = _serve(recorded, "--link", str(link))
    try:
        assert ready["link"] == str(link) and ready["pty"].startswith("/dev/pts/")
        logged = _logged_poses(recorded)
        for _session in range(2):                   # CLOSE returns it to the sync wait
            got = _probe(str(link), tmp_path)
            assert got["identity"][0]["name"] == "PowerBotSim"
            assert got["identity"][0]["subclass"] == "powerbot"
            assert got["config"][0]["present"] is True
            sips = got["sip"]
            assert 7 <= len(sips) <= 12              # 1 s of a 10 Hz recording
            poses = [(round(s["x_m"], 4), round(s["y_m"], 4)) for s in sips]
            # the recorded SIPs, in order (probe prints those after its handshake)
            start = logged.index(poses[-1]) - len(poses) + 1
            assert 0 <= start <= 5 and poses == logged[start:start + len(poses)]
            dts = [b["t_s"] - a["t_s"] for a, b in itertools.pairwise(sips)]
            assert all(0.05 < dt < 0.2 for dt in dts)  # with their original timing
    finally:
        proc.send_signal(signal.SIGTERM)
        assert proc.wait(10) == 0
    assert not link.exists()


@pytest.mark.slow  # `powerbot` subprocesses
def test_replay_as_robot_on_tcp(recorded, tmp_path):
    proc, ready = _serve(recorded, "--tcp", "127.0.0.1:0", "--sessions", "1")
    try:
        assert ready["port"] > 0 and ready["port"] != 8101
        got = _probe(f"tcp://127.0.0.1:{ready['port']}", tmp_path)
        assert got["identity"] and len(got["sip"]) >= 7
        assert proc.wait(10) == 0                    # --sessions 1: done after one client
    finally:
        if proc.poll() is None:
            proc.kill()


@pytest.mark.slow  # `powerbot` subprocesses
def test_estimate_reruns_sources_offline(recorded, tmp_path):
    def est(kind):
        p = _powerbot("replay", recorded, "--estimate", kind, "--json", cwd=tmp_path)
        assert p.returncode == 0, p.stderr
        return json.loads(p.stdout)

    enn = est("enn-sg")                              # the source the run used (the default)
    assert enn["logged_kind"] == "enn-sg" and enn["compared"] >= 50
    assert max(enn["rms_vs_logged_estimate_rad_s"].values()) < 1e-6  # reproduced exactly
    assert enn["truth_log"] is not None and min(enn["rms_vs_truth_rad_s"].values()) > 0
    sip = est("sip")
    assert max(sip["rms_vs_measured_rad_s"].values()) < 1e-9
    assert max(sip["rms_vs_truth_rad_s"].values()) < 0.1   # the SIP speeds are near truth
    fd = est("finite-difference")
    assert max(fd["rms_vs_logged_estimate_rad_s"].values()) > 1e-3  # a different source


@pytest.mark.slow  # `powerbot` subprocesses
def test_replay_refuses_a_log_without_packets(tmp_path):
    p = tmp_path / "empty.jsonl"
    FieldLog(p).close()
    r = _powerbot("replay", p, "--as-robot", cwd=tmp_path)
    assert r.returncode == 2 and "rx packet records" in r.stderr
