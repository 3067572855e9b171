"""Reference trajectories for the tracking controllers.

Owns: :class:`RefSample` (the pinned contract of ``docs/interfaces.md``), the reference kinds
(straight line, circle, figure eight, smooth path through waypoints), the seed scenarios as
named presets with their initial poses (model.md §6) and loading references from YAML
(``etc/trajectories/*.yaml``). Pure: no I/O except :func:`load_reference`, which reads one file,
and :func:`reference_by_name`, which finds one through ``powerbot.arcos.datafiles``.
Imports numpy, pyyaml, the standard library and ``powerbot.arcos.datafiles`` only.

What a reference describes: the planar trajectory of the *tracked point* -- its position,
velocity and acceleration in the world frame (SI) -- plus the tangent heading ``th_rad``,
the path speed ``v_m_s`` (>= 0) and the heading rate ``w_rad_s``. The linearizing controller
tracks it with the look-ahead point P (model.md §3); the Kanayama controller tracks it with
the axle midpoint A as a posture ``(x, y, th)`` with speeds ``(v_r, w_r)`` (model.md §4.1).

Time: ``sample(t)`` takes seconds since the reference started. Before 0 the reference holds
its first point (with its initial velocity, so a controller started at t = 0 sees the true
start); at and after ``duration_s`` it holds its final point with zero velocity and
acceleration and ``finished=True``.

Headings are wrapped to (-pi, pi]; the heading at a point of zero velocity is the path
tangent (line direction, circle tangent, waypoint path tangent).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

import numpy as np

from powerbot.arcos.angles import wrap_angle as _wrap
from powerbot.arcos.datafiles import find_data_file, list_data_files
from powerbot.control.errors import ControlError

__all__ = [
    "DEFAULT_COM_OFFSET_M",
    "PRESET_NAMES",
    "CircleReference",
    "FigureEightReference",
    "Frame",
    "FramedReference",
    "InitialPose",
    "LineReference",
    "RefSample",
    "Reference",
    "ReferenceConfigError",
    "WaypointReference",
    "anchor",
    "initial_axle_pose",
    "load_reference",
    "preset_names",
    "preset_reference",
    "reanchor",
    "reference_by_name",
    "reference_from_mapping",
    "seed000_circle",
    "seed000_circle_compact",
    "seed000_line",
    "seed001_line",
]

#: Seed 000's mass-centre offset d (model.md §1.1), used only to convert the seed's initial
#: poses of G into axle poses when the caller does not pass its own ``com_offset_m``.
DEFAULT_COM_OFFSET_M = 0.0717

_EPS_SPEED = 1e-9


class ReferenceConfigError(ControlError, ValueError):
    """A reference could not be built from its description.

    Carries the source (file path or ``"<mapping>"``), the offending key, what was expected
    and what was found, so the message points straight at the bad line.
    """

    def __init__(self, source: str, key: str, expected: str, found: object) -> None:
        self.source = source
        self.key = key
        self.expected = expected
        self.found = found
        super().__init__(f"{source}: key {key!r}: expected {expected}, found {found!r}")


@dataclass(frozen=True, slots=True)
class RefSample:
    """The reference at one instant (SI, world frame; contract in ``docs/interfaces.md``).

    ``finished`` (additive to the contract) is True at and after the reference's end; the
    controllers then command a stop.
    """

    t: float
    x_m: float
    y_m: float
    vx_m_s: float
    vy_m_s: float
    ax_m_s2: float
    ay_m_s2: float
    th_rad: float
    v_m_s: float
    w_rad_s: float
    finished: bool = False


@dataclass(frozen=True, slots=True)
class InitialPose:
    """A scenario's starting pose, with the point it refers to made explicit.

    Seed 000 gives its initial poses for the mass centre G (model.md §6); ARCOS odometry and
    the controllers use the axle midpoint A, which lies ``com_offset_m`` behind G.

    Attributes:
        x_m, y_m: position of ``point`` (m).
        th_rad: heading (rad, CCW from +x).
        point: ``"com"`` (G) or ``"axle"`` (A).
    """

    x_m: float
    y_m: float
    th_rad: float
    point: Literal["com", "axle"] = "axle"

    def __post_init__(self) -> None:
        if self.point not in ("com", "axle"):
            raise ValueError(f"InitialPose.point: expected 'com' or 'axle', found {self.point!r}")

    def axle(self, com_offset_m: float = DEFAULT_COM_OFFSET_M) -> tuple[float, float, float]:
        """Axle pose ``(x_A, y_A, th)``; G is ``com_offset_m`` ahead of A."""
        if self.point == "axle":
            return (self.x_m, self.y_m, self.th_rad)
        c, s = math.cos(self.th_rad), math.sin(self.th_rad)
        return (self.x_m - com_offset_m * c, self.y_m - com_offset_m * s, self.th_rad)

    def com(self, com_offset_m: float = DEFAULT_COM_OFFSET_M) -> tuple[float, float, float]:
        """Mass-centre pose ``(x_G, y_G, th)``."""
        if self.point == "com":
            return (self.x_m, self.y_m, self.th_rad)
        c, s = math.cos(self.th_rad), math.sin(self.th_rad)
        return (self.x_m + com_offset_m * c, self.y_m + com_offset_m * s, self.th_rad)


class Reference:
    """Base class: subclasses implement ``_kinematics(t)`` for 0 <= t <= duration_s.

    ``_kinematics`` returns ``(x, y, vx, vy, ax, ay, tangent_heading)``.
    """

    kind: str = "reference"

    def __init__(self, duration_s: float, initial_pose: InitialPose | None = None,
                 name: str | None = None) -> None:
        if not (duration_s > 0 and math.isfinite(duration_s)):
            raise ValueError(f"duration_s: expected a finite value > 0, found {duration_s!r}")
        self.duration_s = float(duration_s)
        self.initial_pose = initial_pose
        self.name = name or self.kind

    def _kinematics(self, t: float) -> tuple[float, float, float, float, float, float, float]:
        raise NotImplementedError

    def sample(self, t: float) -> RefSample:
        """The reference at time ``t`` (s since start); see the module docstring for t < 0
        and t >= duration_s."""
        finished = t >= self.duration_s
        tc = min(max(t, 0.0), self.duration_s)
        x, y, vx, vy, ax, ay, th_tan = self._kinematics(tc)
        if finished:
            return RefSample(t, x, y, 0.0, 0.0, 0.0, 0.0, _wrap(th_tan), 0.0, 0.0, True)
        v2 = vx * vx + vy * vy
        v = math.sqrt(v2)
        if v > _EPS_SPEED:
            th = math.atan2(vy, vx)
            w = (vx * ay - vy * ax) / v2
        else:
            th = th_tan
            w = 0.0
        return RefSample(t, x, y, vx, vy, ax, ay, _wrap(th), v, w, False)

    def final_sample(self) -> RefSample:
        return self.sample(self.duration_s)

    def __repr__(self) -> str:
        return f"<{type(self).__name__} {self.name!r} duration_s={self.duration_s:g}>"


class LineReference(Reference):
    """Straight line at constant speed: p(t) = start + speed * t * (cos h, sin h).

    Args:
        start_m: (x, y) at t = 0 (m).
        heading_rad: direction of the line (rad).
        speed_m_s: signed speed along that direction; negative runs the line backwards
            (the tangent heading then points the other way, model.md §7.2 item 10).
        duration_s: length of the reference in time (s).
    """

    kind = "line"

    def __init__(self, start_m: tuple[float, float] = (0.0, 0.0), heading_rad: float = 0.0,
                 speed_m_s: float = 0.3, duration_s: float = 20.0, *,
                 initial_pose: InitialPose | None = None, name: str | None = None) -> None:
        super().__init__(duration_s, initial_pose, name)
        self.start_m = (float(start_m[0]), float(start_m[1]))
        self.heading_rad = float(heading_rad)
        self.speed_m_s = float(speed_m_s)

    def _kinematics(self, t: float) -> tuple[float, float, float, float, float, float, float]:
        c, s = math.cos(self.heading_rad), math.sin(self.heading_rad)
        u = self.speed_m_s
        th = self.heading_rad if u >= 0 else self.heading_rad + math.pi
        return (self.start_m[0] + u * t * c, self.start_m[1] + u * t * s, u * c, u * s,
                0.0, 0.0, th)


class CircleReference(Reference):
    """Circle at constant speed.

    p(t) = centre + R (cos a(t), sin a(t)),  a(t) = phase + sigma * (U/R) t, sigma = +1 CCW.

    Args:
        center_m: centre (m). radius_m: R (m, > 0). speed_m_s: U (m/s, > 0).
        ccw: direction of travel. phase_rad: polar angle of the start point (rad).
    """

    kind = "circle"

    def __init__(self, center_m: tuple[float, float] = (0.0, 0.0), radius_m: float = 1.0,
                 speed_m_s: float = 0.3, *, ccw: bool = True, phase_rad: float = 0.0,
                 duration_s: float = 60.0, initial_pose: InitialPose | None = None,
                 name: str | None = None) -> None:
        super().__init__(duration_s, initial_pose, name)
        if not radius_m > 0:
            raise ValueError(f"radius_m: expected > 0, found {radius_m!r}")
        if not speed_m_s > 0:
            raise ValueError(f"speed_m_s: expected > 0 (use ccw=False to reverse), "
                             f"found {speed_m_s!r}")
        self.center_m = (float(center_m[0]), float(center_m[1]))
        self.radius_m = float(radius_m)
        self.speed_m_s = float(speed_m_s)
        self.ccw = bool(ccw)
        self.phase_rad = float(phase_rad)

    @property
    def angular_rate_rad_s(self) -> float:
        """Signed Omega = sigma U / R."""
        return (1.0 if self.ccw else -1.0) * self.speed_m_s / self.radius_m

    def _kinematics(self, t: float) -> tuple[float, float, float, float, float, float, float]:
        om = self.angular_rate_rad_s
        r = self.radius_m
        a = self.phase_rad + om * t
        c, s = math.cos(a), math.sin(a)
        th = a + (math.pi / 2 if self.ccw else -math.pi / 2)
        return (self.center_m[0] + r * c, self.center_m[1] + r * s, -r * om * s, r * om * c,
                -r * om * om * c, -r * om * om * s, th)


class FigureEightReference(Reference):
    """Lemniscate of Gerono, traversed with a uniform parameter rate.

    p(t) = centre + Rot(rotation) * (a sin s, (a/2) sin 2s),  s = 2 pi t / period.

    The speed |p'| = a (2pi/T) sqrt(cos^2 s + cos^2 2s) never vanishes (cos s and cos 2s are
    never zero together), so the tangent heading is smooth; the robot starts at the crossing
    point heading +45 deg (rotated). Peak speed a*2pi/T*sqrt(2) at the crossing.

    Args:
        center_m: crossing point (m). half_width_m: a (m). period_s: time of one full eight.
        rotation_rad: rotation of the whole figure. duration_s: defaults to one period.
    """

    kind = "figure_eight"

    def __init__(self, center_m: tuple[float, float] = (0.0, 0.0), half_width_m: float = 2.0,
                 period_s: float = 60.0, *, rotation_rad: float = 0.0,
                 duration_s: float | None = None, initial_pose: InitialPose | None = None,
                 name: str | None = None) -> None:
        super().__init__(period_s if duration_s is None else duration_s, initial_pose, name)
        if not half_width_m > 0:
            raise ValueError(f"half_width_m: expected > 0, found {half_width_m!r}")
        if not period_s > 0:
            raise ValueError(f"period_s: expected > 0, found {period_s!r}")
        self.center_m = (float(center_m[0]), float(center_m[1]))
        self.half_width_m = float(half_width_m)
        self.period_s = float(period_s)
        self.rotation_rad = float(rotation_rad)

    @property
    def peak_speed_m_s(self) -> float:
        return self.half_width_m * 2 * math.pi / self.period_s * math.sqrt(2.0)

    def _kinematics(self, t: float) -> tuple[float, float, float, float, float, float, float]:
        a = self.half_width_m
        k = 2 * math.pi / self.period_s
        s = k * t
        px, py = a * math.sin(s), 0.5 * a * math.sin(2 * s)
        vx, vy = a * k * math.cos(s), a * k * math.cos(2 * s)
        ax, ay = -a * k * k * math.sin(s), -2 * a * k * k * math.sin(2 * s)
        cr, sr = math.cos(self.rotation_rad), math.sin(self.rotation_rad)

        def rot(u: float, w: float) -> tuple[float, float]:
            return (cr * u - sr * w, sr * u + cr * w)

        px, py = rot(px, py)
        vx, vy = rot(vx, vy)
        ax, ay = rot(ax, ay)
        return (self.center_m[0] + px, self.center_m[1] + py, vx, vy, ax, ay,
                math.atan2(vy, vx))


#: one piece of a waypoint path: kind (``line``/``arc``), start arc length, length, and the
#: geometry (line: start point, direction; arc: centre, radius, start angle, turn sign)
_Piece = tuple[str, float, float, tuple[Any, ...]]  # Any: numpy points and floats, by kind


class WaypointReference(Reference):
    """Smooth path through waypoints: straight segments joined by circular blends, traversed
    with a speed profile that respects ``v_max`` and ``a_max``.

    Geometry: each interior corner with turn angle delta is replaced by a circular arc of
    radius ``blend_radius_m`` tangent to both segments (shrunk so each tangent length is at
    most half its segment), so the path is C1 (velocity continuous). The path passes
    *near* the interior waypoints (the arc cuts the corner) and exactly through the first
    and the last.

    Timing: starts and ends at rest. The speed profile is computed on a grid of
    ``ds_m`` with constant tangential acceleration per cell (forward/backward pass), so
    s(t) is exactly piecewise quadratic. Limits: speed <= v_max; on straight cells
    |tangential acc| <= a_max; on arcs the speed is capped so the centripetal acceleration is
    <= a_max/sqrt(2) and the tangential acceleration is <= a_max/sqrt(2), hence the total
    acceleration never exceeds a_max. The acceleration is discontinuous where a
    segment meets an arc (curvature jump), bounded by the limits above.

    Args:
        waypoints_m: sequence of at least two (x, y) points (m); consecutive points distinct,
            no 180 deg reversals.
        v_max_m_s, a_max_m_s2: limits (> 0). blend_radius_m: corner radius (m, > 0).
        duration_s: defaults to the time the profile needs.
    """

    kind = "waypoints"

    def __init__(self, waypoints_m: Sequence[Sequence[float]], *, v_max_m_s: float = 0.5,
                 a_max_m_s2: float = 0.3, blend_radius_m: float = 0.5, ds_m: float = 0.005,
                 duration_s: float | None = None, initial_pose: InitialPose | None = None,
                 name: str | None = None) -> None:
        pts = np.asarray(waypoints_m, dtype=float)
        if pts.ndim != 2 or pts.shape[1] != 2 or pts.shape[0] < 2:
            raise ValueError(f"waypoints_m: expected at least two (x, y) points, "
                             f"found shape {pts.shape}")
        for name_, val in (("v_max_m_s", v_max_m_s), ("a_max_m_s2", a_max_m_s2),
                           ("blend_radius_m", blend_radius_m), ("ds_m", ds_m)):
            if not val > 0:
                raise ValueError(f"{name_}: expected > 0, found {val!r}")
        self.waypoints_m = [tuple(map(float, p)) for p in pts]
        self.v_max_m_s = float(v_max_m_s)
        self.a_max_m_s2 = float(a_max_m_s2)
        self.blend_radius_m = float(blend_radius_m)
        self._build_geometry(pts)
        self._build_profile(ds_m)
        super().__init__(self._t_total if duration_s is None else duration_s, initial_pose, name)

    # -- geometry: list of pieces (kind, s0, length, data) ----------------------------
    def _build_geometry(self, pts: np.ndarray) -> None:
        seg = np.diff(pts, axis=0)
        lens = np.hypot(seg[:, 0], seg[:, 1])
        if np.any(lens <= 1e-9):
            i = int(np.argmax(lens <= 1e-9))
            raise ValueError(f"waypoints_m: points {i} and {i + 1} coincide")
        dirs = seg / lens[:, None]
        n = len(pts)
        tang = np.zeros(n)  # tangent length cut from each side of corner i
        radius = np.zeros(n)
        turn = np.zeros(n)
        for i in range(1, n - 1):
            d0, d1 = dirs[i - 1], dirs[i]
            delta = math.atan2(d0[0] * d1[1] - d0[1] * d1[0], float(d0 @ d1))
            if abs(abs(delta) - math.pi) < 1e-6:
                raise ValueError(f"waypoints_m: the path reverses at point {i}")
            if abs(delta) < 1e-9:
                continue
            half = abs(math.tan(delta / 2))
            rad = min(self.blend_radius_m, 0.5 * lens[i - 1] / half, 0.5 * lens[i] / half)
            tang[i], radius[i], turn[i] = rad * half, rad, delta
        pieces: list[_Piece] = []
        s = 0.0
        for i in range(n - 1):
            start = pts[i] + dirs[i] * tang[i]
            length = lens[i] - tang[i] - tang[i + 1]
            if length > 1e-12:
                pieces.append(("line", s, length, (start, dirs[i])))
                s += length
            j = i + 1
            if j < n - 1 and radius[j] > 0:
                p_in = pts[j] - dirs[i] * tang[j]
                sgn = 1.0 if turn[j] > 0 else -1.0
                normal = np.array([-dirs[i][1], dirs[i][0]]) * sgn
                centre = p_in + normal * radius[j]
                a0 = math.atan2(p_in[1] - centre[1], p_in[0] - centre[0])
                length = radius[j] * abs(turn[j])
                pieces.append(("arc", s, length, (centre, radius[j], a0, sgn)))
                s += length
        self._pieces = pieces
        self._length = s
        self._piece_s0 = np.array([p[1] for p in pieces])

    @property
    def length_m(self) -> float:
        return self._length

    def _piece_at(self, s: float) -> _Piece:
        i = int(np.searchsorted(self._piece_s0, s, side="right")) - 1
        return self._pieces[min(max(i, 0), len(self._pieces) - 1)]

    def _geom(self, s: float) -> tuple[float, float, float, float, float, float]:
        """Position, unit tangent and d(tangent)/ds at arc length s."""
        kind, s0, length, data = self._piece_at(s)
        u = min(max(s - s0, 0.0), length)
        if kind == "line":
            start, d = data
            return (start[0] + d[0] * u, start[1] + d[1] * u, d[0], d[1], 0.0, 0.0)
        centre, rad, a0, sgn = data
        a = a0 + sgn * u / rad
        c, si = math.cos(a), math.sin(a)
        tx, ty = -sgn * si, sgn * c
        kx, ky = -c / rad, -si / rad
        return (centre[0] + rad * c, centre[1] + rad * si, tx, ty, kx, ky)

    # -- speed profile ---------------------------------------------------------------
    def _build_profile(self, ds_m: float) -> None:
        n_cells = max(1, math.ceil(self._length / ds_m))
        s_grid = np.linspace(0.0, self._length, n_cells + 1)
        ds = s_grid[1] - s_grid[0]
        # a cell counts as arc if any part of it overlaps an arc piece (exact interval test:
        # an arc shorter than a cell must still cap that cell's speed), so the
        # lateral-acceleration share of the limit applies to every cell that turns
        curv = np.zeros(n_cells)
        for kind, s0, length, data in self._pieces:
            if kind != "arc":
                continue
            first = min(max(math.floor(s0 / ds), 0), n_cells - 1)
            last = min(max(math.ceil((s0 + length) / ds) - 1, first), n_cells - 1)
            curv[first:last + 1] = np.maximum(curv[first:last + 1], 1.0 / data[1])
        on_arc = curv > 0
        a_t = np.where(on_arc, self.a_max_m_s2 / math.sqrt(2.0), self.a_max_m_s2)
        v_cell = np.full(n_cells, self.v_max_m_s)
        with np.errstate(divide="ignore"):
            v_arc = np.sqrt(self.a_max_m_s2 / math.sqrt(2.0) / np.where(curv > 0, curv, np.inf))
        v_cell = np.minimum(v_cell, np.where(on_arc, v_arc, np.inf))
        # node limits: min of adjacent cells; rest at both ends
        v_node = np.empty(n_cells + 1)
        v_node[1:-1] = np.minimum(v_cell[:-1], v_cell[1:])
        v_node[0] = v_node[-1] = 0.0
        for i in range(n_cells):  # forward pass
            v_node[i + 1] = min(v_node[i + 1], math.sqrt(v_node[i] ** 2 + 2 * a_t[i] * ds))
        for i in range(n_cells - 1, -1, -1):  # backward pass
            v_node[i] = min(v_node[i], math.sqrt(v_node[i + 1] ** 2 + 2 * a_t[i] * ds))
        acc = (v_node[1:] ** 2 - v_node[:-1] ** 2) / (2 * ds)
        dt = 2 * ds / (v_node[:-1] + v_node[1:])
        self._s_grid = s_grid
        self._v_node = v_node
        self._acc = acc
        self._t_grid = np.concatenate(([0.0], np.cumsum(dt)))
        self._t_total = float(self._t_grid[-1])

    def _kinematics(self, t: float) -> tuple[float, float, float, float, float, float, float]:
        i = int(np.searchsorted(self._t_grid, t, side="right")) - 1
        i = min(max(i, 0), len(self._acc) - 1)
        t0, t1 = float(self._t_grid[i]), float(self._t_grid[i + 1])
        tau = min(t - t0, t1 - t0)
        v0, a = float(self._v_node[i]), float(self._acc[i])
        s = float(self._s_grid[i]) + v0 * tau + 0.5 * a * tau * tau
        sd = max(v0 + a * tau, 0.0)
        x, y, tx, ty, kx, ky = map(float, self._geom(min(s, self._length)))
        return (x, y, tx * sd, ty * sd, kx * sd * sd + tx * a, ky * sd * sd + ty * a,
                math.atan2(ty, tx))


# ---------------------------------------------------------------- presets (model.md §6)

def seed000_line(speed_m_s: float = 0.3, duration_s: float = 20.0) -> LineReference:
    """Seed 000's straight line: the 45 deg line through the origin (model.md §6).

    The initial pose (0, 0, 90 deg) is that of the mass centre G; the axle then starts at
    (0, -d) and P at (0, L_r) (0.3583 m), off the reference, which starts at the origin.
    """
    return LineReference((0.0, 0.0), math.radians(45.0), speed_m_s, duration_s,
                         initial_pose=InitialPose(0.0, 0.0, math.radians(90.0), "com"),
                         name="seed000-line")


def seed000_circle(radius_m: float = 31.0, speed_m_s: float = 1.0, duration_s: float = 60.0,
                   start_m: tuple[float, float] = (5.0, 30.6),
                   name: str = "seed000-circle") -> CircleReference:
    """Seed 000's circle: centre 0, CCW, phase at the robot's polar angle; initial pose
    (5, 30.6, 225 deg) of G (model.md §6)."""
    phase = math.atan2(start_m[1], start_m[0])
    return CircleReference((0.0, 0.0), radius_m, speed_m_s, ccw=True, phase_rad=phase,
                           duration_s=duration_s,
                           initial_pose=InitialPose(start_m[0], start_m[1],
                                                    math.radians(225.0), "com"),
                           name=name)


def seed000_circle_compact(duration_s: float = 60.0) -> CircleReference:
    """The decimetre reading of seed 000's circle: R 3.1 m, U 0.3 m/s, start (0.5, 3.06,
    225 deg) of G (model.md §6)."""
    return seed000_circle(3.1, 0.3, duration_s, (0.5, 3.06), name="seed000-circle-compact")


def seed001_line(speed_m_s: float = 0.31415, length_m: float = 5.0) -> LineReference:
    """Seed 001's straight run along +x: 5 m at 0.31415 m/s (model.md §4.5), from the axle
    pose (0, 0, 0) -- seed 001's posture is the axle midpoint."""
    return LineReference((0.0, 0.0), 0.0, speed_m_s, length_m / speed_m_s,
                         initial_pose=InitialPose(0.0, 0.0, 0.0, "axle"), name="seed001-line")


