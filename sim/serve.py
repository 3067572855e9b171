"""Real-time serving of the sans-IO firmware over a pty or a TCP listener.

Owns the simulator's I/O: creating the pty (raw mode, optional ``--link`` symlink kept like
socat's ``link=``), the TCP listener (MobileSim-style, one session after another), the
``select`` loop that maps the monotonic clock (optionally sped up) to firmware time, the
fault hooks that need a file descriptor (hang up the pty, reset the TCP connection), and the
baud-change request of HOSTBAUD. All protocol logic stays in ``sim.firmware``.

Timing rules (spec §1.4, §8): each packet is written with one ``write()``/``sendall()``, so
no packet is ever paused mid-way. The loop blocks in one ``select`` on the link (and a wake-up
pipe for :meth:`Server.stop`) until the next due time: the next SIP or reply, the next fault
event or delayed packet; the plant is advanced lazily to the time of each wake-up. While no
session is open and the robot is at rest with its motors off (``Firmware.quiescent``) there is
no due time at all: the loop sleeps until a client writes, and the idle time costs no plant
ticks (``Firmware.skip_idle``). Otherwise no single wait is longer than ``max_wait_s``, so a
robot coasting to rest after CLOSE is stepped to rest and the loop can then go quiet.

pty semantics: the server holds its own slave descriptor, so a client closing the device
(even all clients) never hangs the pty up, and the raw settings survive reopening. Bytes a
client does not read pile up in the slave queue; beyond ``stale_limit`` bytes the queue is
flushed, so an absent client costs nothing and a returning one sees at most ~1 s of old
SIPs (which is what a reconnecting ARIA expects of a robot still open, §4.4).

Connections that are gone (issue 10, §2): bytes from a connection never start anything after
that connection has closed. TCP serves one client at a time; a second connection while one is
attached is accepted and reset at once, with a ``tcp_refused`` log line, so nothing it wrote is
ever read. Bytes read together with the end of their connection (a client that connected,
wrote and hung up before they were read) are passed through :func:`stopping_only`: only the
commands that stop the robot or end its session (STOP, E-STOP, ENABLE 0, VEL/RVEL 0, CLOSE)
still act, so a client's last CLOSE is not lost but nothing can start a session or move the
robot. On a pty, where the server holds its own slave descriptor, the openers of the slave
are counted with inotify (Linux): bytes read when no client has the slave open any more are
filtered the same way, and so are bytes read while a second process has it open (logged,
``pty_second_client``): on a pty the two writers' bytes cannot be told apart, so while two
have it open nothing but a stop acts.

Exceptions: :class:`ServeError` (an ``OSError``) when the pty or socket cannot be set up.
"""

from __future__ import annotations

import contextlib
import ctypes
import ctypes.util
import errno
import fcntl
import math
import os
import select
import socket
import stat
import struct
import termios
import threading
import time
import tty
from collections.abc import Callable
from typing import Protocol

import structlog

from powerbot.arcos.constants import Command
from powerbot.sim.errors import SimError

from .faults import FaultInjector, FaultTarget
from .firmware import Firmware

__all__ = ["PtyEndpoint", "ScaledClock", "ServeError", "ServedRobot", "Server", "ServerClock",
           "TcpEndpoint",
           "parse_hostport", "stopping_only"]

log = structlog.get_logger(__name__)

_BAUD_CONST = {9600: termios.B9600, 19200: termios.B19200, 38400: termios.B38400,
               57600: termios.B57600, 115200: termios.B115200}


class ServeError(SimError, OSError):
    """The simulator could not set up or use its pty or socket."""


def parse_hostport(text: str, default_port: int = 8101) -> tuple[str, int]:
    """``"HOST:PORT"``, ``":PORT"`` or ``"HOST"`` -> (host, port); port 0 = ephemeral."""
    host, sep, port = text.rpartition(":")
    if not sep:
        host, port = text, str(default_port)
    try:
        p = int(port)
    except ValueError:
        raise ServeError(errno.EINVAL, f"--tcp: expected HOST:PORT, found {text!r}") from None
    if not 0 <= p <= 65535:
        raise ServeError(errno.EINVAL, f"--tcp: expected a port 0..65535, found {p}")
    return host or "127.0.0.1", p


#: commands that can only stop the robot or end its session (when their value is 0)
_STOP_ANY = {int(Command.STOP), int(Command.ESTOP), int(Command.CLOSE), int(Command.PULSE)}
_STOP_ZERO = {int(Command.ENABLE), int(Command.VEL), int(Command.RVEL), int(Command.VEL2)}


