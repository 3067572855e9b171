"""The pure parts of ``arcos.conform``: registry, selection, verdicts, statistics, and the
judging helpers on golden and spoiled packets (each must be able to fail)."""

from __future__ import annotations

import math

import pytest

from powerbot.arcos import commands as cmds
from powerbot.arcos.codec import Decoder, encode_packet
from powerbot.arcos.conform import CHECKS, CheckResult, Level, Result, summarize
from powerbot.arcos.conform import checks as C
from powerbot.arcos.conform.bench import Rx
from powerbot.arcos.conform.core import ConformError, median, percentile, select
from powerbot.arcos.packets import Sip, decode_packet, encode_sip
from powerbot.arcos.params import load_robot_params
from powerbot.arcos.units import OdometryUnwrapper, sip_to_state


def test_registry_ids_levels_sections():
    ids = [c.id for c in CHECKS]
    assert len(ids) == len(set(ids)) >= 40
    assert all(c.section.startswith("§") and c.title for c in CHECKS)
    assert {c.level for c in CHECKS} == set(Level)
    groups = {i.split(".")[0] for i in ids}
    assert groups == {"handshake", "sip", "robust", "session", "safety", "cmd", "opt"}
    # the named ids are stable
    assert {"handshake.sync-echo", "session.motors-gated", "safety.watchdog-stops"} <= set(ids)


def test_select_by_id_and_prefix_in_run_order():
    got = select(CHECKS, ["cmd.vel", "handshake."])
    assert [c.id for c in got][:2] == ["handshake.sync-echo", "handshake.identity"]
    assert got[-1].id == "cmd.vel"
    with pytest.raises(ConformError, match=r"unknown check id 'cmd\.fly'"):
        select(CHECKS, ["cmd.fly"])
    assert select(CHECKS, None) == CHECKS


def _r(level: Level, result: Result) -> CheckResult:
    return CheckResult("x", "t", level, "§1", result, "d", {}, 0.0)


def test_verdicts():
    assert summarize([_r(Level.MUST, Result.PASS), _r(Level.MAY, Result.SKIP)]).verdict \
        == "conforms"
    s = summarize([_r(Level.MUST, Result.PASS), _r(Level.SHOULD, Result.FAIL)])
    assert s.musts_pass and "some should" in s.verdict
    s = summarize([_r(Level.MUST, Result.ERROR)])
    assert not s.musts_pass and s.verdict == "does not conform" and s.counts["error"] == 1


def test_percentile_and_median():
    xs = [0.1] * 98 + [0.2, 0.5]
    assert median(xs) == pytest.approx(0.1)
    assert percentile(xs, 1.0) == 0.5
    assert percentile([1.0, 3.0], 0.5) == 2.0
    assert math.isnan(median([]))


def _rx(pkt: bytes) -> Rx:
    (p,) = Decoder().feed(pkt)
    return Rx(0.0, p, decode_packet(p))


def test_sip_layout_judge_accepts_the_spec_example_and_spoiled_ones_fail():
    # §1.6: a SIP with two sonar readings and the tail through FAULTFLAGS
    good = bytes.fromhex("FAFB2832E8030CFE0004640078007D0000000" "01F00000200DC0501C4090000"
                         "00FFFF7D00001700000039B1")
    assert C._tail_problem(_rx(good), 32) is None
    assert "SonarNum" in (C._tail_problem(_rx(good), 1) or "")
    body = bytearray(good[3:-2])
    body[19] = 9                       # count says 9 readings, there is room for 6
    assert "sonar count 9" in (C._tail_problem(_rx(encode_packet(bytes(body))), 32) or "")
    cut = encode_packet(bytes(good[3:-2])[:-1])   # FAULTFLAGS cut in half
    assert "inside a field group" in (C._tail_problem(_rx(cut), 32) or "")
    other = encode_packet(b"\x34" + bytes(good[4:-2]))
    assert "type 0x34" in (C._tail_problem(_rx(other), 32) or "")


def test_bad_checksum_spoils_only_the_checksum():
    pkt = cmds.close(1)
    bad = C._bad_checksum(pkt)
    assert bad[:-2] == pkt[:-2] and bad[-2:] != pkt[-2:]
    d = Decoder()
    assert d.feed(bad) == [] and d.rejected["bad_checksum"] == 1


def _drive(xs: list[int]) -> list[Rx]:
    params = load_robot_params("powerbot")
    un = OdometryUnwrapper()
    out = []
    for i, x in enumerate(xs):
        pkt = encode_sip(Sip(xpos=x & 0xFFFF, left_vel=1000, right_vel=1000))
        rx = _rx(pkt)
        rx.t = i * 0.1
        assert isinstance(rx.decoded, Sip)
        rx.state = sip_to_state(rx.decoded, params, un, rx.t)
        out.append(rx)
    return out


def test_position_wrap_judge_passes_a_clean_wrap_and_fails_a_jump():
    step = round(0.1 / 0.0005813)    # 1 m/s for 0.1 s in counts
    clean = [(32000 + i * step) % 32768 for i in range(12)]
    ok = C._judge_wrap(_drive(clean), 0.5813)
    assert ok.result is Result.PASS and ok.figures["wraps"] == 1
    jumpy = clean[:6] + [(c + 5000) % 32768 for c in clean[6:]]
    bad = C._judge_wrap(_drive(jumpy), 0.5813)
    assert bad.result is Result.FAIL
