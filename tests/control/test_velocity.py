"""``control.velocity``: the SIP source, estimator wrapping (fed once per SIP), the factory."""

from __future__ import annotations

import math
from dataclasses import dataclass

import pytest

from powerbot.control.velocity import (
    EstimatorVelocitySource,
    SipVelocitySource,
    VelocitySourceError,
    make_velocity_source,
)

R, B = 0.135, 0.313


@dataclass(frozen=True)
class State:
    t_s: float
    x_m: float
    y_m: float
    th_rad: float
    left_m_s: float = 0.0
    right_m_s: float = 0.0


def test_sip_source_divides_wheel_speeds_by_radius():
    src = make_velocity_source("sip", wheel_radius_m=R, half_track_m=B)
    assert isinstance(src, SipVelocitySource)
    w_r, w_l = src.update(State(0.0, 0, 0, 0, left_m_s=0.27, right_m_s=-0.135))
    assert (w_r, w_l) == pytest.approx((-1.0, 2.0))
    src.reset()


def test_factory_errors():
    with pytest.raises(VelocitySourceError, match="expected one of"):
        make_velocity_source("radar", wheel_radius_m=R, half_track_m=B)
    with pytest.raises(VelocitySourceError, match="takes no options"):
        make_velocity_source("sip", wheel_radius_m=R, half_track_m=B, alpha=0.8)
    with pytest.raises(VelocitySourceError, match="wheel_radius_m"):
        make_velocity_source("sip", wheel_radius_m=0.0, half_track_m=B)


class CountingEstimator:
    def __init__(self):
        self.calls = []

    def update(self, t_s, x_m, y_m, th_rad):
        self.calls.append((t_s, x_m, y_m, th_rad))

        @dataclass
        class WR:
            w_r: float
            w_l: float

        return WR(len(self.calls), -len(self.calls))

    def reset(self):
        self.calls.clear()


def test_estimator_fed_each_sip_once():
    est = CountingEstimator()
    src = EstimatorVelocitySource(est, wheel_radius_m=0.1, half_track_m=0.3, kind="fake")
    s1, s2 = State(0.1, 1, 2, 0.3), State(0.2, 1.1, 2, 0.3)
    assert src.update(s1) == (1.0, -1.0)
    assert src.update(s1) == (1.0, -1.0)  # same SIP again: no new step
    assert src.update(s2) == (2.0, -2.0)
    assert est.calls == [(0.1, 1, 2, 0.3), (0.2, 1.1, 2, 0.3)]
    src.reset()
    assert est.calls == [] and src.update(s1) == (1.0, -1.0)


@pytest.mark.parametrize("kind", ["finite-difference", "kalman", "enn"])
def test_observer_kinds_estimate_wheel_rates_on_a_circle(kind):
    pytest.importorskip("powerbot.observer")
    # axle on a circle of radius 2 m at 0.5 m/s, SIPs at 10 Hz
    src = make_velocity_source(kind, wheel_radius_m=R, half_track_m=B)
    v, w = 0.5, 0.25
    wr_true, wl_true = (v + B * w) / R, (v - B * w) / R
    est = (0.0, 0.0)
    for k in range(600):
        t = 0.1 * k
        th = w * t
        est = src.update(State(t, 2 * math.sin(th), 2 - 2 * math.cos(th), th))
    # noise-free SIPs: every kind is within 1e-4 here; 2 % still fails a 12 % scale error
    tol = 0.02
    assert est[0] == pytest.approx(wr_true, rel=tol)
    assert est[1] == pytest.approx(wl_true, rel=tol)