def stopping_only(data: bytes) -> tuple[bytes, int]:
    """The packets of ``data`` that can only stop the robot or close its session, and how many
    packets were dropped. Incomplete or unframed bytes are dropped as well."""
    kept = bytearray()
    dropped = 0
    i, n = 0, len(data)
    while i < n:
        j = data.find(b"\xfa\xfb", i)
        if j < 0 or j + 3 > n:
            break
        end = j + 3 + data[j + 2]
        if end > n or data[j + 2] < 3:
            dropped += 1
            break
        pkt = data[j:end]
        cmd = pkt[3]
        body = pkt[4:-2]
        zero = len(body) == 3 and body[0] in (0x3B, 0x1B) and body[1] == 0 and body[2] == 0
        if cmd in _STOP_ANY or (cmd in _STOP_ZERO and zero):
            kept += pkt
        else:
            dropped += 1
        i = end
    return bytes(kept), dropped


class _OpenWatch:
    """Counts the processes that have a device open, from inotify's open/close events."""

    _IN_OPEN, _IN_CLOSE = 0x20, 0x08 | 0x10

    def __init__(self) -> None:
        self.fd = -1
        self.wd = -1
        self.count = 0
        name = ctypes.util.find_library("c")
        try:
            self._libc = ctypes.CDLL(name or "libc.so.6", use_errno=True)
            self.fd = self._libc.inotify_init1(os.O_NONBLOCK | os.O_CLOEXEC)
        except (OSError, AttributeError):
            self.fd = -1

    @property
    def available(self) -> bool:
        return self.fd >= 0 and self.wd >= 0

    def watch(self, path: str) -> None:
        """Watch ``path`` from now on (openers before this call are not counted)."""
        if self.fd < 0:
            return
        if self.wd >= 0:
            self._libc.inotify_rm_watch(self.fd, self.wd)
        self.wd = self._libc.inotify_add_watch(self.fd, path.encode(),
                                               self._IN_OPEN | self._IN_CLOSE)
        self.count = 0

    def drain(self) -> list[int]:
        """Apply the pending events; returns the counts after each change."""
        changes: list[int] = []
        if self.fd < 0:
            return changes
        while True:
            try:
                buf = os.read(self.fd, 4096)
            except (BlockingIOError, OSError):
                return changes
            i = 0
            while i + 16 <= len(buf):
                wd, mask, _cookie, ln = struct.unpack_from("iIII", buf, i)
                i += 16 + ln
                if wd != self.wd:
                    continue
                if mask & self._IN_OPEN:
                    self.count += 1
                    changes.append(self.count)
                elif mask & self._IN_CLOSE:
                    self.count = max(0, self.count - 1)
                    changes.append(self.count)

    def close(self) -> None:
        if self.fd >= 0:
            os.close(self.fd)
            self.fd = -1


class ServerClock(Protocol):
    """What the server reads of its clock: the firmware's time in seconds. A
    :class:`ScaledClock` also scales the server's waits to wall time; any other clock (a
    test's virtual one) waits its own seconds."""

    def now(self) -> float: ...


class ScaledClock:
    """Monotonic time scaled by ``speed`` (1.0 = real time), starting at ``start``."""

    def __init__(self, speed: float = 1.0, start: float = 0.0,
                 source: Callable[[], float] = time.monotonic) -> None:
        if not speed > 0:
            raise ValueError(f"speed: expected > 0, found {speed!r}")
        self.speed = speed
        self._src = source
        self._m0 = source()
        self._start = start

    def now(self) -> float:
        return self._start + (self._src() - self._m0) * self.speed

    def wall_delay(self, sim_dt: float) -> float:
        return sim_dt / self.speed


