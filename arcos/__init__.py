"""arcos: the ARCOS wire protocol (spec ``arcos-protocol.md``) for PowerBot / Pioneer robots.

Pure (sans-IO) modules: ``constants``, ``checksum``, ``codec`` (framing + streaming decoder),
``commands`` (client command encoders / server-side decoding), ``packets`` (server packets),
``params`` (robot parameter files in ``etc/robots``), ``units`` (raw ↔ SI, odometry unwrap),
``connection``. I/O modules: ``transport``, ``client``, ``probe``. The error tree lives in
``arcos.errors``.

Only light, pure names are re-exported here so ``import arcos`` stays cheap and never touches
I/O.
"""

from __future__ import annotations

from .codec import Decoder, Packet, encode_packet
from .errors import (
    ArcosError,
    CommandError,
    ConnectError,
    LinkLost,
    ParamsError,
    ProtocolError,
    TransportError,
)

__all__ = [
    "ArcosError",
    "CommandError",
    "ConnectError",
    "Decoder",
    "LinkLost",
    "Packet",
    "ParamsError",
    "ProtocolError",
    "TransportError",
    "encode_packet",
]
