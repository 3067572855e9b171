"""Wall contact geometry: the smallest shove that takes the robot's body out of the walls.

Owns :func:`push_out`, the minimum translation (separating-axis test of the footprint
rectangle against each wall segment, resolved wall by wall) that separates the body from every
wall of a :class:`sim.world.World`. ``sim.plant.Plant`` uses it for the sliding contact rule
(see ``docs/sim.md``, "Walls and collisions"): the wall removes the part of a tick's motion
that would enter it and shoves back a corner that a turn swings into it, so a robot touching
a wall can still turn in place and slide along it, and never penetrates. Pure: no I/O, no time.
"""

from __future__ import annotations

import math

from .world import Wall, World

__all__ = ["MAX_PUSH_M", "push_out"]

#: largest shove one tick may need: 2 m/s x 10 ms of travel plus a corner swept at 360 deg/s
#: (0.66 m from the axle) in 10 ms, rounded up; anything larger is a real obstacle (a thin
#: wall across the body), which the plant refuses instead of teleporting through.
MAX_PUSH_M = 0.08
_CLEARANCE_M = 1e-6


def _corners(world: World, x: float, y: float, th: float) -> list[tuple[float, float]]:
    b = world.bumpers
    c, s = math.cos(th), math.sin(th)
    hw = 0.5 * b.width_m
    return [(x + c * lx - s * ly, y + s * lx + c * ly)
            for lx in (b.front_x_m, b.rear_x_m) for ly in (hw, -hw)]


def _mtv(corners: list[tuple[float, float]], th: float, w: Wall) -> tuple[float, float] | None:
    """Minimum translation separating the rectangle from the segment, None if apart."""
    axes = [(math.cos(th), math.sin(th)), (-math.sin(th), math.cos(th))]
    ex, ey = w.x1 - w.x0, w.y1 - w.y0
    length = math.hypot(ex, ey)
    if length > 0:
        axes.append((-ey / length, ex / length))
    best: tuple[float, float, float] | None = None
    for ax, ay in axes:
        proj = [ax * px + ay * py for px, py in corners]
        rmin, rmax = min(proj), max(proj)
        s0, s1 = ax * w.x0 + ay * w.y0, ax * w.x1 + ay * w.y1
        smin, smax = min(s0, s1), max(s0, s1)
        overlap = min(rmax - smin, smax - rmin)
        if overlap < 0:
            return None                      # a separating axis: not in contact
        sign = -1.0 if (rmin + rmax) < (smin + smax) else 1.0
        if best is None or overlap < best[0]:
            best = (overlap, sign * ax, sign * ay)
    assert best is not None
    d = best[0] + _CLEARANCE_M
    return best[1] * d, best[2] * d


def push_out(world: World, x_m: float, y_m: float, th_rad: float,
             max_push_m: float = MAX_PUSH_M) -> tuple[float, float] | None:
    """(dx, dy) in metres that moves the body at the TRUE axle pose clear of every wall
    ((0, 0) when it already is), or None when no shove of at most ``max_push_m`` does."""
    dx = dy = 0.0
    for _ in range(8):
        corners = _corners(world, x_m + dx, y_m + dy, th_rad)
        moved = False
        for w in world.walls:
            m = _mtv(corners, th_rad, w)
            if m is None:
                continue
            dx += m[0]
            dy += m[1]
            moved = True
            corners = _corners(world, x_m + dx, y_m + dy, th_rad)
        if not moved:
            break
        if math.hypot(dx, dy) > max_push_m:
            return None
    if math.hypot(dx, dy) > max_push_m or world.body_overlaps_wall(x_m + dx, y_m + dy, th_rad):
        return None
    return dx, dy
