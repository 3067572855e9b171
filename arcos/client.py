"""``ArcosClient``: a single-threaded ARCOS robot client with SI commands and safe shutdown.

This module owns the thin I/O driver that joins a :class:`arcos.transport.Transport`, the
sans-IO :class:`arcos.connection.Connection` and the SI conversion of ``arcos.units``. It starts
no thread: :meth:`ArcosClient.poll` reads from the transport (waiting at most until the
connection's next deadline, so keep-alives go out on time) and processes what arrives. A
lockstep transport may therefore advance virtual time inside ``read()``.

Time comes from an injected clock (any object with ``now() -> float``, monotonic seconds;
default :func:`time.monotonic`). Every SIP becomes a :class:`arcos.units.RobotState` stamped
with its receive time; get it from :attr:`ArcosClient.state`, from ``poll()``'s return value,
from the ``on_sip`` callback or from the :meth:`ArcosClient.stream` iterator.

Commands are in SI units and are clamped to the robot's limits: the CONFIG packet's *Top*
(absolute) and current maxima, overridden by non-zero parameter-file values, as ARIA does
(spec §6.1 "How ARIA uses it"), and by the wire's own ranges. Each clamp is logged and counted
in :attr:`ArcosClient.stats`.

Safety: :meth:`ArcosClient.close` always tries VEL 0 + RVEL 0, ENABLE 0, CLOSE(1) (§4.3) and is
idempotent. As a context manager the client closes on normal exit, on exceptions, on Ctrl-C
(``KeyboardInterrupt``) and on SIGTERM: while inside ``with``, if SIGTERM still has its default
action and we are in the main thread, a handler turns it into ``SystemExit(143)`` so the block
unwinds through ``close()``; the previous handler is restored on exit.
"""

from __future__ import annotations

import math
import signal
import threading
from collections import Counter
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from types import FrameType
from typing import Any, Self, TypedDict, Unpack

import structlog

from . import commands as cmds
from .angles import wrap_angle
from .clock import Clock, MonotonicClock
from .codec import Decoder, Packet
from .connection import (
    Closed,
    ConfigReceived,
    Connected,
    Connection,
    Event,
    HandshakeFailed,
    LinkDown,
    PacketReceived,
    RobotReset,
    Send,
    SetBaud,
    SipReceived,
    State,
)
from .constants import DEFAULT_SIP_CYCLE_S
from .errors import ArcosError, ConnectError, LinkLost, TransportError
from .limits import Limits, compute_limits
from .packets import ConfigPacket, Identity
from .params import RobotParams
from .rest import brake_to_rest
from .transport import Transport, open_transport
from .units import OdometryUnwrapper, RobotState, line_load, sip_to_state

__all__ = ["ArcosClient", "ClientOptions", "ClientStats", "Limits", "MonotonicClock"]

log = structlog.get_logger(__name__)

_MOVE_WIRE_MAX_M = 32.767
_CLOSE_WAIT_LIMIT_S = 2.0  # never spend longer than this shutting down
#: above this fraction of the serial line, the SIP stream is warned about (once per session)
LINE_LOAD_WARN = 0.9


@dataclass(frozen=True, slots=True)
class ClientStats:
    """A snapshot of the client's counters."""

    rx_bytes: int
    rx_packets: int
    tx_bytes: int
    tx_packets: int
    sips: int
    keepalives: int
    rx_rejected: dict[str, int]
    clamps: dict[str, int]
    sent: dict[str, int]

    def to_dict(self) -> dict[str, int | dict[str, int]]:
        return {k: getattr(self, k) for k in self.__slots__}


@dataclass(slots=True)
class _Mutable:
    clamps: Counter[str] = field(default_factory=Counter)