class PtyEndpoint:
    """A pseudo-terminal in raw mode; the client opens :attr:`path` (or the link)."""

    kind = "pty"

    def __init__(self, link: str | None = None, stale_limit: int = 2048) -> None:
        self.link = os.path.abspath(link) if link else None
        self.stale_limit = stale_limit
        self.master = -1
        self.slave = -1
        self.path = ""
        self.openers = _OpenWatch()
        self._open()

    def _check_link(self, ours: str) -> None:
        """Refuse a ``--link`` that is not ours to replace: anything but a symlink, or a
        symlink to a pty that is still live (another simulator serves it). A dangling link
        (a simulator that was killed) is replaced."""
        link = self.link
        assert link is not None
        if not os.path.lexists(link):
            return
        if not os.path.islink(link):
            self._fail_link(f"--link {link}: expected a symlink or nothing, found an existing "
                            "file; choose another path")
        target = os.readlink(link)
        if target in (ours, self.path):  # our old pty, or a dead one whose number we got
            return
        try:
            live = stat.S_ISCHR(os.stat(link).st_mode)
        except OSError:
            live = False
        if live:
            self._fail_link(f"--link {link}: expected a free path, found a link to the live "
                            f"pty {target} (another simulator?); stop it or choose another path")

    def _fail_link(self, message: str) -> None:
        self._close_fds()
        raise ServeError(errno.EEXIST, message)

    def _open(self) -> None:
        old_path = self.path
        try:
            self.master, self.slave = os.openpty()
            tty.setraw(self.slave)
            attrs = termios.tcgetattr(self.slave)
            attrs[4] = attrs[5] = termios.B9600
            termios.tcsetattr(self.slave, termios.TCSANOW, attrs)
            os.set_blocking(self.master, False)
            self.path = os.ttyname(self.slave)
            self.openers.watch(self.path)
        except OSError as exc:
            raise ServeError(exc.errno or errno.EIO, f"cannot create a pty: {exc}") from exc
        if self.link:
            self._check_link(old_path)
            tmp = f"{self.link}.tmp{os.getpid()}"
            try:
                if os.path.lexists(tmp):
                    os.unlink(tmp)
                os.symlink(self.path, tmp)
                os.replace(tmp, self.link)
            except OSError as exc:
                raise ServeError(exc.errno or errno.EIO,
                                 f"--link {self.link}: cannot create the symlink: {exc}") from exc

    def describe(self) -> dict[str, str]:
        d = {"pty": self.path}
        if self.link:
            d["link"] = self.link
        return d

    def fileno(self) -> int:
        return self.master

    def clients_changed(self) -> None:
        """Apply open/close events of the slave; log a second opener."""
        for count in self.openers.drain():
            log.info("pty_clients", clients=count, pty=self.path)
            if count > 1:
                log.warning("pty_second_client", clients=count, pty=self.path,
                            message="a second process opened the robot's pty while a client "
                                    "has it open; both are heard")

    def peer_closed(self) -> bool:
        """True when the bytes read cannot be trusted to come from one attached client: no
        process has the slave open any more, or two do (their bytes are interleaved and
        cannot be told apart). Known only with inotify (Linux); otherwise always False."""
        self.clients_changed()
        return self.openers.available and self.openers.count != 1

    def read(self) -> bytes | None:
        try:
            return os.read(self.master, 4096)
        except BlockingIOError:
            return b""
        except OSError as exc:
            if exc.errno == errno.EIO:
                return None
            raise

    def connected(self) -> bool:
        return True

    def write(self, data: bytes) -> None:
        self._drop_stale()
        try:
            n = os.write(self.master, data)
            if n < len(data):  # queue full: drop the rest rather than stall the robot
                log.debug("pty_short_write", wrote=n, of=len(data))
        except BlockingIOError:
            pass

    def _drop_stale(self) -> None:
        buf = bytearray(4)
        try:
            fcntl.ioctl(self.slave, termios.FIONREAD, buf)
        except OSError:
            return
        if struct.unpack("i", bytes(buf))[0] > self.stale_limit:
            termios.tcflush(self.slave, termios.TCIFLUSH)

    def set_baud(self, baud: int) -> None:
        const = _BAUD_CONST.get(baud)
        if const is None:
            return
        attrs = termios.tcgetattr(self.slave)
        attrs[4] = attrs[5] = const
        termios.tcsetattr(self.slave, termios.TCSANOW, attrs)

    def hangup(self) -> None:
        """Fault: the cable is pulled. Close this pty and make a new one (link follows)."""
        old, old_fds = self.path, (self.slave, self.master)
        self._open()               # the new device first, so it never reuses the old number
        for fd in old_fds:
            with contextlib.suppress(OSError):
                os.close(fd)
        log.warning("pty_hangup", old=old, new=self.path, link=self.link)

    def _close_fds(self) -> None:
        for fd in (self.slave, self.master):
            if fd >= 0:
                with contextlib.suppress(OSError):
                    os.close(fd)
        self.master = self.slave = -1

    def close(self) -> None:
        path = self.path
        self._close_fds()
        self.openers.close()
        # remove only our own link: another simulator may have it now
        if self.link and os.path.islink(self.link):
            try:
                if os.readlink(self.link) == path:
                    os.unlink(self.link)
            except OSError:
                pass


