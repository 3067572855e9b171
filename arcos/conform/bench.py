"""The conformance bench: holds the run's one link and the clock, records every packet, stops
the robot.

A check never touches a transport: it asks the :class:`Bench` for a :class:`RawLink` (bytes
in, timestamped packets out: for the handshake and session-level checks that must misbehave
on purpose) or a :class:`Session` (a connected :class:`~arcos.client.ArcosClient`, ARIA's
handshake, keep-alive and SI states), sends command bytes through it and judges the packets
it collects. Time comes from the injected clock and passes only while the bench reads from a
link, so the same checks run in real time against a robot and on the virtual clock of
``sim.lockstep`` in tests.

One link for the whole run. The bench opens the robot's link once and lends it to every raw
link and session; nothing a check does closes it. A real serial robot has one port and many
sessions, and MobileSim/AMRISim serve one TCP client and then leave their port (§9.1, §9.3),
so a link per check could judge neither. Sessions are separated by CLOSE and a new
SYNC0-SYNC2 on the same link. The session the first handshake opened is kept across checks
(stopped, motors disabled and at rest between them) for as long as no check needs the sync
wait, so a server that serves one session per connection (AMRISim) is still judged on
everything one session can show. :meth:`Bench.run` runs the checks in the phases of
:data:`~arcos.conform.core.PHASES`: those sharing the run's session, the malformed-input ones
(each followed by a health probe, :meth:`Bench._health`: a server they wedged gets a new
link), the one that ends the session with CLOSE, and those that need new handshakes. When
the server hangs up (or goes silent on CLOSE) the bench opens the URL again for up to
``reopen_s``, and a reopened link must answer a handshake; if nothing does, the remaining
checks are ``skip`` (after CLOSE) or ``error`` (otherwise) with the reason
(:class:`LinkGone`). A client that "vanishes" is emulated on the held link
by going silent past the watchdog (:meth:`RawLink.vanish`).

Safety (every exit path, exceptions and Ctrl-C included):

* after every check the run's session is brought to rest (VEL 0 + RVEL 0, three SIPs at
  rest) and its motors disabled (ENABLE 0, FLAGS bit 0 clear); it is closed through
  :meth:`ArcosClient.close` (stop, wait for rest, ENABLE 0, CLOSE(1), as the daemon does)
  before a raw link, at the end of the run and by :meth:`Bench.close`;
* a :class:`RawLink` that sent OPEN is closed the same way by hand (VEL 0 + RVEL 0, wait for
  rest, ENABLE 0, 100 ms, CLOSE(1)) unless the check closed it itself or let it vanish;
* checks marked ``motion`` are skipped without ``allow_motion``; with it, the motion sizes
  come from :meth:`Bench.motion_limits` (CONFIG and parameter-file limits, whichever is
  lower) and ``warn_motion`` is called once, before the first one.
"""

from __future__ import annotations

import contextlib
import math
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from typing import NoReturn

from .. import commands as cmds
from ..client import ArcosClient
from ..clock import Clock
from ..codec import Decoder, Packet
from ..constants import SIP_TYPES, PacketType
from ..errors import ArcosError, ConnectError, LinkLost, TransportError
from ..limits import Limits
from ..packets import ConfigPacket, Identity, ServerPacket, Sip, decode_packet
from ..params import RobotParams
from ..rest import REST_V_M_S, REST_W_RAD_S
from ..transport import Transport
from ..units import RobotState
from .core import PHASE_MALFORMED, Check, CheckResult, ConformError, Outcome, Result

__all__ = ["Bench", "Clock", "CloseSeen", "LinkGone", "MotionLimits", "RawLink", "Rx", "Session",
           "WireRecord"]

SYNC_REPLY_TIMEOUT_S = 1.0   # ARIA waits this long for each SYNC reply (spec §4.2 step 2)
STOP_WAIT_S = 5.0            # longest wait for the robot to come to rest before ENABLE 0
REOPEN_S = 5.0               # after a hangup, how long the URL is tried again (every 0.25 s;
                             # AMRISim retries its port 2 s and 4 s after a client leaves)
