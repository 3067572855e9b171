"""control.streamstats: exact while small, within ~1 % of the exact quantiles after the switch
to the histogram, and bounded in memory however many values go in."""

from __future__ import annotations

import math
import random
import sys

import pytest

from powerbot.control.records import TimingStats
from powerbot.control.streamstats import EXACT_LIMIT, RunningMoments, StreamingQuantiles


def _fill(values):
    q = StreamingQuantiles()
    for v in values:
        q.add(v)
    return q


def test_exact_below_the_limit():
    rng = random.Random(1)
    vals = [rng.expovariate(500.0) for _ in range(EXACT_LIMIT)]
    assert _fill(vals).stats() == TimingStats.of(vals)
    assert _fill([]).stats().n == 0 and math.isnan(_fill([math.nan]).stats().median)


@pytest.mark.parametrize("dist", ["expo", "lognormal", "uniform", "bimodal"])
def test_histogram_quantiles_within_one_percent(dist):
    rng = random.Random(7)
    gen = {"expo": lambda: rng.expovariate(400.0),
           "lognormal": lambda: rng.lognormvariate(-7.0, 1.5),
           "uniform": lambda: rng.uniform(0.0, 0.01),
           "bimodal": lambda: rng.choice((0.0006, 0.0022)) * rng.uniform(0.9, 1.1)}[dist]
    vals = [gen() for _ in range(50_000)]
    got, want = _fill(vals).stats(), TimingStats.of(vals)
    assert got.n == want.n and got.max == want.max
    assert got.median == pytest.approx(want.median, rel=0.011)
    assert got.p99 == pytest.approx(want.p99, rel=0.011)


def test_zeros_and_negatives_do_not_break_it():
    q = _fill([0.0] * 6000 + [-1e-6] * 10 + [0.5])
    s = q.stats()
    assert s.n == 6011 and s.max == 0.5 and s.median <= 1e-9


def test_memory_is_bounded():
    q = _fill(range(1, EXACT_LIMIT + 2))
    size = sys.getsizeof(q._bins)
    for i in range(200_000):
        q.add(1e-4 * (i % 1000 + 1))
    assert sys.getsizeof(q._bins) == size and q._exact is None and q.n == 200_000 + EXACT_LIMIT + 1


def test_running_moments_match_the_list_formulas():
    vals = [0.3, 0.01, 0.2, 0.05]
    m = RunningMoments()
    assert math.isnan(m.rms) and math.isnan(m.max)
    for v in vals:
        m.add(v)
    assert m.rms == math.sqrt(sum(e * e for e in vals) / len(vals)) and m.max == 0.3
