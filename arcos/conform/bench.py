"""The conformance bench: owns the links and the clock, records every packet, stops the robot.

A check never touches a transport: it asks the :class:`Bench` for a :class:`RawLink` (bytes
in, timestamped packets out: for the handshake and session-level checks that must misbehave
on purpose) or a :class:`Session` (a connected :class:`~arcos.client.ArcosClient`, ARIA's
handshake, keep-alive and SI states), sends command bytes through it and judges the packets
it collects. Time comes from the injected clock and passes only while the bench reads from a
link, so the same checks run in real time against a robot and on the virtual clock of
``sim.lockstep`` in tests.

Safety (every exit path, exceptions and Ctrl-C included):

* a :class:`Session` is closed through :meth:`ArcosClient.close`: stop, wait for the SIPs to
  show the robot at rest, ENABLE 0, CLOSE(1), exactly as the daemon does;
* a :class:`RawLink` that sent OPEN is closed the same way by hand (VEL 0 + RVEL 0, wait for
  rest, ENABLE 0, 100 ms, CLOSE(1)) unless the check closed it itself;
* checks marked ``motion`` are skipped without ``allow_motion``; with it, the motion sizes
  come from :meth:`Bench.motion_limits` (CONFIG and parameter-file limits, whichever is
  lower) and ``warn_motion`` is called once, before the first one.
"""

from __future__ import annotations

import contextlib
import math
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass

from .. import commands as cmds
from ..client import ArcosClient
from ..clock import Clock
from ..codec import Decoder, Packet
from ..constants import SIP_TYPES
from ..errors import ArcosError, ConnectError, LinkLost, TransportError
from ..limits import Limits
from ..packets import ConfigPacket, Identity, ServerPacket, Sip, decode_packet
from ..params import RobotParams
from ..transport import Transport
from ..units import RobotState
from .core import Check, CheckResult, ConformError, Outcome

__all__ = ["Bench", "Clock", "MotionLimits", "RawLink", "Rx", "Session", "WireRecord"]

SYNC_REPLY_TIMEOUT_S = 1.0   # ARIA waits this long for each SYNC reply (spec §4.2 step 2)
REST_M_S = 0.005             # below this both wheels count as standing still
STOP_WAIT_S = 5.0            # longest wait for the robot to come to rest before ENABLE 0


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

    def finish(self) -> None:
        """The stop path for a raw session the check left open (or CLOSE(1) after a bare
        identity exchange), then release the link."""
        try:
            if self.opened and not self.closed and not self.eof:
                vel_conv = self.bench.params.vel_conv if self.bench.params else 1.0
                self.send(cmds.vel(0.0) + cmds.rvel(0.0), "stop")

                def at_rest(rx: Rx) -> bool:
                    sip = rx.sip
                    return sip is not None and max(abs(sip.left_vel), abs(sip.right_vel)) \
                        * vel_conv / 1000.0 < REST_M_S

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
        finally:
            self.transport.close()


class Session:
    """A connected :class:`ArcosClient` whose every packet the bench records."""

    def __init__(self, bench: Bench, client: ArcosClient) -> None:
        self.bench = bench
        self.client = client
        self.received: list[Rx] = []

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
        """Before the client's own stop path: if the motors are on or a wheel turns, send
        VEL 0 + RVEL 0 and wait (≤ 5 s) for three SIPs in a row at rest, so that ENABLE 0
        never lets a slowly creeping robot coast (wheel speeds jitter near zero)."""
        st = self.state
        if st is None or not (st.motors_enabled or _moving(st)):
            return
        self.send(cmds.vel(0.0) + cmds.rvel(0.0), "stop")
        run = 0
        end = self.bench.clock.now() + STOP_WAIT_S
        while run < 3 and self.bench.clock.now() < end:
            for x in self.sips(min(0.2, max(0.0, end - self.bench.clock.now()))):
                run = 0 if _moving(x) else run + 1

    def _on_rx(self, packet: Packet, t: float) -> None:
        self.bench.records.append(WireRecord("rx", t, packet.raw))
        self.received.append(Rx(t, packet, decode_packet(packet)))

    def _on_sip(self, state: RobotState) -> None:
        if self.received and self.received[-1].is_sip:
            self.received[-1].state = state

    def _on_tx(self, data: bytes, t: float) -> None:
        self.bench.records.append(WireRecord("tx", t, bytes(data)))