_PRESETS: dict[str, Callable[[], Reference]] = {
    "seed000-line": seed000_line,
    "seed000-circle": seed000_circle,
    "seed000-circle-compact": seed000_circle_compact,
    "seed001-line": seed001_line,
}
PRESET_NAMES = tuple(_PRESETS)


#: where trajectory presets live in the data directory (``powerbot.arcos.datafiles``)
TRAJECTORY_DIR = "trajectories"


def preset_names() -> list[str]:
    """Every reference name :func:`reference_by_name` accepts: the files of
    ``etc/trajectories/`` (shipped, user directory or ``$POWERBOT_ETC``) and the coded seeds."""
    return sorted(set(list_data_files(TRAJECTORY_DIR)) | set(_PRESETS))


def reference_by_name(name: str) -> Reference:
    """The reference called ``name``: ``trajectories/<name>.yaml`` found by the data locator
    (a user's file wins over the shipped one), else a coded seed preset. Raises ``KeyError``
    listing every name for an unknown one, :class:`ReferenceConfigError` for a bad file."""
    files = list_data_files(TRAJECTORY_DIR)
    if name in files:
        return load_reference(find_data_file(files[name].relpath).path)
    if name in _PRESETS:
        return _PRESETS[name]()
    raise KeyError(f"unknown reference preset {name!r}; expected one of "
                   f"{', '.join(preset_names())}")


