"""The client zoo: scripted ARCOS clients, each one a real behaviour, and the links they use.

Clients (each written from the protocol reference, spec arcos-protocol §4, and from what public
clients do; bytes built with ``arcos.commands``, replies read with ``arcos.codec``):

* :func:`aria` - ARIA's exact sequence (§4.2): WMS2 junk on serial, 200 ms drain, the sync
  loop with its 1 s waits, restart on any unexpected reply, CLOSE(1) per SIP of a robot left
  open, 80 ms between attempts, 100 ms before OPEN(1), CONFIG(1) every 200 ms, HOSTBAUD on
  serial, BATTERYINFO(1), state-reflector refreshes; ENABLE 0, 100 ms, CLOSE(1), 1 s.
* :func:`p2os` - bare SYNCs, a bare CLOSE + flush + restart on any non-echo (§4.4), 200 ms
  steps, bare OPEN then PULSE (§10), bare STOP + bare CLOSE at shutdown.
* :func:`close_first` - issue 12's third-party client: a bare CLOSE before anything, one
  packet read per SYNC (1 s timeout), the SYNC resent when that packet's type byte is not the
  SYNC's number or nothing came (late replies stay queued), bare OPEN and at once
  a PULSE ("from its PULSE thread"), "Failed to receive SIPs" after 2 s.
* :func:`rebaud` - closes and re-opens the port at the next baud of 115200 ... 9600 between
  tries (and every connection).
* :func:`no_config` - ARIA-like, never sends CONFIG.
* :func:`slow_pulse` - after ENABLE/VEL sends nothing but a PULSE every 1.5 s (watchdog 2 s).

A connection counts as a success (:class:`Result`) when, after the client's own handshake,
SIPs flow and a VEL after ENABLE moves the robot (odometry in the SIPs advances >= 20 mm).

Links (:class:`Link`): :class:`LockstepLink` (in-process, virtual time), :class:`ServedLink`
(the real ``sim.serve.Server`` over a real pty or a real TCP socket, stepped from the client's
thread on a virtual clock: real kernel bytes, no sleeps) and :class:`RealTimeLink` (the server
in its own thread on the monotonic clock, the client sleeping for real).
"""

from __future__ import annotations

import math
import select
import socket
import threading
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field

import serial

from powerbot.arcos import commands as C
from powerbot.arcos.codec import Decoder, Packet, encode_packet
from powerbot.arcos.packets import ConfigPacket, Sip, decode_packet
from powerbot.sim.firmware import Firmware, FirmwareConfig
from powerbot.sim.lockstep import LockstepRobot, LockstepTransport, VirtualClock, make_plant
from powerbot.sim.serve import PtyEndpoint, Server, TcpEndpoint

WMS2 = b"WMS2\r"
DIST_CONV_MM = 0.5813   # powerbot.p


def bare(n: int) -> bytes:
    return encode_packet(bytes((n,)))