def _moving(st: RobotState) -> bool:
    return max(abs(st.left_m_s), abs(st.right_m_s)) >= REST_M_S or abs(st.w_rad_s) >= 0.01


class Bench:
    """Runs checks against one robot (see the module docstring).

    Args:
        open_link: opens a new link to the robot (a URL's transport; ``robot.transport`` of a
            ``sim.lockstep.LockstepRobot``). Called once per raw link or session.
        clock: ``now()`` in monotonic seconds; must be the clock the links' reads advance.
        url: for messages and the report.
        allow_motion: run the checks that move the robot.
        allow_long_drive: also run the checks that drive tens of metres (position wrap).
        warn_motion: called once with a line naming the motion, before the first motion.
        connect_timeout_s: handshake limit of each session.
    """

    def __init__(self, open_link: Callable[[], Transport], *, clock: Clock, url: str,
                 allow_motion: bool = False, allow_long_drive: bool = False,
                 warn_motion: Callable[[str], None] | None = None,
                 connect_timeout_s: float = 10.0) -> None:
        self.open_link = open_link
        self.clock = clock
        self.url = url
        self.allow_motion = allow_motion
        self.allow_long_drive = allow_long_drive
        self.warn_motion = warn_motion
        self.connect_timeout_s = connect_timeout_s
        self.records: list[WireRecord] = []
        self.identity: Identity | None = None
        self.config: ConfigPacket | None = None
        self.params: RobotParams | None = None
        self.limits: Limits | None = None
        self.serial = False
        self.baud: int | None = None
        self.cache: dict[str, list[Rx]] = {}
        self._warned = False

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

    # ------------------------------------------------------------------ links
    def _open(self) -> Transport:
        return self.open_link()

    @contextlib.contextmanager
    def raw(self) -> Iterator[RawLink]:
        link = RawLink(self, self._open())
        try:
            yield link
        finally:
            link.finish()

    @contextlib.contextmanager
    def session(self, *, keepalive: bool = True, enable: bool = False) -> Iterator[Session]:
        """A connected session; closed through the client's stop path on every exit."""
        transport = self._open()
        client = ArcosClient(transport, clock=self.clock, url=self.url,
                             keepalive_s=0.5 if keepalive else 3600.0,
                             connect_timeout_s=self.connect_timeout_s)
        sess = Session(self, client)
        client.on_rx, client.on_tx, client.on_sip = sess._on_rx, sess._on_tx, sess._on_sip
        with client:
            if self.identity is None:
                self._learn(client)
            if enable and not sess.enable():
                raise ConformError("ENABLE 1 was not answered by FLAGS bit 0 within 0.5 s",
                                   expected="motors enabled", found="motors off")
            yield sess
            sess.settle()

    def _learn(self, client: ArcosClient) -> None:
        self.identity = client.identity
        self.config = client.config
        self.params = client.params
        self.limits = client.limits
        self.serial = client.connection.serial
        self.baud = client.baud

    def discover(self) -> None:
        """Connect once to learn identity, CONFIG, params and limits.

        Raises:
            ConnectError: nothing answered (the CLI's exit 3).
        """
        with self.session() as s:
            s.collect(2 * self.sip_cycle_s)

    # ------------------------------------------------------------------ running
    def run(self, checks: Sequence[Check],
            on_result: Callable[[CheckResult], None] | None = None) -> list[CheckResult]:
        results = []
        for c in checks:
            t0 = self.clock.now()
            self.records.append(WireRecord("check", t0, note=c.id))
            out = self._run_one(c)
            dur = self.clock.now() - t0
            res = CheckResult(c.id, c.title, c.level, c.section, out.result, out.detail,
                              dict(out.figures), dur)
            self.records.append(WireRecord("result", self.clock.now(),
                                           note=f"{c.id} {out.result.value} {out.detail}"))
            results.append(res)
            if on_result is not None:
                on_result(res)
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
        except (ConnectError, LinkLost, TransportError) as exc:
            return Outcome.errored(f"{type(exc).__name__}: {exc}")
        except ArcosError as exc:
            return Outcome.errored(str(exc))
        except Exception as exc:  # noqa: BLE001 - a broken check is reported, the run goes on
            return Outcome.errored(f"internal error in the check: {type(exc).__name__}: {exc}")
