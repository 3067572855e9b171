"""Packet framing: ``encode_packet`` and the streaming, never-raising ``Decoder`` (spec §1).

The decoder is sans-IO: bytes (and optionally the receive time) go in, :class:`Packet` objects
come out. It accepts any chunking, down to one byte per call.

Resynchronisation policy (spec §1.4; deliberately more liberal than ARIA):

* The decoder hunts for the two-byte header ``FA FB``. Unlike ARIA, a byte that fails the
  ``FB`` test *is* re-tested as a new ``FA`` (so ``FA FA FB`` still finds the header). This
  never loses a packet ARIA would find, and finds some ARIA would lose.
* A count byte below 3 is impossible (§1.1) → ``bad_length``; hunting resumes right after the
  ``FA``.
* A complete candidate whose checksum fails → ``bad_checksum``; hunting resumes right after
  the ``FA`` of that candidate (not after the whole candidate, as ARIA does), so a valid packet
  hidden inside a false candidate (garbage ``FA FB nn`` in front of a real packet) survives.
* Each run of bytes skipped while hunting counts once as ``bad_header``.
* When ``now`` is passed and more than ``inter_byte_timeout_s`` (ARIA: 100 ms) has passed since
  the previous byte while a packet is incomplete, the partial packet is discarded (counted
  ``truncated``) before the new bytes are processed; complete packets already buffered behind a
  false header are still recovered. Without ``now`` there is no timeout.

Nothing on the wire can make :meth:`Decoder.feed` raise.
"""

from __future__ import annotations

from dataclasses import dataclass

from .checksum import checksum
from .constants import HEADER, MAX_COUNT, MIN_COUNT

__all__ = ["REJECT_REASONS", "Decoder", "Packet", "encode_packet"]

REJECT_REASONS = ("bad_header", "bad_checksum", "bad_length", "truncated")


@dataclass(frozen=True, slots=True)
class Packet:
    """One framed packet: ``type`` (first body byte), ``payload`` (rest of body), ``raw`` (wire)."""

    type: int
    payload: bytes
    raw: bytes

    @property
    def body(self) -> bytes:
        """Type byte + payload (what the checksum covers)."""
        return self.raw[3:-2]


def encode_packet(body: bytes | bytearray) -> bytes:
    """Frame ``body`` (type/command byte + payload): header, count, body, checksum (§1.1, §1.3).

    Raises ``ValueError`` for an empty body or a body too long for the count byte; these are
    programming errors, not wire input.
    """
    n = len(body)
    if n < 1 or n + 2 > MAX_COUNT:
        raise ValueError(f"packet body must be 1..{MAX_COUNT - 2} bytes, found {n}")
    ck = checksum(body)
    return b"".join((HEADER, bytes((n + 2,)), bytes(body), bytes((ck >> 8, ck & 0xFF))))


class Decoder:
    """Streaming ARCOS packet decoder (see module docstring for the resync policy).

    ``rejected`` counts rejections by reason: ``bad_header``, ``bad_checksum``, ``bad_length``,
    ``truncated``. ``accepted`` counts packets returned.
    """

    __slots__ = ("_buf", "_last_rx", "accepted", "inter_byte_timeout_s", "rejected")

    def __init__(self, inter_byte_timeout_s: float = 0.1) -> None:
        self.inter_byte_timeout_s = inter_byte_timeout_s
        self.rejected: dict[str, int] = {reason: 0 for reason in REJECT_REASONS}
        self.accepted = 0
        self._buf = bytearray()
        self._last_rx: float | None = None

    @property
    def pending(self) -> int:
        """Number of buffered bytes belonging to an incomplete packet (or a lone ``FA``)."""
        return len(self._buf)

    def reset(self) -> None:
        """Forget any partial packet (e.g. after a baud change); counters are kept."""
        self._buf.clear()
        self._last_rx = None

    def feed(self, data: bytes | bytearray | memoryview, now: float | None = None) -> list[Packet]:
        """Add received bytes (arrived at monotonic time ``now``); return the complete packets."""
        out: list[Packet] = []
        if (
            now is not None
            and self._buf
            and self._last_rx is not None
            and now - self._last_rx > self.inter_byte_timeout_s
        ):
            self._parse(out, flush=True)
        if data:
            if now is not None:
                self._last_rx = now  # time of the last *byte*; empty feeds do not reset it
            self._buf += data
            self._parse(out, flush=False)
        return out

    def _parse(self, out: list[Packet], flush: bool) -> None:
        # ``quiet`` = end of the last rejected candidate: bytes skipped before it were already
        # counted under that candidate's reason, so they are not also counted as bad_header.
        buf = self._buf
        rejected = self.rejected
        n_buf = len(buf)
        i = 0
        quiet = 0
        dropped_partial = False
        while True:
            j = buf.find(HEADER, i)
            if j < 0:
                # Keep a trailing lone FA: it may be the first header byte of the next packet.
                end = n_buf - 1 if (n_buf > i and buf[-1] == 0xFA and not flush) else n_buf
                if end > max(i, quiet):
                    rejected["bad_header"] += 1
                i = end
                break
            if j > max(i, quiet):
                rejected["bad_header"] += 1
            if j + 3 > n_buf:
                if flush:
                    dropped_partial = True
                    i = n_buf
                else:
                    i = j
                break
            count = buf[j + 2]
            if count < MIN_COUNT:
                rejected["bad_length"] += 1
                quiet = j + 3
                i = j + 2
                continue
            end = j + 3 + count
            if end > n_buf:
                if flush:
                    dropped_partial = True
                    quiet = n_buf
                    i = j + 2
                    continue
                i = j
                break
            body = bytes(buf[j + 3 : end - 2])
            if checksum(body) != (buf[end - 2] << 8 | buf[end - 1]):
                rejected["bad_checksum"] += 1
                quiet = max(quiet, end)
                i = j + 2
                continue
            out.append(Packet(body[0], body[1:], bytes(buf[j:end])))
            self.accepted += 1
            i = end
        if dropped_partial:
            rejected["truncated"] += 1
        if i:
            del buf[:i]