HEALTH_S = 1.0               # after a malformed-input check: CONFIG must come back this soon
DRAIN_MAX_S = 0.5            # before a raw link: read (and record) leftovers at most this long
VANISH_MARGIN_S = 0.5        # a vanished client stays silent this long past the watchdog


class LinkGone(ConformError):
    """The server hung up on CLOSE and accepts no new link: the check cannot run (skip)."""


@dataclass(slots=True)
class Rx:
    """One packet received at ``t`` (bench clock), decoded; ``state`` for SIPs in a session."""

    t: float
    packet: Packet
    decoded: ServerPacket
    state: RobotState | None = None

    @property
    def type(self) -> int:
        return self.packet.type

    @property
    def is_sip(self) -> bool:
        return self.packet.type in SIP_TYPES

    @property
    def sip(self) -> Sip | None:
        return self.decoded if isinstance(self.decoded, Sip) else None


@dataclass(frozen=True, slots=True)
class WireRecord:
    """For the packet log: ``kind`` is ``rx``, ``tx`` or ``check`` (a check starts; ``note`` =
    its id) or ``result`` (``note`` = "id result detail")."""

    kind: str
    t: float
    raw: bytes = b""
    note: str = ""


@dataclass(frozen=True, slots=True)
class MotionLimits:
    """Sizes of the bounded test motions (SI), already capped by the robot's limits."""

    v_m_s: float          # test speed (0.1 m/s, or half the robot's max if lower)
    w_rad_s: float        # test turn rate (15 deg/s, or half the max)
    turn_rad: float       # test heading change (15 deg)
    move_m: float         # test MOVE distance (0.1 m)
    v_max_m_s: float
    w_max_rad_s: float


@dataclass(frozen=True, slots=True)
class CloseSeen:
    """What followed the CLOSE(1) that ended a session (:meth:`Bench.close_observed`)."""

    t_close: float
    after: list[Rx]       # packets received after the CLOSE
    hung_up: bool         # the server closed the link (MobileSim/AMRISim on TCP, §9.3)


def _rx(r: WireRecord) -> Rx:
    """A recorded packet as an :class:`Rx` (its first framed packet)."""
    pkt = _packets(r.raw)[0]
    return Rx(r.t, pkt, decode_packet(pkt))


class _HeldLink:
    """The run's one transport, lent to raw links and sessions: ``close()`` does nothing (the
    bench closes the real one); a hangup is remembered (``lost``), with whether it followed a
    CLOSE the bench or a check sent (``after_close``)."""

    def __init__(self, transport: Transport) -> None:
        self.transport = transport
        self.url = transport.url
        self.is_serial = transport.is_serial
        #: the line speed it was opened at: a session's HOSTBAUD is undone after its CLOSE
        self.start_baud = transport.baud if transport.is_serial else None
        self.lost: str | None = None
        self.close_sent = False
        self.after_close = False
        self.reset = False      # the bench dropped it on purpose (a wedged server)

    @property
    def baud(self) -> int:
        return self.transport.baud

    def _gone(self, exc: LinkLost) -> None:
        if self.lost is None:
            self.lost = str(exc) or "hangup"
            self.after_close = self.close_sent

    def write(self, data: bytes) -> None:
        if self.lost is not None:
            raise LinkLost(f"{self.url}: {self.lost}")
        try:
            self.transport.write(data)
        except LinkLost as exc:
            self._gone(exc)
            raise
        if _has_close(data):
            self.close_sent = True
        elif self.close_sent and _has_command(data, (0,)):
            self.close_sent = False   # SYNC0: a new handshake; a later hangup is not CLOSE's

    def read(self, timeout_s: float) -> bytes:
        if self.lost is not None:
            raise LinkLost(f"{self.url}: {self.lost}")
        try:
            return self.transport.read(timeout_s)
        except LinkLost as exc:
            self._gone(exc)
            raise

    def set_baud(self, baud: int) -> None:
        self.transport.set_baud(baud)

    def close(self) -> None:
        """Lent links are never closed by their borrower."""


def _packets(data: bytes) -> list[Packet]:
    return Decoder(inter_byte_timeout_s=math.inf).feed(data, 0.0)


