"""Byte transports for the ARCOS client, opened from a URL through pyserial.

This module owns the I/O seam between :class:`arcos.client.ArcosClient` and the wire. It knows
nothing about packets: it moves bytes, waits with a timeout, changes the baud rate and turns
every way a link can die (EOF on a pty or socket, ``EIO``, connection reset) into
:class:`arcos.errors.LinkLost`. Opening problems (bad URL, missing device, permission denied,
connection refused) become :class:`arcos.errors.TransportError` with one clear line.

URL schemes (one explicit table, no guessing: the project style rules):

=====================  ==========================================================  =========
URL                    opens                                                       serial?
=====================  ==========================================================  =========
``/dev/ttyUSB0``       a device or pty path, 8N1, no flow control (spec §4.5)      yes
``tcp://host:port``    a TCP stream (MobileSim/AMRISim, serial bridges; §9.1);     no
                       no port means 8101, as in ARIA and MobileSim (§4.2, §9.1)
``socket://host:port`` the same (pyserial's own spelling)                          no
``loop://``            pyserial's in-memory loopback (tests)                       no
=====================  ==========================================================  =========

"serial?" decides whether the connection does the serial-only parts of the handshake (the
``WMS2`` modem prefix, the blind CLOSE burst and the HOSTBAUD switch, spec §4.2).
"""

from __future__ import annotations

import contextlib
import errno
import os
import re
import select
import urllib.parse
from typing import Protocol, runtime_checkable

import serial
import structlog

from .errors import LinkLost, TransportError

__all__ = ["DEFAULT_TCP_PORT", "SCHEMES", "SerialTransport", "Transport", "open_transport",
           "tcp_address", "validate_url"]

log = structlog.get_logger(__name__)

#: scheme → what it means (used in error messages)
SCHEMES: dict[str, str] = {
    "": "device or pty path, e.g. /dev/ttyUSB0",
    "tcp": "tcp://host:port",
    "socket": "socket://host:port",
    "loop": "loop:// (in-memory loopback)",
}

#: the port of ``tcp://host`` without one: ARIA's and MobileSim's default (spec §9.1)
DEFAULT_TCP_PORT = 8101

_READ_CHUNK = 4096


@runtime_checkable
class Transport(Protocol):
    """What the client needs from a link (docs/interfaces.md, ``arcos.transport``).

    ``url`` names the link in messages; ``is_serial`` is true for a line with a baud rate (a
    device or a pty: the client then does WMS2, the CLOSE burst and the HOSTBAUD switch);
    ``baud`` is that line's current speed (ignored when ``is_serial`` is false).
    """

    url: str
    is_serial: bool

    @property
    def baud(self) -> int: ...

    def write(self, data: bytes) -> None:
        """Write all of ``data``; raise :class:`LinkLost` if the peer has gone."""

    def read(self, timeout_s: float) -> bytes:
        """Wait up to ``timeout_s`` for at least one byte; return what is available.

        Returns ``b""`` on timeout; raises :class:`LinkLost` on hangup or reset.
        """

    def set_baud(self, baud: int) -> None:
        """Change the line speed (a no-op on links without one)."""

    def close(self) -> None:
        """Release the link; safe to call twice."""


