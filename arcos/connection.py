"""The client side of an ARCOS session as a sans-IO state machine (spec §4, §8).

This module owns the connection lifecycle: the SYNC0-SYNC2 handshake with ARIA's retry and
stale-session rules, OPEN, the CONFIG request, the choice of robot parameters by SYNC2
subclass, the HOSTBAUD switch, the keep-alive, link-loss detection and the shutdown sequence.
It never reads, writes or sleeps: bytes and the time come in, events go out.

Theory of operation
-------------------
The caller (``arcos.client.ArcosClient``) drives a :class:`Connection` with three inputs:

* :meth:`Connection.receive_data` ``(data, now)`` -- bytes that arrived at monotonic ``now``;
* :meth:`Connection.tick` ``(now)`` -- time passed; call it no later than
  :meth:`Connection.next_deadline`;
* :meth:`Connection.send` / :meth:`Connection.close` -- the application's wishes.

Each returns a list of events, in order. Two kinds are *requests to the I/O layer* and must be
carried out in order before the rest: :class:`Send` (write these bytes) and :class:`SetBaud`
(change the line speed; everything written after it goes at the new speed, everything fed in
after it was received at the new speed). The others report what happened.

Handshake, exactly as ARIA does it (spec §4.2, ``asyncConnectHandler``)::

    INIT ──(serial: "WMS2\\r", drain 200 ms)──► SYNC(0) ─► SYNC(1) ─► SYNC(2) ─► OPEN_PAUSE
      each SYNC(n): send bare SYNCn, wait ≤ 1 s for ONE packet, then pause 80 ms:
        reply id == n          → next step
        reply is a SIP 0x32/33 → CLOSE(1) (again for every SIP) until 200 ms after the send,
                                 then back to SYNC(0)                         (stale session)
          ... but if that SIP shows the robot moving with its motors on (not ARIA: issue 10),
          first STALE_BRAKE: VEL 0 + RVEL 0, again every 200 ms, until a SIP shows it at
          rest (or 6 s pass), and only then CLOSE(1): CLOSE disables the motors, and a robot
          whose motors go off while moving coasts instead of braking
        other id / 0xFF        → back to SYNC(0)
        nothing for 1 s        → a miss; give up when misses > 5 and misses ≥ tries, or
                                 misses > 10, or tries > 50; 2nd miss on serial with no reply
                                 yet: blind CLOSE(1) at 5 bauds; from the 4th miss: OPEN(1)
    OPEN_PAUSE ─(100 ms)─► send OPEN(1), choose params by subclass (IOREQUEST 2 / ENCODER 2
      if they ask), CONFIG(1) ─► CONFIG
    CONFIG: CONFIG(1) again every ≥ 200 ms until a 0x20 arrives or 1 s after OPEN
    BAUD (serial, CONFIG AutoBaud == 2, params ask for a faster rate): HOSTBAUD n, 10 ms,
      SetBaud, 10 ms, PULSE; PULSE every 100 ms until any packet arrives (success) or 900 ms
      pass (SetBaud back to the old rate)
    finish: BATTERYINFO(1) (+ CONFIG(1) again if none arrived) ─► CONNECTED

Connected: every SIP becomes a :class:`SipReceived`; no client packet for longer than
``0.9 × keepalive_s`` sends the last sticky motion command again, or PULSE when there is none,
so the firmware watchdog (2 s) never fires (§4.1, §8); no SIP for ``link_timeout_s`` → a
:class:`LinkDown` event and state LOST (never a hang); a 0xFE/0xFF packet → :class:`RobotReset`
and LOST, as ARIA drops the link (§4.4). :meth:`Connection.close` sends VEL 0 + RVEL 0,
ENABLE 0, waits 100 ms, then CLOSE(1) (§4.3).

Every allowed state change is listed in :data:`TRANSITIONS`; :meth:`Connection._goto`
refuses any other, so a test can walk the table.
"""

from __future__ import annotations

import enum
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import structlog

from . import commands as cmds
from .codec import Decoder, Packet, encode_packet
from .constants import HEADER, HOSTBAUD_CODES, SIP_TYPES, Command, PacketType
from .errors import ArcosError, LinkLost
from .frozen import fast_init
from .packets import ConfigPacket, Identity, ServerPacket, Sip, decode_packet

if TYPE_CHECKING:
    from .params import RobotParams

