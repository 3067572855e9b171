"""Transports by URL over real ptys and sockets (no mocks of serial)."""

from __future__ import annotations

import os
import socket
import time

import pytest
import serial

from powerbot.arcos.errors import LinkLost, TransportError
from powerbot.arcos.transport import SerialTransport, Transport, open_transport


@pytest.fixture
def server():
    srv = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
    srv.bind(("127.0.0.1", 0))
    srv.listen(1)
    yield srv
    srv.close()


def test_pty_path_opens_as_8n1_serial_without_flow_control(pty_pair):
    master, path = pty_pair
    t = open_transport(path, baud=9600)
    try:
        assert isinstance(t, Transport) and t.is_serial
        port = t._port
        assert isinstance(port, serial.Serial)
        assert (port.bytesize, port.parity, port.stopbits) == (8, "N", 1)
        assert not (port.xonxoff or port.rtscts or port.dsrdtr)
        assert t.baud == 9600
        t.set_baud(38400)
        assert t.baud == 38400
        os.write(master, b"\xfa\xfb\x03\x00\x00\x00")
        assert t.read(1.0) == b"\xfa\xfb\x03\x00\x00\x00"
        t.write(b"hello")
        assert os.read(master, 100) == b"hello"
    finally:
        t.close()
        t.close()  # idempotent


def test_read_times_out_with_empty_bytes(pty_pair):
    master, path = pty_pair
    t = open_transport(path)
    try:
        t0 = time.monotonic()
        assert t.read(0.15) == b""
        assert 0.14 <= time.monotonic() - t0 < 0.5
        assert t.read(0.0) == b""
    finally:
        t.close()


def test_read_returns_what_is_available_not_a_fixed_size(pty_pair):
    master, path = pty_pair
    t = open_transport(path)
    try:
        os.write(master, bytes(range(200)))
        got = b""
        while len(got) < 200:
            chunk = t.read(1.0)
            assert chunk
            got += chunk
        assert got == bytes(range(200))
    finally:
        t.close()


def test_pty_hangup_raises_link_lost(pty_pair):
    master, path = pty_pair
    t = open_transport(path)
    try:
        os.close(master)
        with pytest.raises(LinkLost, match="hangup"):
            t.read(1.0)
    finally:
        t.close()


@pytest.mark.slow
def test_tcp_url_reads_writes_and_detects_peer_close(server):
    port = server.getsockname()[1]
    t = open_transport(f"tcp://127.0.0.1:{port}")
    conn, _ = server.accept()
    try:
        assert not t.is_serial
        t.set_baud(115200)  # no line speed on TCP: a no-op
        t.write(b"\xfa\xfb")
        assert conn.recv(10) == b"\xfa\xfb"
        conn.sendall(b"abc")
        assert t.read(1.0) == b"abc"
        assert t.read(0.05) == b""
        conn.close()
        with pytest.raises(LinkLost):
            t.read(1.0)
    finally:
        t.close()


@pytest.mark.slow
def test_tcp_reset_raises_link_lost(server):
    import struct

    port = server.getsockname()[1]
    t = open_transport(f"tcp://127.0.0.1:{port}")
    conn, _ = server.accept()
    conn.setsockopt(socket.SOL_SOCKET, socket.SO_LINGER, struct.pack("ii", 1, 0))
    conn.close()  # RST
    try:
        with pytest.raises(LinkLost):
            for _ in range(3):
                t.read(1.0)
                t.write(b"x" * 10)
    finally:
        t.close()


def test_socket_scheme_and_loop_scheme():
    t = open_transport("loop://")
    try:
        t.write(b"xyz")
        assert t.read(0.5) == b"xyz"
        assert t.read(0.01) == b""
    finally:
        t.close()