def _has_close(data: bytes) -> bool:
    """A CLOSE with its argument (ARIA's form; bare, command 2 is SYNC2)."""
    return any(p.type == 2 and p.payload for p in _packets(data))


def _has_command(data: bytes, numbers: tuple[int, ...]) -> bool:
    return any(p.type in numbers for p in _packets(data))


class RawLink:
    """A bare link: the check writes bytes, the bench collects and timestamps the packets."""

    def __init__(self, bench: Bench, transport: Transport) -> None:
        self.bench = bench
        self.transport = transport
        self.decoder = Decoder(inter_byte_timeout_s=math.inf)
        self.eof = False
        self.opened = False     # OPEN was sent: the stop path must run at the end
        self.closed = False     # CLOSE was sent after the last OPEN
        self.synced = False     # an identity answered SYNC2 and neither OPEN nor CLOSE followed
        self.received: list[Rx] = []

    def send(self, data: bytes, what: str = "raw") -> float:
        """Write ``data``; returns the time it was written."""
        t = self.bench.clock.now()
        if self.eof:
            return t
        try:
            self.transport.write(data)
        except LinkLost:
            self.eof = True
            return t
        self.bench.records.append(WireRecord("tx", t, bytes(data), what))
        if what == "OPEN":
            self.opened, self.closed, self.synced = True, False, False
        elif what == "CLOSE":
            self.closed, self.synced = True, False
        return t

    def collect(self, duration_s: float,
                until: Callable[[Rx], bool] | None = None) -> list[Rx]:
        """Packets received during ``duration_s`` (less when ``until`` matches one; that one
        is the last returned). A hangup ends the collection early and sets :attr:`eof`."""
        clock = self.bench.clock
        end = clock.now() + max(0.0, duration_s)
        got: list[Rx] = []
        while not self.eof:
            now = clock.now()
            if now >= end:
                break
            try:
                data = self.transport.read(end - now)
            except LinkLost:
                self.eof = True
                break
            if not data:
                continue
            t = clock.now()
            for pkt in self.decoder.feed(data, t):
                rx = Rx(t, pkt, decode_packet(pkt))
                self.bench.records.append(WireRecord("rx", t, pkt.raw))
                got.append(rx)
                self.received.append(rx)
                if until is not None and until(rx):
                    return got
        return got

    def sync(self, n: int, timeout_s: float = SYNC_REPLY_TIMEOUT_S) -> tuple[Rx | None, float]:
        """Send bare SYNCn; the first packet back within ``timeout_s`` and the send time."""
        t = self.send(cmds.encode_command(n), f"SYNC{n}")
        got = self.collect(timeout_s, until=lambda rx: True)
        if n == 2 and got and got[0].type == 2:
            self.synced = True
        return (got[0] if got else None), t

    def handshake(self) -> Identity | None:
        """SYNC0, SYNC1, SYNC2 with one retry from SYNC0; the identity, or None."""
        for _ in range(2):
            ok = True
            for n in (0, 1, 2):
                rx, _t = self.sync(n)
                if rx is None or rx.type != n:
                    ok = False
                    break
                if n == 2 and isinstance(rx.decoded, Identity):
                    return rx.decoded
            if not ok:
                self.collect(0.1)
        return None

    def vanish(self) -> float:
        """Emulate a client that vanished without CLOSE, on the held link: send nothing for
        the watchdog time + :data:`VANISH_MARGIN_S` (what arrives is recorded), and leave the
        session open (no stop path at the end). Returns how long it stayed silent."""
        self.opened = False
        quiet = self.bench.watchdog_s + VANISH_MARGIN_S
        self.collect(quiet)
        return quiet

    def finish(self) -> None:
        """The stop path for a raw session the check left open (or CLOSE(1) after a bare
        identity exchange). The link itself stays open (the bench holds it)."""
        if self.opened and not self.closed and not self.eof:
            vel_conv = self.bench.params.vel_conv if self.bench.params else 1.0
            self.send(cmds.vel(0.0) + cmds.rvel(0.0), "stop")

            def at_rest(rx: Rx) -> bool:
                sip = rx.sip
                return sip is not None and max(abs(sip.left_vel), abs(sip.right_vel)) \
                    * vel_conv / 1000.0 < REST_V_M_S

            self.collect(STOP_WAIT_S, until=at_rest)
            self.send(cmds.enable(False), "ENABLE 0")
            self.collect(0.1)
            self.send(cmds.close(1), "CLOSE")
            self.collect(0.2)
        elif self.synced and not self.eof:
            # identity given, no OPEN: back to the sync wait as ARIA does when it gives
            # up after SYNC2 (CLOSE(1); a bare 2 would be SYNC2 again)
            self.send(cmds.close(1), "CLOSE")
            self.collect(0.1)