class SerialTransport:
    """A :class:`Transport` over any open ``serial.Serial``-like object (device, socket, loop).

    Args:
        port: an open pyserial port object.
        url: the URL it was opened from (for messages).
        is_serial: True for a real line with a baud rate (device or pty).
    """

    def __init__(self, port: serial.SerialBase, *, url: str, is_serial: bool) -> None:
        self._port = port
        self.url = url
        self.is_serial = is_serial
        self._closed = False
        try:
            # posix serial: wait with select, read non-blocking
            self._fd: int | None = port.fileno()
        except (AttributeError, OSError, serial.SerialException):
            self._fd = None
        if self._fd is not None:
            port.timeout = 0

    @property
    def baud(self) -> int:
        """Current line speed in baud."""
        return int(self._port.baudrate)

    def write(self, data: bytes) -> None:
        if self._closed:
            raise LinkLost(f"{self.url}: write on a closed transport")
        try:
            if self._fd is not None:
                self._write_fd(self._fd, data)
            else:
                self._port.write(data)
        except (serial.SerialException, OSError) as exc:
            raise LinkLost(f"{self.url}: write failed, peer gone ({exc})") from exc

    @staticmethod
    def _write_fd(fd: int, data: bytes) -> None:
        # One os.write per packet batch (pyserial's own write adds a select per call). The fd
        # is non-blocking (pyserial opens it so), so a full queue waits for writability.
        view = memoryview(data)
        while view:
            try:
                n = os.write(fd, view)
            except BlockingIOError:
                select.select([], [fd], [])
                continue
            view = view[n:]

    def read(self, timeout_s: float) -> bytes:
        if self._closed:
            raise LinkLost(f"{self.url}: read on a closed transport")
        timeout_s = max(0.0, timeout_s)
        try:
            if self._fd is not None:
                # One wait per call, exactly as long as the caller's deadline allows; then one
                # non-blocking os.read (pyserial's read would select a second time).
                ready, _, _ = select.select([self._fd], [], [], timeout_s)
                if not ready:
                    return b""
                try:
                    data = os.read(self._fd, _READ_CHUNK)
                except BlockingIOError:  # spurious wake-up: nothing after all
                    return b""
                if not data:
                    # select said readable but nothing came: the other end is gone
                    raise LinkLost(f"{self.url}: hangup (readable but no data)")
                return data
            self._port.timeout = timeout_s
            first = self._port.read(1)
            if not first:
                return b""
            self._port.timeout = 0
            return bytes(first) + bytes(self._port.read(_READ_CHUNK))
        except LinkLost:
            raise
        except (serial.SerialException, OSError) as exc:
            raise LinkLost(f"{self.url}: hangup ({exc})") from exc

    def set_baud(self, baud: int) -> None:
        if not self.is_serial:
            return
        try:
            self._port.flush()  # let queued bytes leave at the old speed first
            self._port.baudrate = baud
        except (serial.SerialException, OSError, ValueError) as exc:
            raise TransportError(f"{self.url}: cannot set baud", expected="a supported rate",
                                 found=baud) from exc
        log.debug("baud changed", url=self.url, baud=baud)

    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        with contextlib.suppress(serial.SerialException, OSError):  # a dead link: not news
            self._port.close()

    def __repr__(self) -> str:
        return f"SerialTransport({self.url!r}, serial={self.is_serial})"


def tcp_address(url: str) -> tuple[str, int]:
    """``(host, port)`` of a ``tcp://`` / ``socket://`` URL; no port means
    :data:`DEFAULT_TCP_PORT` (8101). Raises :class:`TransportError` for a malformed one."""
    return _parse_host_port(url, urllib.parse.urlsplit(url))


def _parse_host_port(url: str, parts: urllib.parse.SplitResult) -> tuple[str, int]:
    try:
        host, port = parts.hostname, parts.port
    except ValueError as exc:  # port not a number or out of range
        raise TransportError("bad TCP URL", expected="tcp://host:port with port 1-65535",
                             found=url) from exc
    if port is None and not parts.netloc.endswith(":"):
        port = DEFAULT_TCP_PORT
    if not host or port is None or not 0 < port < 65536 or parts.path not in ("", "/"):
        raise TransportError("bad TCP URL", expected="tcp://host:port with port 1-65535",
                             found=url)
    return host, port


def validate_url(url: str) -> tuple[str, str, int | None]:
    """Check ``url``'s form without opening anything: ``(scheme, host or path, port)``.

    Every subcommand calls this before it creates a file or touches a device, so a malformed
    URL (``tcp://[::1``) is one clear line, never a traceback or a half-made log.

    Raises:
        TransportError: empty, unknown scheme, or a TCP URL without a valid host and port.
    """
    if not isinstance(url, str) or not url.strip():
        raise TransportError("no robot URL given", expected="a device path or tcp://host:port",
                             found=url)
    url = url.strip()
    try:
        parts = urllib.parse.urlsplit(url) if "://" in url else None
    except ValueError as exc:  # e.g. "Invalid IPv6 URL" for tcp://[::1
        raise TransportError(f"malformed URL ({exc})", expected="a device path or "
                             "tcp://host:port (IPv6: tcp://[::1]:8101)", found=url) from exc
    scheme = parts.scheme.lower() if parts else ""
    if scheme not in SCHEMES:
        raise TransportError(f"unknown URL scheme {scheme!r}",
                             expected="one of " + ", ".join(SCHEMES.values()), found=url)
    if scheme in ("tcp", "socket"):
        assert parts is not None
        host, port = _parse_host_port(url, parts)
        return scheme, host, port
    return scheme, url, None


