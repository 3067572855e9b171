"""Framing and the streaming decoder (spec §1, §10 framing ideas)."""

from __future__ import annotations

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from powerbot.arcos.codec import Decoder, Packet, encode_packet

# Every worked packet of spec §1.6 and the §6.1 CONFIG, byte for byte.
GOLDEN = {
    "SYNC0": "FA FB 03 00 00 00",
    "SYNC1": "FA FB 03 01 00 01",
    "SYNC2": "FA FB 03 02 00 02",
    "OPEN(1)": "FA FB 06 01 3B 01 00 02 3B",
    "CLOSE(1)": "FA FB 06 02 3B 01 00 03 3B",
    "ENABLE 1": "FA FB 06 04 3B 01 00 05 3B",
    "ENABLE 0": "FA FB 06 04 3B 00 00 04 3B",
    "CONFIG(1)": "FA FB 06 12 3B 01 00 13 3B",
    "SONAR 1": "FA FB 06 1C 3B 01 00 1D 3B",
    "VEL 300": "FA FB 06 0B 3B 2C 01 37 3C",
    "VEL -300": "FA FB 06 0B 1B 2C 01 37 1C",
    "RVEL 30": "FA FB 06 15 3B 1E 00 33 3B",
    "RVEL -30": "FA FB 06 15 1B 1E 00 33 1B",
    "HEAD 90": "FA FB 06 0C 3B 5A 00 66 3B",
    "DHEAD -45": "FA FB 06 0D 1B 2D 00 3A 1B",
    "SETA -300": "FA FB 06 05 1B 2C 01 31 1C",
    "SETV 1500": "FA FB 06 06 3B DC 05 E2 40",
    "SETO": "FA FB 03 07 00 07",
    "ENCODER 2": "FA FB 06 13 3B 02 00 15 3B",
    "HOSTBAUD 2": "FA FB 06 32 3B 02 00 34 3B",
    "BATTERYINFO 1": "FA FB 06 3E 3B 01 00 3F 3B",
    "SAY AB": "FA FB 08 0F 2B 02 41 42 00 53 6C",
    "VEL2 100/200": "FA FB 06 20 3B 0A 05 2A 40",
    "VEL2 -100/200": "FA FB 06 20 1B F6 04 16 1F",
    "SYNC2 reply p3dx": "FA FB 1A 02 4D 6F 62 69 6C 65 53 69 6D 00 50 69 6F 6E 65 65 72 00 70 "
    "33 64 78 00 93 45",
    "SYNC2 reply powerbot": "FA FB 1E 02 4D 6F 62 69 6C 65 53 69 6D 00 50 69 6F 6E 65 65 72 00 "
    "70 6F 77 65 72 62 6F 74 00 93 39",
    "minimal SIP": "FA FB 1B 32 00 00 00 00 00 00 00 00 00 00 82 00 00 00 00 00 00 00 00 00 00 "
    "00 FF FF 33 7E",
    "SIP example": "FA FB 28 32 E8 03 0C FE 00 04 64 00 78 00 7D 00 00 00 00 1F 00 00 02 00 DC "
    "05 01 C4 09 00 00 00 FF FF 7D 00 00 17 00 00 00 39 B1",
    "CONFIG": """FA FB 7F 20 50 69 6F 6E 65 65 72 00 70 6F 77 65 72 62 6F 74 00 53 49 4D 00 00
    68 01 D0 07 2C 01 E8 03 90 01 4D 6F 62 69 6C 65 53 69 6D 00 64 00 00 00 00 01 00 01 00 00
    00 00 D0 07 00 00 00 00 00 00 00 00 00 64 00 E8 03 64 00 64 00 00 00 00 00 00 00 2C 01 2C
    01 00 00 00 00 00 00 07 05 00 00 00 00 00 00 00 00 00 00 00 00 53 2E 30 00 00 00 00 00 00
    00 00 00 00 00 00 00 00 00 00 00 00 61 CA""",
}
GOLDEN_BYTES = {k: bytes.fromhex(v) for k, v in GOLDEN.items()}
ALL = list(GOLDEN_BYTES.values())


@pytest.mark.parametrize("name", GOLDEN)
def test_golden_encode_decode(name: str) -> None:
    raw = GOLDEN_BYTES[name]
    body = raw[3:-2]
    assert raw[2] == len(raw) - 3
    assert encode_packet(body) == raw
    d = Decoder()
    (pkt,) = d.feed(raw)
    assert pkt == Packet(body[0], body[1:], raw)
    assert pkt.body == body
    assert d.rejected == {"bad_header": 0, "bad_checksum": 0, "bad_length": 0, "truncated": 0}