def preset_reference(name: str) -> Reference:
    """A named seed scenario with its ``initial_pose``; raises ``KeyError`` listing names."""
    try:
        return _PRESETS[name]()
    except KeyError:
        raise KeyError(f"unknown reference preset {name!r}; expected one of "
                       f"{', '.join(PRESET_NAMES)}") from None


# ---------------------------------------------------------------- YAML
#
# Schema (schema_version 1) of etc/trajectories/*.yaml -- one reference per file:
#
#   schema_version: 1                 # optional, must be 1
#   kind: line | circle | figure_eight | waypoints | preset
#   name: <text>                      # optional
#   duration_s: <s>                   # optional for figure_eight/waypoints/preset
#   initial_pose: {x_m: .., y_m: .., th_deg: .. | th_rad: .., point: com | axle}  # optional
#   # kind-specific keys:
#   line:          start_m: [x, y], heading_deg | heading_rad, speed_m_s
#   circle:        center_m: [x, y], radius_m, speed_m_s, ccw: bool,
#                  phase_deg | phase_rad | phase_from_initial_pose: true
#   figure_eight:  center_m, half_width_m, period_s, rotation_deg | rotation_rad
#   waypoints:     waypoints_m: [[x, y], ...], v_max_m_s, a_max_m_s2, blend_radius_m
#   preset:        preset: <one of PRESET_NAMES>   (no other keys except name)
#
# Unknown keys, missing required keys and wrong types raise ReferenceConfigError naming the
# file and the key.