class Session:
    """One check's view of the run's connected :class:`ArcosClient`: every packet the bench
    records, and those that arrived during the check in :attr:`received`."""

    def __init__(self, bench: Bench, client: ArcosClient) -> None:
        self.bench = bench
        self.client = client
        self.received: list[Rx] = []
        client.on_rx, client.on_tx, client.on_sip = self._on_rx, self._on_tx, self._on_sip

    @property
    def state(self) -> RobotState | None:
        return self.client.state

    def send(self, data: bytes, what: str = "raw") -> float:
        """Write command bytes (no clamping); returns the time."""
        t = self.bench.clock.now()
        self.client.send_raw(data, what)
        return t

    def collect(self, duration_s: float,
                until: Callable[[Rx], bool] | None = None) -> list[Rx]:
        """As :meth:`RawLink.collect`; the keep-alive goes on (unless the session was opened
        with ``keepalive=False``). Raises :class:`LinkLost` when the link dies."""
        clock = self.bench.clock
        start = len(self.received)
        scan = start
        end = clock.now() + max(0.0, duration_s)
        while True:
            now = clock.now()
            if now >= end:
                break
            self.client.poll(end - now)
            if until is not None:
                while scan < len(self.received):
                    scan += 1
                    if until(self.received[scan - 1]):
                        return self.received[start:scan]
        return self.received[start:]

    def sips(self, duration_s: float) -> list[RobotState]:
        return [rx.state for rx in self.collect(duration_s) if rx.state is not None]

    def wait_state(self, pred: Callable[[RobotState], bool],
                   timeout_s: float) -> RobotState | None:
        """The first SIP state within ``timeout_s`` that satisfies ``pred`` (None: none did)."""
        got = self.collect(timeout_s, until=lambda rx: rx.state is not None and pred(rx.state))
        last = got[-1].state if got else None
        return last if last is not None and pred(last) else None

    def enable(self) -> bool:
        """ENABLE 1 and wait (≤ 0.5 s) for FLAGS to show the motors on."""
        self.send(cmds.enable(True), "ENABLE 1")
        return self.wait_state(lambda s: s.motors_enabled, 0.5) is not None

    def settle(self) -> None:
        """After every check: if the motors are on or a wheel turns, send VEL 0 + RVEL 0 and
        wait (≤ 5 s) for three SIPs in a row at rest, so that ENABLE 0 never lets a slowly
        creeping robot coast (wheel speeds jitter near zero); then ENABLE 0 and wait (≤ 5
        cycles) for FLAGS bit 0 to clear. The session stays open for the next check."""
        if not self.client.is_connected:
            return
        st = self.state
        if st is None or not (st.motors_enabled or _moving(st)):
            return
        self.send(cmds.vel(0.0) + cmds.rvel(0.0), "stop")
        run = 0
        end = self.bench.clock.now() + STOP_WAIT_S
        while run < 3 and self.bench.clock.now() < end:
            for x in self.sips(min(0.2, max(0.0, end - self.bench.clock.now()))):
                run = 0 if _moving(x) else run + 1
        if self.state is not None and self.state.motors_enabled:
            self.send(cmds.enable(False), "ENABLE 0")
            self.wait_state(lambda x: not x.motors_enabled, 5 * self.bench.sip_cycle_s)

    def _on_rx(self, packet: Packet, t: float) -> None:
        self.bench.records.append(WireRecord("rx", t, packet.raw))
        self.received.append(Rx(t, packet, decode_packet(packet)))

    def _on_sip(self, state: RobotState) -> None:
        if self.received and self.received[-1].is_sip:
            self.received[-1].state = state

    def _on_tx(self, data: bytes, t: float, what: str) -> None:
        self.bench.records.append(WireRecord("tx", t, bytes(data)))