def test_config_example_is_130_bytes() -> None:
    assert len(GOLDEN_BYTES["CONFIG"]) == 130


@pytest.mark.parametrize("name", GOLDEN)
def test_every_flipped_bit_rejected(name: str) -> None:
    raw = GOLDEN_BYTES[name]
    # Flip each bit after the count byte (body and both checksum bytes).
    for pos in range(3, len(raw)):
        for bit in range(8):
            bad = bytearray(raw)
            bad[pos] ^= 1 << bit
            d = Decoder()
            assert d.feed(bytes(bad)) == [], (name, pos, bit)
            assert d.rejected["bad_checksum"] + d.pending >= 1


def test_flipped_checksum_byte_counts_bad_checksum() -> None:
    raw = bytearray(GOLDEN_BYTES["VEL 300"])
    raw[-1] ^= 0x01
    d = Decoder()
    assert d.feed(bytes(raw)) == []
    assert d.rejected == {"bad_header": 0, "bad_checksum": 1, "bad_length": 0, "truncated": 0}


def test_one_byte_at_a_time() -> None:
    stream = b"".join(ALL)
    d = Decoder()
    out = []
    for b in stream:
        out += d.feed(bytes((b,)))
    assert [p.raw for p in out] == ALL
    assert d.pending == 0


def test_two_packets_in_one_read() -> None:
    d = Decoder()
    out = d.feed(GOLDEN_BYTES["VEL 300"] + GOLDEN_BYTES["SYNC0"])
    assert [p.type for p in out] == [0x0B, 0x00]


@pytest.mark.parametrize(
    "garbage",
    [b"WMS2\r", b"\xfa", b"\xfa\xfa", b"\xfa\xfb\x00", b"\xfa\xfb\x02", b"\xfb\xfa\x00",
     b"\x00\xff\xfa\xfb\x05\x01\x02", b"\xfa\xfb\xff\x00\x00"],
)
def test_resync_after_garbage(garbage: bytes) -> None:
    good = GOLDEN_BYTES["SIP example"]
    d = Decoder()
    out = d.feed(garbage + good + b"\x00" * 300)
    assert good in [p.raw for p in out]


def test_skipped_runs_are_counted_once_as_bad_header_including_trailing_ones() -> None:
    good = GOLDEN_BYTES["SIP example"]
    none = {"bad_header": 0, "bad_checksum": 0, "bad_length": 0, "truncated": 0}
    d = Decoder()
    assert [p.raw for p in d.feed(b"WMS2\r" + good + b"\x00" * 300)] == [good]
    assert d.rejected == dict(none, bad_header=2) and d.pending == 0  # in front, and trailing
    d = Decoder()
    d.feed(good + b"\x00\x01\xfa")  # a trailing FA may start the next header: kept, pending
    assert d.rejected == dict(none, bad_header=1) and d.pending == 1
    d.feed(b"\x00")  # it did not
    assert d.rejected == dict(none, bad_header=2) and d.pending == 0
    d.feed(b"\xfb")  # a lone FB is skipped too
    assert d.rejected == dict(none, bad_header=3) and d.pending == 0


def test_fa_fa_fb_header_is_found() -> None:
    # More liberal than ARIA: the byte that fails the FB test is re-tested as FA.
    d = Decoder()
    out = d.feed(b"\xfa" + GOLDEN_BYTES["VEL 300"])
    assert [p.raw for p in out] == [GOLDEN_BYTES["VEL 300"]]
    assert d.rejected["bad_header"] == 1


def test_impossible_counts_rejected() -> None:
    d = Decoder()
    for c in (0, 1, 2):
        d.feed(bytes((0xFA, 0xFB, c)))
    assert d.rejected["bad_length"] == 3
    (pkt,) = d.feed(GOLDEN_BYTES["SYNC1"])
    assert pkt.type == 1


def test_count_255_accepted() -> None:
    body = bytes((0x77,)) + bytes(range(252))
    raw = encode_packet(body)
    assert raw[2] == 255 and len(raw) == 258
    (pkt,) = Decoder().feed(raw)
    assert pkt.payload == body[1:]


def test_oversize_body_refused_by_encoder() -> None:
    with pytest.raises(ValueError):
        encode_packet(bytes(254))
    with pytest.raises(ValueError):
        encode_packet(b"")