@pytest.mark.parametrize("url, fragment", [
    ("ftp://robot:21", "unknown URL scheme 'ftp'"),
    ("tcp://127.0.0.1:", "bad TCP URL"),
    ("tcp://127.0.0.1:notaport", "bad TCP URL"),
    ("tcp://:8101", "bad TCP URL"),
    ("tcp://127.0.0.1:70000", "bad TCP URL"),
    ("", "no robot URL"),
])
def test_bad_urls_are_one_line_transport_errors(url, fragment):
    with pytest.raises(TransportError) as ei:
        open_transport(url)
    msg = str(ei.value)
    assert fragment in msg and "\n" not in msg
    assert "expected" in msg


def test_tcp_without_a_port_means_8101_as_in_aria_and_mobilesim():
    from powerbot.arcos.transport import DEFAULT_TCP_PORT, tcp_address

    assert DEFAULT_TCP_PORT == 8101
    assert tcp_address("tcp://localhost") == ("localhost", 8101)
    assert tcp_address("tcp://robot.lab/") == ("robot.lab", 8101)
    assert tcp_address("tcp://localhost:8102") == ("localhost", 8102)
    with pytest.raises(TransportError, match="bad TCP URL"):
        tcp_address("tcp://localhost:0")


@pytest.mark.parametrize("url", ["localhost:8101", "10.0.0.5:8101", "[::1]:8101"])
def test_bare_host_port_gets_a_tcp_hint(url):
    with pytest.raises(TransportError) as ei:
        open_transport(url)
    assert f"write tcp://{url}" in str(ei.value) and "\n" not in str(ei.value)


def test_missing_device_is_a_clear_error(tmp_path):
    path = str(tmp_path / "ttyNOPE0")
    with pytest.raises(TransportError, match=r"no such device .*ttyNOPE0"):
        open_transport(path)


#: a file that even root cannot open read/write: a read-only sysfs attribute (kernfs refuses
#: a writable open of a file without a write method with EACCES, whoever asks)
_ROOT_PROOF = "/sys/kernel/notes"


def test_permission_denied_is_a_clear_error(tmp_path):
    if os.geteuid() == 0:  # root passes mode checks (CI runs as root): use a kernel file
        if not os.path.exists(_ROOT_PROOF):
            pytest.skip(f"running as root and {_ROOT_PROOF} is absent (no sysfs)")
        path = _ROOT_PROOF
    else:
        p = tmp_path / "ttyLOCKED"
        p.write_bytes(b"")
        p.chmod(0)
        path = str(p)
    with pytest.raises(TransportError, match="permission denied") as ei:
        open_transport(path)
    assert path in str(ei.value) and "\n" not in str(ei.value)


def test_not_a_tty_is_a_clear_error(tmp_path):
    p = tmp_path / "plainfile"
    p.write_bytes(b"")
    with pytest.raises(TransportError, match="cannot open") as ei:
        open_transport(str(p))
    assert "\n" not in str(ei.value)


def test_connection_refused_is_a_clear_error():
    s = socket.socket()
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()  # nobody listens there now
    with pytest.raises(TransportError, match="connection refused"):
        open_transport(f"tcp://127.0.0.1:{port}")


def test_unsupported_baud_is_refused(pty_pair):
    _, path = pty_pair
    with pytest.raises(TransportError, match="baud"):
        open_transport(path, baud=12345)


def test_write_after_close_is_link_lost(pty_pair):
    _, path = pty_pair
    t = open_transport(path)
    t.close()
    with pytest.raises(LinkLost):
        t.write(b"x")
    assert isinstance(t, SerialTransport)


def test_os_level_permission_error_is_named():
    # what pyserial raises when open(2) fails with EACCES (covers the root-run case above)
    import errno

    from powerbot.arcos.transport import _reason

    exc = serial.SerialException(errno.EACCES, "could not open port /dev/ttyS0: [Errno 13]")
    assert _reason(exc) == "permission denied"
    assert _reason(serial.SerialException(errno.EBUSY, "busy")).startswith("device busy")