__all__ = [
    "TRANSITIONS",
    "WMS2",
    "Closed",
    "ConfigReceived",
    "Connected",
    "Connection",
    "ConnectionStats",
    "Event",
    "HandshakeFailed",
    "IdentityReceived",
    "LinkDown",
    "PacketReceived",
    "RobotReset",
    "Send",
    "SetBaud",
    "SipReceived",
    "State",
]

log = structlog.get_logger(__name__)

# --- timing and counts, all from spec §4.2 / §8 (ARIA's values) ------------------------------
SYNC_REPLY_TIMEOUT_S = 1.0  # wait for one reply to each SYNCn
SYNC_PAUSE_S = 0.08  # blockingConnect sleeps 0.8 × cycle between attempts
INIT_DRAIN_S = 0.2  # cycle × connectionCycleMultiplier
STALE_WINDOW_S = 0.2  # CLOSE window after a SIP answered a SYNC, counted from the send
STALE_BRAKE_RESEND_S = 0.2  # a moving stale session: VEL 0 + RVEL 0 again this often
STALE_BRAKE_MAX_S = 6.0  # ... and CLOSE anyway after this long (2 m/s at 0.3 m/s^2 + margin)
STALE_REST_RAW = 5  # |left_vel|, |right_vel| at or below this (SIP units, ~mm/s): at rest
OPEN_PAUSE_S = 0.1  # one cycle between the SYNC2 reply and OPEN
CONFIG_RETRY_S = 0.2
CONFIG_GIVE_UP_S = 1.0
BAUD_STEP_S = 0.01  # HOSTBAUD, 10 ms, set baud, 10 ms, PULSE
BAUD_PROBE_S = 0.1
BAUD_GIVE_UP_S = 0.9
CLOSE_PAUSE_S = 0.1  # ENABLE 0, 100 ms, CLOSE(1)
MISS_LIMIT = 5  # myAsyncConnectSyncPacketRetries
MISS_HARD_LIMIT = 10
TRY_LIMIT = 50
CLOSE_BURST_MISS = 2  # blind CLOSE burst on this miss (serial, nothing heard yet)
DISLODGE_AFTER_MISSES = 3  # OPEN(1) "to dislodge" from the 4th miss on
CLOSE_BURST_BAUDS = (9600, 38400, 115200, 19200, 57600)
KEEPALIVE_FRACTION = 0.9  # send at 0.9 × keepalive_s of silence so the gap stays < keepalive_s

WMS2 = b"WMS2\r"  # old radio-modem wake-up ARIA writes on serial links (§4.2 step 1)
RESET_TYPES = frozenset((PacketType.RESET_FE, PacketType.RESET_FF))
_SIP_TYPE_BYTES = frozenset(int(t) for t in SIP_TYPES)  # plain ints: the cheapest membership


def _moving(sip: ServerPacket) -> bool:
    """A SIP of a robot whose wheels turn with its motors enabled (FLAGS bit 0)."""
    if not isinstance(sip, Sip):
        return False
    return bool(sip.flags & 1) and max(abs(sip.left_vel), abs(sip.right_vel)) > STALE_REST_RAW


class State(enum.Enum):
    IDLE = "idle"  # not started
    INIT = "init"  # serial: WMS2 written, draining stale input
    SYNC = "sync"  # SYNCn sent, waiting ≤ 1 s for one packet
    SYNC_PAUSE = "sync_pause"  # 80 ms between attempts
    STALE_CLOSE = "stale_close"  # a SIP answered a SYNC: CLOSE(1) sent, draining the window
    STALE_BRAKE = "stale_brake"  # ... from a moving robot: braking it before the CLOSE
    OPEN_PAUSE = "open_pause"  # identity known, 100 ms before OPEN
    CONFIG = "config"  # OPEN sent, CONFIG(1) requested
    BAUD = "baud"  # HOSTBAUD switch in progress
    CONNECTED = "connected"
    CLOSING = "closing"  # stop + ENABLE 0 sent, CLOSE(1) due
    CLOSED = "closed"
    FAILED = "failed"  # handshake gave up
    LOST = "lost"  # link went silent, hung up, or the controller reset


