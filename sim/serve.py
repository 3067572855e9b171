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

Exceptions: :class:`ServeError` (an ``OSError``) when the pty or socket cannot be set up.
"""

from __future__ import annotations

import errno
import fcntl
import math
import os
import select
import socket
import struct
import termios
import threading
import time
import tty
from collections.abc import Callable
from typing import Any

import structlog

from powerbot.sim.errors import SimError

from .faults import FaultInjector
from .firmware import Firmware

__all__ = ["PtyEndpoint", "ScaledClock", "ServeError", "Server", "TcpEndpoint", "parse_hostport"]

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
        self._open()

    def _open(self) -> None:
        try:
            self.master, self.slave = os.openpty()
            tty.setraw(self.slave)
            attrs = termios.tcgetattr(self.slave)
            attrs[4] = attrs[5] = termios.B9600
            termios.tcsetattr(self.slave, termios.TCSANOW, attrs)
            os.set_blocking(self.master, False)
            self.path = os.ttyname(self.slave)
        except OSError as exc:
            raise ServeError(exc.errno or errno.EIO, f"cannot create a pty: {exc}") from exc
        if self.link:
            tmp = f"{self.link}.tmp{os.getpid()}"
            try:
                if os.path.lexists(tmp):
                    os.unlink(tmp)
                os.symlink(self.path, tmp)
                os.replace(tmp, self.link)
            except OSError as exc:
                raise ServeError(exc.errno or errno.EIO,
                                 f"--link {self.link}: cannot create the symlink: {exc}") from exc

    def describe(self) -> dict[str, Any]:
        d: dict[str, Any] = {"pty": self.path}
        if self.link:
            d["link"] = self.link
        return d

    def fileno(self) -> int:
        return self.master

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
            try:
                os.close(fd)
            except OSError:
                pass
        log.warning("pty_hangup", old=old, new=self.path, link=self.link)

    def _close_fds(self) -> None:
        for fd in (self.slave, self.master):
            if fd >= 0:
                try:
                    os.close(fd)
                except OSError:
                    pass
        self.master = self.slave = -1

    def close(self) -> None:
        self._close_fds()
        if self.link and os.path.islink(self.link):
            try:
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

    def describe(self) -> dict[str, Any]:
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
        log.info("tcp_client", peer=f"{addr[0]}:{addr[1]}")
        return True

    def read(self) -> bytes | None:
        assert self.client is not None
        try:
            data = self.client.recv(4096)
        except BlockingIOError:
            return b""
        except OSError:
            return None
        return data if data else None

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
        try:
            self.client.close()
        except OSError:
            pass
        self.client = None

    def hangup(self) -> None:
        """Fault: reset the connection (RST); the next client is accepted as usual."""
        log.warning("tcp_reset")
        self.drop(reset=True)

    def close(self) -> None:
        self.drop()
        self.listener.close()


class Server:
    """Runs :class:`Firmware` in real time (or ``speed`` x) over one endpoint.

    Args:
        firmware: the robot.
        endpoint: :class:`PtyEndpoint` or :class:`TcpEndpoint`.
        clock: object with ``now()`` in firmware seconds (default :class:`ScaledClock`).
        faults: optional :class:`FaultInjector`.
        max_wait_s: longest single wait while the robot is not quiescent (wall seconds).
    """

    def __init__(self, firmware: Firmware, endpoint: PtyEndpoint | TcpEndpoint, *,
                 clock: Any | None = None, faults: FaultInjector | None = None,
                 max_wait_s: float = 0.25) -> None:
        self.firmware = firmware
        self.endpoint = endpoint
        self.clock = clock or ScaledClock(start=firmware.now)
        self.faults = faults or FaultInjector(t0=self.clock.now())
        self.max_wait_s = max_wait_s
        self.stop_event = threading.Event()
        self._queue: list[tuple[float, bytes]] = []
        self.loops = 0
        self._wake_r, self._wake_w = os.pipe()  # stop() wakes a select with no timeout
        os.set_blocking(self._wake_r, False)
        os.set_blocking(self._wake_w, False)

    def _wall_wait(self, sim_dt: float) -> float:
        scale = getattr(self.clock, "wall_delay", None)
        w = scale(sim_dt) if scale else sim_dt
        return max(0.0, min(self.max_wait_s, w))

    def stop(self) -> None:
        self.stop_event.set()
        try:
            os.write(self._wake_w, b"x")
        except OSError:  # pipe full (already woken) or closed
            pass

    def _timeout(self, now: float, quiet: bool) -> float | None:
        """Wall seconds to wait: to the next due time; ``None`` (no limit) when quiet."""
        due = min(self.firmware.next_due(), self.faults.next_event_time(),
                  self._queue[0][0] if self._queue else math.inf)
        if due == math.inf:
            return None if quiet else self.max_wait_s
        return self._wall_wait(due - now)

    def step(self, wait: bool = True) -> None:
        """One loop iteration: wait for input or the next due time, then serve."""
        fw, ep = self.firmware, self.endpoint
        now = self.clock.now()
        quiet = fw.quiescent()
        if quiet:
            fw.skip_idle(now)
        timeout = self._timeout(now, quiet) if wait else 0.0
        listen_tcp = isinstance(ep, TcpEndpoint) and not ep.connected()
        try:
            r, _, _ = select.select([ep.fileno(), self._wake_r], [], [], timeout)
        except (OSError, ValueError):
            r = []
        now = self.clock.now()
        if quiet:
            fw.skip_idle(now)  # the idle time up to this wake-up cost no plant ticks
        if self._wake_r in r:
            try:
                os.read(self._wake_r, 64)
            except OSError:
                pass
            r = [fd for fd in r if fd != self._wake_r]
        if r:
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
                    data = self.faults.incoming(data, now)
                    if data:
                        fw.receive(data, now)
        self.faults.update(now, fw)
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
            try:
                os.close(fd)
            except OSError:
                pass
        self._wake_r = self._wake_w = -1