# ------------------------------------------------------------------------------------ links
class Link:
    """What a client script sees: a port with a clock. Packets read but not yet consumed are
    queued (ARIA's reader thread keeps reading while the main thread sleeps)."""

    serial = True
    kind = "?"
    firmware: Firmware

    def __init__(self) -> None:
        self.dec = Decoder()
        self.queue: deque[tuple[float, Packet]] = deque()
        self.baud = 9600

    # to implement
    def now(self) -> float:
        raise NotImplementedError

    def write(self, data: bytes) -> None:
        raise NotImplementedError

    def _recv(self, timeout_s: float) -> bytes:
        """Bytes that arrive within ``timeout_s`` (advancing time); b'' if none."""
        raise NotImplementedError

    def _reopen(self, baud: int) -> None:
        raise NotImplementedError

    def close(self) -> None:
        raise NotImplementedError

    def set_baud(self, baud: int) -> None:
        self.baud = baud

    def pulse_thread(self, period_s: float) -> Callable[[], None] | None:
        """Start a thread writing a PULSE now and every ``period_s``; returns its stop
        function. Links on a virtual clock have no threads (None: the script interleaves)."""
        return None

    # common
    def _fill(self, timeout_s: float) -> None:
        data = self._recv(timeout_s)
        if data:
            t = self.now()
            self.queue.extend((t, p) for p in self.dec.feed(data, t))

    def read_one(self, timeout_s: float) -> Packet | None:
        """The first valid packet within ``timeout_s`` (None on timeout)."""
        end = self.now() + timeout_s
        while not self.queue:
            left = end - self.now()
            if left <= 1e-9:
                return None
            self._fill(left)
        return self.queue.popleft()[1]

    def read_for(self, dt: float) -> list[Packet]:
        """Everything that arrives in the next ``dt`` seconds (plus what was queued)."""
        end = self.now() + dt
        while self.now() < end - 1e-9:
            self._fill(end - self.now())
        out = [p for _, p in self.queue]
        self.queue.clear()
        return out

    def sleep(self, dt: float) -> None:
        """The client's thread sleeps; arriving packets queue up."""
        end = self.now() + dt
        while self.now() < end - 1e-9:
            self._fill(end - self.now())

    def flush(self) -> None:
        """Discard queued and pending input (tcflush)."""
        self._fill(0.0)
        self.queue.clear()
        self.dec.reset()

    def reopen(self, baud: int | None = None) -> None:
        """Close the port and open it again (at ``baud``): unread input is lost client-side."""
        self.queue.clear()
        self.dec.reset()
        self.baud = baud or self.baud
        self._reopen(self.baud)


class LockstepLink(Link):
    """In-process link on a virtual clock (``sim.lockstep``)."""

    serial = True
    kind = "lockstep"

    def __init__(self, config: FirmwareConfig | None = None) -> None:
        super().__init__()
        self.clock = VirtualClock()
        self.robot = LockstepRobot(self.clock, config=config or FirmwareConfig())
        self.firmware = self.robot.firmware
        self.tr: LockstepTransport = self.robot.transport()

    def now(self) -> float:
        return self.clock.now()

    def write(self, data: bytes) -> None:
        self.tr.write(data)

    def _recv(self, timeout_s: float) -> bytes:
        return self.tr.read(timeout_s)

    def set_baud(self, baud: int) -> None:
        super().set_baud(baud)
        self.tr.set_baud(baud)

    def _reopen(self, baud: int) -> None:
        self.tr.close()
        self.tr = self.robot.transport()
        self.tr.set_baud(baud)

    def close(self) -> None:
        self.tr.close()


class _Port:
    """The client end of a real pty (pyserial) or TCP socket, non-blocking."""

    def __init__(self, ep: PtyEndpoint | TcpEndpoint, baud: int) -> None:
        self.sock: socket.socket | None = None
        self.ser: serial.Serial | None = None
        if isinstance(ep, TcpEndpoint):
            self.sock = socket.create_connection(("127.0.0.1", ep.port))
            self.sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
            self.sock.setblocking(False)
        else:
            self.ser = serial.Serial(ep.link or ep.path, baud, timeout=0)

    def fileno(self) -> int:
        return self.sock.fileno() if self.sock is not None else self.ser.fileno()

    def write(self, data: bytes) -> None:
        if self.sock is not None:
            self.sock.sendall(data)
        else:
            self.ser.write(data)

    def read(self) -> bytes:
        if self.sock is not None:
            try:
                return self.sock.recv(65536)
            except BlockingIOError:
                return b""
        return self.ser.read(65536)

    def set_baud(self, baud: int) -> None:
        if self.ser is not None:
            self.ser.baudrate = baud

    def close(self) -> None:
        if self.sock is not None:
            self.sock.close()
        else:
            self.ser.close()


def _endpoint(kind: str, link_path: str | None) -> PtyEndpoint | TcpEndpoint:
    return TcpEndpoint("127.0.0.1", 0) if kind == "tcp" else PtyEndpoint(link_path)


