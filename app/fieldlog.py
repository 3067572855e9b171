"""The JSON-lines field log: writer, reader and schema check (format: docs/log-format.md).

Owns: the record vocabulary (``header session rx tx tick warning fault summary``), the
durability rules (one ``write`` + ``flush`` per line, so a SIGKILL leaves a valid prefix; the
reader skips and reports at most one torn last line), size-based rotation into parts
``PATH.1``, ``PATH.2`` ..., the no-silent-truncation rule (an existing log is refused unless
``force``), and the small schema validator the tests run logs through.

Records are rendered here, once each: ``ts`` and ``event`` first, then the fields in the order
given, by one precompiled stdlib JSON encoder (compact, NaN-free: non-finite floats become
``null``), and written with one unbuffered ``write`` per line, so no line is ever held in a
buffer. ``rx``/``tx`` lines, the bulk of a log, are formatted without the encoder. Warnings
and faults are also sent to ``structlog.get_logger()`` so they stay readable on the console.

Imports: stdlib and structlog only.
"""

from __future__ import annotations

import contextlib
import io
import json
import math
import os
import pathlib
import sys
import time
from collections.abc import Callable, Iterator, Mapping
from dataclasses import dataclass, field
from typing import Any, TypeAlias

import structlog

from powerbot.app.errors import AppError
from powerbot.arcos.jsontypes import JsonValue  # what _clean makes of any field

LOG_SCHEMA = "powerbot.fieldlog"
LOG_SCHEMA_VERSION = 1

_console = structlog.get_logger("powerbot.fieldlog")


class FieldLogError(AppError):
    """A field log cannot be written (exists, unwritable) or read (bad line, bad header)."""


#: one record as read back (``json.loads`` of a line): an object whose values are JSON values
Record: TypeAlias = dict[str, Any]  # Any: json.loads' values; readers narrow with isinstance


# --------------------------------------------------------------------------------- writing