_COMMON_KEYS = {"schema_version", "kind", "name", "duration_s", "initial_pose"}
_KIND_KEYS: dict[str, tuple[set[str], set[str]]] = {  # (required, optional)
    "line": ({"speed_m_s"}, {"start_m", "heading_deg", "heading_rad"}),
    "circle": ({"radius_m", "speed_m_s"},
               {"center_m", "ccw", "phase_deg", "phase_rad", "phase_from_initial_pose"}),
    "figure_eight": ({"half_width_m", "period_s"},
                     {"center_m", "rotation_deg", "rotation_rad"}),
    "waypoints": ({"waypoints_m"}, {"v_max_m_s", "a_max_m_s2", "blend_radius_m"}),
    "preset": ({"preset"}, set()),
}


class _Reader:
    def __init__(self, data: Mapping[str, object], source: str) -> None:
        self.data = data
        self.source = source

    def err(self, key: str, expected: str, found: object) -> ReferenceConfigError:
        return ReferenceConfigError(self.source, key, expected, found)

    def num(self, key: str, default: float | None = None, *, positive: bool = False) -> float:
        if key not in self.data:
            if default is None:
                raise self.err(key, "a number (required)", "<missing>")
            return default
        v = self.data[key]
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
            raise self.err(key, "a finite number", v)
        if positive and not v > 0:
            raise self.err(key, "a number > 0", v)
        return float(v)

    def point(self, key: str, default: tuple[float, float] = (0.0, 0.0)) -> tuple[float, float]:
        if key not in self.data:
            return default
        v = self.data[key]
        if (not isinstance(v, (list, tuple)) or len(v) != 2
                or not all(isinstance(c, (int, float)) and not isinstance(c, bool) for c in v)):
            raise self.err(key, "[x, y] in metres", v)
        return (float(v[0]), float(v[1]))

    def angle(self, base: str, default: float = 0.0) -> float:
        deg, rad = f"{base}_deg", f"{base}_rad"
        if deg in self.data and rad in self.data:
            raise self.err(rad, f"only one of {deg}/{rad}", self.data[rad])
        if deg in self.data:
            return math.radians(self.num(deg))
        return self.num(rad, default)

    def boolean(self, key: str, default: bool) -> bool:
        v = self.data.get(key, default)
        if not isinstance(v, bool):
            raise self.err(key, "true or false", v)
        return v