class ServedLink(Link):
    """The real server over a real pty/TCP socket, stepped on a virtual clock by the client.

    Every byte goes through the kernel (pty line discipline in raw mode, loopback TCP) and
    through ``sim.serve.Server.step``; only time is virtual, so a 20-connection run costs
    CPU, not wall time.
    """

    def __init__(self, kind: str, config: FirmwareConfig | None = None,
                 link_path: str | None = None) -> None:
        super().__init__()
        self.kind = kind
        self.serial = kind == "pty"
        self.clock = VirtualClock()
        self.firmware = Firmware(make_plant(), config or FirmwareConfig(), start=0.0)
        self.endpoint = _endpoint(kind, link_path)
        self.server = Server(self.firmware, self.endpoint, clock=self.clock)
        self.port = _Port(self.endpoint, 9600)
        self._pump(settle_s=0.05)

    def now(self) -> float:
        return self.clock.now()

    def _pump(self, settle_s: float = 0.0) -> None:
        """Let the server take everything the kernel holds for it, at the current time."""
        fd = self.endpoint.fileno
        if settle_s:
            select.select([fd()], [], [], settle_s)
        for _ in range(100):
            self.server.step(wait=False)
            r, _, _ = select.select([fd()], [], [], 0)
            if not r:
                return

    def write(self, data: bytes) -> None:
        self.port.write(data)
        self._pump(settle_s=0.02)

    def _recv(self, timeout_s: float) -> bytes:
        deadline = self.clock.now() + max(0.0, timeout_s)
        while True:
            tx = self.firmware.stats.tx_packets
            self._pump()
            wait = 0.05 if self.firmware.stats.tx_packets != tx else 0.0
            r, _, _ = select.select([self.port.fileno()], [], [], wait)
            data = self.port.read() if r else b""
            if data:
                return data
            now = self.clock.now()
            if now >= deadline - 1e-12:
                return b""
            nxt = min(self.firmware.next_due(), self.server.faults.next_event_time(), deadline)
            self.clock.advance_to(max(nxt, now + 1e-6))

    def set_baud(self, baud: int) -> None:
        super().set_baud(baud)
        self.port.set_baud(baud)

    def _reopen(self, baud: int) -> None:
        self.port.close()
        self._pump(settle_s=0.02)      # a TCP server sees the close
        self.port = _Port(self.endpoint, baud)
        self._pump(settle_s=0.02)      # ... and accepts the new connection

    def close(self) -> None:
        self.port.close()
        self.server.close()


class RealTimeLink(Link):
    """The server in its own thread (monotonic clock), the client sleeping for real."""

    def __init__(self, kind: str, config: FirmwareConfig | None = None) -> None:
        super().__init__()
        self.kind = kind
        self.serial = kind == "pty"
        self.firmware = Firmware(make_plant(), config or FirmwareConfig())
        self.endpoint = _endpoint(kind, None)
        self.server = Server(self.firmware, self.endpoint)
        self.thread = threading.Thread(target=self.server.serve_forever, daemon=True)
        self.thread.start()
        self.port = _Port(self.endpoint, 9600)
        self.t0 = time.monotonic()
        self.lock = threading.Lock()

    def now(self) -> float:
        return time.monotonic() - self.t0

    def write(self, data: bytes) -> None:
        with self.lock:
            self.port.write(data)

    def pulse_thread(self, period_s: float) -> Callable[[], None]:
        done = threading.Event()

        def run() -> None:
            while not done.is_set():
                self.write(bare(0))
                done.wait(period_s)

        th = threading.Thread(target=run, daemon=True)
        th.start()

        def stop() -> None:
            done.set()
            th.join(2)
        return stop

    def _recv(self, timeout_s: float) -> bytes:
        r, _, _ = select.select([self.port.fileno()], [], [], max(0.0, timeout_s))
        return self.port.read() if r else b""

    def set_baud(self, baud: int) -> None:
        super().set_baud(baud)
        self.port.set_baud(baud)

    def _reopen(self, baud: int) -> None:
        with self.lock:
            self.port.close()
            time.sleep(0.02)
            self.port = _Port(self.endpoint, baud)

    def close(self) -> None:
        self.port.close()
        self.server.stop()
        self.thread.join(2)
        self.server.close()


# ---------------------------------------------------------------------------------- results
@dataclass
class Result:
    ok: bool
    why: str = ""
    sips: int = 0
    moved_mm: float = 0.0
    attempts: int = 1
    notes: list[str] = field(default_factory=list)


class ConnectFailed(Exception):
    pass