def _clean(obj: object) -> JsonValue:
    """JSON-safe copy: non-finite floats become null, tuples lists, bytes hex."""
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if isinstance(obj, dict):
        return {str(k): _clean(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_clean(v) for v in obj]
    if isinstance(obj, (bytes, bytearray)):
        return bytes(obj).hex()
    item = getattr(obj, "item", None)  # a numpy scalar (numpy is not imported here)
    if callable(item):
        return _clean(item())
    if isinstance(obj, (str, int, bool)) or obj is None:
        return obj
    return str(obj)


#: one encoder for every line (``json.dumps`` with options builds a new one per call)
_ENCODE = json.JSONEncoder(separators=(",", ":"), allow_nan=False).encode
_isfinite = math.isfinite
_float_repr = float.__repr__


def _plain_text(text: str) -> bool:
    """JSON would write ``text`` between quotes unchanged (printable ASCII, no quote/escape)."""
    return text.isascii() and text.isprintable() and '"' not in text and "\\" not in text


def _dumps(event_dict: Mapping[str, object]) -> str:
    try:
        return _ENCODE(event_dict)
    except (TypeError, ValueError):  # NaN/inf, numpy scalars, bytes...: the careful path
        return _ENCODE(_clean(dict(event_dict)))


def part_path(path: pathlib.Path, part: int) -> pathlib.Path:
    """Part 0 is ``path`` itself; part n > 0 is ``path.n``."""
    return path if part == 0 else path.with_name(f"{path.name}.{part}")


class _LineSink:
    """Where the field log's lines go: one unbuffered ``write`` per line, and rotation."""

    def __init__(self, path: pathlib.Path, rotate_bytes: int,
                 on_rotate: Callable[[int], str]) -> None:
        self._path = path
        self._rotate_bytes = rotate_bytes
        self._on_rotate = on_rotate
        self._part = 0
        self._fh: io.FileIO | None = io.FileIO(path, "w")
        self._size = 0
        self.lines = 0

    @property
    def part(self) -> int:
        return self._part

    def msg(self, line: str) -> None:
        if self._fh is None:
            return
        if self._rotate_bytes and self._size >= self._rotate_bytes:
            self._rotate()
        self._size += self._put(line)
        self.lines += 1

    def _put(self, line: str) -> int:
        assert self._fh is not None
        data = (line + "\n").encode("utf-8")
        n = self._fh.write(data) or 0  # unbuffered: the line is in the file when this returns
        while n < len(data):  # a short write (signal, nearly full disk): write the rest
            n += self._fh.write(data[n:]) or 0
        return len(data)

    def _rotate(self) -> None:
        assert self._fh is not None
        self._fh.close()
        self._part += 1
        self._fh = io.FileIO(part_path(self._path, self._part), "w")
        self._size = 0
        self._size += self._put(self._on_rotate(self._part))

    def fsync(self) -> None:
        if self._fh is not None:
            os.fsync(self._fh.fileno())

    def close(self) -> None:
        if self._fh is not None:
            self._fh.close()
            self._fh = None


class FieldLog:
    """Writer of one field log.

    Args:
        path: the log file (part 0).
        force: replace an existing log (and its parts); otherwise an existing file is an error.
        rotate_bytes: start a new part once the current one reaches this size; 0 = never.
        packets: record ``rx``/``tx`` packets (they dominate the size).
        wall_clock: UTC epoch seconds for ``ts`` (injected so tests can pin it).

    Raises:
        FieldLogError: the log exists and ``force`` is false, or it cannot be created.
    """

    def __init__(self, path: str | os.PathLike[str], *, force: bool = False,
                 rotate_bytes: int = 0, packets: bool = True,
                 wall_clock: Callable[[], float] = time.time) -> None:
        self.path = pathlib.Path(path)
        self.packets = packets
        self._wall = wall_clock
        existing = list(self._existing_parts())
        odd = [p for p in existing if not p.is_file() or p.is_symlink()]
        if odd:  # never unlink a device, a directory or a link (--force /dev/null ...)
            raise FieldLogError(f"{odd[0]}: expected a regular file for the field log, found "
                                "a device, directory or symlink; choose another --log")
        if existing and not force:
            raise FieldLogError(
                f"{self.path}: expected a new log file, found an existing one "
                f"({len(existing)} part(s)); pass --force to replace it or choose another --log")
        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            for p in existing:
                p.unlink()
            self._sink = _LineSink(self.path, rotate_bytes, self._header_line)
        except OSError as exc:
            raise FieldLogError(f"{self.path}: cannot create the field log: {exc}") from exc
        #: the first write error (e.g. ENOSPC): after it the log writes nothing more, and the
        #: daemon stops the robot normally (brake, ENABLE 0, CLOSE) and exits 7
        self.error: OSError | None = None
        self.closed = False
        try:
            self._sink.msg(self._header_line(0))
        except OSError as exc:
            raise FieldLogError(f"{self.path}: cannot write the field log: {exc}") from exc

    def _existing_parts(self) -> Iterator[pathlib.Path]:
        """``PATH`` and every ``PATH.N`` there is, also without ``PATH`` (a lone rotated part
        still blocks the run) and with gaps."""
        if os.path.lexists(self.path):
            yield self.path
        try:
            siblings = list(self.path.parent.iterdir()) if self.path.parent.is_dir() else []
        except OSError:
            siblings = []
        prefix = self.path.name + "."
        parts = sorted((int(p.name[len(prefix):]), p) for p in siblings
                       if p.name.startswith(prefix) and p.name[len(prefix):].isdigit())
        for _, p in parts:
            yield p

    def _header_line(self, part: int) -> str:
        return _dumps({"ts": round(self._wall(), 6), "event": "header", "schema": LOG_SCHEMA,
                       "schema_version": LOG_SCHEMA_VERSION, "part": part})

    # records ------------------------------------------------------------------------
    def write(self, event: str, **fields: object) -> None:
        """Write one record (``event`` plus fields); a no-op after :meth:`close` or a write
        error. A write error never raises (the robot's stop path must not depend on the
        log): it is kept as :attr:`error` and said once on stderr."""
        if not self.closed and self.error is None:
            self._record(event, fields)

    def _record(self, event: str, fields: Mapping[str, object]) -> None:
        rec: dict[str, object] = {"ts": round(self._wall(), 6), "event": event}
        rec.update(fields)
        self._emit(_dumps(rec))

    def _packet(self, event: str, t: float, raw: bytes, type_name: str) -> None:
        if self.closed or self.error is not None:
            return
        ts = round(self._wall(), 6)
        if (type(t) is float and type(ts) is float and _isfinite(t) and _isfinite(ts)
                and _plain_text(type_name)):
            # the same bytes the encoder would write, without building a dict
            self._emit(f'{{"ts":{_float_repr(ts)},"event":"{event}","t":{_float_repr(t)},'
                           f'"hex":"{raw.hex()}","type":"{type_name}"}}')
        else:
            self._emit(_dumps({"ts": ts, "event": event, "t": t, "hex": raw.hex(),
                                   "type": type_name}))

    def _emit(self, line: str) -> None:
        try:
            self._sink.msg(line)
        except OSError as exc:
            self.error = exc
            print(f"powerbot: fault: field log {self.path}: write failed "
                  f"({exc.strerror or exc}); no more records; stopping the robot",
                  file=sys.stderr, flush=True)

    def session(self, *, version: str, config: Mapping[str, object],
                identity: Mapping[str, object] | None,
                robot_config: Mapping[str, object] | None, **extra: object) -> None:
        self.write("session", version=version, config=_clean(dict(config)),
                   identity=_clean(identity), robot_config=_clean(robot_config), **extra)

    def rx(self, t: float, raw: bytes, type_name: str) -> None:
        if self.packets:
            self._packet("rx", t, raw, type_name)

    def tx(self, t: float, raw: bytes, type_name: str) -> None:
        if self.packets:
            self._packet("tx", t, raw, type_name)

    def tick(self, record: Mapping[str, object]) -> None:
        """One ``tick`` record; give it JSON-ready values (``TickRecord.json_fields``: no NaN)
        and it is encoded once."""
        if not self.closed and self.error is None:
            self._record("tick", record)

    def warning(self, kind: str, message: str, t: float | None = None, **fields: object
                ) -> None:
        self.write("warning", kind=kind, message=message, t=t, **fields)
        _console.warning(message, kind=kind, t=t, **fields)

    def fault(self, kind: str, message: str, t: float | None = None, **fields: object
              ) -> None:
        self.write("fault", kind=kind, message=message, t=t, **fields)
        _console.error(message, kind=kind, t=t, **fields)

    def summary(self, **fields: object) -> None:
        self.write("summary", **fields)

    @property
    def lines(self) -> int:
        return self._sink.lines

    def close(self) -> None:
        if not self.closed:
            self.closed = True
            with contextlib.suppress(OSError):
                self._sink.fsync()
            try:
                self._sink.close()
            except OSError as exc:  # the flush of a full disk
                if self.error is None:
                    self.error = exc

    def __enter__(self) -> FieldLog:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


# --------------------------------------------------------------------------------- reading

@dataclass(frozen=True, slots=True)
class LogContents:
    """What :func:`read_log` found.

    Attributes:
        records: every complete record, in order, across all parts.
        torn: the torn last line that was skipped (``None`` if the log ended cleanly).
        parts: the files read.
    """

    records: list[Record]
    torn: str | None = None
    parts: list[pathlib.Path] = field(default_factory=list)

    def of(self, event: str) -> list[Record]:
        return [r for r in self.records if r.get("event") == event]

    @property
    def session(self) -> Record | None:
        s = self.of("session")
        return s[0] if s else None

    @property
    def summary(self) -> Record | None:
        last = self.records[-1] if self.records else None
        return last if last is not None and last.get("event") == "summary" else None


def _parse_part(path: pathlib.Path, is_last: bool) -> tuple[list[Record], str | None]:
    try:
        text = path.read_text(encoding="utf-8", errors="replace")
    except OSError as exc:
        raise FieldLogError(f"{path}: cannot read the field log: {exc}") from exc
    lines = text.split("\n")
    if lines[-1] == "":
        lines.pop()
    records: list[Record] = []
    torn: str | None = None
    for i, line in enumerate(lines, start=1):
        try:
            obj = json.loads(line)
            if not isinstance(obj, dict):
                raise ValueError("not an object")
        except ValueError as exc:
            # Only the very last line of the last part may be torn (a crash mid-write).
            if is_last and i == len(lines):
                torn = line
                break
            raise FieldLogError(
                f"{path}:{i}: expected one JSON object per line, found {line[:60]!r} ({exc})"
            ) from exc
        records.append(obj)
    return records, torn


def read_log(path: str | os.PathLike[str]) -> LogContents:
    """Read a field log and its rotated parts.

    Raises:
        FieldLogError: missing file, a bad line before the last, or a bad/missing header.
    """
    base = pathlib.Path(path)
    if not base.exists():
        raise FieldLogError(f"{base}: no such field log")
    parts = []
    n = 0
    while part_path(base, n).exists():
        parts.append(part_path(base, n))
        n += 1
    records: list[Record] = []
    torn: str | None = None
    for i, p in enumerate(parts):
        recs, t = _parse_part(p, is_last=i == len(parts) - 1)
        if not recs or recs[0].get("event") != "header":
            raise FieldLogError(f"{p}: expected a header line first, found "
                                f"{(recs[0].get('event') if recs else 'nothing')!r}")
        hdr = recs[0]
        if hdr.get("schema") != LOG_SCHEMA:
            raise FieldLogError(f"{p}: expected schema {LOG_SCHEMA!r}, found {hdr.get('schema')!r}")
        if hdr.get("schema_version") != LOG_SCHEMA_VERSION:
            raise FieldLogError(f"{p}: expected schema_version {LOG_SCHEMA_VERSION}, "
                                f"found {hdr.get('schema_version')!r}")
        records.extend(recs if i == 0 else recs[1:])
        torn = t
    return LogContents(records=records, torn=torn, parts=parts)


# ------------------------------------------------------------------------------ validation

_NUM = (int, float)
_OPT_NUM = (int, float, type(None))

#: event -> {field: accepted python types}; the machine-readable form of docs/log-format.md
SCHEMA: dict[str, dict[str, tuple[type, ...]]] = {
    "header": {"schema": (str,), "schema_version": (int,), "part": (int,)},
    "session": {"version": (str,), "config": (dict,), "identity": (dict, type(None)),
                "robot_config": (dict, type(None))},
    "rx": {"t": _NUM, "hex": (str,), "type": (str,)},
    "tx": {"t": _NUM, "hex": (str,), "type": (str,)},
    "tick": {
        "t": _NUM, "x": _OPT_NUM, "y": _OPT_NUM, "th": _OPT_NUM,
        "px": _OPT_NUM, "py": _OPT_NUM, "px_ref": _OPT_NUM, "py_ref": _OPT_NUM,
        "th_ref": _OPT_NUM, "e_track": _OPT_NUM, "v_cmd": _OPT_NUM, "w_cmd": _OPT_NUM,
        "wr_meas": _OPT_NUM, "wl_meas": _OPT_NUM, "wr_est": _OPT_NUM, "wl_est": _OPT_NUM,
        "dt": _OPT_NUM, "late": (int, float, bool, type(None)),
    },
    "check": {"id": (str,), "t": _NUM, "result": (str, type(None))},  # powerbot conform
    "warning": {"kind": (str,), "message": (str,), "t": _OPT_NUM},
    "fault": {"kind": (str,), "message": (str,), "t": _OPT_NUM},
    "summary": {
        "ticks": (int,), "overruns": (int,), "clamps": (int,), "reconnects": (int,),
        "time_without_link_s": _NUM, "rmse_track": _OPT_NUM, "max_track": _OPT_NUM,
        "settle_s": _NUM, "rx_rejected": (dict,), "exit": (str,),
    },
}


def validate_record(rec: Mapping[str, object]) -> list[str]:
    """Problems with one record against :data:`SCHEMA` (empty list = valid)."""
    problems: list[str] = []
    ts = rec.get("ts")
    if not isinstance(ts, _NUM) or isinstance(ts, bool):
        problems.append(f"ts: expected a number, found {ts!r}")
    event = rec.get("event")
    spec = SCHEMA.get(event) if isinstance(event, str) else None
    if spec is None:
        problems.append(f"event: expected one of {', '.join(SCHEMA)}, found {event!r}")
        return problems
    for key, types_ in spec.items():
        if key not in rec:
            problems.append(f"{event}.{key}: missing")
            continue
        v = rec[key]
        if (isinstance(v, bool) and bool not in types_) or not isinstance(v, types_):
            problems.append(f"{event}.{key}: expected {'/'.join(t.__name__ for t in types_)}, "
                            f"found {v!r}")
    return problems + _value_problems(str(event), rec)


def _value_problems(event: str, rec: Mapping[str, object]) -> list[str]:
    """What the types alone do not check: hex digits, integer rejection counts."""
    problems: list[str] = []
    hexed, rejected = rec.get("hex"), rec.get("rx_rejected")
    if event in ("rx", "tx") and isinstance(hexed, str):
        try:
            bytes.fromhex(hexed)
        except ValueError:
            problems.append(f"{event}.hex: expected hex digits, found {hexed[:20]!r}")
    if event == "summary" and isinstance(rejected, dict):
        for k, v in rejected.items():
            if not isinstance(v, int) or isinstance(v, bool):
                problems.append(f"summary.rx_rejected.{k}: expected int, found {v!r}")
    return problems


def validate_log(contents: LogContents, *, require_summary: bool = True) -> list[str]:
    """Problems with a whole log: every record valid, order rules of docs/log-format.md."""
    problems: list[str] = []
    recs = contents.records
    if not recs or recs[0].get("event") != "header":
        problems.append("line 1: expected a header record")
    for i, rec in enumerate(recs, start=1):
        problems.extend(f"record {i}: {p}" for p in validate_record(rec))
    sessions = [i for i, r in enumerate(recs) if r.get("event") == "session"]
    ticks = [i for i, r in enumerate(recs) if r.get("event") == "tick"]
    if ticks and (not sessions or sessions[0] > ticks[0]):
        problems.append("a session record must come before the first tick")
    summaries = [i for i, r in enumerate(recs) if r.get("event") == "summary"]
    if len(summaries) > 1:
        problems.append(f"expected at most one summary, found {len(summaries)}")
    if summaries and summaries[0] != len(recs) - 1:
        problems.append("the summary must be the last record")
    if require_summary and not summaries:
        problems.append("expected a summary as the last record, found none")
    last_t = -math.inf
    for i in ticks:
        t = recs[i].get("t")
        if isinstance(t, _NUM) and t < last_t:
            problems.append(f"record {i + 1}: tick t went backwards ({t} < {last_t})")
        if isinstance(t, _NUM):
            last_t = t
    return problems


# -------------------------------------------------------------------------------- summary

class TrackStats:
    """Running tracking statistics for the ``summary`` record.

    The convergence window (docs/log-format.md): ``rmse_track`` and ``max_track`` use the
    ticks with reference time ``t_ref >= settle_s`` and a finite ``e_track``; ``None`` when
    there are none.
    """

    __slots__ = ("_max", "_n", "_sum_sq", "overruns", "settle_s", "ticks")

    def __init__(self, settle_s: float) -> None:
        self.settle_s = settle_s
        self.ticks = 0
        self.overruns = 0
        self._n = 0
        self._sum_sq = 0.0
        self._max = 0.0

    def add(self, t: float, e_track: float | None) -> None:
        """One tick at reference time ``t`` (s) with tracking error ``e_track`` (m)."""
        self.ticks += 1
        if t >= self.settle_s and e_track is not None and math.isfinite(e_track):
            self._n += 1
            self._sum_sq += e_track * e_track
            self._max = max(self._max, abs(e_track))

    @property
    def window_ticks(self) -> int:
        return self._n

    @property
    def rmse_track(self) -> float | None:
        return math.sqrt(self._sum_sq / self._n) if self._n else None

    @property
    def max_track(self) -> float | None:
        return self._max if self._n else None