class TcpEndpoint:
    """A TCP listener serving one client connection at a time (like MobileSim)."""

    kind = "tcp"

    def __init__(self, host: str = "127.0.0.1", port: int = 8101) -> None:
        try:
            self.listener = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
            self.listener.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
            self.listener.bind((host, port))
            self.listener.listen(4)
            self.listener.setblocking(False)
        except OSError as exc:
            raise ServeError(exc.errno or errno.EIO,
                             f"cannot listen on {host}:{port}: {exc}") from exc
        self.host, self.port = self.listener.getsockname()[:2]
        self.client: socket.socket | None = None
        self._eof = False
        self.refused = 0

    def describe(self) -> dict[str, str]:
        return {"tcp": f"{self.host}:{self.port}"}

    def fileno(self) -> int:
        return self.client.fileno() if self.client is not None else self.listener.fileno()

    def connected(self) -> bool:
        return self.client is not None

    def accept(self) -> bool:
        try:
            conn, addr = self.listener.accept()
        except BlockingIOError:
            return False
        conn.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        conn.setblocking(False)
        self.client = conn
        self._eof = False
        log.info("tcp_client", peer=f"{addr[0]}:{addr[1]}")
        return True

    def refuse_pending(self) -> int:
        """Reset every connection waiting on the listener while a client is attached."""
        n = 0
        while True:
            try:
                conn, addr = self.listener.accept()
            except (BlockingIOError, OSError):
                return n
            conn.setsockopt(socket.SOL_SOCKET, socket.SO_LINGER, struct.pack("ii", 1, 0))
            conn.close()
            n += 1
            self.refused += 1
            log.warning("tcp_refused", peer=f"{addr[0]}:{addr[1]}",
                        message="a client is already connected: second connection reset, "
                                "nothing it sent was read")

    def read(self) -> bytes | None:
        """What is waiting, in one piece; ``None`` at the end of the connection. When the
        end is already in sight behind the data, :meth:`peer_closed` turns true."""
        assert self.client is not None
        if self._eof:
            return None
        chunks: list[bytes] = []
        while True:
            try:
                data = self.client.recv(65536)
            except BlockingIOError:
                break
            except OSError:
                self._eof = True
                break
            if not data:
                self._eof = True
                break
            chunks.append(data)
        if not chunks:
            return None if self._eof else b""
        return b"".join(chunks)

    def peer_closed(self) -> bool:
        return self._eof

    def write(self, data: bytes) -> None:
        if self.client is None:
            return
        try:
            self.client.sendall(data)
        except BlockingIOError:
            pass
        except OSError:
            self.drop()

    def set_baud(self, baud: int) -> None:
        pass

    def drop(self, reset: bool = False) -> None:
        if self.client is None:
            return
        if reset:
            self.client.setsockopt(socket.SOL_SOCKET, socket.SO_LINGER, struct.pack("ii", 1, 0))
        with contextlib.suppress(OSError):
            self.client.close()
        self.client = None

    def hangup(self) -> None:
        """Fault: reset the connection (RST); the next client is accepted as usual."""
        log.warning("tcp_reset")
        self.drop(reset=True)

    def close(self) -> None:
        self.drop()
        self.listener.close()


class ServedRobot(Protocol):
    """What :class:`Server` serves: :class:`Firmware`, or ``app.replay``'s recorded robot."""

    def receive(self, data: bytes, now: float) -> None: ...
    def poll_packets(self, now: float) -> list[bytes]: ...
    def next_due(self) -> float: ...
    def quiescent(self) -> bool: ...
    def skip_idle(self, now: float) -> None: ...
    def connection_lost(self) -> None: ...
    def take_baud_request(self) -> int | None: ...


