"""`powerbot replay`: the recorded robot (sans-IO core, then over a real pty with probe), and
`--estimate` over a lockstep field log."""

from __future__ import annotations

import pytest

from arcos.codec import Decoder
from arcos.commands import encode_command
from arcos.constants import Command, PacketType
from arcos.packets import (
    Identity,
    Sip,
    decode_packet,
    encode_identity,
    encode_sip,
    encode_sync_reply,
)
from control.fieldlog import FieldLog, read_log
from control.replay import RecordedRobot, ReplayError, recording_from_log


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