S = State
#: every allowed state change (from → set of to)
TRANSITIONS: dict[State, frozenset[State]] = {
    S.IDLE: frozenset({S.INIT, S.SYNC, S.CLOSED}),
    S.INIT: frozenset({S.SYNC, S.FAILED, S.CLOSED, S.LOST}),
    S.SYNC: frozenset({S.SYNC_PAUSE, S.STALE_CLOSE, S.STALE_BRAKE, S.OPEN_PAUSE, S.FAILED,
                       S.CLOSED, S.LOST}),
    S.STALE_BRAKE: frozenset({S.STALE_CLOSE, S.FAILED, S.CLOSED, S.LOST}),
    S.SYNC_PAUSE: frozenset({S.SYNC, S.FAILED, S.CLOSED, S.LOST}),
    S.STALE_CLOSE: frozenset({S.SYNC_PAUSE, S.FAILED, S.CLOSED, S.LOST}),
    S.OPEN_PAUSE: frozenset({S.CONFIG, S.FAILED, S.CLOSED, S.LOST}),
    S.CONFIG: frozenset({S.BAUD, S.CONNECTED, S.FAILED, S.CLOSING, S.LOST}),
    S.BAUD: frozenset({S.CONNECTED, S.FAILED, S.CLOSING, S.LOST}),
    S.CONNECTED: frozenset({S.CLOSING, S.LOST}),
    S.CLOSING: frozenset({S.CLOSED}),
    S.CLOSED: frozenset(),
    S.FAILED: frozenset({S.CLOSED}),
    S.LOST: frozenset({S.CLOSING, S.CLOSED}),
}
#: states in which OPEN has been sent, so shutdown must stop the robot and CLOSE the session
_OPENED = frozenset({S.CONFIG, S.BAUD, S.CONNECTED, S.LOST})
_HANDSHAKE = frozenset({S.INIT, S.SYNC, S.SYNC_PAUSE, S.STALE_CLOSE, S.STALE_BRAKE,
                        S.OPEN_PAUSE, S.CONFIG, S.BAUD})


# --- events -----------------------------------------------------------------------------------
@fast_init
@dataclass(frozen=True, slots=True)
class Event:
    """Base of everything a :class:`Connection` emits."""


@fast_init
@dataclass(frozen=True, slots=True)
class Send(Event):
    """I/O request: write ``data`` now. ``what`` names it (e.g. ``"SYNC0"``, ``"PULSE"``)."""

    data: bytes
    what: str


@fast_init
@dataclass(frozen=True, slots=True)
class SetBaud(Event):
    """I/O request: change the line speed to ``baud`` (serial links only)."""

    baud: int


@fast_init
@dataclass(frozen=True, slots=True)
class PacketReceived(Event):
    """A valid packet arrived at ``t_s`` (every one, for logging hooks); ``decoded`` as by
    ``arcos.packets.decode_packet``."""

    packet: Packet
    decoded: ServerPacket
    t_s: float


@fast_init
@dataclass(frozen=True, slots=True)
class IdentityReceived(Event):
    identity: Identity


@fast_init
@dataclass(frozen=True, slots=True)
class ConfigReceived(Event):
    config: ConfigPacket
    t_s: float


@fast_init
@dataclass(frozen=True, slots=True)
class SipReceived(Event):
    sip: Sip  # raw units
    packet: Packet
    t_s: float


@fast_init
@dataclass(frozen=True, slots=True)
class Connected(Event):
    identity: Identity
    config: ConfigPacket | None  # None when the robot never answered CONFIG
    params: RobotParams
    baud: int | None  # line speed in use (None on links without one)


@fast_init
@dataclass(frozen=True, slots=True)
class LinkDown(Event):
    """The link is gone: ``reason`` says why (silence, hangup, reset)."""

    reason: str


@fast_init
@dataclass(frozen=True, slots=True)
class RobotReset(Event):
    """The controller sent a reset packet (0xFE/0xFF); a :class:`LinkDown` follows."""

    packet_type: int


@fast_init
@dataclass(frozen=True, slots=True)
class HandshakeFailed(Event):
    """The handshake gave up: ``reason``, what was ``tried`` and what was ``heard``."""

    reason: str
    tried: str
    heard: str


@fast_init
@dataclass(frozen=True, slots=True)
class Closed(Event):
    """The session is over (CLOSE sent, or nothing to close)."""


@dataclass(slots=True)
class ConnectionStats:
    """Counters of one :class:`Connection` (mutable; read them, don't write)."""

    rx_bytes: int = 0
    rx_packets: int = 0
    tx_bytes: int = 0
    tx_packets: int = 0
    sips: int = 0
    keepalives: int = 0
    ignored_packets: int = 0  # valid packets that arrived when nothing wanted them
    sent: Counter[str] = field(default_factory=Counter)  # per named packet, e.g. "SYNC0"
    unexpected: Counter[str] = field(default_factory=Counter)  # "SYNC1 answered with id 0x32"


def _default_params_loader(subclass: str | None) -> RobotParams:
    from .params import load_robot_params  # pure; imported late so tests can inject params

    return load_robot_params(subclass)