def _initial_pose(value: object, source: str) -> InitialPose:
    if not isinstance(value, Mapping):
        raise ReferenceConfigError(source, "initial_pose", "a mapping", value)
    allowed = {"x_m", "y_m", "th_deg", "th_rad", "point"}
    for k in value:
        if k not in allowed:
            raise ReferenceConfigError(source, f"initial_pose.{k}",
                                       f"one of {sorted(allowed)}", k)
    r = _Reader(value, f"{source} initial_pose")
    point = value.get("point", "axle")
    if point not in ("com", "axle"):
        raise ReferenceConfigError(source, "initial_pose.point", "'com' or 'axle'", point)
    return InitialPose(r.num("x_m", 0.0), r.num("y_m", 0.0), r.angle("th"), point)


def reference_from_mapping(data: object, source: str = "<mapping>"  # noqa: C901 - one branch per schema kind
                           ) -> Reference:
    """Build a reference from a parsed YAML mapping (schema above)."""
    if not isinstance(data, Mapping):
        raise ReferenceConfigError(source, "<top>", "a mapping", type(data).__name__)
    kind = data.get("kind")
    if kind not in _KIND_KEYS:
        raise ReferenceConfigError(source, "kind", f"one of {sorted(_KIND_KEYS)}", kind)
    if data.get("schema_version", 1) != 1:
        raise ReferenceConfigError(source, "schema_version", "1", data["schema_version"])
    required, optional = _KIND_KEYS[kind]
    allowed = _COMMON_KEYS | required | optional
    if kind == "preset":
        allowed = {"schema_version", "kind", "name", "preset"}
    for k in data:
        if k not in allowed:
            raise ReferenceConfigError(source, str(k), f"one of {sorted(allowed)}", k)
    for k in sorted(required):
        if k not in data:
            raise ReferenceConfigError(source, k, "a value (required)", "<missing>")
    r = _Reader(data, source)
    name = data.get("name")
    if name is not None and not isinstance(name, str):
        raise r.err("name", "a string", name)
    pose = _initial_pose(data["initial_pose"], source) if "initial_pose" in data else None
    dur = r.num("duration_s", positive=True) if "duration_s" in data else None
    try:
        if kind == "preset":
            p = data["preset"]
            if p not in _PRESETS:
                raise r.err("preset", f"one of {list(PRESET_NAMES)}", p)
            ref = _PRESETS[p]()
            if name:
                ref.name = name
            return ref
        if kind == "line":
            return LineReference(r.point("start_m"), r.angle("heading"), r.num("speed_m_s"),
                                 dur if dur is not None else 20.0, initial_pose=pose, name=name)
        if kind == "circle":
            centre = r.point("center_m")
            if r.boolean("phase_from_initial_pose", False):
                if pose is None:
                    raise r.err("phase_from_initial_pose", "an initial_pose to take it from",
                                True)
                px, py, _ = pose.com()
                phase = math.atan2(py - centre[1], px - centre[0])
            else:
                phase = r.angle("phase")
            return CircleReference(centre, r.num("radius_m", positive=True),
                                   r.num("speed_m_s", positive=True),
                                   ccw=r.boolean("ccw", True), phase_rad=phase,
                                   duration_s=dur if dur is not None else 60.0,
                                   initial_pose=pose, name=name)
        if kind == "figure_eight":
            return FigureEightReference(r.point("center_m"),
                                        r.num("half_width_m", positive=True),
                                        r.num("period_s", positive=True),
                                        rotation_rad=r.angle("rotation"), duration_s=dur,
                                        initial_pose=pose, name=name)
        wps = data["waypoints_m"]
        if (not isinstance(wps, list) or len(wps) < 2 or not all(
                isinstance(p, list) and len(p) == 2
                and all(isinstance(c, (int, float)) and not isinstance(c, bool) for c in p)
                for p in wps)):
            raise r.err("waypoints_m", "a list of at least two [x, y] points", wps)
        return WaypointReference(wps, v_max_m_s=r.num("v_max_m_s", 0.5, positive=True),
                                 a_max_m_s2=r.num("a_max_m_s2", 0.3, positive=True),
                                 blend_radius_m=r.num("blend_radius_m", 0.5, positive=True),
                                 duration_s=dur, initial_pose=pose, name=name)
    except ReferenceConfigError:
        raise
    except ValueError as exc:  # geometric checks inside the constructors
        raise ReferenceConfigError(source, str(kind), "a valid reference", str(exc)) from exc


