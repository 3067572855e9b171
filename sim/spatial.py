"""A uniform-grid spatial index over wall segments, and vectorised ray casting against it.

Owns :class:`SegmentGrid` and :func:`ray_hits`, the simulator's one ray-segment test (sonar
and laser both come through it). The world is cut into square cells (``cell_m``, 1 m by
default); each cell lists the segments that touch it. The queries that keep a 10 000-line map
cheap:

* :meth:`SegmentGrid.near` -- the indices of every segment with a point within ``radius_m``
  (Chebyshev, i.e. a square) of a query point. The answer is computed for the query point's
  *cell* (cell box grown by the radius, a superset for any point in that cell) and cached,
  so a robot that stays in a cell pays one dictionary look-up per query. A small
  neighbourhood walks its cells; a large one (the laser's 32 m) is one vectorised
  bounding-box filter over all segments. :meth:`SegmentGrid.within` drops from it the
  segments farther (Euclidean) than the radius from every point of the cell, also cached;
* :meth:`SegmentGrid.cast` -- ranges along many rays at once (numpy, rays x candidate
  segments), in tiers of growing radius: a ray whose nearest hit lies within a tier's radius
  is settled by that tier's candidates (any closer hit would be among them too); the others go
  on to the next, larger tier. Indoors almost every ray ends in the first tier;
* :meth:`SegmentGrid.cast_fan` -- a laser scan (rays from one origin at a fixed increment):
  each candidate is tested only against the rays inside the angle it subtends, in one pass
  (a numpy call costs about a microsecond whatever its size, so one pass over the few hundred
  candidates within the laser's range beats tiers of passes; tiers remain for huge sets).

Pure: no I/O, no time. Results equal a brute-force search over all segments (the tests check
this on random worlds).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
import numpy.typing as npt

__all__ = ["SegmentGrid", "ray_hits"]

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.intp]
BoolArray = npt.NDArray[np.bool_]

_EMPTY = np.zeros(0, dtype=np.intp)


def ray_hits(qx: FloatArray, qy: FloatArray, ex: FloatArray, ey: FloatArray, dx: FloatArray,
             dy: FloatArray) -> FloatArray:
    """Distance along unit rays (direction ``(dx, dy)``) to segments that start ``(qx, qy)``
    from the ray origin and run ``(ex, ey)``; inf where a ray misses (or runs parallel).
    Arrays broadcast: rays x segments, or one pair per element. The one ray-segment test of
    the simulator (sonar, laser, bumper-free ranges all come through here)."""
    den = dx * ey - dy * ex
    # parallel (or degenerate) pairs divide by nan: no hit, and no warning to silence
    den = np.where(np.abs(den) < 1e-12, np.nan, den)
    t = (qx * ey - qy * ex) / den
    u = (qx * dy - qy * dx) / den
    hits: FloatArray = np.where((t >= 0.0) & (u >= 0.0) & (u <= 1.0), t, np.inf)
    return hits


def _seg_box(x0: float, y0: float, x1: float, y1: float, bx0: float, by0: float, bx1: float,
             by1: float) -> bool:
    """True when the segment has a point inside or on the box (Liang-Barsky)."""
    dx, dy = x1 - x0, y1 - y0
    t0, t1 = 0.0, 1.0
    for p, q in ((-dx, x0 - bx0), (dx, bx1 - x0), (-dy, y0 - by0), (dy, by1 - y0)):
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


class SegmentGrid:
    """Uniform grid of segments ``(x0, y0, x1, y1)`` in metres. See the module docstring."""

    def __init__(self, segments: Sequence[tuple[float, float, float, float]],
                 cell_m: float = 1.0,
                 tiers_m: Sequence[float] = (2.0, 4.0, 8.0, 16.0)) -> None:
        if not cell_m > 0:
            raise ValueError(f"cell_m: expected > 0, found {cell_m!r}")
        self.cell_m = float(cell_m)
        #: at most this many candidates within the full range: cast in one pass, no tiers
        self.single_pass_max = 256
        #: the laser's fan cast in one pass up to this many candidates (each pass costs some
        #: fifty numpy calls whatever its size, so tiers pay only on huge candidate sets)
        self.fan_single_pass_max = 4096
        #: a neighbourhood of more cells than this is found by a vectorised bounding-box
        #: filter over all segments instead of a walk over the cells
        self.walk_cells_max = 64
        self.tiers_m = tuple(float(t) for t in tiers_m)
        arr = np.asarray(segments, dtype=np.float64).reshape(-1, 4)
        self.x0, self.y0, self.x1, self.y1 = (np.ascontiguousarray(arr[:, k]) for k in range(4))
        self.ex = self.x1 - self.x0
        self.ey = self.y1 - self.y0
        self.xmin, self.xmax = np.minimum(self.x0, self.x1), np.maximum(self.x0, self.x1)
        self.ymin, self.ymax = np.minimum(self.y0, self.y1), np.maximum(self.y0, self.y1)
        self.count = len(arr)
        cells: dict[tuple[int, int], list[int]] = {}
        c = self.cell_m
        for k in range(self.count):
            ax, ay, bx, by = float(arr[k, 0]), float(arr[k, 1]), float(arr[k, 2]), float(arr[k, 3])
            i0, i1 = math.floor(min(ax, bx) / c), math.floor(max(ax, bx) / c)
            j0, j1 = math.floor(min(ay, by) / c), math.floor(max(ay, by) / c)
            exact = (i1 - i0 + 1) * (j1 - j0 + 1) > 2 * (max(i1 - i0, j1 - j0) + 2)
            for i in range(i0, i1 + 1):
                for j in range(j0, j1 + 1):
                    if exact and not _seg_box(ax, ay, bx, by, i * c, j * c, (i + 1) * c,
                                              (j + 1) * c):
                        continue
                    cells.setdefault((i, j), []).append(k)
        self._cells = {key: np.asarray(v, dtype=np.intp) for key, v in cells.items()}
        self._cache: dict[tuple[int, int, int], IntArray] = {}
        self._rings: dict[tuple[int, int], tuple[IntArray, IntArray, IntArray]] = {}
        self._gather: dict[int, tuple[IntArray, tuple[FloatArray, FloatArray, FloatArray,
                                                       FloatArray]]] = {}
        self._fan_rows: dict[int, tuple[IntArray, FloatArray]] = {}
        self._steps: dict[tuple[int, float], FloatArray] = {}
        if self._cells:
            keys = np.asarray(list(self._cells), dtype=np.int64)
            self._imin, self._jmin = int(keys[:, 0].min()), int(keys[:, 1].min())
            self._imax, self._jmax = int(keys[:, 0].max()), int(keys[:, 1].max())
        else:
            self._imin = self._jmin = 0
            self._imax = self._jmax = -1

    # ------------------------------------------------------------------ queries
    def near(self, x_m: float, y_m: float, radius_m: float) -> IntArray:
        """Indices (sorted, unique) of every segment with a point within ``radius_m`` of
        ``(x_m, y_m)`` in both x and y; may include a few more (the whole cell's
        neighbourhood)."""
        c = self.cell_m
        i, j = math.floor(x_m / c), math.floor(y_m / c)
        k = math.ceil(radius_m / c - 1e-12)
        key = (i, j, k)
        hit = self._cache.get(key)
        if hit is not None:
            return hit
        if (2 * k + 1) ** 2 > self.walk_cells_max:
            # every segment whose bounding box meets the neighbourhood's box (a superset)
            bx0, by0 = (i - k) * c, (j - k) * c
            bx1, by1 = (i + k + 1) * c, (j + k + 1) * c
            out = np.flatnonzero((self.xmax >= bx0) & (self.xmin <= bx1)
                                 & (self.ymax >= by0) & (self.ymin <= by1))
        else:
            parts = []
            for ii in range(max(i - k, self._imin), min(i + k, self._imax) + 1):
                for jj in range(max(j - k, self._jmin), min(j + k, self._jmax) + 1):
                    arr = self._cells.get((ii, jj))
                    if arr is not None:
                        parts.append(arr)
            out = np.unique(np.concatenate(parts)) if parts else _EMPTY
        if len(self._cache) > 4096:
            self._cache.clear()
            self._rings.clear()
        self._cache[key] = out
        return out

    def within(self, x_m: float, y_m: float, radius_m: float) -> IntArray:
        """:meth:`near`, less the segments farther than ``radius_m`` (Euclidean) from every
        point of the query point's cell: what a ray of that length from anywhere in the cell
        can reach. Cached per cell like :meth:`near`."""
        c = self.cell_m
        i, j = math.floor(x_m / c), math.floor(y_m / c)
        key = (i, j, -1 - math.ceil(radius_m / c - 1e-12))
        hit = self._cache.get(key)
        if hit is not None:
            return hit
        idx = self.near(x_m, y_m, radius_m)
        # distance from the cell's centre to each segment, less the cell's half diagonal
        cx, cy = (i + 0.5) * c, (j + 0.5) * c
        ax, ay = self.x0[idx] - cx, self.y0[idx] - cy
        ex, ey = self.ex[idx], self.ey[idx]
        ee = ex * ex + ey * ey
        u = np.clip(-(ax * ex + ay * ey) / np.where(ee > 0.0, ee, 1.0), 0.0, 1.0)
        dist = np.hypot(ax + u * ex, ay + u * ey)
        out = idx[dist <= radius_m + c * math.sqrt(0.5) + 1e-9]
        self._cache[key] = out
        return out

    def cast(self, ox: FloatArray, oy: FloatArray, angles: FloatArray, max_range_m: float,
             centre: tuple[float, float], reach_m: float = 0.0) -> FloatArray:
        """Range (m) along each ray ``(ox[i], oy[i])`` at heading ``angles[i]`` to the nearest
        segment, capped at ``max_range_m``.

        ``centre`` is a point every ray origin lies within ``reach_m`` of (the robot's axle),
        so one candidate set serves all rays of a sensor.
        """
        n = len(angles)
        whole = self.within(centre[0], centre[1], max_range_m + reach_m) if self.count else _EMPTY
        if n == 0 or not len(whole):
            return np.full(n, max_range_m, dtype=np.float64)
        dx, dy = np.cos(angles), np.sin(angles)
        if len(whole) <= self.single_pass_max:
            # few candidates (sonar, a sparse map): one pass beats the tier bookkeeping
            return np.minimum(self._ranges(ox, oy, dx, dy, whole), max_range_m)
        out = np.full(n, max_range_m, dtype=np.float64)
        todo = np.arange(n)
        best = np.full(n, np.inf)          # nearest hit so far among the segments tested
        prev: IntArray = _EMPTY
        for tier in (*[t for t in self.tiers_m if t < max_range_m], max_range_m):
            idx = self.near(centre[0], centre[1], tier + reach_m)
            new = self._ring(prev, idx)    # only segments the previous tier did not test
            prev = idx
            if len(new):
                r = self._ranges(ox[todo], oy[todo], dx[todo], dy[todo], new)
                best[todo] = np.minimum(best[todo], r)
            done = best[todo] <= tier
            out[todo[done]] = np.minimum(best[todo[done]], max_range_m)
            todo = todo[~done]
            if not len(todo):
                break
        return out

    def cast_fan(self, ox: float, oy: float, first_rad: float, increment_rad: float, n: int,
                 max_range_m: float) -> FloatArray:
        """Ranges (m) along ``n`` rays from one origin at ``first_rad + i * increment_rad``
        (world frame), capped at ``max_range_m``: a laser scan.

        Each candidate segment is tested only against the rays inside the angle it subtends
        from the origin (its two end angles bound it; a segment through the origin covers
        every ray), so the work is the candidates plus the ray-segment pairs that can meet,
        not rays x candidates. Candidates come in the same tiers as :meth:`cast`: a ray whose
        hit lies within a tier is settled there, and a farther tier's segments are looked at
        only when some unsettled ray falls inside the angle they subtend."""
        best = np.full(n, np.inf, dtype=np.float64)
        if self.count == 0 or n <= 0 or not increment_rad > 0:
            return np.full(max(n, 0), max_range_m, dtype=np.float64)
        whole = self.within(ox, oy, max_range_m)
        if len(whole) <= self.fan_single_pass_max:
            if len(whole):
                self._fan(whole, ox, oy, first_rad, increment_rad, n, best, None)
            return np.minimum(best, max_range_m)
        todo = np.ones(n, dtype=bool)
        prev: IntArray = _EMPTY
        for tier in (*[t for t in self.tiers_m if t < max_range_m], max_range_m):
            idx = self.near(ox, oy, tier)
            new = self._ring(prev, idx)
            prev = idx
            if len(new):
                self._fan(new, ox, oy, first_rad, increment_rad, n, best, todo)
            todo &= best > tier
            if not todo.any():
                break
        return np.minimum(best, max_range_m)

    def _fan(self, idx: IntArray, ox: float, oy: float, first_rad: float,
             increment_rad: float, n: int, best: FloatArray, todo: BoolArray | None) -> None:
        """Lower ``best`` (per ray of the fan) by the hits on the segments ``idx``; with
        ``todo``, segments whose angle holds no unsettled ray are skipped.

        Each segment gets one interval of ray numbers, a superset of the rays that can meet
        it (the exact test is :func:`ray_hits`, on those pairs only). Written for few numpy
        calls, each of which costs about a microsecond whatever its size: both end angles in
        one ``arctan2``, ``floor`` instead of ``mod``, one gather per pair, a per-scan cosine
        table."""
        tau = 2.0 * math.pi
        span = (n - 1) * increment_rad
        rows = self._rows(idx)                       # y0, y1, x0, x1, ey, ex (absolute)
        p = rows - np.array((oy, oy, ox, ox, 0.0, 0.0))[:, None]
        a = np.arctan2(p[:2], p[2:4])
        a -= first_rad
        a -= tau * np.floor(a * (1.0 / tau))         # both end angles from the first ray,
        d = a[1] - a[0]                              # in [0, 2 pi)
        d -= tau * np.floor(d * (1.0 / tau))
        short = d <= math.pi
        lo = np.where(short, a[0], a[1])             # the arc the segment subtends:
        width = np.where(short, d, tau - d)          # [lo, lo + width], width <= pi
        eps = 1e-9
        # every ray: the origin on (or next to) the segment, an arc that meets the scan at
        # both of its ends, or a scan of a whole turn or more
        full = (width >= math.pi - 1e-7) | ((lo <= span + eps) & (lo + width >= tau - eps))
        if span >= tau - 1e-7:
            full[:] = True
        # an arc that starts past the last ray can only meet rays by running past 2 pi
        lo -= np.where(lo > span + eps, tau, 0.0)
        rinc = 1.0 / increment_rad
        i_lo = np.ceil((lo - eps) * rinc)
        i_hi = np.floor((lo + (width + eps)) * rinc)
        np.maximum(i_lo, 0.0, out=i_lo)
        np.minimum(i_hi, n - 1.0, out=i_hi)
        if full.any():
            i_lo[full] = 0.0
            i_hi[full] = n - 1.0
        if todo is not None:
            # unsettled rays inside each interval (prefix sums over the todo mask)
            open_ = np.concatenate(([0], np.cumsum(todo)))
            shut = open_[np.maximum(i_hi, -1.0).astype(np.intp) + 1] <= open_[
                i_lo.astype(np.intp).clip(0, n)]
            i_hi[shut] = -1.0
        counts = (i_hi - i_lo + 1.0).clip(0.0, None).astype(np.intp)
        ends = np.cumsum(counts)
        total = int(ends[-1])
        if total == 0:
            return
        seg = np.repeat(np.arange(len(idx)), counts)
        ray = np.arange(total) + np.repeat(i_lo.astype(np.intp) - ends + counts, counts)
        cos_r, sin_r = self._trig(first_rad, increment_rad, n)
        t = ray_hits(p[2].take(seg), p[0].take(seg), p[5].take(seg), p[4].take(seg),
                     cos_r.take(ray), sin_r.take(ray))
        np.minimum.at(best, ray, t)

    def _trig(self, first_rad: float, increment_rad: float, n: int
              ) -> tuple[FloatArray, FloatArray]:
        """cos and sin of the fan's ray headings."""
        key = (n, increment_rad)
        steps = self._steps.get(key)
        if steps is None:
            steps = np.arange(n, dtype=np.float64) * increment_rad
            self._steps[key] = steps
        ang = steps + first_rad
        return np.cos(ang), np.sin(ang)

    def _rows(self, idx: IntArray) -> FloatArray:
        """A 6 x S block of y0, y1, x0, x1, ey, ex for the segments ``idx`` (the fan's layout),
        cached by identity like :meth:`_gathered`."""
        hit = self._fan_rows.get(id(idx))
        if hit is not None and hit[0] is idx:
            return hit[1]
        rows = np.stack((self.y0[idx], self.y1[idx], self.x0[idx], self.x1[idx],
                         self.ey[idx], self.ex[idx]))
        if len(self._fan_rows) > 4096:
            self._fan_rows.clear()
        self._fan_rows[id(idx)] = (idx, rows)
        return rows

    def _gathered(self, idx: IntArray) -> tuple[FloatArray, FloatArray, FloatArray,
                                                   FloatArray]:
        """Rows (1 x S) of x0, y0, ex, ey for the segments ``idx``, cached by identity (the
        index arrays come from the :meth:`near` / ring caches, so they repeat)."""
        hit = self._gather.get(id(idx))
        if hit is not None and hit[0] is idx:
            return hit[1]
        rows = (self.x0[idx][None, :], self.y0[idx][None, :], self.ex[idx][None, :],
                self.ey[idx][None, :])
        if len(self._gather) > 4096:
            self._gather.clear()
        self._gather[id(idx)] = (idx, rows)
        return rows

    def _ring(self, inner: IntArray, outer: IntArray) -> IntArray:
        """``outer`` minus ``inner`` (both sorted unique), cached by identity."""
        if not len(inner):
            return outer
        key = (id(inner), id(outer))
        hit = self._rings.get(key)
        if hit is not None and hit[0] is inner and hit[1] is outer:
            return hit[2]
        ring = np.setdiff1d(outer, inner, assume_unique=True)
        if len(self._rings) > 4096:
            self._rings.clear()
        self._rings[key] = (inner, outer, ring)
        return ring

    def _ranges(self, ox: FloatArray, oy: FloatArray, dx: FloatArray, dy: FloatArray,
                idx: IntArray) -> FloatArray:
        """Nearest hit distance per ray against the segments ``idx`` (inf for a miss)."""
        x0, y0, ex, ey = self._gathered(idx)
        t = ray_hits(x0 - ox[:, None], y0 - oy[:, None], ex, ey, dx[:, None], dy[:, None])
        nearest: npt.NDArray[np.float64] = t.min(axis=1)
        return nearest