class Server:
    """Runs :class:`Firmware` in real time (or ``speed`` x) over one endpoint.

    Args:
        firmware: the robot (any :class:`ServedRobot`; the faults' state changes apply to a
            :class:`Firmware` only).
        endpoint: :class:`PtyEndpoint` or :class:`TcpEndpoint`.
        clock: a :class:`ServerClock` in firmware seconds (default :class:`ScaledClock`).
        faults: optional :class:`FaultInjector`.
        max_wait_s: longest single wait while the robot is not quiescent (wall seconds).
    """

    def __init__(self, firmware: ServedRobot, endpoint: PtyEndpoint | TcpEndpoint, *,
                 clock: ServerClock | None = None, faults: FaultInjector | None = None,
                 max_wait_s: float = 0.25) -> None:
        self.firmware = firmware
        self._fault_target: FaultTarget | None = \
            firmware if isinstance(firmware, Firmware) else None
        self.endpoint = endpoint
        self.clock = clock or ScaledClock(
            start=firmware.now if isinstance(firmware, Firmware) else 0.0)
        self.faults = faults or FaultInjector(t0=self.clock.now())
        self.max_wait_s = max_wait_s
        self.stop_event = threading.Event()
        self._queue: list[tuple[float, bytes]] = []
        self.loops = 0
        self._wake_r, self._wake_w = os.pipe()  # stop() wakes a select with no timeout
        os.set_blocking(self._wake_r, False)
        os.set_blocking(self._wake_w, False)

    def _wall_wait(self, sim_dt: float) -> float:
        clock = self.clock
        w = clock.wall_delay(sim_dt) if isinstance(clock, ScaledClock) else sim_dt
        return max(0.0, min(self.max_wait_s, w))

    def stop(self) -> None:
        self.stop_event.set()
        with contextlib.suppress(OSError):  # pipe full (already woken) or closed
            os.write(self._wake_w, b"x")

    def _timeout(self, now: float, quiet: bool) -> float | None:
        """Wall seconds to wait: to the next due time; ``None`` (no limit) when quiet."""
        due = min(self.firmware.next_due(), self.faults.next_event_time(),
                  self._queue[0][0] if self._queue else math.inf)
        if due == math.inf:
            return None if quiet else self.max_wait_s
        return self._wall_wait(due - now)

    def step(self, wait: bool = True) -> None:  # noqa: C901 - the serve loop: inputs, timers, link
        """One loop iteration: wait for input or the next due time, then serve."""
        fw, ep = self.firmware, self.endpoint
        now = self.clock.now()
        quiet = fw.quiescent()
        if quiet:
            fw.skip_idle(now)
        timeout = self._timeout(now, quiet) if wait else 0.0
        listen_tcp = isinstance(ep, TcpEndpoint) and not ep.connected()
        fds = [ep.fileno()]
        if isinstance(ep, TcpEndpoint) and not listen_tcp:
            fds.append(ep.listener.fileno())
        elif isinstance(ep, PtyEndpoint) and ep.openers.fd >= 0:
            fds.append(ep.openers.fd)
        try:
            r, _, _ = select.select([*fds, self._wake_r], [], [], timeout)
        except (OSError, ValueError):
            r = []
        now = self.clock.now()
        if quiet:
            fw.skip_idle(now)  # the idle time up to this wake-up cost no plant ticks
        if self._wake_r in r:
            with contextlib.suppress(OSError):
                os.read(self._wake_r, 64)
            r = [fd for fd in r if fd != self._wake_r]
        if isinstance(ep, TcpEndpoint) and not listen_tcp and ep.listener.fileno() in r:
            ep.refuse_pending()
        if isinstance(ep, PtyEndpoint) and ep.openers.fd >= 0 and ep.openers.fd in r:
            ep.clients_changed()   # only when inotify has events (a failed read costs more)
        if ep.fileno() in r:
            if listen_tcp:
                assert isinstance(ep, TcpEndpoint)
                ep.accept()
            else:
                data = ep.read()
                if data is None:
                    fw.connection_lost()
                    if isinstance(ep, TcpEndpoint):
                        log.info("tcp_client_gone")
                        ep.drop()
                    else:
                        time.sleep(self._wall_wait(0.01))  # pty with no slave: EIO spins
                elif data:
                    if ep.peer_closed():  # its connection is gone: only stops may act
                        data, dropped = stopping_only(data)
                        if dropped:
                            log.warning("closed_client_bytes", dropped_packets=dropped,
                                        kept_bytes=len(data),
                                        message="bytes from a connection that has closed: "
                                                "only stop/close commands acted")
                    data = self.faults.incoming(data, now)
                    if data:
                        fw.receive(data, now)
        self.faults.update(now, self._fault_target)
        if self.faults.take_hangup():
            fw.connection_lost()
            ep.hangup()
            self._queue.clear()
        for item in self.faults.outgoing(fw.poll_packets(now), now):
            self._queue.append(item)
        self._queue.sort(key=lambda it: it[0])
        while self._queue and self._queue[0][0] <= now:
            data = self._queue.pop(0)[1]
            if ep.connected():
                ep.write(data)
        baud = fw.take_baud_request()
        if baud is not None:
            ep.set_baud(baud)
        self.loops += 1

    def serve_forever(self) -> None:
        """Serve until :meth:`stop` (or the stop event) is set."""
        while not self.stop_event.is_set():
            self.step()

    def close(self) -> None:
        self.endpoint.close()
        for fd in (self._wake_r, self._wake_w):
            with contextlib.suppress(OSError):
                os.close(fd)
        self._wake_r = self._wake_w = -1
