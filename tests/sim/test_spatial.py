"""The uniform grid (sim/spatial.py) answers exactly what a brute-force search over every
segment answers: ray casts, neighbourhood queries, and the World queries built on them."""

from __future__ import annotations

import math
import random

import numpy as np
import pytest

from powerbot.sim.spatial import SegmentGrid
from powerbot.sim.world import Wall, World

from ._raycast import ray_segment as _ray_segment


def _random_segments(rng: random.Random, n: int, span: float = 30.0) -> list[Wall]:
    out = []
    for _ in range(n):
        x, y = rng.uniform(-span, span), rng.uniform(-span, span)
        a, L = rng.uniform(0, 2 * math.pi), rng.choice([0.05, 0.5, 2.0, 8.0, 40.0])
        out.append(Wall(x, y, x + L * math.cos(a), y + L * math.sin(a)))
    return out


@pytest.mark.parametrize("seed, single_pass_max", [(0, 0), (1, 0), (2, 10**9)])
def test_cast_equals_brute_force(seed, single_pass_max):
    rng = random.Random(seed)
    walls = _random_segments(rng, 400)
    grid = SegmentGrid([(w.x0, w.y0, w.x1, w.y1) for w in walls], cell_m=1.0,
                       tiers_m=(1.0, 4.0))
    grid.single_pass_max = single_pass_max       # tiered casts, and one pass over all
    for _ in range(20):
        cx, cy = rng.uniform(-20, 20), rng.uniform(-20, 20)
        n = 50
        ox = cx + np.array([rng.uniform(-0.5, 0.5) for _ in range(n)])
        oy = cy + np.array([rng.uniform(-0.5, 0.5) for _ in range(n)])
        ang = np.array([rng.uniform(-math.pi, math.pi) for _ in range(n)])
        got = grid.cast(ox, oy, ang, 12.0, (cx, cy), reach_m=0.75)
        for i in range(n):
            want = min([12.0] + [_ray_segment(ox[i], oy[i], math.cos(ang[i]), math.sin(ang[i]),
                                              w) for w in walls])
            assert got[i] == pytest.approx(want, abs=1e-9)


@pytest.mark.parametrize("walk_cells_max", [0, 10**9])
def test_near_and_within_are_supersets_of_segments_within_the_radius(walk_cells_max):
    """Both ways of gathering a neighbourhood (walking its cells, or the bounding-box filter
    over all segments) miss no segment within the radius; ``within`` keeps every segment
    within the (Euclidean) radius."""
    from powerbot.sim.world import _point_segment_distance, segment_overlaps_box

    rng = random.Random(7)
    walls = _random_segments(rng, 300)
    grid = SegmentGrid([(w.x0, w.y0, w.x1, w.y1) for w in walls], cell_m=0.7)
    grid.walk_cells_max = walk_cells_max
    for _ in range(200):
        x, y, r = rng.uniform(-25, 25), rng.uniform(-25, 25), rng.uniform(0.1, 9.0)
        near = set(grid.near(x, y, r).tolist())
        within = set(grid.within(x, y, r).tolist())
        assert within <= near
        for k, w in enumerate(walls):
            if segment_overlaps_box(w.x0, w.y0, w.x1, w.y1, x - r, x + r, y - r, y + r):
                assert k in near
            if _point_segment_distance(x, y, w.x0, w.y0, w.x1, w.y1) <= r:
                assert k in within


def test_world_queries_match_brute_force_on_a_cluttered_world():
    rng = random.Random(3)
    walls = tuple(_random_segments(rng, 250, span=8.0))
    world = World(walls=walls)
    for _ in range(60):
        x, y, th = rng.uniform(-8, 8), rng.uniform(-8, 8), rng.uniform(-math.pi, math.pi)
        # sonar: each transducer's three-ray cone against every wall
        c, s = math.cos(th), math.sin(th)
        for (num, got), unit in zip(world.ranges_m(x, y, th), world.sonar, strict=True):
            want = world.max_range_m
            if not unit.placeholder:
                ox, oy = x + c * unit.x_m - s * unit.y_m, y + s * unit.x_m + c * unit.y_m
                for off in (-world.half_cone_rad, 0.0, world.half_cone_rad):
                    a = th + unit.heading_rad + off
                    for w in walls:
                        want = min(want, _ray_segment(ox, oy, math.cos(a), math.sin(a), w))
            assert num == unit.number and got == pytest.approx(want, abs=1e-9)
        brute = any(World(walls=(w,)).body_overlaps_wall(x, y, th) for w in walls)
        assert world.body_overlaps_wall(x, y, th) == brute


def test_empty_grid_and_no_walls():
    g = SegmentGrid([])
    assert g.near(0, 0, 5).size == 0
    r = g.cast(np.zeros(3), np.zeros(3), np.zeros(3), 5.0, (0.0, 0.0))
    assert r.tolist() == [5.0, 5.0, 5.0]
    assert World().ranges_m(0, 0, 0)[0][1] == 5.0


@pytest.mark.parametrize("seed, tiered", [(0, False), (1, False), (2, True), (3, True)])
def test_fan_cast_equals_brute_force(seed, tiered):
    rng = random.Random(seed)
    walls = _random_segments(rng, 300, span=15.0)
    # a segment through the origin of one of the fans, and one ending exactly on a ray
    walls += [Wall(-1.0, -1.0, 1.0, 1.0), Wall(3.0, 0.0, 3.0, 2.0)]
    grid = SegmentGrid([(w.x0, w.y0, w.x1, w.y1) for w in walls], tiers_m=(1.0, 4.0))
    if tiered:                  # the tiers, and the bounding-box neighbourhoods past 64 cells
        grid.fan_single_pass_max = 0
    else:
        grid.walk_cells_max = 10**9
    fans = [(0.0, 0.0, -math.pi / 2, math.radians(1.0), 181),
            (0.0, 0.0, 0.0, math.radians(0.5), 361)]
    fans += [(rng.uniform(-10, 10), rng.uniform(-10, 10), rng.uniform(-7, 7),
              math.radians(rng.choice([0.25, 0.5, 1.0, 2.0])), rng.randint(1, 721))
             for _ in range(12)]
    for ox, oy, a0, inc, n in fans:
        got = grid.cast_fan(ox, oy, a0, inc, n, 12.0)
        for i in range(n):
            a = a0 + i * inc
            want = min([12.0] + [_ray_segment(ox, oy, math.cos(a), math.sin(a), w)
                                 for w in walls])
            assert got[i] == pytest.approx(want, abs=1e-9), (ox, oy, a0, inc, n, i)
