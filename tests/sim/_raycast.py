"""A scalar brute-force ray cast: the tests' oracle for ``sim.spatial`` (the simulator's one
ray-segment test is the vectorised ``sim.spatial.ray_hits``; this is written apart from it on
purpose, so the two cannot share a mistake)."""

from __future__ import annotations

import math
from collections.abc import Iterable

from powerbot.sim.world import Wall


def ray_segment(ox: float, oy: float, dx: float, dy: float, w: Wall) -> float:
    """Distance along the unit ray (ox, oy) + t (dx, dy) to the wall, or inf if it misses."""
    ex, ey = w.x1 - w.x0, w.y1 - w.y0
    den = dx * ey - dy * ex
    if abs(den) < 1e-12:
        return math.inf
    qx, qy = w.x0 - ox, w.y0 - oy
    t = (qx * ey - qy * ex) / den
    u = (qx * dy - qy * dx) / den
    if t < 0.0 or u < 0.0 or u > 1.0:
        return math.inf
    return t


def cast(ox: float, oy: float, angle_rad: float, walls: Iterable[Wall], max_range_m: float
         ) -> float:
    """Nearest hit along one ray over every wall, capped at ``max_range_m``."""
    c, s = math.cos(angle_rad), math.sin(angle_rad)
    return min([max_range_m] + [ray_segment(ox, oy, c, s, w) for w in walls])
