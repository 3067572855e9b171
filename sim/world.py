"""The simulated robot's surroundings: wall segments, the sonar and bumpers that sense them,
and the body they stop.

Owns the world geometry (straight wall segments, metres, world frame) and the range sensing
the firmware reports in the SIP (spec arcos-protocol §5.4). Pure: no I/O, no time. The world
is empty by default (every transducer reads its maximum range, as a real sonar with no echo).

Sonar geometry comes from the robot's parameter file layout (`SonarUnit n x y heading`, spec
§7); the PowerBot layout is the default. A transducer reads the distance along its axis to the
nearest wall within a narrow cone (three rays, ±``half_cone_rad``), capped at ``max_range_m``.
Placeholder transducers (heading −180° at the origin, spec §7) read ``max_range_m``.

Bumpers: a ring segment (a straight piece of the front/rear edge of the footprint) reports
contact when a wall comes within ``Bumpers.contact_m`` of any point of it.

Collision (:meth:`World.body_overlaps_wall`, used by ``sim.plant.Plant.set_obstacles``): the
robot's body is the footprint rectangle the bumper rings span (``RobotLengthFront`` ahead of
the axle, ``RobotLengthRear`` behind it, ``RobotWidth`` wide; 0.911 m x 0.68 m for the
PowerBot), and walls are solid unless ``World(solid=False)``. The plant integrates each 10 ms
tick as usual and refuses a tick whose end pose would make the footprint touch or overlap a
wall: the body keeps its pose and both wheel rates drop to zero (a perfectly inelastic impact
against a wall that grips: no bounce, no slip, so odometry stays true). While the drive keeps
pushing into the wall every tick is refused, the wheel PIDs saturate and the plant's stall
detection (torque saturated, measured speed below ``stall_speed_m_s``, for ``stall_time_s``)
sets both stall bits, as MobileSim reports a collision as a stall (spec peers.md). A tick whose
motion does not reach the wall (backing out, turning the touching corner away) is accepted, so
the robot drives off once its torque turns round.

Sliding (``sim.contact.push_out``, given to the plant with the walls by ``sim.firmware``): a
tick that would enter a wall is shoved clear of it instead of refused, so a robot in contact
turns in place and slides along the wall (docs/sim.md). Limits: the body is a rectangle (no
rounded corners); a body that already overlaps a wall (an initial pose inside one) is not
constrained until it is clear of every wall; the firmware's speed profile keeps running while
blocked (a reverse command first ramps the old setpoint down); BUMPSTALL is the firmware's.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np
import numpy.typing as npt

from powerbot.sim.errors import SimError

from .spatial import SegmentGrid

if TYPE_CHECKING:
    from powerbot.arcos.params import RobotParams

__all__ = [
    "P3DX_SONAR",
    "POWERBOT_SONAR",
    "Bumpers",
    "SonarUnit",
    "Wall",
    "World",
    "WorldError",
    "parse_wall",
    "segment_overlaps_box",
    "sonar_layout",
    "sonar_units",
]


class WorldError(SimError, ValueError):
    """A world description that cannot be used (bad wall spec, ...)."""


@dataclass(frozen=True, slots=True)
class Wall:
    """A straight wall from (x0, y0) to (x1, y1), metres, world frame."""

    x0: float
    y0: float
    x1: float
    y1: float


@dataclass(frozen=True, slots=True)
class SonarUnit:
    """One transducer: position on the robot (m, axle frame, +x forward) and axis heading."""

    number: int
    x_m: float
    y_m: float
    heading_rad: float
    placeholder: bool = False


def _units(table: Sequence[tuple[int, int, int, int]]) -> tuple[SonarUnit, ...]:
    out = []
    for n, x_mm, y_mm, h_deg in table:
        out.append(SonarUnit(n, x_mm / 1000.0, y_mm / 1000.0, math.radians(h_deg),
                             placeholder=(x_mm == 0 and y_mm == 0 and h_deg == -180)))
    return tuple(out)


# Layouts from the ARIA parameter files, spec §7 (mm, mm, degrees).
_POWERBOT_FRONT = [(152, 278, 90), (200, 267, 65), (241, 238, 45), (274, 200, 35),
                   (300, 153, 25), (320, 96, 15), (332, 33, 5)]
_POWERBOT_REAR = [(-298, -278, -90), (-347, -267, -115), (-388, -238, -135),
                  (-420, -200, -145), (-447, -153, -155), (-467, -96, -165),
                  (-478, -33, -175)]


def _powerbot_table() -> list[tuple[int, int, int, int]]:
    rows: list[tuple[int, int, int, int]] = []
    rows += [(i, *p) for i, p in enumerate(_POWERBOT_FRONT)]
    rows.append((7, 0, 0, -180))
    rows += [(8 + i, x, -y, -h) for i, (x, y, h) in enumerate(reversed(_POWERBOT_FRONT))]
    rows.append((15, 0, 0, -180))
    rows += [(16 + i, *p) for i, p in enumerate(_POWERBOT_REAR)]
    rows.append((23, 0, 0, -180))
    rows += [(24 + i, x, -y, -h) for i, (x, y, h) in enumerate(reversed(_POWERBOT_REAR))]
    rows.append((31, 0, 0, -180))
    return rows


POWERBOT_SONAR: tuple[SonarUnit, ...] = _units(_powerbot_table())
P3DX_SONAR: tuple[SonarUnit, ...] = _units([
    (0, 69, 136, 90), (1, 114, 119, 50), (2, 148, 78, 30), (3, 166, 27, 10),
    (4, 166, -27, -10), (5, 148, -78, -30), (6, 114, -119, -50), (7, 69, -136, -90),
    (8, -157, -136, -90), (9, -203, -119, -130), (10, -237, -78, -150), (11, -255, -27, -170),
    (12, -255, 27, 170), (13, -237, 78, 150), (14, -203, 119, 130), (15, -157, 136, 90),
])


def sonar_layout(subclass: str) -> tuple[SonarUnit, ...]:
    """The transducer layout for a robot subclass (PowerBot ring unless it is a P3-DX)."""
    return P3DX_SONAR if subclass.lower().startswith("p3") else POWERBOT_SONAR


def sonar_units(params: RobotParams | None, subclass: str) -> tuple[SonarUnit, ...]:
    """Transducers from robot parameters (``arcos.params.RobotParams.sonar_units``, the
    numbers ARIA knows, so it never warns about an unknown sonar number, spec §5.2), else the
    built-in layout for ``subclass``. Units at the origin facing -180 deg are placeholders."""
    units = params.sonar_units if params is not None else None
    if not units:
        return sonar_layout(subclass)
    out = []
    for u in units:
        ph = u.x_m == 0 and u.y_m == 0 and abs(abs(u.th_rad) - math.pi) < 1e-6
        out.append(SonarUnit(int(u.number), float(u.x_m), float(u.y_m), float(u.th_rad), ph))
    return tuple(out)


def parse_wall(spec: str) -> Wall:
    """Parse ``"x0,y0,x1,y1"`` (metres) into a :class:`Wall`.

    Raises:
        WorldError: not four comma-separated numbers.
    """
    parts = spec.split(",")
    try:
        vals = [float(p) for p in parts]
    except ValueError:
        vals = []
    if len(vals) != 4:
        raise WorldError(f"wall spec: expected 'x0,y0,x1,y1' in metres, found {spec!r}")
    return Wall(*vals)


def _point_segment_distance(px: float, py: float, ax: float, ay: float, bx: float,
                            by: float) -> float:
    ex, ey = bx - ax, by - ay
    L2 = ex * ex + ey * ey
    u = 0.0 if L2 == 0 else max(0.0, min(1.0, ((px - ax) * ex + (py - ay) * ey) / L2))
    return math.hypot(ax + u * ex - px, ay + u * ey - py)


def _segment_distance(ax: float, ay: float, bx: float, by: float, w: Wall) -> float:
    """Distance between the segment (a, b) and a wall (0 when they cross)."""
    cx, cy, dx, dy = w.x0, w.y0, w.x1, w.y1
    d1 = (bx - ax) * (cy - ay) - (by - ay) * (cx - ax)
    d2 = (bx - ax) * (dy - ay) - (by - ay) * (dx - ax)
    d3 = (dx - cx) * (ay - cy) - (dy - cy) * (ax - cx)
    d4 = (dx - cx) * (by - cy) - (dy - cy) * (bx - cx)
    if d1 * d2 < 0 and d3 * d4 < 0:
        return 0.0
    return min(_point_segment_distance(ax, ay, cx, cy, dx, dy),
               _point_segment_distance(bx, by, cx, cy, dx, dy),
               _point_segment_distance(cx, cy, ax, ay, bx, by),
               _point_segment_distance(dx, dy, ax, ay, bx, by))


def segment_overlaps_box(x0: float, y0: float, x1: float, y1: float, x_min: float,
                         x_max: float, y_min: float, y_max: float) -> bool:
    """True when the segment (x0, y0)-(x1, y1) has a point inside or on the axis-aligned box
    (Liang-Barsky clipping)."""
    if ((x0 > x_max and x1 > x_max) or (x0 < x_min and x1 < x_min)
            or (y0 > y_max and y1 > y_max) or (y0 < y_min and y1 < y_min)):
        return False                     # both ends beyond the same side: the usual case
    dx, dy = x1 - x0, y1 - y0
    t0, t1 = 0.0, 1.0
    for p, q in ((-dx, x0 - x_min), (dx, x_max - x0), (-dy, y0 - y_min), (dy, y_max - y0)):
        if p == 0.0:
            if q < 0.0:
                return False
        else:
            t = q / p
            if p < 0.0:
                if t > t1:
                    return False
                t0 = max(t0, t)
            else:
                if t < t0:
                    return False
                t1 = min(t1, t)
    return t0 <= t1


_SonarGeometry = tuple[tuple[int, ...], npt.NDArray[np.float64], npt.NDArray[np.float64],
                       npt.NDArray[np.float64], float, tuple[int, ...], npt.NDArray[np.intp],
                       npt.NDArray[np.float64]]


def _sonar_geometry(units: tuple[SonarUnit, ...]) -> _SonarGeometry:
    """Numbers, positions and headings of the live (non-placeholder) transducers, as arrays
    for the vectorised cast, their farthest offset from the axle, every unit's number, and
    for every unit the live unit whose range it reports (the last live one of its number;
    -1, the max-range slot, for a placeholder), with the three-ray cone offsets (unit
    radians; scaled by ``half_cone_rad`` at cast time)."""
    live = [u for u in units if not u.placeholder]
    ux = np.array([u.x_m for u in live])
    uy = np.array([u.y_m for u in live])
    uh = np.array([u.heading_rad for u in live])
    reach = float(np.hypot(ux, uy).max()) if live else 0.0
    last = {u.number: k for k, u in enumerate(live)}
    slots = np.array([-1 if u.placeholder else last[u.number] for u in units], dtype=np.intp)
    return (tuple(u.number for u in live), ux, uy, uh, reach, tuple(u.number for u in units),
            slots, np.array([-1.0, 0.0, 1.0]))


@dataclass(frozen=True, slots=True)
class Bumpers:
    """Bumper rings: segments spread across the front/rear edge of the footprint (m, axle
    frame). Segment i of a ring is reported as bit i+1 of its SIP byte (spec §5.2). The same
    rectangle (``rear_x_m``..``front_x_m`` by ``width_m``) is the body walls stop."""

    front_x_m: float = 0.369
    rear_x_m: float = -0.542
    width_m: float = 0.68
    front_segments: int = 7
    rear_segments: int = 5
    contact_m: float = 0.02

    @classmethod
    def from_params(cls, params: RobotParams | None) -> Bumpers:
        d = cls()
        if params is None:
            return d
        p = params   # a zero (unset) value keeps the default
        nf = (p.num_front_bumpers or d.front_segments) if p.front_bumpers else 0
        nr = (p.num_rear_bumpers or d.rear_segments) if p.rear_bumpers else 0
        return cls(p.robot_length_front_m or d.front_x_m,
                   -(p.robot_length_rear_m or -d.rear_x_m),
                   p.robot_width_m or d.width_m, int(nf), int(nr), d.contact_m)


@dataclass(frozen=True, slots=True)
class World:
    """Walls plus sonar range model, bumper contact and body collision. Empty by default.

    ``solid=False`` makes the walls visible to sonar and bumpers only (the robot drives
    through them)."""

    walls: tuple[Wall, ...] = ()
    max_range_m: float = 5.0
    half_cone_rad: float = math.radians(7.5)
    sonar: tuple[SonarUnit, ...] = field(default=POWERBOT_SONAR)
    bumpers: Bumpers = field(default_factory=Bumpers)
    solid: bool = True
    #: uniform grid over ``walls`` (``sim.spatial``), built once; every query goes through it
    index: SegmentGrid = field(init=False, compare=False, repr=False)
    _sonar_geom: _SonarGeometry = field(init=False, compare=False, repr=False)

    def __post_init__(self) -> None:
        object.__setattr__(self, "walls", tuple(self.walls))
        object.__setattr__(self, "index", SegmentGrid(
            [(w.x0, w.y0, w.x1, w.y1) for w in self.walls]))
        object.__setattr__(self, "_sonar_geom", _sonar_geometry(self.sonar))

    def body_radius_m(self) -> float:
        """Distance from the axle to the farthest footprint corner (m)."""
        b = self.bumpers
        return math.hypot(max(b.front_x_m, -b.rear_x_m), 0.5 * b.width_m)

    def walls_near(self, x_m: float, y_m: float, radius_m: float) -> list[Wall]:
        """The walls with a point within ``radius_m`` of (x, y) in x and y (a superset)."""
        ws = self.walls
        return [ws[k] for k in self.index.near(x_m, y_m, radius_m).tolist()]

    def with_walls(self, walls: Iterable[Wall]) -> World:
        return World(tuple(walls), self.max_range_m, self.half_cone_rad, self.sonar,
                     self.bumpers, self.solid)

    def body_overlaps_wall(self, x_m: float, y_m: float, th_rad: float) -> bool:
        """True when the body (the footprint rectangle of :class:`Bumpers`) at the TRUE axle
        pose touches or overlaps any wall."""
        b = self.bumpers
        c, s = math.cos(th_rad), math.sin(th_rad)
        hw = 0.5 * b.width_m
        for w in self.walls_near(x_m, y_m, self.body_radius_m()):
            # the wall in the axle frame, clipped against the footprint box
            ax, ay = w.x0 - x_m, w.y0 - y_m
            bx, by = w.x1 - x_m, w.y1 - y_m
            if segment_overlaps_box(c * ax + s * ay, c * ay - s * ax, c * bx + s * by,
                                    c * by - s * bx, b.rear_x_m, b.front_x_m, -hw, hw):
                return True
        return False

    def bumper_bits(self, x_m: float, y_m: float, th_rad: float) -> int:
        """STALL&BUMPERS bits for walls within ``contact_m`` of a bumper segment (any point
        of it) at the TRUE axle pose: front segment i -> bit 9+i (high byte bit i+1), rear
        segment i -> bit 1+i.
        Front segment 0 is at the robot's left (+y), rear segment 0 at its right (-y): each
        ring is numbered from its own left as seen facing outwards (an assumption; the
        manuals do not say)."""
        if not self.walls:
            return 0
        b = self.bumpers
        c, s = math.cos(th_rad), math.sin(th_rad)
        bits = 0
        reach = self.body_radius_m() + b.contact_m
        near = [w for w in self.walls_near(x_m, y_m, reach)
                if _point_segment_distance(x_m, y_m, w.x0, w.y0, w.x1, w.y1) <= reach]
        if not near:
            return 0
        for ring_x, n, shift, sign in ((b.front_x_m, b.front_segments, 9, 1.0),
                                       (b.rear_x_m, b.rear_segments, 1, -1.0)):
            px, py = x_m + c * ring_x, y_m + s * ring_x
            for i in range(n):
                ly0 = sign * (b.width_m / 2 - b.width_m * i / n)
                ly1 = sign * (b.width_m / 2 - b.width_m * (i + 1) / n)
                ax, ay = px - s * ly0, py + c * ly0
                bx, by = px - s * ly1, py + c * ly1
                if any(_segment_distance(ax, ay, bx, by, w) <= b.contact_m
                       for w in near):
                    bits |= 1 << (shift + i)
        return bits

    def ranges_m(self, x_m: float, y_m: float, th_rad: float) -> list[tuple[int, float]]:
        """Every transducer's range (m) for the robot's TRUE axle pose."""
        live, ux, uy, uh, reach, numbers, slots, cone = self._sonar_geom
        if not self.walls or not live:
            return [(u.number, self.max_range_m) for u in self.sonar]
        c, s = math.cos(th_rad), math.sin(th_rad)
        ox = np.repeat(x_m + c * ux - s * uy, 3)
        oy = np.repeat(y_m + s * ux + c * uy, 3)
        ang = ((th_rad + uh)[:, None] + self.half_cone_rad * cone).ravel()
        r = self.index.cast(ox, oy, ang, self.max_range_m, (x_m, y_m), reach)
        per_unit = np.append(r.reshape(-1, 3).min(axis=1), self.max_range_m)[slots]
        return list(zip(numbers, per_unit.tolist(), strict=True))

    def distance_to_nearest_wall_m(self, x_m: float, y_m: float) -> float:
        """Euclidean distance from a point to the nearest wall (inf in an empty world)."""
        best = math.inf
        for w in self.walls:
            ex, ey = w.x1 - w.x0, w.y1 - w.y0
            L2 = ex * ex + ey * ey
            u = 0.0 if L2 == 0 else max(0.0, min(1.0, ((x_m - w.x0) * ex + (y_m - w.y0) * ey) / L2))
            best = min(best, math.hypot(w.x0 + u * ex - x_m, w.y0 + u * ey - y_m))
        return best
