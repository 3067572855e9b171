"""Exception hierarchy of the ``arcos`` package (one root, one tree).

Every error says what was expected and what was found, where that is meaningful::

    ArcosError                 root; optional ``expected`` / ``found`` attributes
    ├── ProtocolError          a packet or argument that violates the wire format (spec §1-2)
    │   └── CommandError       a command we refuse to encode (range, length, unknown number)
    ├── ParamsError            a malformed robot-parameter file (path, key, expected, found)
    ├── DataFileError          a data file (etc/) that is missing or unreadable (arcos.datafiles)
    ├── ConnectError           the handshake failed (url, what was tried, what was heard)
    ├── LinkLost               an established link went silent or hung up
    └── TransportError         opening/using a serial, pty or TCP transport failed

Wire *input* never raises: the decoder counts rejections instead (see ``arcos.codec``).
These errors are for bad *local* requests (encode out of range), bad files and I/O.
"""

from __future__ import annotations

import enum

__all__ = [
    "ArcosError",
    "CommandError",
    "ConnectError",
    "DataFileError",
    "LinkLost",
    "ParamsError",
    "ProtocolError",
    "TransportError",
]

_UNSET = object()


class ArcosError(Exception):
    """Root of every error raised by ``arcos``.

    ``expected`` and ``found`` are kept as attributes (``None`` when not meaningful) and, when
    given, appended to the message as ``(expected X, found Y)``.
    """

    def __init__(self, message: str, *, expected: object = _UNSET, found: object = _UNSET
                 ) -> None:
        self.expected = None if expected is _UNSET else expected
        self.found = None if found is _UNSET else found
        parts = []
        if expected is not _UNSET:
            parts.append(f"expected {expected}")
        if found is not _UNSET:
            parts.append(f"found {found!r}")
        full = f"{message} ({', '.join(parts)})" if parts else message
        super().__init__(full)
        self.message = message


class ProtocolError(ArcosError):
    """Something violates the ARCOS wire format (spec §1-2)."""


class CommandError(ProtocolError):
    """A client command that cannot be encoded: argument out of range, string too long, ..."""

    def __init__(self, message: str, *, command: int | None = None, expected: object = _UNSET,
                 found: object = _UNSET) -> None:
        self.command = command
        prefix = f"{_command_label(command)}: " if command is not None else ""
        super().__init__(prefix + message, expected=expected, found=found)


def _command_label(command: int) -> str:
    if isinstance(command, enum.Enum):
        return f"{command.name}({int(command)})"
    return f"command {command}"


class ParamsError(ArcosError):
    """A robot-parameter file is missing a key or holds a value of the wrong kind."""

    def __init__(self, path: object, key: str, expected: object, found: object) -> None:
        self.path = path
        self.key = key
        super().__init__(f"robot params {path}: key {key!r}", expected=expected, found=found)


class DataFileError(ArcosError):
    """A data file is missing or unreadable; ``file`` names it (a path or ``robots/x.yaml``)."""

    def __init__(self, file: str, expected: str, found: str) -> None:
        self.file = file
        super().__init__(f"data file {file}", expected=expected, found=found)


class ConnectError(ArcosError):
    """The ARCOS handshake failed: names the URL, what was tried and what was heard."""

    def __init__(self, url: str, tried: str, heard: str, *, message: str | None = None) -> None:
        self.url = url
        self.tried = tried
        self.heard = heard
        text = message or f"no ARCOS robot answered at {url}"
        super().__init__(f"{text}: tried {tried}; heard {heard}")


class LinkLost(ArcosError):
    """An established link stopped delivering packets (timeout) or the peer hung up."""


class TransportError(ArcosError):
    """A transport could not be opened or used (bad URL, missing device, permission, ...)."""