def _unwrap(d: int) -> int:
    d &= 0x7FFF
    return d - 0x8000 if d > 0x4000 else d


class Drive:
    """Watches SIPs for 'SIPs flow' and 'VEL moved the robot' (odometry from the SIPs)."""

    def __init__(self) -> None:
        self.sips = 0
        self.enabled_seen = False
        self._x: int | None = None
        self._y: int | None = None
        self.dx = 0
        self.dy = 0

    def feed(self, packets: list[Packet]) -> None:
        for p in packets:
            if p.type not in (0x32, 0x33):
                continue
            s = decode_packet(p)
            assert isinstance(s, Sip)
            self.sips += 1
            self.enabled_seen |= bool(s.flags & 0x01)
            if self._x is not None and self._y is not None:
                self.dx += _unwrap(s.xpos - self._x)
                self.dy += _unwrap(s.ypos - self._y)
            self._x, self._y = s.xpos, s.ypos

    @property
    def moved_mm(self) -> float:
        return math.hypot(self.dx, self.dy) * DIST_CONV_MM


def _drive(link: Link, *, keepalive: Callable[[Link, float], None], seconds: float,
           use_vel2: bool = False) -> Drive:
    """After the handshake: SIPs must flow, then ENABLE 1 + VEL 300 must move the robot."""
    d = Drive()
    d.feed(link.read_for(0.35))
    if d.sips < 2:
        raise ConnectFailed("Failed to receive SIPs")
    link.write(C.enable(True))
    link.write(C.vel2(0.3, 0.3) if use_vel2 else C.vel(0.3))
    end = link.now() + seconds
    while link.now() < end - 1e-9:
        keepalive(link, end)
        d.feed(link.read_for(0.0))
    if not d.enabled_seen:
        raise ConnectFailed("motors never reported enabled")
    if d.moved_mm < 20:
        raise ConnectFailed(f"VEL 300 after ENABLE moved the robot {d.moved_mm:.1f} mm")
    link.write(C.vel(0))
    return d


def _every(period_s: float, *packets: bytes) -> Callable[[Link, float], None]:
    def keepalive(link: Link, end: float) -> None:
        link.sleep(min(period_s, max(0.0, end - link.now())))
        if link.now() < end - 1e-9:
            for p in packets:
                link.write(p)
    return keepalive


def _collect_sleep(link: Link, d: Drive | None, dt: float) -> None:
    pk = link.read_for(dt)
    if d is not None:
        d.feed(pk)


# -------------------------------------------------------------------------------- ARIA
def aria_sync(link: Link, *, try_harder: bool = True) -> Packet:
    """ARIA's sync loop (spec §4.2 steps 1-2); returns the SYNC2 reply."""
    if link.serial:
        link.write(WMS2)
    link.read_for(0.2)                    # drain window
    state, misses, tries = 0, 0, 0
    while True:
        tries += 1
        if tries > 50:
            raise ConnectFailed("ARIA: 50 sync tries")
        link.write(bare(state))
        p = link.read_one(1.0)
        if p is None:
            misses += 1
            if misses > 10 or (misses > 5 and misses >= tries):
                raise ConnectFailed("ARIA: Could not connect, no robot responding")
            if link.serial and misses == 2 and misses == tries:
                start = link.baud
                for b in (9600, 38400, 115200, 19200, 57600):
                    link.set_baud(b)
                    link.write(C.close(1))
                    link.sleep(0.003)
                link.set_baud(start)
            if link.serial and misses >= 4:
                link.write(C.open_(1))
            state = 0
        elif p.type == state:
            state += 1
            if state == 3:
                return p
        elif p.type == 0x32 and try_harder:
            link.write(C.close(1))
            end = link.now() + 0.2
            while link.now() < end - 1e-9:
                q = link.read_one(end - link.now())
                if q is not None and q.type == 0x32:
                    link.write(C.close(1))
            state = 0
        elif p.type == 0xFF:
            link.flush()
            state = 0
        else:
            state = 0
        link.sleep(0.08)