def load_reference(path: str | Path) -> Reference:
    """Read one reference from a YAML file (schema above), as strictly as the daemon's config
    (``control.strictyaml``: regular file, size cap, no aliases, bounded nesting,
    no duplicate keys)."""
    from powerbot.control.strictyaml import StrictYamlError, load_yaml_file  # only I/O here

    p = Path(path)
    try:
        data = load_yaml_file(p, str(p))
    except StrictYamlError as exc:
        raise ReferenceConfigError(str(p), exc.key, exc.expected, exc.found) from exc
    ref = reference_from_mapping(data, str(p))
    if ref.name == ref.kind:
        ref.name = p.stem
    return ref


# ---------------------------------------------------------------------- framing (odometry)

Pose = tuple[float, float, float]


@dataclass(frozen=True, slots=True)
class Frame:
    """Planar rigid transform from the reference's world frame into odometry:
    ``odom = R(dth) · world + (dx, dy)``."""

    dx: float = 0.0
    dy: float = 0.0
    dth: float = 0.0

    @classmethod
    def anchoring(cls, world_pose: Pose, odom_pose: Pose) -> Frame:
        """The transform that maps ``world_pose`` onto ``odom_pose``."""
        dth = odom_pose[2] - world_pose[2]
        c, s = math.cos(dth), math.sin(dth)
        wx, wy = world_pose[0], world_pose[1]
        return cls(odom_pose[0] - (c * wx - s * wy), odom_pose[1] - (s * wx + c * wy), dth)

    def to_dict(self) -> dict[str, float]:
        return {"dx": self.dx, "dy": self.dy, "dth": self.dth}


