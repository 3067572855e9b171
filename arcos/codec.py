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
from .frozen import fast_init

__all__ = ["REJECT_REASONS", "Decoder", "Packet", "encode_packet"]

REJECT_REASONS = ("bad_header", "bad_checksum", "bad_length", "truncated")


@fast_init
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

    Speed (issue 14): the buffer is scanned with ``bytearray.find`` for the header, each packet
    is copied out once through a ``memoryview``, and the checksum is summed over strided slices
    in C. While a packet is incomplete the decoder remembers how many bytes it still needs
    (``_need``) and only appends, so bytes fed one at a time cost one comparison each.
    """

    __slots__ = ("_buf", "_last_rx", "_need", "accepted", "inter_byte_timeout_s", "rejected")

    def __init__(self, inter_byte_timeout_s: float = 0.1) -> None:
        self.inter_byte_timeout_s = inter_byte_timeout_s
        self.rejected: dict[str, int] = dict.fromkeys(REJECT_REASONS, 0)
        self.accepted = 0
        self._buf = bytearray()
        self._last_rx: float | None = None
        self._need = 1  # parse again once the buffer holds this many bytes

    @property
    def pending(self) -> int:
        """Number of buffered bytes belonging to an incomplete packet (or a lone ``FA``)."""
        return len(self._buf)

    def reset(self) -> None:
        """Forget any partial packet (e.g. after a baud change); counters are kept."""
        self._buf.clear()
        self._last_rx = None
        self._need = 1

    def feed(self, data: bytes | bytearray | memoryview, now: float | None = None) -> list[Packet]:
        """Add received bytes (arrived at monotonic time ``now``); return the complete packets."""
        out: list[Packet] = []
        buf = self._buf
        if now is not None:
            if (buf and self._last_rx is not None
                    and now - self._last_rx > self.inter_byte_timeout_s):
                self._parse(out, flush=True)
            if data:
                self._last_rx = now  # time of the last *byte*; empty feeds do not reset it
        if data:
            buf += data
            if len(buf) >= self._need:  # below it, parsing would stop where it stopped before
                self._parse(out, flush=False)
        return out

    def _parse(self, out: list[Packet], flush: bool) -> None:
        # ``quiet`` = end of the last rejected candidate: bytes skipped before it were already
        # counted under that candidate's reason, so they are not also counted as bad_header.
        buf = self._buf
        rejected = self.rejected
        find = buf.find
        n_buf = len(buf)
        i = 0
        quiet = 0
        dropped_partial = False
        accepted = 0
        with memoryview(buf) as view:
            while True:
                j = find(HEADER, i)
                if j < 0:
                    # Keep a trailing lone FA: it may be the first header byte of the next one.
                    end = n_buf - 1 if (n_buf > i and buf[-1] == 0xFA and not flush) else n_buf
                    if end > i and end > quiet:
                        rejected["bad_header"] += 1
                    i = end
                    break
                if j > i and j > quiet:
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
                raw = bytes(view[j:end])
                # checksum (spec §1.3, as arcos.checksum) over body = raw[3:count+1]
                even = 3 + ((count - 2) & ~1)
                ck = ((sum(raw[3:even:2]) << 8) + sum(raw[4:even:2])) & 0xFFFF
                if count & 1:  # odd body length
                    ck ^= raw[count]
                if ck != (raw[count + 1] << 8 | raw[count + 2]):
                    rejected["bad_checksum"] += 1
                    quiet = max(quiet, end)
                    i = j + 2
                    continue
                out.append(Packet(raw[3], raw[4 : count + 1], raw))
                accepted += 1
                i = end
        self.accepted += accepted
        if dropped_partial:
            rejected["truncated"] += 1
        if i:
            del buf[:i]
        n = len(buf)  # what is left starts with a header (n >= 2) or is at most a lone FA
        self._need = (buf[2] + 3 if n >= 3 else 3) if n >= 2 else n + 1