class ClientOptions(TypedDict, total=False):
    """The keyword options of :class:`ArcosClient` that :meth:`ArcosClient.open` forwards
    (their defaults are ``__init__``'s)."""

    params: RobotParams | None
    link_timeout_s: float
    keepalive_s: float
    on_rx: Callable[[Packet, float], None] | None
    on_tx: Callable[[bytes, float, str], None] | None
    on_sip: Callable[[RobotState], None] | None
    switch_baud: bool
    connect_timeout_s: float
    stop_timeout_s: float


class ArcosClient:
    """A single-threaded ARCOS client (see the module docstring and docs/interfaces.md).

    Args:
        transport: an open :class:`Transport`, or a URL string for :func:`open_transport`.
        clock: object with ``now()`` (monotonic seconds); default :class:`MonotonicClock`.
        params: :class:`arcos.params.RobotParams` to use instead of choosing by subclass.
        link_timeout_s: no SIP for this long → :class:`LinkLost` from :meth:`poll`.
        keepalive_s: longest client silence once connected (firmware watchdog is 2 s).
        on_rx: ``on_rx(packet, t)`` for every valid received packet.
        on_tx: ``on_tx(data, t, what)`` for every write; ``what`` is the name its sender
            gave it (``Send.what``: ``SYNC0``, ``PULSE``, ``velocity``, ``ENABLE 1`` ...;
            ``arcos.constants.send_label`` turns it into the command names).
        on_sip: ``on_sip(state)`` for every SIP, as a :class:`RobotState`.
        switch_baud: allow the HOSTBAUD switch on serial links (§4.2 step 6).
        url: a name for messages (default: the transport's ``url`` or its repr).
        connect_timeout_s: handshake limit used when ``with`` connects the client.
        stop_timeout_s: on ``close()``, how long to wait for a moving robot to come to rest
            after the stop command before ENABLE 0 (motors disabled while moving would let
            it coast instead of braking).
    """

    def __init__(
        self,
        transport: Transport | str,
        *,
        clock: Clock | None = None,
        params: RobotParams | None = None,
        link_timeout_s: float = 2.0,
        keepalive_s: float = 0.5,
        on_rx: Callable[[Packet, float], None] | None = None,
        on_tx: Callable[[bytes, float, str], None] | None = None,
        on_sip: Callable[[RobotState], None] | None = None,
        switch_baud: bool = True,
        url: str | None = None,
        connect_timeout_s: float = 10.0,
        stop_timeout_s: float = 5.0,
    ) -> None:
        if isinstance(transport, str):
            url = url or transport
            transport = open_transport(transport)
        self.transport = transport
        self.url = url or transport.url
        self._clock = clock if clock is not None else MonotonicClock()
        self.connect_timeout_s = connect_timeout_s
        self.stop_timeout_s = stop_timeout_s
        self.on_rx, self.on_tx, self.on_sip = on_rx, on_tx, on_sip
        serial_link = transport.is_serial
        # No inter-byte timeout in the decoder: single-threaded, we stamp bytes when we read
        # them, not when they arrived, so a slow application between two reads of one packet
        # would look like a mid-packet stall (§1.4) and lose a good SIP. A genuinely broken
        # packet still fails its checksum and the decoder resynchronises on the next header.
        self._conn = Connection(
            serial=serial_link, baud=transport.baud if serial_link else None,
            link_timeout_s=link_timeout_s, keepalive_s=keepalive_s, params=params,
            switch_baud=switch_baud, decoder=Decoder(inter_byte_timeout_s=math.inf),
        )
        self._unwrapper = OdometryUnwrapper()
        self._state: RobotState | None = None
        self._limits: Limits | None = None
        self._user_limits: dict[str, float] = {}  # current fields set by SETV/SETRV/SETA/SETRA
        self._m = _Mutable()
        self._lost: str | None = None
        self._failed: HandshakeFailed | None = None
        self._closed = False
        self._braking = False
        self._sip_bytes_max = 0
        self._load_warned = False
        # the line load is judged only at the link's final baud: a SIP that arrives during the
        # HOSTBAUD switch (still at the old, slower rate) must not count (issue 17)
        self._load_live = False
        self._prev_sigterm: Any = None
        self._sigterm_installed = False

    @classmethod
    def open(cls, url: str, *, baud: int = 9600, clock: Clock | None = None,
             **kw: Unpack[ClientOptions]) -> ArcosClient:
        """Open ``url`` with :func:`open_transport` at ``baud`` and wrap it (not connected yet);
        ``kw`` are :meth:`__init__`'s other keyword options (:class:`ClientOptions`).

        Raises:
            TransportError: the URL is bad, the device is missing, permission is denied...
        """
        return cls(open_transport(url, baud=baud), clock=clock, url=url, **kw)

    # --- properties ----------------------------------------------------------------------
    @property
    def identity(self) -> Identity | None:
        """The SYNC2 identity (``arcos.packets.Identity``), once known."""
        return self._conn.identity

    @property
    def config(self) -> ConfigPacket | None:
        """The robot's CONFIG packet (``arcos.packets.ConfigPacket``), or ``None``."""
        return self._conn.config

    @property
    def params(self) -> RobotParams | None:
        """The robot parameters in use (``arcos.params.RobotParams``), once connected."""
        return self._conn.params

    @property
    def state(self) -> RobotState | None:
        """The latest :class:`RobotState` (SI), or ``None`` before the first SIP."""
        return self._state

    @property
    def limits(self) -> Limits | None:
        """The command limits in force (``None`` before connecting)."""
        return self._limits

    @property
    def is_connected(self) -> bool:
        return self._conn.state is State.CONNECTED

    @property
    def baud(self) -> int | None:
        return self._conn.baud

    @property
    def line_load(self) -> float | None:
        """Fraction of the serial line's capacity the SIP stream takes (largest SIP seen this
        session, CONFIG's SIP cycle, the line's baud, 8N1); ``None`` before the first SIP or on
        links without a baud (TCP). Above :data:`LINE_LOAD_WARN` SIPs arrive late and stale,
        and a warning is logged once per session."""
        baud = self._conn.baud
        if not baud or not self._sip_bytes_max:
            return None
        cfg = self._conn.config
        cycle_s = cfg.sip_cycle_ms / 1000.0 if cfg is not None and cfg.sip_cycle_ms else \
            DEFAULT_SIP_CYCLE_S
        return line_load(baud, self._sip_bytes_max, cycle_s)

    @property
    def connection(self) -> Connection:
        """The underlying sans-IO state machine (read-only use)."""
        return self._conn

    @property
    def stats(self) -> ClientStats:
        s = self._conn.stats
        return ClientStats(
            rx_bytes=s.rx_bytes, rx_packets=s.rx_packets, tx_bytes=s.tx_bytes,
            tx_packets=s.tx_packets, sips=s.sips, keepalives=s.keepalives,
            rx_rejected=dict(self._conn.decoder.rejected), clamps=dict(self._m.clamps),
            sent=dict(s.sent),
        )

    # --- connecting ----------------------------------------------------------------------
    def connect(self, timeout_s: float = 10.0) -> None:
        """Run the handshake (SYNC0-2, OPEN(1), CONFIG, params by subclass; spec §4.2).

        Raises:
            ConnectError: nobody answered properly; names the URL, what was tried and heard.
            TransportError: the link could not be used.
        """
        if self._closed:
            raise ArcosError("client is closed", expected="an open client", found="closed")
        if self.is_connected:
            return
        now = self._clock.now()
        try:
            self._dispatch(self._conn.start(now, give_up_after_s=timeout_s), [])
            while self._conn.state not in (State.CONNECTED, State.FAILED):
                now = self._clock.now()
                dl = self._conn.next_deadline()
                wait = 0.05 if dl is None else max(0.0, dl - now)
                data = self._read(wait)
                now = self._clock.now()
                evs = self._conn.receive_data(data, now) if data else self._conn.tick(now)
                self._dispatch(evs, [])
        except LinkLost as exc:  # a write failed: the peer went away mid-handshake
            tried, heard = self._conn.describe_attempts()
            raise ConnectError(self.url, tried, heard,
                               message=f"link to {self.url} lost during the handshake "
                                       f"({exc})") from exc
        if self._failed is not None:
            f = self._failed
            raise ConnectError(self.url, f.tried, f.heard,
                               message=f"no ARCOS robot answered at {self.url} ({f.reason})")

    # --- receiving -----------------------------------------------------------------------
    def poll(self, timeout_s: float = 0.0) -> list[RobotState]:
        """Read and process what arrives; keep-alive when due.

        Waits up to ``timeout_s`` for at least one SIP; returns the states processed (possibly
        ``[]``). Call it often (at least every ``keepalive_s``) to keep the robot's watchdog fed.

        Raises:
            LinkLost: no SIP for ``link_timeout_s``, the peer hung up, or the controller reset.
        """
        self._require_connected("poll")
        states: list[RobotState] = []
        now = self._clock.now()
        end = now + max(0.0, timeout_s)
        # One wait per turn, to the nearer of the caller's end and the connection's next
        # deadline (keep-alive, link timeout); bytes already buffered return at once.
        dl = self._conn.next_deadline()
        wait = max(0.0, end - now if dl is None else min(end - now, dl - now))
        while True:
            data = self._read(wait)
            now = self._clock.now()
            evs = self._conn.receive_data(data, now) if data else self._conn.tick(now)
            self._dispatch(evs, states)
            if states or now >= end:
                return states
            dl = self._conn.next_deadline()
            wait = max(0.0, end - now if dl is None else min(end - now, dl - now))

    def stream(self, duration_s: float | None = None, *,
               poll_s: float = 0.1) -> Iterator[RobotState]:
        """Yield every :class:`RobotState` as it arrives, for ``duration_s`` (None: forever)."""
        end = None if duration_s is None else self._clock.now() + duration_s
        while True:
            now = self._clock.now()
            if end is not None and now >= end:
                return
            step = poll_s if end is None else min(poll_s, end - now)
            yield from self.poll(step)

    # --- commands (SI) -------------------------------------------------------------------
    def set_velocity(self, v_m_s: float, w_rad_s: float) -> None:
        """Translational and rotational velocity, sent as VEL + RVEL (repeated as keep-alive)."""
        lim = self._lim()
        v = self._clamp("VEL", v_m_s, lim.v_max_m_s)
        w = self._clamp("RVEL", w_rad_s, lim.w_max_rad_s)
        self._send(cmds.vel(v) + cmds.rvel(w), "velocity", sticky=True)

    def set_wheel_velocities(self, left_m_s: float, right_m_s: float) -> None:
        """Per-wheel velocities as VEL2 (in Vel2Divisor steps, spec §3)."""
        lim = self._lim()
        left = self._clamp("VEL2", left_m_s, lim.wheel_max_m_s)
        right = self._clamp("VEL2", right_m_s, lim.wheel_max_m_s)
        self._send(cmds.vel2(left, right, self._vel2_divisor()), "VEL2", sticky=True)

    def set_heading(self, th_rad: float) -> None:
        """Absolute heading in the odometry frame of :attr:`state` (HEAD, −180…180°)."""
        th = wrap_angle(_finite("HEAD", th_rad))
        self._send(cmds.head(th), "HEAD", sticky=True)

    def set_delta_heading(self, dth_rad: float) -> None:
        """Turn by ``dth_rad`` relative to the current heading (DHEAD); not repeated."""
        d = self._clamp("DHEAD", dth_rad, math.pi)
        self._send(cmds.dhead(d), "DHEAD", sticky=False)

    def move(self, d_m: float) -> None:
        """Translate by ``d_m`` (MOVE); not repeated as keep-alive."""
        d = self._clamp("MOVE", d_m, _MOVE_WIRE_MAX_M)
        self._send(cmds.move(d), "MOVE", sticky=False)

    def rotate(self, w_rad_s: float) -> None:
        """Rotate at ``w_rad_s`` (ROTATE, the same as RVEL)."""
        w = self._clamp("ROTATE", w_rad_s, self._lim().w_max_rad_s)
        self._send(cmds.rotate(w), "ROTATE", sticky=True)

    def stop(self) -> None:
        """Stop as ARIA does: VEL 0 + RVEL 0 (decelerating normally)."""
        self._send(cmds.vel(0.0) + cmds.rvel(0.0), "stop", sticky=True)

    def estop(self) -> None:
        """Emergency stop with maximum deceleration (ESTOP)."""
        self._send(cmds.estop(), "ESTOP", sticky=False)

    def enable_motors(self, on: bool = True) -> None:
        """ENABLE 1 / ENABLE 0 (motors start disabled after every OPEN, spec §3)."""
        self._send(cmds.enable(on), f"ENABLE {int(bool(on))}")

    def set_velocity_limits(self, v_max_m_s: float | None = None,
                            w_max_rad_s: float | None = None) -> None:
        """Set the firmware's current maxima (SETV, SETRV), capped at the absolute tops."""
        lim = self._lim()
        out = b""
        names: list[str] = []
        if v_max_m_s is not None:
            v = self._clamp("SETV", abs(v_max_m_s), lim.v_top_m_s)
            self._user_limits["v_max_m_s"] = v
            out += cmds.setv(v)
            names.append("SETV")
        if w_max_rad_s is not None:
            w = self._clamp("SETRV", abs(w_max_rad_s), lim.w_top_rad_s)
            self._user_limits["w_max_rad_s"] = w
            out += cmds.setrv(w)
            names.append("SETRV")
        self._recompute_limits()
        if out:
            self._send(out, "+".join(names))

    def set_accel_limits(self, accel_m_s2: float | None = None,
                         decel_m_s2: float | None = None,
                         rot_accel_rad_s2: float | None = None,
                         rot_decel_rad_s2: float | None = None) -> None:
        """Set accelerations (SETA +a / SETA −d, SETRA +a / SETRA −d), capped at the tops."""
        lim = self._lim()
        out = b""
        names: list[str] = []
        if accel_m_s2 is not None:
            a = self._clamp("SETA", abs(accel_m_s2), lim.accel_top_m_s2)
            self._user_limits["accel_m_s2"] = a
            out += cmds.seta(a)
            names.append("SETA")
        if decel_m_s2 is not None:
            d = self._clamp("SETA", abs(decel_m_s2), lim.accel_top_m_s2)
            self._user_limits["decel_m_s2"] = d
            out += cmds.seta(-d)
            names.append("SETA")
        if rot_accel_rad_s2 is not None:
            ra = self._clamp("SETRA", abs(rot_accel_rad_s2), lim.rot_accel_top_rad_s2)
            self._user_limits["rot_accel_rad_s2"] = ra
            out += cmds.setra(ra)
            names.append("SETRA")
        if rot_decel_rad_s2 is not None:
            rd = self._clamp("SETRA", abs(rot_decel_rad_s2), lim.rot_accel_top_rad_s2)
            self._user_limits["rot_decel_rad_s2"] = rd
            out += cmds.setra(-rd)
            names.append("SETRA")
        self._recompute_limits()
        if out:
            self._send(out, "+".join(names))

    def send_raw(self, data: bytes, what: str = "raw") -> None:
        """Send already-framed command bytes (no clamping; for tools and tests)."""
        self._send(bytes(data), what)

    # --- closing -------------------------------------------------------------------------
    def close(self) -> None:
        """Stop, ENABLE 0, CLOSE(1), then release the transport. Idempotent; never raises for
        a link that is already gone."""
        if self._closed or self._braking:
            return
        self._braking = True
        try:
            self._brake_to_rest()
        except (LinkLost, TransportError, OSError) as exc:
            log.info("arcos brake on a dead link", url=self.url, error=str(exc))
        finally:
            self._braking = False
        self._closed = True
        try:
            evs = self._conn.close(self._clock.now())
            self._dispatch(evs, [], quiet=True)
            t_limit = self._clock.now() + _CLOSE_WAIT_LIMIT_S
            for _ in range(1000):
                if self._conn.state is not State.CLOSING:
                    break
                now = self._clock.now()
                if now >= t_limit:
                    break
                dl = self._conn.next_deadline()
                data = self._read(max(0.0, (dl if dl is not None else now) - now))
                now = self._clock.now()
                evs = self._conn.receive_data(data, now) if data else self._conn.tick(now)
                self._dispatch(evs, [], quiet=True)
        except (LinkLost, TransportError, OSError) as exc:
            log.info("arcos close on a dead link", url=self.url, error=str(exc))
        finally:
            try:
                self.transport.close()
            except Exception as exc:  # noqa: BLE001 - closing is best effort
                log.info("arcos transport close failed", error=repr(exc))
        log.info("arcos closed", url=self.url, stats=self.stats.to_dict())

    def _brake_to_rest(self) -> None:
        """Before ENABLE 0: command a stop and wait (up to ``stop_timeout_s``) for the SIPs
        to show the robot at rest, so it brakes under control instead of coasting
        (``arcos.rest``; nothing is sent to a robot already at rest)."""
        if not brake_to_rest(self, self._clock, self.stop_timeout_s, fresh=False):
            log.warning("arcos robot still moving after stop; disabling motors anyway",
                        timeout_s=self.stop_timeout_s,
                        v_m_s=self._state.v_m_s if self._state else None)

    def __enter__(self) -> Self:
        self._install_sigterm()
        try:
            if not self.is_connected:
                self.connect(self.connect_timeout_s)
        except BaseException:
            self.close()
            self._restore_sigterm()
            raise
        return self

    def __exit__(self, *exc: object) -> None:
        try:
            self.close()
        finally:
            self._restore_sigterm()

    # --- internals -----------------------------------------------------------------------
    def _install_sigterm(self) -> None:
        if threading.current_thread() is not threading.main_thread():
            return
        try:
            current = signal.getsignal(signal.SIGTERM)
        except (ValueError, OSError):  # pragma: no cover - platform without SIGTERM
            return
        if current is not signal.SIG_DFL:
            return  # someone (e.g. the daemon) handles it already; leave theirs alone
        self._prev_sigterm = current
        signal.signal(signal.SIGTERM, self._on_sigterm)
        self._sigterm_installed = True

    def _on_sigterm(self, signum: int, frame: FrameType | None) -> None:
        if self._closed or self._braking:  # shutting down: let close() finish the stop
            log.warning("arcos SIGTERM during shutdown; finishing the stop first")
            return
        raise SystemExit(128 + signum)

    def _restore_sigterm(self) -> None:
        if self._sigterm_installed:
            signal.signal(signal.SIGTERM, self._prev_sigterm)
            self._sigterm_installed = False

    def _read(self, timeout_s: float) -> bytes:
        try:
            return self.transport.read(timeout_s)
        except LinkLost as exc:
            evs = self._conn.link_lost(str(exc), self._clock.now())
            self._dispatch(evs, [], quiet=self._closed)
            return b""

    def _write(self, data: bytes) -> None:
        try:
            self.transport.write(data)
        except LinkLost as exc:
            self._lost = self._lost or str(exc)
            self._conn.link_lost(str(exc), self._clock.now())
            raise

    def _dispatch(self, evs: list[Event], states: list[RobotState], *,  # noqa: C901 - by event type
                  quiet: bool = False) -> None:
        """Carry out I/O requests in order and turn reports into client state."""
        for e in evs:
            if isinstance(e, Send):
                try:
                    self._write(e.data)
                except LinkLost:
                    if quiet:
                        continue
                    raise
                if self.on_tx is not None:
                    self.on_tx(e.data, self._clock.now(), e.what)
            elif isinstance(e, SetBaud):
                self.transport.set_baud(e.baud)
            elif isinstance(e, PacketReceived):
                if self.on_rx is not None:
                    self.on_rx(e.packet, e.t_s)
            elif isinstance(e, SipReceived):
                self._on_sip(e, states)
            elif isinstance(e, ConfigReceived):
                self._recompute_limits()
            elif isinstance(e, Connected):
                self._unwrapper = OdometryUnwrapper()
                self._sip_bytes_max, self._load_warned, self._load_live = 0, False, True
                self._recompute_limits()
                log.info("arcos client connected", url=self.url, identity=repr(e.identity),
                         baud=e.baud, limits=repr(self._limits))
            elif isinstance(e, RobotReset):
                log.warning("arcos controller reset", url=self.url, packet=e.packet_type)
            elif isinstance(e, LinkDown):
                self._lost = e.reason
            elif isinstance(e, HandshakeFailed):
                self._failed = e
            elif isinstance(e, Closed):
                pass
        if self._lost is not None and not quiet and not self._closed:
            raise LinkLost(f"{self.url}: {self._lost}")

    def _on_sip(self, e: SipReceived, states: list[RobotState]) -> None:
        params = self._conn.params
        if params is None:  # SIP before params are chosen cannot be converted
            return
        if self._load_live and len(e.packet.raw) > self._sip_bytes_max:
            self._sip_bytes_max = len(e.packet.raw)
            load = self.line_load
            if load is not None and load > LINE_LOAD_WARN and not self._load_warned:
                self._load_warned = True
                log.warning("arcos line saturated: SIPs will arrive late", url=self.url,
                            expected=f"SIP stream below {LINE_LOAD_WARN:.0%} of the line",
                            found=f"{load:.0%} of {self._conn.baud} baud "
                                  f"({self._sip_bytes_max}-byte SIPs)")
        st = sip_to_state(e.sip, params, self._unwrapper, e.t_s)
        self._state = st
        states.append(st)
        if self.on_sip is not None:
            self.on_sip(st)

    def _require_connected(self, action: str) -> None:
        if self._lost is not None:
            raise LinkLost(f"{self.url}: {self._lost}")
        if self._closed:
            raise ArcosError(f"cannot {action}: client is closed", expected="connected",
                             found="closed")
        if not self.is_connected:
            raise ArcosError(f"cannot {action} before connect()", expected="connected",
                             found=self._conn.state.value)

    def _send(self, data: bytes, what: str, *, sticky: bool | None = None) -> None:
        self._require_connected(f"send {what}")
        evs = self._conn.send(data, self._clock.now(), what=what, sticky=sticky)
        self._dispatch(evs, [])

    def _lim(self) -> Limits:
        if self._limits is None:
            self._require_connected("command")
            self._recompute_limits()
        assert self._limits is not None
        return self._limits

    def _clamp(self, command: str, value: float, limit: float) -> float:
        value = _finite(command, value)
        if abs(value) <= limit:
            return value
        clamped = math.copysign(limit, value)
        self._m.clamps[command] += 1
        log.warning("arcos command clamped", command=command, requested=value, limit=limit,
                    sent=clamped)
        return clamped

    def _vel2_divisor(self) -> float:
        params = self._conn.params
        return params.vel2_divisor if params is not None and params.vel2_divisor > 0 else 20.0

    def _recompute_limits(self) -> None:
        self._limits = compute_limits(self._conn.config, self._conn.params,
                                      user=self._user_limits,
                                      vel2_divisor=self._vel2_divisor())


def _finite(command: str, value: float) -> float:
    v = float(value)
    if not math.isfinite(v):
        raise ValueError(f"{command}: expected a finite number, found {value!r}")
    return v

