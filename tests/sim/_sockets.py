"""The internet sockets a process holds, from ``/proc`` (Linux): which addresses it is
bound to, and whether it listens. For the tests that ``powerbot view`` opens no port."""

from __future__ import annotations

import ipaddress
import os
import pathlib
import socket
import struct
from dataclasses import dataclass


@dataclass(frozen=True)
class InetSocket:
    proto: str                 # tcp, tcp6, udp, udp6
    address: str
    port: int
    listening: bool

    @property
    def loopback(self) -> bool:
        return ipaddress.ip_address(self.address).is_loopback


def _address(hexaddr: str) -> tuple[str, int]:
    ip_hex, port_hex = hexaddr.split(":")
    raw = bytes.fromhex(ip_hex)
    if len(raw) == 4:
        ip = socket.inet_ntop(socket.AF_INET, struct.pack("<I", struct.unpack(">I", raw)[0]))
    else:   # four little-endian 32-bit words
        words = struct.unpack("<4I", raw)
        ip = socket.inet_ntop(socket.AF_INET6, struct.pack(">4I", *words))
    return ip, int(port_hex, 16)


def inet_sockets(pid: int) -> list[InetSocket]:
    """Every TCP/UDP socket (IPv4 and IPv6) the process ``pid`` has open."""
    inodes = set()
    for fd in pathlib.Path(f"/proc/{pid}/fd").iterdir():
        try:
            target = os.readlink(fd)
        except OSError:
            continue
        if target.startswith("socket:["):
            inodes.add(target[8:-1])
    out = []
    for proto in ("tcp", "tcp6", "udp", "udp6"):
        table = pathlib.Path(f"/proc/{pid}/net/{proto}")
        if not table.exists():
            continue
        for line in table.read_text().splitlines()[1:]:
            f = line.split()
            if len(f) > 9 and f[9] in inodes:
                ip, port = _address(f[1])
                out.append(InetSocket(proto, ip, port,
                                      listening=proto.startswith("tcp") and f[3] == "0A"))
    return out
