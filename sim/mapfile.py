"""ARIA map files (``.map``, the ``2D-Map`` text format of ARIA's ``ArMap``, MobileSim and
Mapper3) read as simulator worlds.

Owns :func:`parse_map` / :func:`load_map` (text -> :class:`AriaMap`) and the translation of a
map into walls (:meth:`AriaMap.walls`): every ``LINES`` entry becomes a solid wall segment,
every ``DATA`` point a small square obstacle (one map ``Resolution`` wide, so adjacent points
of a scanned wall close up), which sonar, laser, bumpers and the body all see. Pure: no I/O
except :func:`load_map` reading the file.

The format, as ARIA documents it (``ArMap`` "Map File Format", AriaCoda ``src/ArMap.cpp``):

* the first line is the intro ``2D-Map`` (or ``2D-Map-Ex``, ``2D-Map-Ex2`` .. ``-Ex4``);
* then metadata lines ``Key: values``: ``MinPos: X Y``, ``MaxPos: X Y`` (bounding box of
  DATA), ``LineMinPos``/``LineMaxPos`` (of LINES), ``NumPoints``, ``NumLines``,
  ``Resolution`` (mm), ``Cairn: Type X Y Theta "internal" ICON "label" [...]``, ``MapInfo``,
  ``Sources``, ``CustomInfo`` ...; unknown keys are kept, not errors (ARIA ignores them too);
* then data sections: ``LINES`` followed by ``X1 Y1 X2 Y2`` lines, ``DATA`` followed by
  ``X Y`` lines (millimetres, integers or decimals). ``2D-Map-Ex`` maps may add sensor
  sections ``Name_LINES`` / ``Name_DATA``; they are read the same way;
* blank lines are ignored, and ``;`` or ``#`` starts a comment to the end of the line
  (ARIA ``ArFileParser``'s default comment delimiters).

Counts in the header (``NumLines``, ``NumPoints``) are advisory: ARIA recommends counting the
data, so a mismatch is logged, not refused. Units: the file is mm and degrees; everything this
module returns is metres and radians, world frame = map frame.

Start pose (:meth:`AriaMap.home`): the first ``Cairn: RobotHome``, else the first cairn whose
type ends in ``Home``; MobileSim's fallback without one is the centre of the map
(:meth:`AriaMap.start_pose`).

Errors: anything that cannot be read raises :class:`MapError` naming the file, the line number,
what was expected and what was found (one line; the CLI prints it and exits 2).
"""

from __future__ import annotations

import math
import pathlib
import re
import shlex
from dataclasses import dataclass, field

import structlog

from powerbot.arcos.datafiles import find_data_file
from powerbot.arcos.errors import DataFileError

from .world import Wall, WorldError

__all__ = ["INTROS", "AriaMap", "Cairn", "MapError", "load_map", "parse_map", "resolve_map"]

log = structlog.get_logger(__name__)

#: accepted first lines (ArMap ABNF ``MapIntro``)
INTROS = ("2D-Map", "2D-Map-Ex", "2D-Map-Ex2", "2D-Map-Ex3", "2D-Map-Ex4")

_MM = 1e-3
_COMMENT = re.compile(r"[;#]")
_NUM = r"[-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?"
_KEY = re.compile(r"^([A-Za-z][A-Za-z0-9_]*):(?:\s+(.*)|)$")
_PAIR_KEYS = ("MinPos", "MaxPos", "LineMinPos", "LineMaxPos")
_DEFAULT_POINT_SIZE_M = 0.1   # a DATA point without a header Resolution


class MapError(WorldError):
    """A map file that cannot be read: names the file and line, expected and found."""

    def __init__(self, source: str, line: int, expected: str, found: str) -> None:
        self.source = source
        self.line = line
        where = f"map {source} line {line}" if line > 0 else f"map {source}"
        super().__init__(f"{where}: expected {expected}, found {found}")


@dataclass(frozen=True, slots=True)
class Cairn:
    """A map object (``Cairn:`` line): type, pose (m, m, rad), names, extra tokens."""

    type: str
    x_m: float
    y_m: float
    th_rad: float
    internal_name: str = ""
    icon: str = ""
    label: str = ""
    extra: tuple[str, ...] = ()
    line: int = 0


