"""Field log: writer/reader round trip, durability, rotation, and the schema check."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time

import pytest

from powerbot.app.fieldlog import (
    LOG_SCHEMA_VERSION,
    FieldLog,
    FieldLogError,
    TrackStats,
    read_log,
    validate_log,
    validate_record,
)

TICK = dict(t=0.1, x=0.0, y=0.0, th=0.0, px=0.43, py=0.0, px_ref=0.5, py_ref=0.0, th_ref=0.0,
            e_track=0.07, v_cmd=0.1, w_cmd=0.0, wr_meas=0.0, wl_meas=0.0, wr_est=0.0,
            wl_est=0.0, dt=0.1, late=False)
SUMMARY = dict(ticks=1, overruns=0, clamps=0, reconnects=0, time_without_link_s=0.0,
               rmse_track=None, max_track=None, settle_s=10.0, rx_rejected={}, exit="completed")


def _full_log(path, **kw):
    wall = iter(range(1000, 100000))
    log = FieldLog(path, wall_clock=lambda: float(next(wall)), **kw)
    log.session(version="0.1.0", config={"a": 1}, identity={"name": "x"}, robot_config=None)
    log.rx(0.05, b"\xfa\xfb\x03\x00\x00\x00", "SYNC0")
    log.tx(0.06, b"\xfa\xfb\x03\x00\x00\x00", "SYNC0")
    log.tick(TICK)
    log.warning("clamp", "v clamped", t=0.1, value=2.0)  # noqa: PLE1205 - FieldLog, not logging
    log.summary(**SUMMARY)
    log.close()
    return log


def test_round_trip_validates(tmp_path):
    p = tmp_path / "a.jsonl"
    _full_log(p)
    c = read_log(p)
    assert c.torn is None
    assert [r["event"] for r in c.records] == ["header", "session", "rx", "tx", "tick",
                                               "warning", "summary"]
    assert c.records[0]["schema_version"] == LOG_SCHEMA_VERSION
    assert validate_log(c) == []
    assert c.summary["exit"] == "completed"
    # ts first, event second on every line (greppable)
    for line in p.read_text().splitlines():
        assert line.startswith('{"ts":') and '"event":' in line[:40]


def test_refuses_to_overwrite_without_force(tmp_path):
    p = tmp_path / "a.jsonl"
    _full_log(p)
    before = p.read_text()
    with pytest.raises(FieldLogError, match="--force"):
        FieldLog(p)
    assert p.read_text() == before  # untouched
    FieldLog(p, force=True).close()
    assert read_log(p).records[-1]["event"] == "header"


def test_force_never_removes_something_that_is_not_a_regular_file(tmp_path):
    target = tmp_path / "precious"
    target.write_text("keep")
    link = tmp_path / "a.jsonl"
    link.symlink_to(target)
    with pytest.raises(FieldLogError, match="regular file"):
        FieldLog(link, force=True)
    (tmp_path / "d.jsonl").mkdir()
    with pytest.raises(FieldLogError, match="regular file"):
        FieldLog(tmp_path / "d.jsonl", force=True)
    assert target.read_text() == "keep" and link.is_symlink()


def test_nonfinite_and_numpy_values_are_json_safe(tmp_path):
    import numpy as np

    p = tmp_path / "a.jsonl"
    log = FieldLog(p)
    log.write("warning", kind="x", message="m", t=float("nan"), v=np.float64(1.5),
              arr=(1, 2), raw=b"\x01")
    log.close()
    rec = read_log(p).records[1]
    assert rec["t"] is None and rec["v"] == 1.5 and rec["arr"] == [1, 2] and rec["raw"] == "01"


def test_torn_last_line_is_skipped_and_reported(tmp_path):
    p = tmp_path / "a.jsonl"
    _full_log(p)
    text = p.read_text()
    p.write_text(text + '{"ts": 1, "event": "ti')
    c = read_log(p)
    assert c.torn == '{"ts": 1, "event": "ti'
    assert len(c.records) == 7


def test_torn_line_in_the_middle_is_an_error(tmp_path):
    p = tmp_path / "a.jsonl"
    _full_log(p)
    lines = p.read_text().splitlines()
    lines[3] = lines[3][:10]
    p.write_text("\n".join(lines) + "\n")
    with pytest.raises(FieldLogError, match=r"a\.jsonl:4: expected one JSON object"):
        read_log(p)


def test_bad_header(tmp_path):
    p = tmp_path / "a.jsonl"
    p.write_text('{"ts": 1, "event": "tick"}\n')
    with pytest.raises(FieldLogError, match="header"):
        read_log(p)
    p.write_text('{"ts":1,"event":"header","schema":"powerbot.fieldlog","schema_version":99,'
                 '"part":0}\n')
    with pytest.raises(FieldLogError, match="schema_version"):
        read_log(p)


def test_rotation_into_parts_reads_back_whole(tmp_path):
    p = tmp_path / "a.jsonl"
    log = FieldLog(p, rotate_bytes=2000)
    log.session(version="0", config={}, identity=None, robot_config=None)
    for i in range(100):
        log.tick(dict(TICK, t=0.1 * (i + 1)))
    log.summary(**dict(SUMMARY, ticks=100))
    log.close()
    c = read_log(p)
    assert len(c.parts) > 3
    assert all(json.loads(q.read_text().splitlines()[0])["event"] == "header" for q in c.parts)
    assert len(c.of("tick")) == 100 and validate_log(c) == []
    # force removes every old part, not only part 0
    FieldLog(p, force=True).close()
    assert len(read_log(p).parts) == 1


def test_validator_catches_problems():
    assert validate_record({"ts": 1, "event": "nope"})[0].startswith("event:")
    probs = validate_record({"ts": "x", "event": "tick", **{k: v for k, v in TICK.items()
                                                           if k != "e_track"}})
    assert any("ts" in q for q in probs) and any("tick.e_track: missing" in q for q in probs)
    assert validate_record({"ts": 1, "event": "rx", "t": 0, "hex": "zz", "type": "X"})
    assert validate_record({"ts": 1, "event": "summary", **dict(SUMMARY, ticks=True)})


def test_validate_log_order_rules(tmp_path):
    p = tmp_path / "a.jsonl"
    log = FieldLog(p)
    log.tick(TICK)  # tick before session
    log.summary(**SUMMARY)
    log.warning("x", "late warning")  # noqa: PLE1205 - FieldLog; summary not last
    log.close()
    probs = validate_log(read_log(p))
    assert any("session" in q for q in probs) and any("last" in q for q in probs)


@pytest.mark.slow
def test_sigkill_leaves_a_valid_prefix(tmp_path):
    p = tmp_path / "k.jsonl"
    code = (
        "import sys; from powerbot.app.fieldlog import FieldLog\n"
        "log = FieldLog(sys.argv[1])\n"
        "log.session(version='0', config={}, identity=None, robot_config=None)\n"
        "print('ready', flush=True)\n"
        "i = 0\n"
        "while True:\n"
        "    i += 1; log.rx(i * 1e-3, bytes(range(64)), 'SIP_MOVING')\n"
    )
    proc = subprocess.Popen([sys.executable, "-c", code, str(p)], stdout=subprocess.PIPE)
    assert proc.stdout.readline().strip() == b"ready"
    time.sleep(0.3)
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait(5)
    c = read_log(p)
    assert len(c.of("rx")) > 10
    assert validate_log(c, require_summary=False) == []


@pytest.mark.slow
def test_sigkill_right_after_a_small_write_keeps_that_record(tmp_path):
    # one short line, then the writer is killed: it must already be in the file (a flush per
    # line), not in an 8 KiB buffer that dies with the process
    p = tmp_path / "k1.jsonl"
    code = (
        "import sys, time; from powerbot.app.fieldlog import FieldLog\n"
        "log = FieldLog(sys.argv[1])\n"
        "log.session(version='0', config={}, identity=None, robot_config=None)\n"
        "log.rx(0.25, bytes.fromhex('c0ffee'), 'SIP')\n"
        "print('written', flush=True)\n"
        "time.sleep(60)\n"
    )
    proc = subprocess.Popen([sys.executable, "-c", code, str(p)], stdout=subprocess.PIPE)
    try:
        assert proc.stdout.readline().strip() == b"written"
    finally:
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(5)
        proc.stdout.close()
    c = read_log(p)
    assert [(r["t"], r["hex"]) for r in c.of("rx")] == [(0.25, "c0ffee")]
    assert c.session is not None
    assert validate_log(c, require_summary=False) == []


def test_tick_time_going_backwards_is_a_problem(tmp_path):
    p = tmp_path / "b.jsonl"
    with FieldLog(p) as log:
        log.session(version="0", config={}, identity=None, robot_config=None)
        log.tick(dict(TICK, t=0.2))
        log.tick(dict(TICK, t=0.2))  # equal is fine
        log.tick(dict(TICK, t=0.1))
        log.summary(**SUMMARY)
    assert validate_log(read_log(p)) == ["record 5: tick t went backwards (0.1 < 0.2)"]


def test_track_stats_window():
    s = TrackStats(settle_s=1.0)
    for t, e in [(0.5, 9.0), (1.0, 0.3), (1.5, 0.4), (2.0, None), (2.5, float("nan"))]:
        s.add(t, e)
    assert s.ticks == 5 and s.window_ticks == 2
    assert s.max_track == pytest.approx(0.4)
    assert s.rmse_track == pytest.approx(((0.09 + 0.16) / 2) ** 0.5)
    assert TrackStats(5.0).rmse_track is None


def test_after_a_write_error_a_tick_writes_nothing_and_the_fault_is_said_once(tmp_path, capfd):
    """ENOSPC on a packet line, then a tick: the log is dead after the first error, so the
    tick neither tries the disk again nor says the fault a second time (it did when the disk
    happened to fill on a packet line rather than a tick line)."""
    log = FieldLog(tmp_path / "r.jsonl")
    tries = []

    def full(line):
        tries.append(line)
        raise OSError(28, "No space left on device")

    log._sink.msg = full
    log.rx(0.05, b"\xfa\xfb\x03\x00\x00\x00", "SYNC0")
    log.tick(TICK)
    log.write("fault", kind="x", message="y")
    log.close()
    assert len(tries) == 1 and '"rx"' in tries[0]
    assert isinstance(log.error, OSError)
    assert capfd.readouterr().err.count("powerbot: fault: field log") == 1