def open_transport(url: str, baud: int = 9600) -> SerialTransport:
    """Open ``url`` (see the module table) at ``baud`` (serial lines only; ARIA's default 9600).

    Raises:
        TransportError: unknown scheme, malformed URL, missing device, permission denied,
            connection refused, or any other failure to open; one line, no traceback needed.
    """
    scheme, host, port = validate_url(url)
    url = url.strip()
    try:
        if scheme in ("tcp", "socket"):
            netloc = f"[{host}]" if ":" in host else host   # IPv6 literal
            port_obj = serial.serial_for_url(f"socket://{netloc}:{port}", timeout=0)
            return SerialTransport(port_obj, url=url, is_serial=False)
        if scheme == "loop":
            return SerialTransport(serial.serial_for_url("loop://", timeout=0), url=url,
                                   is_serial=False)
        return _open_device(url, baud)
    except TransportError:
        raise
    except (serial.SerialException, OSError, ValueError) as exc:
        raise TransportError(f"cannot open {url}: {_reason(exc)}") from exc


#: ``host:port`` / ``[v6]:port`` written without ``tcp://`` (gets a hint, never guessed)
_HOST_PORT = re.compile(r"(?:[A-Za-z0-9][A-Za-z0-9.-]*|\[[0-9A-Fa-f:.]+\]):\d{1,5}")


def _open_device(path: str, baud: int) -> SerialTransport:
    if not os.path.exists(path) and _HOST_PORT.fullmatch(path):
        raise TransportError(f"no such device {path}; for a TCP robot write tcp://{path}",
                             expected="a device path or tcp://host:port", found=path)
    if not os.path.exists(path):
        raise TransportError(f"no such device {path}",
                             expected="an existing serial device or pty path", found=path)
    if not os.access(path, os.R_OK | os.W_OK):
        raise TransportError(f"permission denied on {path} (is your user in the dialout group?)",
                             expected="read/write access", found=path)
    if baud not in serial.SerialBase.BAUDRATES:
        raise TransportError("unsupported baud rate", expected="a standard rate such as 9600",
                             found=baud)
    try:
        port = serial.Serial(
            path, baudrate=baud, bytesize=serial.EIGHTBITS, parity=serial.PARITY_NONE,
            stopbits=serial.STOPBITS_ONE, xonxoff=False, rtscts=False, dsrdtr=False, timeout=0,
        )
    except serial.SerialException as exc:
        raise TransportError(f"cannot open {path}: {_reason(exc)}") from exc
    return SerialTransport(port, url=path, is_serial=True)


def _reason(exc: BaseException) -> str:
    """The useful part of a pyserial/OS error, e.g. 'connection refused'."""
    err = exc.errno if isinstance(exc, OSError) else None   # SerialException is an OSError
    if err is None and exc.args and isinstance(exc.args[0], int):
        err = exc.args[0]
    for cause in (exc, exc.__cause__, exc.__context__):
        code = cause.errno if isinstance(cause, OSError) else None
        if code is not None:
            err = code
            break
    if err == errno.ECONNREFUSED or "Connection refused" in str(exc):
        return "connection refused (is the robot or simulator listening?)"
    if err in (errno.EACCES, errno.EPERM):
        return "permission denied"
    if err == errno.ENOENT:
        return "no such device"
    if err == errno.EBUSY:
        return "device busy (another program has it open?)"
    text = str(exc).strip() or type(exc).__name__
    return text.splitlines()[0]