@dataclass(frozen=True, slots=True)
class AriaMap:
    """One parsed map. Coordinates in metres (world frame = map frame)."""

    source: str
    intro: str
    lines: tuple[Wall, ...]
    points: tuple[tuple[float, float], ...]
    cairns: tuple[Cairn, ...]
    header: dict[str, tuple[str, ...]] = field(default_factory=dict)
    min_pos: tuple[float, float] | None = None
    max_pos: tuple[float, float] | None = None
    line_min_pos: tuple[float, float] | None = None
    line_max_pos: tuple[float, float] | None = None
    resolution_m: float | None = None

    def home(self) -> Cairn | None:
        """The first ``RobotHome`` cairn, else the first cairn whose type ends in ``Home``."""
        for c in self.cairns:
            if c.type == "RobotHome":
                return c
        for c in self.cairns:
            if c.type.lower().endswith("home"):
                return c
        return None

    def bounds(self) -> tuple[float, float, float, float] | None:
        """``(x_min, y_min, x_max, y_max)`` in metres: the extent of the data and lines, or of
        the header boxes when the map holds no data; None for an empty map with no header."""
        xs: list[float] = []
        ys: list[float] = []
        for w in self.lines:
            xs += (w.x0, w.x1)
            ys += (w.y0, w.y1)
        for x, y in self.points:
            xs.append(x)
            ys.append(y)
        if not xs:
            for p in (self.min_pos, self.max_pos, self.line_min_pos, self.line_max_pos):
                if p is not None:
                    xs.append(p[0])
                    ys.append(p[1])
        if not xs:
            return None
        return (min(xs), min(ys), max(xs), max(ys))

    def start_pose(self) -> tuple[float, float, float]:
        """The home cairn's pose; without one the centre of the bounds, heading 0 (MobileSim);
        the origin for an empty map."""
        h = self.home()
        if h is not None:
            return (h.x_m, h.y_m, h.th_rad)
        b = self.bounds()
        if b is None:
            return (0.0, 0.0, 0.0)
        return (0.5 * (b[0] + b[2]), 0.5 * (b[1] + b[3]), 0.0)

    def point_size_m(self) -> float:
        """Side of the square obstacle a DATA point becomes: the map Resolution (0.1 m if the
        header has none)."""
        r = self.resolution_m
        return r if r is not None and r > 0 else _DEFAULT_POINT_SIZE_M

    def walls(self) -> list[Wall]:
        """Every LINES segment, then four sides of a square per DATA point."""
        out = list(self.lines)
        h = 0.5 * self.point_size_m()
        for x, y in self.points:
            a, b, c, d = (x - h, y - h), (x + h, y - h), (x + h, y + h), (x - h, y + h)
            out += [Wall(*a, *b), Wall(*b, *c), Wall(*c, *d), Wall(*d, *a)]
        return out

    def describe(self) -> dict[str, object]:
        """Summary for the simulator's ready line (JSON-able)."""
        b = self.bounds()
        home = self.home()
        return {"map": self.source, "lines": len(self.lines), "points": len(self.points),
                "bounds_m": None if b is None else [round(v, 4) for v in b],
                "home": None if home is None else [round(home.x_m, 4), round(home.y_m, 4),
                                                    round(math.degrees(home.th_rad), 3)]}


def _numbers(text: str, n: int) -> list[float] | None:
    parts = text.split()
    if len(parts) != n:
        return None
    try:
        vals = [float(p) for p in parts]
    except ValueError:
        return None
    return vals if all(math.isfinite(v) for v in vals) else None


def _cairn(source: str, lineno: int, rest: str) -> Cairn:
    expected = "'Cairn: Type X Y Theta \"name\" ICON \"label\"' (mm, mm, degrees)"
    try:
        tok = shlex.split(rest, posix=True)
    except ValueError as exc:
        raise MapError(source, lineno, expected, f"{rest.strip()!r} ({exc})") from None
    if len(tok) < 4:
        raise MapError(source, lineno, expected, repr(rest.strip()))
    nums = _numbers(" ".join(tok[1:4]), 3)
    if nums is None:
        raise MapError(source, lineno, expected, repr(rest.strip()))
    names = ([*tok[4:7], "", "", ""])[:3]
    return Cairn(tok[0], nums[0] * _MM, nums[1] * _MM, math.radians(nums[2]), names[0],
                 names[1], names[2], tuple(tok[7:]), lineno)


