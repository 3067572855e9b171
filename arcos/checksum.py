"""The ARCOS packet checksum (spec §1.3), and nothing else.

The checksum covers the *body*: the type/command byte plus the payload (everything after the
count byte and before the two checksum bytes). Bytes are summed in pairs, the first of each pair
as the high byte, modulo 2**16; an odd trailing byte is XORed into the low byte. The result is
sent high byte first (big-endian), unlike every other integer on the wire (§1.5).
"""

from __future__ import annotations

__all__ = ["checksum"]


def checksum(body: bytes | bytearray | memoryview) -> int:
    """Return the 16-bit ARCOS checksum of ``body`` (type byte + payload), spec §1.3."""
    n = len(body)
    even = n - (n & 1)
    # Summing the big-endian 16-bit words: sum(hi)*256 + sum(lo), then fold to 16 bits.
    acc = (sum(body[0:even:2]) << 8) + sum(body[1:even:2])
    acc &= 0xFFFF
    if n & 1:
        acc ^= body[n - 1]
    return acc