def aria(link: Link, *, send_config: bool = True, drive_s: float = 1.5,
         vanish: bool = False) -> Result:
    """ARIA's whole connection, a short drive and its disconnect (spec §4.2, §4.3, §8);
    ``vanish``: the process dies after the drive (no ENABLE 0, no CLOSE, port closed)."""
    aria_sync(link)
    link.sleep(0.1)
    link.write(C.open_(1))
    cfg: ConfigPacket | None = None
    d = Drive()
    if send_config:
        t_open = link.now()
        link.write(C.config_request(1))
        last = link.now()
        while cfg is None and link.now() - t_open < 1.0:
            p = link.read_one(0.2)
            if p is not None and p.type == 0x20:
                c = decode_packet(p)
                assert isinstance(c, ConfigPacket)
                cfg = c
            elif p is not None:
                d.feed([p])
            if cfg is None and link.now() - last >= 0.2:
                link.write(C.config_request(1))
                last = link.now()
        if cfg is None:
            raise ConnectFailed("ARIA: no CONFIG within 1 s of OPEN")
        if link.serial and cfg.auto_baud == 2:
            link.flush()
            link.write(C.hostbaud(38400))
            link.sleep(0.01)
            link.set_baud(38400)
            link.sleep(0.01)
            link.write(C.pulse())
            got = None
            end = link.now() + 0.9
            while got is None and link.now() < end:
                got = link.read_one(0.1)
                if got is None:
                    link.write(C.pulse())
            if got is None:
                raise ConnectFailed("ARIA: Controller did not switch to baud")
            link.queue.appendleft((link.now(), got))
    link.write(C.int_command(62, 1))      # BATTERYINFO(1), a connect callback
    if cfg is not None:
        for pkt in (C.int_command(6, cfg.trans_vel_max), C.int_command(5, cfg.trans_accel),
                    C.int_command(5, -cfg.trans_decel), C.int_command(10, cfg.rot_vel_max),
                    C.int_command(23, cfg.rot_accel), C.int_command(23, -cfg.rot_decel)):
            link.write(pkt)
    # the state reflector refreshes VEL/RVEL every 500 ms
    drv = _drive(link, keepalive=_every(0.5, C.vel(0.3), C.rvel(0.0)), seconds=drive_s)
    if vanish:
        link.reopen(9600)
        return Result(True, sips=drv.sips, moved_mm=drv.moved_mm)
    link.write(C.enable(False))
    link.sleep(0.1)
    link.write(C.close(1))
    link.sleep(1.0)
    link.reopen(9600)                     # ARIA closes the port and restores its baud
    return Result(True, sips=drv.sips, moved_mm=drv.moved_mm)


def no_config(link: Link) -> Result:
    return aria(link, send_config=False)


# -------------------------------------------------------------------------------- p2os
P2OS_BAUDS = (9600, 38400, 19200, 115200, 57600)


def p2os(link: Link, *, drive_s: float = 1.5) -> Result:
    """p2os Setup: baud scan, state machine with bare SYNCs, CLOSE+flush+restart on a
    non-echo, 200 ms steps; then bare OPEN, PULSE; shutdown with bare STOP, bare CLOSE."""
    cycle = 0.2
    ident = None
    for baud in P2OS_BAUDS if link.serial else (9600,):
        if link.serial:
            link.set_baud(baud)
        state, sent = 0, 0
        while ident is None and sent < 5 * 3:
            link.write(bare(state))
            sent += 1
            p = link.read_one(1.0)
            if p is not None and p.type == state:
                state += 1
                if state == 3:
                    ident = p
                    break
            elif p is not None:
                link.write(bare(2))        # CLOSE
                link.sleep(2 * cycle)
                link.flush()
                state = 0
            link.sleep(cycle)
        if ident is not None:
            break
    if ident is None:
        raise ConnectFailed("p2os: Couldn't synchronize with P2OS")
    link.write(bare(1))                    # OPEN
    link.sleep(cycle)
    link.write(bare(0))                    # PULSE
    link.sleep(cycle)
    drv = _drive(link, keepalive=_every(1.0, bare(0)), seconds=drive_s)
    link.write(bare(29))                   # STOP
    link.sleep(cycle)
    link.write(bare(2))                    # CLOSE
    link.sleep(cycle)
    link.reopen(9600)
    return Result(True, sips=drv.sips, moved_mm=drv.moved_mm)


