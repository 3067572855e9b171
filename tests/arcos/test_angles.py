"""arcos.angles.wrap_angle: the project's one angle convention, (-pi, pi]."""

from __future__ import annotations

import math

import pytest
from hypothesis import given
from hypothesis import strategies as st

from powerbot.arcos.angles import wrap_angle


@pytest.mark.parametrize("a,want", [(0.0, 0.0), (math.pi, math.pi), (-math.pi, math.pi),
                                    (3 * math.pi, math.pi), (-3 * math.pi, math.pi),
                                    (math.tau, 0.0), (1.0, 1.0), (-1.0, -1.0),
                                    (math.pi + 0.5, -math.pi + 0.5)])
def test_known_values(a, want):
    assert wrap_angle(a) == pytest.approx(want, abs=1e-12)


@given(st.floats(min_value=-1e6, max_value=1e6, allow_nan=False))
def test_range_and_equivalence(a):
    w = wrap_angle(a)
    assert -math.pi < w <= math.pi
    assert math.cos(w) == pytest.approx(math.cos(a), abs=1e-9)
    assert math.sin(w) == pytest.approx(math.sin(a), abs=1e-9)


def test_every_package_uses_the_one_function():
    from powerbot.control import kanayama, references
    from powerbot.observer import kinematics
    from powerbot.sim import firmware, plant

    assert kanayama.wrap_angle is wrap_angle and kinematics.wrap_angle is wrap_angle
    assert references._wrap is wrap_angle
    assert firmware._wrap is wrap_angle and plant._wrap is wrap_angle
