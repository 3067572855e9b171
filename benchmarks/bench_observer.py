"""Cost of one observer step (forward + training update) per estimator.

Prints ``name: value unit`` lines: microseconds per ``update()`` call on a 100 Hz circle
stream (``enn-sg_10hz``: a 10 Hz one, where ``enn-sg`` hears its Kalman filter), the bare
network step, and the share of the 10 ms (paper mode) and 100 ms (ARCOS SIP) control periods
that one step takes.
"""

from __future__ import annotations

import math
import time
from typing import Any

import numpy as np

from powerbot.observer import ElmanConfig, ElmanNetwork, make_estimator

R, B = 0.135, 0.313


def _stream(n: int, dt: float = 0.01) -> list[tuple[float, float, float, float]]:
    out = []
    for k in range(n):
        t = dt * k
        a = t / 31.0 + 1.4
        out.append((t, 31.0 * math.cos(a), 31.0 * math.sin(a), a + math.pi / 2))
    return out


def _time_updates(est, stream, repeats: int = 3) -> float:
    best = math.inf
    for _ in range(repeats):
        est.reset()
        t0 = time.perf_counter()
        for p in stream:
            est.update(*p)
        best = min(best, (time.perf_counter() - t0) / len(stream))
    return best * 1e6


def main() -> None:
    n = 20000
    stream = _stream(n)
    slow = _stream(n // 4, 0.1)        # the wire's 10 Hz SIPs
    for label, kind, opts in (
        ("enn", "enn", {}),
        ("enn-sg", "enn-sg", {}),
        ("enn-sg_10hz", "enn-sg", {"stream": slow}),
        ("enn-bptt3", "enn", {"bptt_depth": 3}),
        ("enn-h10", "enn", {"n_hidden": 10}),
        ("kalman", "kalman", {}),
        ("finite-difference", "finite-difference", {}),
    ):
        kw: dict[str, Any] = dict(opts)
        st = kw.pop("stream", stream)
        est = make_estimator(kind, wheel_radius_m=R, half_track_m=B, **kw)
        us = _time_updates(est, st)
        print(f"observer_step_{label}: {us:.1f} us")
        print(f"observer_step_{label}_share_of_10ms: {us / 1e4 * 100:.2f} %")
        print(f"observer_step_{label}_share_of_100ms: {us / 1e5 * 100:.3f} %")
    net = ElmanNetwork(ElmanConfig())
    s = np.array([0.3, 0.01])
    tgt = np.array([2.2, 2.2])
    best = math.inf
    for _ in range(3):
        t0 = time.perf_counter()
        for _ in range(n):
            net.forward(s)
            net.train(tgt)
        best = min(best, (time.perf_counter() - t0) / n)
    print(f"elman_forward_train_n5: {best * 1e6:.1f} us")


if __name__ == "__main__":
    main()