def _moving(st: RobotState) -> bool:
    """Either wheel or the turn rate at or above ``arcos.rest``'s limits."""
    return (max(abs(st.left_m_s), abs(st.right_m_s)) >= REST_V_M_S
            or abs(st.w_rad_s) >= REST_W_RAD_S)


class Bench:
    """Runs checks against one robot over one link (see the module docstring).

    Args:
        open_link: opens the link to the robot (a URL's transport; ``robot.transport`` of a
            ``sim.lockstep.LockstepRobot``). Called once for the run, and again only when the
            server hung up (after CLOSE, as MobileSim and AMRISim on TCP).
        clock: ``now()`` in monotonic seconds; must be the clock the links' reads advance.
        url: for messages and the report.
        allow_motion: run the checks that move the robot.
        allow_long_drive: also run the checks that drive tens of metres (position wrap).
        warn_motion: called once with a line naming the motion, before the first motion.
        connect_timeout_s: handshake limit of each session.
        reopen_s: after a hangup, how long ``open_link`` is retried before the server counts
            as accepting no new link.
    """

    def __init__(self, open_link: Callable[[], Transport], *, clock: Clock, url: str,
                 allow_motion: bool = False, allow_long_drive: bool = False,
                 warn_motion: Callable[[str], None] | None = None,
                 connect_timeout_s: float = 10.0, reopen_s: float = REOPEN_S) -> None:
        self.open_link = open_link
        self.clock = clock
        self.url = url
        self.allow_motion = allow_motion
        self.allow_long_drive = allow_long_drive
        self.warn_motion = warn_motion
        self.connect_timeout_s = connect_timeout_s
        self.reopen_s = reopen_s
        self.records: list[WireRecord] = []
        self.identity: Identity | None = None
        self.config: ConfigPacket | None = None
        self.params: RobotParams | None = None
        self.limits: Limits | None = None
        self.serial = False
        self.baud: int | None = None
        self.cache: dict[str, list[Rx]] = {}
        self._warned = False
        self._link: _HeldLink | None = None
        self._client: ArcosClient | None = None
        self._gone: str | None = None     # why no link can be opened any more
        self._gone_on_close = False       # ... because the server hung up on CLOSE
        self._unverified = False          # the link was reopened and no handshake done yet
        self._reopen: tuple[str, bool] = ("", False)   # why it was, and whether on CLOSE
        #: the stop path of a session is running (a signal handler lets it finish)
        self.stopping = False
        #: how often ``open_link`` opened a link (1 for a run the server never hung up on)
        self.links_opened = 0
        #: hangups of the held link, and how many followed a CLOSE
        self.hangups = 0
        self.hangups_after_close = 0
        #: checks after which the server stopped answering (the link was then opened anew)
        self.wedged_by: list[str] = []
        #: the packets of the run's first handshake and the SIPs after its OPEN (the
        #: handshake checks judge ARIA's own sequence from these)
        self.first_session: list[WireRecord] = []

    # ------------------------------------------------------------------ what the robot said
    @property
    def sip_cycle_s(self) -> float:
        ms = self.config.sip_cycle_ms if self.config is not None else None
        return (ms or 100) / 1000.0

    @property
    def watchdog_s(self) -> float:
        ms = self.config.watchdog_ms if self.config is not None else None
        return (ms or 2000) / 1000.0

    @property
    def trans_decel_m_s2(self) -> float:
        v = self.config.trans_decel if self.config is not None else None
        return (v or 300) / 1000.0

    def motion_limits(self) -> MotionLimits | None:
        """Bounded test motions from the robot's limits; None when they are unknown or 0."""
        lim = self.limits
        if lim is None or lim.v_max_m_s <= 0 or lim.w_max_rad_s <= 0:
            return None
        v = min(0.1, 0.5 * lim.v_max_m_s)
        w = min(math.radians(15.0), 0.5 * lim.w_max_rad_s)
        return MotionLimits(v, w, math.radians(15.0), 0.1, lim.v_max_m_s, lim.w_max_rad_s)

    # ------------------------------------------------------------------ the held link
    def _held(self) -> _HeldLink:
        """The run's link; opened on first use, and opened again (for up to ``reopen_s``)
        after the server hung up.

        Raises:
            TransportError: the first open failed (the URL, the device, refused).
            LinkGone: the server hung up on CLOSE and accepts no new link.
            LinkLost: the link was lost otherwise and cannot be opened again.
        """
        link = self._link
        if link is not None and link.lost is None:
            return link
        if self._gone is not None:
            raise (LinkGone if self._gone_on_close else LinkLost)(self._gone)
        if link is None:
            self._link = _HeldLink(self.open_link())
            self.links_opened += 1
            return self._link
        if not link.reset:
            self.hangups += 1
            self.hangups_after_close += link.after_close
        self._drop_client()
        with contextlib.suppress(Exception):
            link.transport.close()
        why = ((link.lost or "reset") if link.reset else "the server hung up on CLOSE"
               if link.after_close else f"the link was lost ({link.lost})")
        self._reopen = (why, link.after_close)
        end = self.clock.now() + self.reopen_s
        while True:
            try:
                self._link = _HeldLink(self.open_link())
                self.links_opened += 1
                self._unverified = True   # a new link must answer a handshake (_connect)
                return self._link
            except TransportError as exc:
                if self.clock.now() >= end:
                    self._give_up(f"{why} and {self.url} accepts no new link "
                                  f"({exc}; tried {self.reopen_s:g} s)", link.after_close,
                                  exc)
                self.clock.sleep(0.25)

    def _give_up(self, why: str, on_close: bool, cause: BaseException) -> NoReturn:
        """No new link will do: every later check that needs one is skipped (the server hung
        up on CLOSE, a documented behaviour) or errs (it was lost otherwise)."""
        self._gone, self._gone_on_close = why, on_close
        link = self._link
        if link is not None and link.lost is None:
            link.lost = why
        raise (LinkGone if on_close else LinkLost)(why) from cause

    def _drop_client(self) -> None:
        client, self._client = self._client, None
        if client is not None:
            self.stopping = True
            try:
                client.close()   # stop, ENABLE 0, CLOSE(1); never raises for a dead link
            finally:
                self.stopping = False
                self._restore_baud()

    def _restore_baud(self) -> None:
        """Back to the starting line speed after a session (ARIA's disconnect, §4.3): CLOSE
        returns the robot to its FLASH default host baud, and the next handshake on the
        held line starts where the first one did."""
        link = self._link
        if link is None or link.lost is not None or link.start_baud is None:
            return
        if link.baud != link.start_baud:
            with contextlib.suppress(TransportError):
                link.set_baud(link.start_baud)

    def _live_client(self) -> ArcosClient | None:
        """The run's session if it is still streaming (a SIP within 3 cycles), else None
        (and it is closed: a check may have made the server end it, e.g. an obeyed
        bad-checksum CLOSE)."""
        client = self._client
        if client is None:
            return None
        if self._link is None or self._link.lost is not None or not client.is_connected:
            self._drop_client()
            return None
        st = client.state
        cyc = self.sip_cycle_s
        if st is not None and self.clock.now() - st.t_s <= 2 * cyc:
            return client
        end = self.clock.now() + 3 * cyc
        try:
            while self.clock.now() < end:
                if client.poll(end - self.clock.now()):
                    return client
        except (LinkLost, TransportError):
            pass
        self._drop_client()
        return None

    def _health(self, after: str) -> None:
        """After a malformed-input check: the session must still answer CONFIG(1) within
        :data:`HEALTH_S`. A server that does not (its parser is wedged: AMRISim after an
        over-long length byte) gets a new link: the session is dropped, the link closed and
        the URL opened again on next use (a TCP server that re-accepts starts afresh)."""
        client = self._live_client()
        if client is None:
            return
        sess = Session(self, client)
        end = self.clock.now() + HEALTH_S
        try:
            while self.clock.now() < end:
                sess.send(cmds.config_request(1), "CONFIG (health)")
                got = sess.collect(min(0.25, max(0.0, end - self.clock.now())),
                                   until=lambda rx: rx.type == PacketType.CONFIG)
                if any(rx.type == PacketType.CONFIG for rx in got):
                    return
        except (LinkLost, TransportError):
            return   # a hangup: the next check opens the link again
        self.wedged_by.append(after)
        self.reset_link(f"the server stopped answering commands (no CONFIG within "
                        f"{HEALTH_S:g} s) after {after}")

    def reset_link(self, why: str, *, on_close: bool = False) -> None:
        """Give up the held link on purpose (the server stopped answering on it): the session
        is dropped and the URL opened again on next use; when that fails, the rest of the
        checks say ``why`` (skips when ``on_close``: the CLOSE behaviour is judged once, by
        ``session.close-stops-sips``; errors otherwise)."""
        self._drop_client()
        link = self._link
        if link is not None and link.lost is None:
            link.lost, link.reset, link.after_close = why, True, on_close

    def end_session(self) -> None:
        """Close the run's session (the client's stop path: stop, rest, ENABLE 0, CLOSE(1));
        the link stays held."""
        self._drop_client()

    def close_observed(self, window_s: float) -> CloseSeen:
        """End the run's session (opening one first if there is none) through the client's
        stop path and watch the link for ``window_s`` after its CLOSE(1): the packets that
        still came, and whether the server hung up."""
        if self._live_client() is None:
            self._connect()
        i0 = len(self.records)
        self._drop_client()
        t_close = next((r.t for r in self.records[i0:] if r.kind == "tx" and _has_close(r.raw)),
                       self.clock.now())
        link = self._link
        after = [_rx(r) for r in self.records[i0:] if r.kind == "rx" and r.t >= t_close]
        if link is not None and link.lost is None:
            raw = RawLink(self, link)
            raw.collect(max(0.0, t_close + window_s - self.clock.now()))
            after += raw.received
        hung = link is not None and link.lost is not None and link.after_close
        return CloseSeen(t_close, after, hung)

    def _drain(self) -> None:
        """Read (and record) what is still in flight, until one SIP cycle passes quietly or
        :data:`DRAIN_MAX_S`, so a raw check's first reply is not a stale packet."""
        link = self._link
        if link is None or link.lost is not None:
            return
        raw = RawLink(self, link)
        end = self.clock.now() + DRAIN_MAX_S
        while self.clock.now() < end and not raw.eof:
            if not raw.collect(min(self.sip_cycle_s, end - self.clock.now())):
                break

    def close(self) -> None:
        """End the run: close the session through the stop path, then release the link."""
        try:
            self._drop_client()
        finally:
            link, self._link = self._link, None
            if link is not None:
                with contextlib.suppress(Exception):
                    link.transport.close()

    def __enter__(self) -> Bench:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # ------------------------------------------------------------------ raw links, sessions
    @contextlib.contextmanager
    def raw(self) -> Iterator[RawLink]:
        """A bare link on the held link; the run's session is ended first (CLOSE)."""
        self.end_session()
        self._held()
        if self._unverified:   # a reopened link: first show that it answers a handshake
            self._connect()
            self.end_session()
        self._drain()
        raw = RawLink(self, self._held())
        try:
            yield raw
        finally:
            raw.finish()

    @contextlib.contextmanager
    def session(self, *, keepalive: bool = True, enable: bool = False,
                fresh: bool = False) -> Iterator[Session]:
        """The run's connected session (a new handshake on the held link when there is none,
        or with ``fresh``: after CLOSE). On every exit it is brought to rest with its motors
        disabled (:meth:`Session.settle`); it stays open for the next check."""
        if fresh:
            self.end_session()
        client = self._live_client()
        if client is None:
            client = self._connect()
        sess = Session(self, client)
        conn = client.connection
        keep = conn.keepalive_s
        if not keepalive:
            conn.keepalive_s = 3600.0
        ok = False
        try:
            if enable and not sess.enable():
                raise ConformError("ENABLE 1 was not answered by FLAGS bit 0 within 0.5 s",
                                   expected="motors enabled", found="motors off")
            yield sess
            ok = True
        finally:
            conn.keepalive_s = keep
            try:
                sess.settle()
            except (LinkLost, TransportError):
                ok = False
            finally:
                if not ok and self._client is client and not client.is_connected:
                    self._drop_client()

    def _connect(self) -> ArcosClient:
        link = self._held()
        i0 = len(self.records)
        client = ArcosClient(link, clock=self.clock, url=self.url, keepalive_s=0.5,
                             connect_timeout_s=self.connect_timeout_s)
        Session(self, client)   # its callbacks record the handshake
        try:
            client.connect(self.connect_timeout_s)
        except ConnectError as exc:
            client.close()
            self._restore_baud()
            if self._unverified:   # reopened after a hangup: it takes a connection only
                why, on_close = self._reopen
                self._give_up(f"{why} and {self.url} takes a new connection but answers no "
                              f"handshake on it ({exc.heard})", on_close, exc)
            raise
        except BaseException:
            client.close()
            self._restore_baud()
            raise
        self._unverified = False
        self._client = client
        if self.identity is None:
            self._learn(client)
            Session(self, client).collect(2 * self.sip_cycle_s)
            self.first_session = self.records[i0:]
        return client

    def _learn(self, client: ArcosClient) -> None:
        self.identity = client.identity
        self.config = client.config
        self.params = client.params
        self.limits = client.limits
        self.serial = client.connection.serial
        self.baud = client.baud

    def discover(self) -> None:
        """Open the link and the run's first session, to learn identity, CONFIG, params and
        limits (the session stays open for the checks).

        Raises:
            TransportError: the link cannot be opened.
            ConnectError: nothing answered (the CLI's exit 3).
        """
        with self.session():
            pass

    # ------------------------------------------------------------------ running
    def run(self, checks: Sequence[Check],
            on_result: Callable[[CheckResult], None] | None = None) -> list[CheckResult]:
        """Run ``checks`` phase by phase (those sharing the run's session, the one ending it,
        those needing new handshakes; registry order within a phase), then end the session
        with CLOSE (the link stays held until :meth:`close`). Results in the order run."""
        results = []
        order = sorted(range(len(checks)), key=lambda i: (checks[i].phase, i))
        try:
            for c in (checks[i] for i in order):
                t0 = self.clock.now()
                self.records.append(WireRecord("check", t0, note=c.id))
                out = self._run_one(c)
                if c.phase == PHASE_MALFORMED and out.result is not Result.SKIP:
                    self._health(c.id)
                dur = self.clock.now() - t0
                res = CheckResult(c.id, c.title, c.level, c.section, out.result, out.detail,
                                  dict(out.figures), dur)
                self.records.append(WireRecord("result", self.clock.now(),
                                               note=f"{c.id} {out.result.value} {out.detail}"))
                results.append(res)
                if on_result is not None:
                    on_result(res)
        finally:
            self.end_session()
        return results
    def _run_one(self, c: Check) -> Outcome:
        if c.motion is not None:
            if not self.allow_motion:
                return Outcome.skipped(f"moves the robot ({c.motion}); pass --allow-motion")
            if c.long_drive and not self.allow_long_drive:
                return Outcome.skipped(f"drives far ({c.motion}); pass --allow-long-drive "
                                       "(wheels off the ground)")
            if self.motion_limits() is None:
                return Outcome.skipped("the robot's speed limits are unknown or 0 (CONFIG), "
                                       "so no motion is sized")
            if not self._warned and self.warn_motion is not None:
                self._warned = True
                self.warn_motion(f"{c.id} {c.motion}; every following motion check moves it "
                                 "too (bounded, Ctrl-C stops it)")
        if c.serial_only and not self.serial:
            return Outcome.skipped("not a serial link (TCP or in-process)")
        try:
            return c.run(self)
        except LinkGone as exc:
            return Outcome.skipped(f"needs a new session on the link, but {exc}")
        except (ConnectError, LinkLost, TransportError) as exc:
            return Outcome.errored(f"{type(exc).__name__}: {exc}")
        except ArcosError as exc:
            return Outcome.errored(str(exc))
        except Exception as exc:  # noqa: BLE001 - a broken check is reported, the run goes on
            return Outcome.errored(f"internal error in the check: {type(exc).__name__}: {exc}")