def test_mid_packet_stall_discards_partial() -> None:
    raw = GOLDEN_BYTES["SIP example"]
    d = Decoder()
    assert d.feed(raw[:10], now=0.0) == []
    # 150 ms later the rest arrives: the partial is dropped, the tail is garbage.
    assert d.feed(raw[10:], now=0.15) == []
    assert d.rejected["truncated"] == 1
    # the next packet decodes normally
    assert [p.raw for p in d.feed(raw, now=0.2)] == [raw]


def test_slow_but_within_timeout_is_kept() -> None:
    raw = GOLDEN_BYTES["SIP example"]
    d = Decoder()
    out = []
    for i, b in enumerate(raw):
        out += d.feed(bytes((b,)), now=i * 0.09)
    assert [p.raw for p in out] == [raw]
    assert d.rejected["truncated"] == 0


def test_empty_feeds_do_not_reset_the_stall_timer() -> None:
    raw = GOLDEN_BYTES["SIP example"]
    d = Decoder()
    d.feed(raw[:10], now=0.0)
    for k in range(1, 4):
        d.feed(b"", now=0.04 * k)  # polls that return nothing
    assert d.rejected["truncated"] == 1 and d.pending == 0


def test_no_timeout_without_now() -> None:
    raw = GOLDEN_BYTES["SIP example"]
    d = Decoder()
    d.feed(raw[:10])
    assert [p.raw for p in d.feed(raw[10:])] == [raw]


def test_stall_recovers_packet_hidden_behind_false_header() -> None:
    good = GOLDEN_BYTES["VEL 300"]
    d = Decoder()
    # garbage header claims 200 bytes; the real packet sits inside it, then the line stalls
    assert d.feed(b"\xfa\xfb\xc8" + good, now=0.0) == []
    out = d.feed(b"", now=0.5)
    assert [p.raw for p in out] == [good]
    assert d.rejected["truncated"] == 1


# --- property tests ------------------------------------------------------------------------

bodies = st.binary(min_size=1, max_size=253)


@settings(derandomize=True)
@given(bodies)
def test_encode_decode_identity(body: bytes) -> None:
    raw = encode_packet(body)
    (pkt,) = Decoder().feed(raw)
    assert pkt.type == body[0] and pkt.payload == body[1:] and pkt.raw == raw


@settings(derandomize=True)
@given(st.binary(max_size=2000), st.lists(st.integers(1, 64), max_size=50),
       st.lists(st.floats(0, 0.3), max_size=50))
def test_arbitrary_stream_never_raises(data: bytes, cuts: list[int], dts: list[float]) -> None:
    d = Decoder()
    pos = 0
    t = 0.0
    for i, c in enumerate(cuts):
        t += dts[i] if i < len(dts) else 0.0
        d.feed(data[pos : pos + c], now=t)
        pos += c
    d.feed(data[pos:])
    assert all(v >= 0 for v in d.rejected.values())


garbage_chunks = st.lists(
    st.one_of(
        st.binary(max_size=20).filter(lambda b: 0xFA not in b),
        st.sampled_from([b"WMS2\r", b"\xfa", b"\xfa\xfa", b"\xfa\xfb", b"\xfa\xfb\x01",
                         b"\xfa\xfb\x06\x0b", b"\xfb"]),
    ),
    max_size=4,
).map(b"".join)


@settings(derandomize=True, max_examples=200)
@given(
    st.lists(st.tuples(garbage_chunks, bodies), min_size=1, max_size=8),
    st.lists(st.integers(1, 40), min_size=1, max_size=30),
)
def test_valid_packets_survive_garbage(items: list[tuple[bytes, bytes]], cuts: list[int]) -> None:
    packets = [encode_packet(b) for _, b in items]
    stream = b"".join(g + p for (g, _), p in zip(items, packets, strict=True)) + b"\x00" * 260
    d = Decoder()
    out = []
    pos = 0
    i = 0
    while pos < len(stream):
        c = cuts[i % len(cuts)]
        out += d.feed(stream[pos : pos + c])
        pos += c
        i += 1
    got = [p.raw for p in out]
    # every valid packet is recovered, in order (garbage may add packets only if it happens to
    # form a valid one, which these garbage pieces cannot)
    assert got == packets


