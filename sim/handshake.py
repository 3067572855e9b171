"""The robot side of the ARCOS sync handshake, sans-IO (spec arcos-protocol §4.1, §4.2, §9.2).

Owns the wait state of the controller: which of the packets 0, 1 and 2 that arrive before a
session is open count as SYNC0, SYNC1 and SYNC2, what each is answered with, and when a
half-done handshake is forgotten. :class:`sim.firmware.Firmware` asks it what to do with
every packet it receives while not synced and acts on the answer; this module never sees the
plant, the session or the wire.

The trouble it exists for: the packet numbers of the handshake are shared with commands.
A bare packet 0 is both SYNC0 and PULSE, a bare packet 1 both SYNC1 and OPEN, a bare packet 2
both SYNC2 and CLOSE (spec §3). A robot that takes every bare packet 2 for a SYNC2 answers a
client's "kill whatever is running" CLOSE with its identity, and the two sides end up one
phase apart (issue 12). So the progression is strict (:attr:`HandshakeRules.strict`):

* **SYNC0** (packet 0) is always accepted: echoed, progress = 1. A client restarting its
  handshake (ARIA after any unexpected reply, §4.2 step 2) is always answered.
* **SYNC1** (a *bare* packet 1) counts only after SYNC0 or after SYNC1 (a retry whose echo
  was in flight): echoed, progress = 2. Anywhere else it is ignored (no reply); so is any
  packet 1 with an argument (ARIA's "dislodge" ``OPEN(1)``, which is an OPEN, not a SYNC1).
* **SYNC2** (a *bare* packet 2) counts only right after SYNC1: identity reply, synced.
  Any other packet 2, bare or with an argument, is a client's CLOSE: no reply, and the
  handshake starts again from nothing (the manual's CLOSE "ends the session", §4.1, and every
  client that sends one during sync restarts at SYNC0 afterwards: ARIA §4.2 step 2, p2os §4.4).
* Anything else (motion commands, CONFIG, junk that happens to checksum) is ignored and
  counted; it does not change the progress.
* Progress older than :attr:`HandshakeRules.expire_s` of silence is forgotten (a client that
  went quiet between two steps for longer than any client waits, ARIA 1.08 s, p2os 0.2 s,
  is gone), as is progress at a lost connection (:meth:`SyncHandshake.reset`).

``HandshakeRules(strict=False)`` is MobileSim's lenient reading (§9.2: every unsynced packet is
a SYNC, the robot adopts the client's number, any bare packet 2 is a SYNC2, and a bare
packet 2 once synced is a CLOSE), kept for a quirk option; it is the behaviour issue 12 traced
the third-party client failure to. Under the strict rules a bare packet 2 once synced (but
not open) is ignored: it is a SYNC2 retry whose reply was in flight, or a bare CLOSE that the
client follows with SYNC0, which restarts the handshake anyway.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import Enum

__all__ = ["HandshakeRules", "SyncHandshake", "SyncReplyKind"]


class SyncReplyKind(Enum):
    """What the firmware must do with one packet received in the wait state."""

    NONE = "none"            # ignore (no reply)
    ECHO0 = "echo0"          # reply FA FB 03 00 00 00
    ECHO1 = "echo1"          # reply FA FB 03 01 00 01
    IDENTITY = "identity"    # reply with the type-2 identity packet; the robot is synced
    CLOSE = "close"          # a CLOSE during the handshake: no reply, progress back to 0


@dataclass(frozen=True, slots=True)
class HandshakeRules:
    """How the wait state reads packets 0/1/2 (the hook for firmware quirk options).

    Args:
        strict: strict SYNC0 -> SYNC1 -> SYNC2 progression (default); ``False`` = MobileSim's
            lenient "adopt the client's number".
        expire_s: seconds of silence after which a half-done handshake is forgotten
            (``math.inf`` = never).
    """

    strict: bool = True
    expire_s: float = 2.0

    def __post_init__(self) -> None:
        if not self.expire_s > 0:
            raise ValueError(f"HandshakeRules.expire_s: expected > 0 s, found {self.expire_s!r}")


class SyncHandshake:
    """Sync progress of the wait state: 0 = nothing yet, 1 = SYNC0 echoed, 2 = SYNC1 echoed."""

    __slots__ = ("_last", "progress", "rules")

    def __init__(self, rules: HandshakeRules | None = None) -> None:
        self.rules = rules or HandshakeRules()
        self.progress = 0
        self._last = -math.inf

    def reset(self) -> None:
        """Forget any progress (connection lost, session closed, identity sent)."""
        self.progress = 0

    def receive(self, number: int, bare: bool, now: float) -> SyncReplyKind:
        """Classify one packet (type byte ``number``, no argument when ``bare``) at ``now``."""
        if now - self._last > self.rules.expire_s:
            self.progress = 0
        if number not in (0, 1, 2):
            return SyncReplyKind.NONE      # not a handshake packet: progress unchanged
        self._last = now
        if not self.rules.strict:
            return self._lenient(number, bare)
        if number == 0:
            self.progress = 1
            return SyncReplyKind.ECHO0
        if number == 1:
            if bare and self.progress >= 1:
                self.progress = 2
                return SyncReplyKind.ECHO1
            return SyncReplyKind.NONE
        if bare and self.progress == 2:
            self.progress = 0
            return SyncReplyKind.IDENTITY
        self.progress = 0
        return SyncReplyKind.CLOSE

    def _lenient(self, number: int, bare: bool) -> SyncReplyKind:
        if number == 0:
            self.progress = 1
            return SyncReplyKind.ECHO0
        if number == 1:
            self.progress = 2
            return SyncReplyKind.ECHO1
        if bare:
            self.progress = 0
            return SyncReplyKind.IDENTITY
        return SyncReplyKind.NONE