class FramedReference:
    """A reference moved into the odometry frame and started at ``t_offset`` of its own time.

    ``sample(t)`` returns the wrapped reference at ``t + t_offset`` with positions, velocities,
    accelerations and heading transformed by ``frame``; ``duration_s`` is what remains.
    """

    def __init__(self, reference: Reference, frame: Frame, t_offset: float = 0.0) -> None:
        self.reference = reference
        self.frame = frame
        self.t_offset = float(t_offset)
        self.duration_s = max(0.0, reference.duration_s - self.t_offset)
        self.name = reference.name
        #: the frame's rotation, once (``sample`` runs on every control tick)
        self._identity = frame.dx == 0.0 and frame.dy == 0.0 and frame.dth == 0.0
        self._c, self._s = math.cos(frame.dth), math.sin(frame.dth)

    def sample(self, t: float) -> RefSample:
        s = self.reference.sample(t + self.t_offset)
        if self._identity:
            return s
        f, c, sn = self.frame, self._c, self._s
        return RefSample(s.t, c * s.x_m - sn * s.y_m + f.dx, sn * s.x_m + c * s.y_m + f.dy,
                         c * s.vx_m_s - sn * s.vy_m_s, sn * s.vx_m_s + c * s.vy_m_s,
                         c * s.ax_m_s2 - sn * s.ay_m_s2, sn * s.ax_m_s2 + c * s.ay_m_s2,
                         _wrap(s.th_rad + f.dth), s.v_m_s, s.w_rad_s, s.finished)