def _bare(cmd: int) -> bytes:
    return encode_packet(bytes((cmd,)))


def _name_of(ptype: int) -> str:
    try:
        return PacketType(ptype).name
    except ValueError:
        return f"0x{ptype:02X}"


class Connection:
    """Sans-IO client side of one ARCOS session (see the module docstring).

    Args:
        serial: the link is a serial line (device or pty): do WMS2, the blind CLOSE burst and
            the HOSTBAUD switch. False for TCP and in-memory links.
        baud: the line speed the link was opened at (serial only).
        link_timeout_s: no SIP for this long once OPEN was sent → :class:`LinkDown`.
        keepalive_s: the longest the client may stay silent once connected.
        params: robot parameters to use; ``None`` chooses them by the SYNC2 subclass.
        params_loader: ``subclass -> RobotParams`` (default ``arcos.params.load_robot_params``).
        switch_baud: allow the HOSTBAUD switch (§4.2 step 6).
        close_burst: allow the blind CLOSE burst at five bauds on serial links.
        decoder: a :class:`arcos.codec.Decoder` to use (default: a fresh one).
    """

    def __init__(
        self,
        *,
        serial: bool = False,
        baud: int | None = 9600,
        link_timeout_s: float = 2.0,
        keepalive_s: float = 0.5,
        params: RobotParams | None = None,
        params_loader: Callable[[str | None], RobotParams] | None = None,
        switch_baud: bool = True,
        close_burst: bool = True,
        decoder: Decoder | None = None,
    ) -> None:
        if link_timeout_s <= 0 or keepalive_s <= 0:
            raise ValueError(f"timeouts must be positive, found link_timeout_s={link_timeout_s}, "
                             f"keepalive_s={keepalive_s}")
        self.serial = serial
        self.baud = baud if serial else None
        self.link_timeout_s = link_timeout_s
        self.keepalive_s = keepalive_s
        self.switch_baud = switch_baud
        self.close_burst = close_burst
        self.decoder = decoder if decoder is not None else Decoder()
        self.stats = ConnectionStats()
        self.identity: Identity | None = None
        self.config: ConfigPacket | None = None
        self.params: RobotParams | None = params
        self._params_given = params is not None
        self._params_loader = params_loader or _default_params_loader
        self.state = State.IDLE
        self._deadline: float | None = None
        self._give_up_at: float | None = None
        self._t_start = 0.0
        # sync bookkeeping
        self._step = 0
        self._tries = 0
        self._misses = 0
        self._attempt_t = 0.0
        self._brake_until = 0.0
        # open / config / baud
        self._open_t = 0.0
        self._config_t = 0.0
        self._baud_phase = ""
        self._baud_t0 = 0.0
        self._baud_old: int | None = None
        self._baud_new: int | None = None
        # connected
        self._last_tx = 0.0
        self._last_sip = 0.0
        self._repeat: tuple[bytes, str] | None = None
        self.lost_reason: str | None = None

    # --- public API -----------------------------------------------------------------------
    @property
    def is_connected(self) -> bool:
        return self.state is State.CONNECTED

    @property
    def is_done(self) -> bool:
        """True once nothing more will happen (closed, failed)."""
        return self.state in (State.CLOSED, State.FAILED)

    def start(self, now: float, *, give_up_after_s: float | None = None) -> list[Event]:
        """Begin the handshake at ``now``; optionally give up after ``give_up_after_s``."""
        self._require({State.IDLE}, "start")
        self._t_start = now
        self._give_up_at = None if give_up_after_s is None else now + give_up_after_s
        out: list[Event] = []
        self.decoder.reset()
        if self.serial:
            self._goto(State.INIT, now + INIT_DRAIN_S)
            self._emit_send(out, WMS2, "WMS2", now)
        else:
            self._begin_attempt(out, now, step=0)
        return out

    def next_deadline(self) -> float | None:
        """The latest time :meth:`tick` must be called (``None``: only on new data)."""
        d = self._deadline
        if self._give_up_at is not None and self.state in _HANDSHAKE:
            d = self._give_up_at if d is None else min(d, self._give_up_at)
        return d

    def receive_data(self, data: bytes, now: float) -> list[Event]:
        """Feed bytes received at ``now``; returns the events they (and the time) cause."""
        out: list[Event] = []
        if data:
            self.stats.rx_bytes += len(data)
        if self.state in (State.CLOSED, State.FAILED, State.IDLE):
            return out
        for pkt in self.decoder.feed(data, now):
            self.stats.rx_packets += 1
            self._on_packet(out, pkt, now)
        if self.state is State.CONNECTED:  # what _on_time does first in this state
            self._connected_time(out, now)
        else:
            self._on_time(out, now)
        return out

    def tick(self, now: float) -> list[Event]:
        """Let time pass to ``now`` (timeouts, retries, keep-alive)."""
        out: list[Event] = []
        if self.state not in (State.CLOSED, State.FAILED, State.IDLE):
            self._on_time(out, now)
        return out

    def send(self, data: bytes, now: float, *, what: str = "command",
             sticky: bool | None = None) -> list[Event]:
        """Queue application command bytes (connected only).

        Args:
            data: one or more framed command packets.
            what: a name for logs and stats.
            sticky: True → these bytes become the keep-alive repeat (a velocity setpoint);
                False → forget the repeat (MOVE, DHEAD, ESTOP must not be repeated); None →
                leave it (limits, ENABLE, SONAR...).

        Raises:
            LinkLost: the link is already down.
            ArcosError: not connected (yet or any more).
        """
        if self.state is State.LOST:
            raise LinkLost(f"cannot send {what}: link is down ({self.lost_reason})")
        self._require({State.CONNECTED}, f"send {what}")
        out: list[Event] = []
        if sticky is True:
            self._repeat = (bytes(data), what)
        elif sticky is False:
            self._repeat = None
        self._emit_send(out, data, what, now)
        return out

    def link_lost(self, reason: str, now: float) -> list[Event]:
        """Tell the machine the I/O layer saw the link die (EOF, reset)."""
        out: list[Event] = []
        if self.state in _HANDSHAKE or self.state is State.CONNECTED:
            self._lose(out, reason)
        return out

    def close(self, now: float) -> list[Event]:
        """Shut down: VEL 0 + RVEL 0, ENABLE 0, then CLOSE(1) after 100 ms (if OPEN was sent).

        Idempotent; before OPEN (or after a failure) there is nothing to send.
        """
        out: list[Event] = []
        if self.state in (State.CLOSED, State.CLOSING):
            return out
        if self.state in _OPENED:
            self._emit_send(out, cmds.vel(0.0) + cmds.rvel(0.0), "stop", now)
            self._emit_send(out, cmds.enable(False), "ENABLE 0", now)
            self._goto(State.CLOSING, now + CLOSE_PAUSE_S)
        else:
            self._goto(State.CLOSED, None)
            out.append(Closed())
        return out

    # --- internals: state changes ---------------------------------------------------------
    def _require(self, states: set[State], action: str) -> None:
        if self.state not in states:
            raise ArcosError(f"cannot {action} now",
                             expected=" or ".join(sorted(s.value for s in states)),
                             found=self.state.value)

    def _goto(self, new: State, deadline: float | None) -> None:
        if new is not self.state and new not in TRANSITIONS[self.state]:
            raise AssertionError(f"illegal transition {self.state.value} -> {new.value}")
        if new is not self.state:
            log.debug("arcos state", old=self.state.value, new=new.value)
        self.state = new
        self._deadline = deadline

    def _emit_send(self, out: list[Event], data: bytes, what: str, now: float) -> None:
        out.append(Send(bytes(data), what))
        self.stats.tx_bytes += len(data)
        self.stats.tx_packets += data.count(HEADER) if what != "WMS2" else 0
        if self.state in _HANDSHAKE or self.state is State.IDLE:
            self.stats.sent[what] += 1
        self._last_tx = now

    def _lose(self, out: list[Event], reason: str) -> None:
        self.lost_reason = reason
        if self.state in _HANDSHAKE:
            self._fail(out, f"link lost during the handshake: {reason}")
            return
        self._goto(State.LOST, None)
        log.info("arcos link lost", reason=reason)
        out.append(LinkDown(reason))

    # --- internals: packets ---------------------------------------------------------------
    def _decode(self, pkt: Packet) -> ServerPacket:
        return decode_packet(pkt)

    def _on_packet(self, out: list[Event], pkt: Packet, now: float) -> None:  # noqa: C901 - by packet type and state
        st = self.state
        decoded = self._decode(pkt)
        out.append(PacketReceived(pkt, decoded, now))  # every valid packet, for logging hooks
        if st is State.CONNECTED and pkt.type in _SIP_TYPE_BYTES:  # the steady state, first
            self._last_sip = now
            self.stats.sips += 1
            if isinstance(decoded, Sip):
                out.append(SipReceived(decoded, pkt, now))
            return
        if st in (State.INIT, State.SYNC_PAUSE, State.OPEN_PAUSE):
            self.stats.ignored_packets += 1  # stale input / late replies: drained
            return
        if st is State.SYNC:
            self._on_sync_reply(out, pkt, now)
            return
        if st is State.STALE_CLOSE:
            if pkt.type in SIP_TYPES:
                self._emit_send(out, cmds.close(1), "CLOSE", now)
            else:
                self.stats.ignored_packets += 1
            return
        if st is State.STALE_BRAKE:
            if pkt.type not in SIP_TYPES:
                self.stats.ignored_packets += 1
            elif not _moving(decoded):
                log.info("arcos stale session at rest: closing it")
                self._stale_close(out, now)
            elif now - self._last_tx >= STALE_BRAKE_RESEND_S:
                self._emit_send(out, cmds.vel(0.0) + cmds.rvel(0.0), "STOP", now)
            return
        if st in (State.CLOSING, State.LOST):
            return
        if pkt.type in RESET_TYPES:
            out.append(RobotReset(pkt.type))
            self._lose(out, f"the controller reported a reset (packet 0x{pkt.type:02X})")
            return
        if pkt.type in SIP_TYPES:
            self._last_sip = now
            self.stats.sips += 1
            if isinstance(decoded, Sip):
                out.append(SipReceived(decoded, pkt, now))
        elif isinstance(decoded, ConfigPacket):
            self.config = decoded
            out.append(ConfigReceived(decoded, now))
        if st is State.CONFIG and pkt.type == PacketType.CONFIG:
            self._after_config(out, now)
        elif st is State.BAUD and self._baud_phase in ("switched", "probing"):
            log.info("arcos baud switched", baud=self._baud_new)
            self.baud = self._baud_new
            self._finish(out, now)

    def _on_sync_reply(self, out: list[Event], pkt: Packet, now: float) -> None:
        step = self._step
        if pkt.type == step:
            if step < 2:
                self._step = step + 1
                self._goto(State.SYNC_PAUSE, now + SYNC_PAUSE_S)
                return
            ident = decode_packet(pkt)
            self.identity = ident if isinstance(ident, Identity) else Identity("", "", "")
            log.info("arcos identity", identity=repr(self.identity))
            out.append(IdentityReceived(self.identity))
            self._goto(State.OPEN_PAUSE, now + OPEN_PAUSE_S)
            return
        self.stats.unexpected[f"SYNC{step} answered with id 0x{pkt.type:02X}"] += 1
        if pkt.type in SIP_TYPES:
            # a session is still open from an earlier client: close it, then re-sync (§4.4)
            sip = decode_packet(pkt)
            if _moving(sip):  # but brake it first: CLOSE cuts the motors and it would coast
                assert isinstance(sip, Sip)
                log.warning("arcos stale session still moving: braking before the CLOSE",
                            left_vel=sip.left_vel, right_vel=sip.right_vel)
                self._emit_send(out, cmds.vel(0.0) + cmds.rvel(0.0), "STOP", now)
                self._brake_until = now + STALE_BRAKE_MAX_S
                self._goto(State.STALE_BRAKE, now + STALE_BRAKE_RESEND_S)
                return
            log.info("arcos closing a stale session", reply=f"0x{pkt.type:02X}")
            self._stale_close(out, now)
            return
        # 0xFF ("correct syncCount") and any other id: back to SYNC0
        self._step = 0
        self._goto(State.SYNC_PAUSE, now + SYNC_PAUSE_S)

    def _stale_close(self, out: list[Event], now: float) -> None:
        self._emit_send(out, cmds.close(1), "CLOSE", now)
        self._step = 0
        self._goto(State.STALE_CLOSE, max(now, self._attempt_t + STALE_WINDOW_S))

    # --- internals: time ------------------------------------------------------------------
    def _on_time(self, out: list[Event], now: float) -> None:
        # Loop: one call may cross several deadlines (e.g. a coarse tick in tests).
        for _ in range(64):
            if (self._give_up_at is not None and self.state in _HANDSHAKE
                    and now >= self._give_up_at):
                self._fail(out, f"gave up after {self._give_up_at - self._t_start:.1f} s")
                return
            st = self.state
            if st is State.CONNECTED:
                self._connected_time(out, now)
                return
            if self._deadline is None or now < self._deadline:
                return
            self._expire(out, self._deadline)

    def _expire(self, out: list[Event], t: float) -> None:
        """The current state's deadline ``t`` has passed; act as if at time ``t``."""
        st = self.state
        if st is State.INIT or st is State.SYNC_PAUSE:
            self._begin_attempt(out, t, step=self._step if st is State.SYNC_PAUSE else 0)
        elif st is State.SYNC:
            self._miss(out, t)
        elif st is State.STALE_CLOSE:
            self._goto(State.SYNC_PAUSE, t + SYNC_PAUSE_S)
        elif st is State.STALE_BRAKE:
            if t >= self._brake_until:
                log.warning("arcos stale session still moving after braking: closing it",
                            braked_s=STALE_BRAKE_MAX_S)
                self._stale_close(out, t)
            else:
                self._emit_send(out, cmds.vel(0.0) + cmds.rvel(0.0), "STOP", t)
                self._deadline = min(t + STALE_BRAKE_RESEND_S, self._brake_until)
        elif st is State.OPEN_PAUSE:
            self._open(out, t)
        elif st is State.CONFIG:
            if t >= self._open_t + CONFIG_GIVE_UP_S:
                log.warning("arcos no CONFIG packet; using parameter-file limits")
                self._after_config(out, t)
            else:
                self._emit_send(out, cmds.config_request(1), "CONFIG", t)
                self._config_t = t
                self._deadline = min(t + CONFIG_RETRY_S, self._open_t + CONFIG_GIVE_UP_S)
        elif st is State.BAUD:
            self._baud_time(out, t)
        elif st is State.CLOSING:
            self._emit_send(out, cmds.close(1), "CLOSE", t)
            self._goto(State.CLOSED, None)
            out.append(Closed())
        else:  # pragma: no cover - states without deadlines
            self._deadline = None

    def _begin_attempt(self, out: list[Event], now: float, *, step: int) -> None:
        if self._tries >= TRY_LIMIT:
            self._fail(out, f"no handshake after {TRY_LIMIT} attempts")
            return
        self._step = step
        self._tries += 1
        self._attempt_t = now
        self._goto(State.SYNC, now + SYNC_REPLY_TIMEOUT_S)
        self._emit_send(out, _bare(Command.SYNC0 + step), f"SYNC{step}", now)

    def _miss(self, out: list[Event], now: float) -> None:
        self._misses += 1
        log.info("arcos no packet", step=f"SYNC{self._step}", misses=self._misses)
        m, tries = self._misses, self._tries
        if (m > MISS_LIMIT and m >= tries) or m > MISS_HARD_LIMIT:
            self._fail(out, "no robot responding")
            return
        if (m == CLOSE_BURST_MISS and m >= tries and self.serial and self.close_burst
                and self.baud is not None):
            # maybe a robot still open at another speed: CLOSE at each host baud (§4.2 step 2)
            for b in CLOSE_BURST_BAUDS:
                out.append(SetBaud(b))
                self._emit_send(out, cmds.close(1), "CLOSE", now)
            out.append(SetBaud(self.baud))
        if m > DISLODGE_AFTER_MISSES:
            self._emit_send(out, cmds.open_(1), "OPEN", now)  # connected-but-not-open robot
        self._step = 0
        self._goto(State.SYNC_PAUSE, now + SYNC_PAUSE_S)

    def _open(self, out: list[Event], now: float) -> None:
        self._emit_send(out, cmds.open_(1), "OPEN", now)
        self._open_t = now
        self._last_sip = now  # the link timer runs from OPEN
        if not self._params_given:
            self.params = self._params_loader(_subclass_of(self.identity))
        # accessory packet streams the param file asks for (§4.2 step 4; false for PowerBot)
        if self.params is not None and self.params.request_io_packets:
            self._emit_send(out, cmds.iorequest(2), "IOREQUEST", now)
        if self.params is not None and self.params.request_encoder_packets:
            self._emit_send(out, cmds.encoder(2), "ENCODER", now)
        self._goto(State.CONFIG, min(now + CONFIG_RETRY_S, now + CONFIG_GIVE_UP_S))
        self._emit_send(out, cmds.config_request(1), "CONFIG", now)
        self._config_t = now

    def _after_config(self, out: list[Event], now: float) -> None:
        target = self._switch_target()
        if target is None:
            self._finish(out, now)
            return
        self._baud_old, self._baud_new = self.baud, target
        self._baud_t0 = now
        self._baud_phase = "sent"
        self._goto(State.BAUD, now + BAUD_STEP_S)
        self._emit_send(out, cmds.hostbaud(target), "HOSTBAUD", now)

    def _switch_target(self) -> int | None:
        if not (self.serial and self.switch_baud and self.config is not None
                and self.baud is not None):
            return None
        if self.config.auto_baud != 2:  # ARIA switches only on AutoBaud 2
            return None
        target = self.params.switch_to_baud if self.params is not None else 0
        if target not in HOSTBAUD_CODES or target <= self.baud:
            return None
        return int(target)

    def _baud_time(self, out: list[Event], t: float) -> None:
        if self._baud_phase == "sent":
            self.decoder.reset()  # bytes from now on arrive at the new speed
            out.append(SetBaud(int(self._baud_new or 0)))
            self._baud_phase = "switched"
            self._deadline = t + BAUD_STEP_S
        elif self._baud_phase == "switched":
            self._emit_send(out, cmds.pulse(), "PULSE", t)
            self._baud_phase = "probing"
            self._deadline = t + BAUD_PROBE_S
        elif t >= self._baud_t0 + BAUD_GIVE_UP_S:
            log.warning("arcos controller did not switch baud", tried=self._baud_new,
                        back_to=self._baud_old)
            self.decoder.reset()
            out.append(SetBaud(int(self._baud_old or 0)))
            self.baud = self._baud_old
            self._finish(out, t)
        else:
            self._emit_send(out, cmds.pulse(), "PULSE", t)
            self._deadline = min(t + BAUD_PROBE_S, self._baud_t0 + BAUD_GIVE_UP_S)

    def _finish(self, out: list[Event], now: float) -> None:
        self._emit_send(out, cmds.batteryinfo(1), "BATTERYINFO", now)
        if self.config is None:
            self._emit_send(out, cmds.config_request(1), "CONFIG", now)
        self._goto(State.CONNECTED, None)
        self._last_sip = max(self._last_sip, now)  # ARIA resets its timeout clocks here
        log.info("arcos connected", identity=repr(self.identity), baud=self.baud,
                 config=self.config is not None)
        assert self.identity is not None and self.params is not None  # set by SYNC2 and OPEN
        out.append(Connected(self.identity, self.config, self.params, self.baud))
        self._set_connected_deadline()

    def _set_connected_deadline(self) -> None:
        self._deadline = min(self._last_sip + self.link_timeout_s,
                             self._last_tx + KEEPALIVE_FRACTION * self.keepalive_s)

    def _connected_time(self, out: list[Event], now: float) -> None:
        silent = now - self._last_sip
        if silent >= self.link_timeout_s:
            self._lose(out, f"no SIP for {silent:.2f} s (link timeout {self.link_timeout_s} s)")
            return
        if now >= self._last_tx + KEEPALIVE_FRACTION * self.keepalive_s:
            data, what = self._repeat if self._repeat else (cmds.pulse(), "PULSE")
            self.stats.keepalives += 1
            self._emit_send(out, data, what, now)
        self._set_connected_deadline()

    # --- internals: failure ---------------------------------------------------------------
    def _fail(self, out: list[Event], reason: str) -> None:
        tried, heard = self.describe_attempts()
        self._goto(State.FAILED, None)
        log.info("arcos handshake failed", reason=reason, tried=tried, heard=heard)
        out.append(HandshakeFailed(reason, tried, heard))

    def describe_attempts(self) -> tuple[str, str]:
        """(what was tried, what was heard), as the handshake error reports them."""
        sent = self.stats.sent
        parts = [f"{name} ×{n}" for name, n in sent.items() if name != "WMS2"]
        tried = ", ".join(parts) if parts else "nothing"
        if sent.get("SYNC0") and self._misses:
            tried += f" ({SYNC_REPLY_TIMEOUT_S:g} s reply timeout, {self._misses} unanswered)"
        rej = {k: v for k, v in self.decoder.rejected.items() if v}
        s = self.stats
        if s.rx_bytes == 0:
            heard = "nothing"
        elif s.rx_packets == 0:
            heard = f"{s.rx_bytes} bytes of garbage, 0 valid packets"
            if rej:
                heard += " (" + ", ".join(f"{k} {v}" for k, v in rej.items()) + ")"
        else:
            heard = f"{s.rx_bytes} bytes, {s.rx_packets} valid packets"
            if s.unexpected:
                heard += "; " + "; ".join(
                    f"{what}" + (f" ×{n}" if n > 1 else "") for what, n in s.unexpected.items())
        return tried, heard


def _subclass_of(identity: Identity | None) -> str | None:
    if identity is None or not identity.subclass:
        return None
    return identity.subclass.lower()
