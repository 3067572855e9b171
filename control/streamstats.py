"""Streaming statistics in constant memory, for the loop's summary (issue 10, §5).

The loop used to keep every tick's timing values in lists for its summary — about 320 B per
tick, 276 MB a day at 10 Hz. :class:`StreamingQuantiles` keeps the values themselves only up
to :data:`EXACT_LIMIT` (so short runs and tests get exact medians and percentiles, as before),
then folds them into a fixed log-spaced histogram: 2 % wide bins from 1 ns to 1000 s, about
1 400 counters, with the exact count and maximum kept on the side. Quantiles are then read by
interpolating inside a bin, so they are within about 1 % of the exact value.
:class:`RunningMoments` is the running count, sum of squares and maximum behind an RMS.

Imports: ``control.records``, stdlib.
"""

from __future__ import annotations

import math

from powerbot.control.records import TimingStats, percentile

__all__ = ["EXACT_LIMIT", "RunningMoments", "StreamingQuantiles"]

#: values kept exactly before switching to the histogram
EXACT_LIMIT = 4096
_LO = 1e-9            # smallest positive value binned (smaller ones, and <= 0, go to bin 0)
_HI = 1e3             # largest binned value (larger ones go to the last bin)
_RATIO = 1.02         # bin width ratio: 2 %
_LOG_RATIO = math.log(_RATIO)
_NBINS = math.ceil(math.log(_HI / _LO) / _LOG_RATIO) + 2


class StreamingQuantiles:
    """Median, p99 and maximum of a stream of floats, in bounded memory (NaNs ignored)."""

    __slots__ = ("_bins", "_exact", "max", "n")

    def __init__(self) -> None:
        self._exact: list[float] | None = []
        self._bins: list[int] | None = None
        self.n = 0
        self.max = -math.inf

    def add(self, x: float) -> None:
        if math.isnan(x):
            return
        self.n += 1
        self.max = max(self.max, x)
        exact = self._exact
        if exact is not None:
            exact.append(x)
            if len(exact) > EXACT_LIMIT:
                self._to_histogram()
            return
        self._bin(x)

    def _to_histogram(self) -> None:
        values = self._exact or []
        self._exact = None
        self._bins = [0] * _NBINS
        for v in values:
            self._bin(v)

    def _bin(self, x: float) -> None:
        bins = self._bins
        assert bins is not None
        if x < _LO:
            i = 0
        elif x >= _HI:
            i = _NBINS - 1
        else:
            i = 1 + int(math.log(x / _LO) / _LOG_RATIO)
        bins[i] += 1

    def quantile(self, q: float) -> float:
        """The ``q``-th percentile (0..100); NaN when empty."""
        if self.n == 0:
            return math.nan
        if self._exact is not None:
            return percentile(sorted(self._exact), q)
        bins = self._bins
        assert bins is not None
        rank = (self.n - 1) * q / 100.0   # as ``percentile``: 0-based fractional rank
        seen = 0
        for i, c in enumerate(bins):
            if c and seen + c > rank:
                if i == 0:
                    return min(_LO, self.max)
                lo = _LO * _RATIO ** (i - 1)
                hi = min(lo * _RATIO, self.max) if i < _NBINS - 1 else self.max
                frac = (rank - seen + 0.5) / c
                return min(lo + (max(hi, lo) - lo) * min(frac, 1.0), self.max)
            seen += c
        return self.max

    def stats(self) -> TimingStats:
        if self.n == 0:
            return TimingStats(math.nan, math.nan, math.nan, 0)
        return TimingStats(self.quantile(50.0), self.quantile(99.0), self.max, self.n)


class RunningMoments:
    """Count, sum of squares and maximum: the RMS and peak of a stream in O(1) memory."""

    __slots__ = ("max", "n", "sumsq")

    def __init__(self) -> None:
        self.n = 0
        self.sumsq = 0.0
        self.max = math.nan

    def add(self, x: float) -> None:
        self.n += 1
        self.sumsq += x * x
        if self.n == 1 or x > self.max:
            self.max = x

    @property
    def rms(self) -> float:
        return math.sqrt(self.sumsq / self.n) if self.n else math.nan