# ------------------------------------------------------------------------- CLOSE-first
def close_first(link: Link, *, drive_s: float = 1.5, tries: int = 5) -> Result:
    """Issue 12's third-party client: a bare CLOSE first, then each SYNC sent and ONE packet
    read (1 s timeout); a packet whose type byte is not the SYNC's number, or none, means
    "send it again" (unread late replies stay queued: the phase slip of issue 12)."""
    link.write(bare(2))                    # kill a server that may still be running
    for n in (0, 1, 2):
        for _ in range(tries):
            link.write(bare(n))
            p = link.read_one(1.0)
            if p is not None and p.type == n:
                break
        else:
            raise ConnectFailed(f"close_first: no reply to SYNC{n}")
    link.write(bare(1))                    # bare OPEN ...
    stop = link.pulse_thread(1.0)          # ... and at once a PULSE thread (real time), or
    if stop is None:                       # its first PULSE written right after the OPEN
        link.write(bare(0))
    try:
        drv = _drive(link, keepalive=_every(1.0, *(() if stop else (bare(0),))),
                     seconds=drive_s)
    finally:
        if stop is not None:
            stop()
    link.write(bare(2))
    link.sleep(0.1)
    link.reopen(link.baud)
    return Result(True, sips=drv.sips, moved_mm=drv.moved_mm)


# ------------------------------------------------------------------------------ rebaud
REBAUD_BAUDS = (115200, 57600, 38400, 19200, 9600)


class Rebaud:
    """Re-opens the port at the next baud before every try (simple sync, 0.5 s timeouts)."""

    def __init__(self) -> None:
        self.i = 0

    def __call__(self, link: Link, *, drive_s: float = 1.5) -> Result:
        for attempt in range(1, 6):  # noqa: B007 - read after the loop
            link.reopen(REBAUD_BAUDS[self.i % len(REBAUD_BAUDS)])
            self.i += 1
            ok = True
            for n in (0, 1, 2):
                link.write(bare(n))
                p = link.read_one(0.5)
                if p is None or p.type != n:
                    ok = False
                    break
            if ok:
                break
            link.write(C.close(1))
        else:
            raise ConnectFailed("rebaud: no handshake in 5 tries")
        link.write(C.open_(1))
        link.write(C.config_request(1))
        drv = _drive(link, keepalive=_every(0.5, C.pulse()), seconds=drive_s, use_vel2=True)
        link.write(C.enable(False))
        link.write(C.close(1))
        link.sleep(0.2)
        return Result(True, sips=drv.sips, moved_mm=drv.moved_mm, attempts=attempt)


# --------------------------------------------------------------------------- slow pulse
def slow_pulse(link: Link) -> Result:
    """ARIA's handshake, then nothing but a PULSE every 1.5 s for 4.5 s (watchdog 2 s)."""
    aria_sync(link)
    link.write(C.open_(1))
    drv = _drive(link, keepalive=_every(1.5, C.pulse()), seconds=4.6)
    if link.firmware.watchdog_tripped or link.firmware.stats.watchdog_trips:
        raise ConnectFailed("slow_pulse: the watchdog tripped")
    link.write(C.enable(False))
    link.write(C.close(1))
    link.sleep(0.2)
    return Result(True, sips=drv.sips, moved_mm=drv.moved_mm)


ZOO: dict[str, Callable[[Link], Result]] = {
    "aria": aria,
    "p2os": p2os,
    "close_first": close_first,
    "rebaud": Rebaud(),
    "no_config": no_config,
    "slow_pulse": slow_pulse,
}


def make_client(name: str) -> Callable[[Link], Result]:
    """A fresh client (the rebaud client keeps its baud cursor across connections)."""
    return Rebaud() if name == "rebaud" else ZOO[name]


def connect_n(link: Link, name: str, n: int) -> list[Result]:
    """Run client ``name`` ``n`` times in a row; a failure is recorded, not raised."""
    client = make_client(name)
    out = []
    for _ in range(n):
        try:
            out.append(client(link))
        except ConnectFailed as exc:
            out.append(Result(False, str(exc)))
            link.reopen(9600)
    return out