def initial_axle_pose(reference: Reference, com_offset_m: float | None = None) -> Pose | None:
    """The reference's initial axle pose (world frame), or None when it carries none."""
    ip = reference.initial_pose
    if ip is None:
        return None
    return ip.axle() if com_offset_m is None else ip.axle(com_offset_m)


def reanchor(frame: Frame, last_pose: Pose | None, pose: Pose, dist_conv_mm: float | None
             ) -> tuple[Frame, bool]:
    """The world→odometry frame on a new connection, and whether the odometry was reset.

    The robot's odometry normally carries on across a reconnect (ARCOS keeps it until SETO or
    a reset), so ``frame`` is kept, shifted by whole 15-bit wraps (``32768 · dist_conv_mm``)
    when the new connection's first pose ``pose`` landed in another wrap period than the
    last known one (``arcos.units.OdometryUnwrapper`` starts afresh). If the odometry was
    reset (the new pose is the origin, the old one was not), the reference is re-anchored on
    the last known pose, as ARIA does (arcos-protocol.md §4.4).
    """
    if last_pose is None:
        return frame, False
    last = last_pose
    if dist_conv_mm is not None and dist_conv_mm > 0:
        wrap = 32768 * dist_conv_mm * 1e-3
        kx = round((last[0] - pose[0]) / wrap)
        ky = round((last[1] - pose[1]) / wrap)
        if kx or ky:
            frame = Frame(frame.dx - kx * wrap, frame.dy - ky * wrap, frame.dth)
            last = (last[0] - kx * wrap, last[1] - ky * wrap, last[2])
    at_origin = math.hypot(pose[0], pose[1]) < 0.01 and abs(pose[2]) < 0.01
    if not (at_origin and math.hypot(last[0], last[1]) > 0.3):
        return frame, False
    # odometry was reset by the robot: keep the world pose where the robot was
    c, s = math.cos(-frame.dth), math.sin(-frame.dth)
    wx, wy = last[0] - frame.dx, last[1] - frame.dy
    world_last = (c * wx - s * wy, s * wx + c * wy, last[2] - frame.dth)
    return Frame.anchoring(world_last, pose), True


def anchor(reference: Reference, pose: Pose, *, com_offset_m: float | None = None,
           frame: Frame | None = None, last_pose: Pose | None = None,
           dist_conv_mm: float | None = None) -> tuple[Frame, bool]:
    """The world→odometry frame for a connection whose first pose is ``pose``: without a
    ``frame`` (the first connection) the reference's initial pose onto ``pose`` (the identity
    when it carries none); else :func:`reanchor` of ``frame`` from ``last_pose``. The second
    value tells that the odometry was reset."""
    if frame is None:
        world = initial_axle_pose(reference, com_offset_m)
        return (Frame() if world is None else Frame.anchoring(world, pose)), False
    return reanchor(frame, last_pose, pose, dist_conv_mm)