@settings(derandomize=True, max_examples=200)
@given(
    st.lists(st.tuples(st.binary(max_size=40), bodies), min_size=1, max_size=6),
    st.lists(st.integers(1, 300), min_size=1, max_size=30),
)
def test_valid_packets_survive_arbitrary_garbage(items: list[tuple[bytes, bytes]],
                                                 cuts: list[int]) -> None:
    """Fully arbitrary garbage (FA, FB, counts...): every valid packet is still recovered, in
    order; extra packets may only come from garbage that is itself a valid packet."""
    packets = [encode_packet(b) for _, b in items]
    stream = b"".join(g + p for (g, _), p in zip(items, packets, strict=True)) + b"\x00" * 260
    d = Decoder()
    got = []
    pos = i = 0
    while pos < len(stream):
        c = cuts[i % len(cuts)]
        got += [p.raw for p in d.feed(stream[pos : pos + c])]
        pos += c
        i += 1
    it = iter(got)
    assert all(any(g == p for g in it) for p in packets), (packets, got)


# --- boundaries and counters, each pinned (cosmic-ray survivors, issue 17) ------------------
NONE = {"bad_header": 0, "bad_checksum": 0, "bad_length": 0, "truncated": 0}


def test_packet_is_frozen_and_slotted() -> None:
    import dataclasses

    (pkt,) = Decoder().feed(GOLDEN_BYTES["VEL 300"])
    with pytest.raises(dataclasses.FrozenInstanceError):
        pkt.type = 1  # type: ignore[misc]
    assert not hasattr(pkt, "__dict__")


def test_encoder_body_length_bounds_and_message() -> None:
    assert len(encode_packet(bytes(1))) == 6
    assert encode_packet(bytes(253))[2] == 255          # 253-byte body: count 255, the most
    with pytest.raises(ValueError, match=r"1\.\.253 bytes, found 254"):
        encode_packet(bytes(254))
    with pytest.raises(ValueError, match=r"1\.\.253 bytes, found 0"):
        encode_packet(b"")


def test_accepted_counts_each_good_packet_once() -> None:
    d = Decoder()
    assert d.accepted == 0
    d.feed(GOLDEN_BYTES["VEL 300"] + b"\x00" + GOLDEN_BYTES["SYNC0"])
    assert d.accepted == 2


def test_a_gap_of_exactly_the_timeout_keeps_the_partial() -> None:
    raw = GOLDEN_BYTES["SIP example"]
    d = Decoder(inter_byte_timeout_s=0.1)
    d.feed(raw[:10], now=0.0)
    assert [p.raw for p in d.feed(raw[10:], now=0.1)] == [raw]   # not more than 100 ms
    assert d.rejected == NONE


def test_one_skipped_byte_in_front_is_one_bad_header() -> None:
    d = Decoder()
    assert [p.raw for p in d.feed(b"\x00" + GOLDEN_BYTES["VEL 300"])] == [GOLDEN_BYTES["VEL 300"]]
    assert d.rejected == dict(NONE, bad_header=1)


def test_a_packet_ending_in_fa_leaves_nothing_pending() -> None:
    body = next(b for k in range(256) for b in [bytes((0x01, k))]
                if encode_packet(b)[-1] == 0xFA)
    d = Decoder()
    assert [p.raw for p in d.feed(encode_packet(body))] == [encode_packet(body)]
    assert d.pending == 0 and d.rejected == NONE


def test_a_header_without_its_count_byte_is_truncated_at_the_timeout() -> None:
    d = Decoder()
    d.feed(b"\xfa\xfb", now=0.0)
    d.feed(b"", now=0.5)
    assert d.rejected == dict(NONE, truncated=1) and d.pending == 0


def test_an_impossible_count_byte_is_bad_length_only() -> None:
    d = Decoder()
    good = GOLDEN_BYTES["VEL 300"]
    assert [p.raw for p in d.feed(b"\xfa\xfb\x02" + good)] == [good]
    assert d.rejected == dict(NONE, bad_length=1)


def test_a_packet_right_after_a_false_header_is_found() -> None:
    # FA FB, then a real packet whose own FA is read as the false header's count (250)
    good = GOLDEN_BYTES["VEL 300"]
    d = Decoder()   # the false candidate completes and fails its checksum
    out = d.feed(b"\xfa\xfb" + good + b"\x00" * 260)
    assert [p.raw for p in out] == [good] and d.rejected["bad_checksum"] == 1
    d = Decoder()   # the false candidate never completes: dropped at the timeout
    assert d.feed(b"\xfa\xfb" + good, now=0.0) == []
    assert [p.raw for p in d.feed(b"", now=0.5)] == [good]
    assert d.rejected["truncated"] == 1
