"""The field log's direct line rendering writes what the schema says (issue 14).

``rx``/``tx`` lines are formatted without the JSON encoder and ticks without
``dataclasses.asdict``; these tests pin them to the generic encoding, byte for byte.
"""

from __future__ import annotations

import dataclasses
import json
import math

from powerbot.app.fieldlog import FieldLog, read_log, validate_log
from powerbot.control.records import TickRecord


def _lines(path):
    return path.read_text(encoding="utf-8").splitlines()


def test_packet_lines_are_the_encoder_s_bytes(tmp_path):
    path = tmp_path / "l.jsonl"
    with FieldLog(path, wall_clock=lambda: 1700000000.1234567) as log:
        log.rx(1.25, b"\xfa\xfb\x03\x00\x00\x00", "SYNC0")
        log.tx(2.5, b"\xfa\xfb\x04\x0b\x3b\x00\x0b\x3b", "VEL+RVEL")
        log.tx(3.0, b"\x00", "SYNC1/OPEN")
        log.rx(4.0, b"\x01", 'odd"name\\')  # needs escaping: the generic path
        log.rx(math.nan, b"\x02", "SIP_MOVING")  # non-finite t: null, as every number
        log.tx(5, b"\x03", "PULSE")  # an int time: written as the encoder writes ints
    lines = _lines(path)[1:]
    expect = [
        {"ts": 1700000000.123457, "event": "rx", "t": 1.25, "hex": "fafb03000000", "type": "SYNC0"},
        {"ts": 1700000000.123457, "event": "tx", "t": 2.5, "hex": "fafb040b3b000b3b",
         "type": "VEL+RVEL"},
        {"ts": 1700000000.123457, "event": "tx", "t": 3.0, "hex": "00", "type": "SYNC1/OPEN"},
        {"ts": 1700000000.123457, "event": "rx", "t": 4.0, "hex": "01", "type": 'odd"name\\'},
        {"ts": 1700000000.123457, "event": "rx", "t": None, "hex": "02", "type": "SIP_MOVING"},
        {"ts": 1700000000.123457, "event": "tx", "t": 5, "hex": "03", "type": "PULSE"},
    ]
    assert lines == [json.dumps(e, separators=(",", ":")) for e in expect]


def test_tick_record_dict_is_asdict_in_field_order_and_round_trips(tmp_path):
    rec = TickRecord(7, 0.7, 1.0, 2.0, 0.5, 1.1, 2.1, 1.2, 2.2, 0.4, math.nan, 0.3, 0.1, 0.35,
                     0.12, 1.0, 0.9, 1.01, 0.91, 0.1, 0.002, 0.002, 0.003, 0.0004,
                     clamps=("v_max", "accel"))
    d = rec.to_dict()
    ref = dataclasses.asdict(rec)
    ref["clamps"] = list(rec.clamps)
    del ref["clock_s"]  # the loop's clock time: the daemon's log time, not a log field
    assert list(d) == list(ref) and d["clamps"] == ["v_max", "accel"]
    assert all((d[k] == ref[k]) or (d[k] != d[k] and ref[k] != ref[k]) for k in ref)
    path = tmp_path / "t.jsonl"
    with FieldLog(path) as log:
        log.session(version="0", config={}, identity=None, robot_config=None)
        log.tick(d)
        log.summary(ticks=1, overruns=0, clamps=0, reconnects=0, time_without_link_s=0.0,
                    rmse_track=None, max_track=None, settle_s=10.0, rx_rejected={}, exit="duration")
    contents = read_log(path)
    assert validate_log(contents) == []
    tick = contents.of("tick")[0]
    assert list(tick)[:3] == ["ts", "event", "tick"] and tick["e_track"] is None
    assert log.lines == len(_lines(path)) == 4


def test_a_tick_with_nan_is_encoded_once(tmp_path, monkeypatch):
    """``TickRecord.json_fields`` turns non-finite floats into None while building the dict,
    so the field log encodes a tick once: the careful re-encoding path is never taken."""
    from powerbot.app import fieldlog

    rec = TickRecord(7, 0.7, 1.0, 2.0, 0.5, 1.1, 2.1, 1.2, 2.2, 0.4, math.nan, 0.3, 0.1, 0.35,
                     0.12, math.inf, 0.9, 1.01, 0.91, 0.1, 0.002, 0.002, 0.003, 0.0004,
                     clock_s=12.5)
    d = rec.json_fields()
    assert d["e_track"] is None and d["wr_meas"] is None and d["x"] == 1.0
    assert "clock_s" not in d and list(d) == list(rec.to_dict())

    def never(obj):
        raise AssertionError("encoded twice")
    monkeypatch.setattr(fieldlog, "_clean", never)
    path = tmp_path / "n.jsonl"
    with FieldLog(path) as log:
        log.tick(d)
    tick = read_log(path).of("tick")[0]
    assert tick["e_track"] is None and tick["wr_meas"] is None and tick["tick"] == 7
