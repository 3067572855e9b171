"""A uniform-grid spatial index over wall segments, and vectorised ray casting against it.

Owns :class:`SegmentGrid`: the world is cut into square cells (``cell_m``, 1 m by default);
each cell lists the segments that touch it. Two queries keep a 10 000-line map cheap:

* :meth:`SegmentGrid.near` -- the indices of every segment with a point within ``radius_m``
  (Chebyshev, i.e. a square) of a query point. The answer is computed for the query point's
  *cell* (cell box grown by the radius, a superset for any point in that cell) and cached,
  so a robot that stays in a cell pays one dictionary look-up per query;
* :meth:`SegmentGrid.cast` -- ranges along many rays at once (numpy, rays x candidate
  segments), in tiers of growing radius: a ray whose nearest hit lies within a tier's radius
  is settled by that tier's candidates (any closer hit would be among them too); the others go
  on to the next, larger tier. Indoors almost every ray ends in the first tier.

Pure: no I/O, no time. Results equal a brute-force search over all segments (the tests check
this on random worlds).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
import numpy.typing as npt

__all__ = ["SegmentGrid"]

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.intp]

_EMPTY = np.zeros(0, dtype=np.intp)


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
        self.tiers_m = tuple(float(t) for t in tiers_m)
        arr = np.asarray(segments, dtype=np.float64).reshape(-1, 4)
        self.x0, self.y0, self.x1, self.y1 = (np.ascontiguousarray(arr[:, k]) for k in range(4))
        self.ex = self.x1 - self.x0
        self.ey = self.y1 - self.y0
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

    def cast(self, ox: FloatArray, oy: FloatArray, angles: FloatArray, max_range_m: float,
             centre: tuple[float, float], reach_m: float = 0.0) -> FloatArray:
        """Range (m) along each ray ``(ox[i], oy[i])`` at heading ``angles[i]`` to the nearest
        segment, capped at ``max_range_m``.

        ``centre`` is a point every ray origin lies within ``reach_m`` of (the robot's axle),
        so one candidate set serves all rays of a sensor.
        """
        n = len(angles)
        out = np.full(n, max_range_m, dtype=np.float64)
        if self.count == 0 or n == 0:
            return out
        dx, dy = np.cos(angles), np.sin(angles)
        whole = self.near(centre[0], centre[1], max_range_m + reach_m)
        if len(whole) <= self.single_pass_max:
            # few candidates (sonar, a sparse map): one pass beats the tier bookkeeping
            if len(whole):
                np.minimum(out, self._ranges(ox, oy, dx, dy, whole), out=out)
            return out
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
        not rays x candidates."""
        out = np.full(n, max_range_m, dtype=np.float64)
        if self.count == 0 or n <= 0 or not increment_rad > 0:
            return out
        idx = self.near(ox, oy, max_range_m)
        if not len(idx):
            return out
        x0, y0, ex, ey = (r[0] for r in self._gathered(idx))
        ax, ay = x0 - ox, y0 - oy
        tau = 2.0 * math.pi
        a0 = np.mod(np.arctan2(ay, ax) - first_rad, tau)
        a1 = np.mod(np.arctan2(ay + ey, ax + ex) - first_rad, tau)
        d = np.mod(a1 - a0, tau)
        short = d <= math.pi
        lo = np.where(short, a0, a1)
        width = np.where(short, d, tau - d)
        eps = 1e-9
        through = width >= math.pi - 1e-7            # the origin on (or next to) the segment
        los, his = [], []
        # ray i sits at i * increment from the first: it meets the arc [lo, lo + width]
        # turned by whole turns k (k = -1 for an arc running past 2 pi; k >= 1 for scans of
        # more than one turn)
        turns = range(-1, int(((n - 1) * increment_rad) // tau) + 1)
        for k in turns:
            i_lo = np.ceil((lo + k * tau - eps) / increment_rad)
            i_hi = np.floor((lo + width + k * tau + eps) / increment_rad)
            los.append(np.where(through, 0.0 if k == 0 else 1.0, np.maximum(i_lo, 0)))
            his.append(np.where(through, n - 1.0 if k == 0 else 0.0,
                                np.minimum(i_hi, n - 1)))
        lo_i = np.concatenate(los).astype(np.intp)
        hi_i = np.concatenate(his).astype(np.intp)
        seg = np.concatenate([np.arange(len(idx))] * len(turns))
        counts = np.maximum(hi_i - lo_i + 1, 0)
        total = int(counts.sum())
        if total == 0:
            return out
        pair_seg = np.repeat(seg, counts)
        starts = np.repeat(np.cumsum(counts) - counts, counts)
        ray = np.repeat(lo_i, counts) + (np.arange(total) - starts)
        ang = first_rad + ray * increment_rad
        dx, dy = np.cos(ang), np.sin(ang)
        qx, qy = ax[pair_seg], ay[pair_seg]
        sx, sy = ex[pair_seg], ey[pair_seg]
        den = dx * sy - dy * sx
        with np.errstate(divide="ignore", invalid="ignore"):
            inv = np.where(np.abs(den) < 1e-12, np.nan, 1.0 / den)
            t = (qx * sy - qy * sx) * inv
            u = (qx * dy - qy * dx) * inv
            ok = (t >= 0.0) & (u >= 0.0) & (u <= 1.0)
        np.minimum.at(out, ray[ok], t[ok])
        return out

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
        dxc, dyc = dx[:, None], dy[:, None]
        qx = x0 - ox[:, None]
        qy = y0 - oy[:, None]
        den = dxc * ey - dyc * ex
        with np.errstate(divide="ignore", invalid="ignore"):
            inv = np.where(np.abs(den) < 1e-12, np.nan, 1.0 / den)
            t = (qx * ey - qy * ex) * inv
            u = (qx * dyc - qy * dxc) * inv
            ok = (t >= 0.0) & (u >= 0.0) & (u <= 1.0)
        t = np.where(ok, t, np.inf)
        nearest: npt.NDArray[np.float64] = t.min(axis=1)
        return nearest