def parse_map(text: str, source: str = "<map>") -> AriaMap:  # noqa: C901 - a branch per map section
    """Parse the text of an ARIA map. Raises :class:`MapError` on the first bad line."""
    intro: str | None = None
    section: str | None = None       # None (metadata), "lines" or "points"
    lines: list[Wall] = []
    points: list[tuple[float, float]] = []
    cairns: list[Cairn] = []
    header: dict[str, tuple[str, ...]] = {}
    pairs: dict[str, tuple[float, float]] = {}
    counts: dict[str, tuple[int, int]] = {}
    resolution: float | None = None
    last = 0
    for lineno, raw in enumerate(text.splitlines(), start=1):
        last = lineno
        m = _COMMENT.search(raw)
        line = (raw[: m.start()] if m else raw).strip()
        if not line:
            continue
        if intro is None:
            if line not in INTROS:
                raise MapError(source, lineno, f"the map intro {' or '.join(INTROS[:2])}",
                               repr(line[:40]))
            intro = line
            continue
        if line == "LINES" or line.endswith("_LINES"):
            section = "lines"
            continue
        if line == "DATA" or line.endswith("_DATA"):
            section = "points"
            continue
        if section == "lines":
            v = _numbers(line, 4)
            if v is None:
                raise MapError(source, lineno, "a LINES entry 'X1 Y1 X2 Y2' (four numbers, mm)",
                               repr(line[:60]))
            lines.append(Wall(v[0] * _MM, v[1] * _MM, v[2] * _MM, v[3] * _MM))
            continue
        if section == "points":
            v = _numbers(line, 2)
            if v is None:
                raise MapError(source, lineno, "a DATA entry 'X Y' (two numbers, mm)",
                               repr(line[:60]))
            points.append((v[0] * _MM, v[1] * _MM))
            continue
        km = _KEY.match(line)
        if km is None:
            raise MapError(source, lineno, "a metadata line 'Key: values', LINES or DATA",
                           repr(line[:60]))
        key, rest = km.group(1), km.group(2) or ""
        if key == "Cairn":
            cairns.append(_cairn(source, lineno, rest))
            continue
        if key in _PAIR_KEYS:
            v = _numbers(rest, 2)
            if v is None:
                raise MapError(source, lineno, f"'{key}: X Y' (two numbers, mm)",
                               repr(line[:60]))
            pairs[key] = (v[0] * _MM, v[1] * _MM)
        elif key in ("NumPoints", "NumLines"):
            v = _numbers(rest, 1)
            if v is None or v[0] < 0 or v[0] != int(v[0]):
                raise MapError(source, lineno, f"'{key}: N' (an integer >= 0)", repr(line[:60]))
            counts[key] = (int(v[0]), lineno)
        elif key == "Resolution":
            v = _numbers(rest, 1)
            if v is None or v[0] < 0:
                raise MapError(source, lineno, "'Resolution: MM' (a number >= 0)",
                               repr(line[:60]))
            resolution = v[0] * _MM if v[0] > 0 else None
        header.setdefault(key, ())
        header[key] = header[key] + (rest,)
    if intro is None:
        raise MapError(source, max(1, last), "the map intro 2D-Map", "an empty file")
    for key, have in (("NumLines", len(lines)), ("NumPoints", len(points))):
        if key in counts and counts[key][0] != have:
            log.warning("map_count_mismatch", map=source, key=key, header=counts[key][0],
                        found=have, line=counts[key][1])
    return AriaMap(source, intro, tuple(lines), tuple(points), tuple(cairns), header,
                   pairs.get("MinPos"), pairs.get("MaxPos"), pairs.get("LineMinPos"),
                   pairs.get("LineMaxPos"), resolution)


def resolve_map(spec: str | pathlib.Path) -> pathlib.Path:
    """A map path as given, or, when no such file exists and ``spec`` is a bare name
    (``corridor-rooms`` or ``corridor-rooms.map``), the shipped or user map of that name
    (``maps/NAME.map`` through ``arcos.datafiles``). Raises :class:`MapError`."""
    p = pathlib.Path(spec)
    if p.exists() or len(p.parts) != 1:
        return p
    name = p.name if p.suffix == ".map" else p.name + ".map"
    try:
        return find_data_file(f"maps/{name}").path
    except DataFileError as exc:
        raise MapError(str(spec), 0, "a map file, or the name of one in etc/maps/",
                       str(exc)) from None


def load_map(path: str | pathlib.Path) -> AriaMap:
    """Read and parse a map file (a path, or a shipped map's name, :func:`resolve_map`).
    Raises :class:`MapError` (also for an unreadable or unknown file)."""
    p = resolve_map(path)
    try:
        text = p.read_text(encoding="latin-1")
    except OSError as exc:
        raise MapError(str(p), 0, "a readable map file", exc.strerror or str(exc)) from None
    return parse_map(text, str(p))
