"""Synthetic pose streams from exact unicycle kinematics, for the observer tests.

A track is an axle path p(t) with its first two derivatives in closed form; heading =
direction of travel, v = |p'|, omega = (p' x p'') / |p'|^2 — exact, no integration error.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import pytest

R_WHEEL = 0.135
B_HALF = 0.313


@dataclass(frozen=True)
class Track:
    t: np.ndarray
    x: np.ndarray
    y: np.ndarray
    th: np.ndarray  # unwrapped
    v: np.ndarray
    w: np.ndarray

    @property
    def w_r(self) -> np.ndarray:
        return (self.v + B_HALF * self.w) / R_WHEEL

    @property
    def w_l(self) -> np.ndarray:
        return (self.v - B_HALF * self.w) / R_WHEEL

    def noisy(self, sigma_m: float, sigma_rad: float, seed: int = 1) -> Track:
        rng = np.random.default_rng(seed)
        n = len(self.t)
        return Track(
            self.t,
            self.x + rng.normal(0, sigma_m, n),
            self.y + rng.normal(0, sigma_m, n),
            self.th + rng.normal(0, sigma_rad, n),
            self.v,
            self.w,
        )


def _from_path(t: np.ndarray, p: Callable, dp: Callable, ddp: Callable) -> Track:
    x, y = p(t)
    vx, vy = dp(t)
    ax, ay = ddp(t)
    sp2 = vx * vx + vy * vy
    th = np.unwrap(np.arctan2(vy, vx))
    return Track(t, x, y, th, np.sqrt(sp2), (vx * ay - vy * ax) / sp2)


def line(t: np.ndarray, speed: float = 0.3, heading: float = math.pi / 4) -> Track:
    c, s = math.cos(heading), math.sin(heading)
    return _from_path(
        t,
        lambda t: (speed * t * c, speed * t * s),
        lambda t: (np.full_like(t, speed * c), np.full_like(t, speed * s)),
        lambda t: (np.zeros_like(t), np.zeros_like(t)),
    )


def circle(t: np.ndarray, radius: float = 31.0, speed: float = 1.0, phase: float = 1.4088) -> Track:
    om = speed / radius
    def a(t):
        return om * t + phase
    return _from_path(
        t,
        lambda t: (radius * np.cos(a(t)), radius * np.sin(a(t))),
        lambda t: (-speed * np.sin(a(t)), speed * np.cos(a(t))),
        lambda t: (-speed * om * np.cos(a(t)), -speed * om * np.sin(a(t))),
    )


def figure_eight(t: np.ndarray, size: float = 2.0, period: float = 40.0) -> Track:
    om = 2 * math.pi / period
    return _from_path(
        t,
        lambda t: (size * np.sin(om * t), 0.5 * size * np.sin(2 * om * t)),
        lambda t: (size * om * np.cos(om * t), size * om * np.cos(2 * om * t)),
        lambda t: (-size * om * om * np.sin(om * t), -2 * size * om * om * np.sin(2 * om * t)),
    )


def times(duration: float, rate_hz: float) -> np.ndarray:
    return np.arange(round(duration * rate_hz) + 1) / rate_hz


def run(est, track: Track) -> tuple[np.ndarray, np.ndarray]:
    """Feed every pose; return the estimated (w_r, w_l) arrays."""
    n = len(track.t)
    wr = np.empty(n)
    wl = np.empty(n)
    for i in range(n):
        e = est.update(float(track.t[i]), float(track.x[i]), float(track.y[i]), float(track.th[i]))
        wr[i] = e.w_r
        wl[i] = e.w_l
    return wr, wl


class _Kit:
    R = R_WHEEL
    B = B_HALF
    Track = Track
    line = staticmethod(line)
    circle = staticmethod(circle)
    figure_eight = staticmethod(figure_eight)
    times = staticmethod(times)
    run = staticmethod(run)


@pytest.fixture
def kit() -> type[_Kit]:
    return _Kit
