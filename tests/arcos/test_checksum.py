"""Checksum (spec §1.3): worked values, odd/even lengths, byte order of the result."""

from __future__ import annotations

from hypothesis import given, settings
from hypothesis import strategies as st

from powerbot.arcos.checksum import checksum


def reference_checksum(body: bytes) -> int:
    """Literal transcription of the §1.3 steps, used as the oracle."""
    acc = 0
    i = 0
    while i + 1 < len(body):
        acc = (acc + ((body[i] << 8) | body[i + 1])) & 0xFFFF
        i += 2
    if len(body) % 2:
        acc ^= body[-1]
    return acc


def test_bare_commands() -> None:
    assert checksum(b"\x00") == 0x0000
    assert checksum(b"\x01") == 0x0001
    assert checksum(b"\x02") == 0x0002


def test_even_length_vel_300() -> None:
    # VEL 300: body 0B 3B 2C 01 -> 0x0B3B + 0x2C01 = 0x373C (§1.6)
    assert checksum(bytes.fromhex("0B3B2C01")) == 0x373C


def test_odd_length_xor_into_low_byte() -> None:
    # SAY "AB": body 0F 2B 02 41 42 00 -> 0x0F2B + 0x0241 + 0x4200 = 0x536C (§1.6)
    assert checksum(bytes.fromhex("0F2B02414200")) == 0x536C
    # 3 bytes: 0x1234 then XOR 0x56 into the low byte
    assert checksum(bytes.fromhex("123456")) == 0x1234 ^ 0x56


def test_overflow_discarded() -> None:
    assert checksum(b"\xff\xff\xff\xff") == 0xFFFE
    assert checksum(b"\xff\xff" * 1000) == (0xFFFF * 1000) & 0xFFFF


@settings(derandomize=True)
@given(st.binary(max_size=300))
def test_matches_reference(body: bytes) -> None:
    assert checksum(body) == reference_checksum(body)
    assert checksum(bytearray(body)) == checksum(body)
