"""Physics figures: cost of one RK4 step (floats vs NumPy), plant real-time factor, step study.

Prints ``name: value unit`` lines:

* ``rk4_step_floats`` / ``rk4_step_numpy``: µs per RK4 step of the 7-state model
  (``sim.model.DynamicModel.rk4_step`` vs the same equations written with NumPy arrays);
* ``plant_realtime_factor``: simulated seconds per wall second of ``sim.plant.Plant`` alone
  (wheel control + physics + sensing, default configuration), and with a 1 ms physics step;
* the step-size study behind ``PlantConfig.physics_dt_s``: the largest RK4 step whose axle
  position stays within 1e-6 m of a 1 ms step over a 60 s run, (a) replaying the same
  piecewise-constant torque schedule (10 ms hold) open loop, and (b) closed loop with the same
  10 ms wheel-controller period. Larger steps than the control period are not possible (the
  torque changes every period), so the candidates are divisors of 10 ms.

Run: ``.venv/bin/python -m benchmarks physics``.
"""

from __future__ import annotations

import math
import time

import numpy as np

from powerbot.model.robot import DynamicModel, PhysicalParams
from powerbot.sim.plant import Plant, PlantConfig

CRITERION_M = 1e-6
DURATION_S = 60.0
PERIOD_S = 0.01
CANDIDATES_S = (0.002, 0.0025, 0.005, 0.01)


class _NumpyModel:
    """The same reduced dynamics as DynamicModel, written with NumPy (for comparison only)."""

    def __init__(self, m: DynamicModel) -> None:
        self.m = m
        self.hinv = np.linalg.inv(m.inertia_matrix())

    def deriv(self, x: np.ndarray, tau: np.ndarray) -> np.ndarray:
        m = self.m
        eta = x[5:7]
        v = m.r * (eta[0] + eta[1]) / 2
        w = m.c * (eta[0] - eta[1])
        c, s = np.cos(x[2]), np.sin(x[2])
        ceta = m.coriolis_k * w * np.array([eta[1], -eta[0]])
        acc = self.hinv @ (tau - ceta - m.viscous * eta)
        return np.array([v * c - m.d * w * s, v * s + m.d * w * c, w, eta[0], eta[1],
                         acc[0], acc[1]])

    def rk4(self, x: np.ndarray, tau: np.ndarray, h: float) -> np.ndarray:
        k1 = self.deriv(x, tau)
        k2 = self.deriv(x + 0.5 * h * k1, tau)
        k3 = self.deriv(x + 0.5 * h * k2, tau)
        k4 = self.deriv(x + h * k3, tau)
        return x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)


def _per_call_us(fn, n: int) -> float:
    best = math.inf
    for _ in range(3):
        t0 = time.perf_counter()
        fn(n)
        best = min(best, (time.perf_counter() - t0) / n * 1e6)
    return best


def _bench_step() -> tuple[float, float, float]:
    m = DynamicModel()
    nm = _NumpyModel(m)
    tau = (1.0, -0.5)

    def floats(n: int) -> None:
        s = (0.0, 0.0, 0.3, 0.0, 0.0, 2.0, 1.0)
        step = m.rk4_step
        for _ in range(n):
            s = step(s, tau, 0.001)

    def numpy(n: int) -> None:
        x = np.array([0.0, 0.0, 0.3, 0.0, 0.0, 2.0, 1.0])
        t = np.array(tau)
        for _ in range(n):
            x = nm.rk4(x, t, 0.001)

    def deriv(n: int) -> None:
        s = (0.0, 0.0, 0.3, 0.0, 0.0, 2.0, 1.0)
        d = m.derivative
        for _ in range(n):
            d(s, tau)

    # agreement check, so the comparison is between equal computations
    s = (0.0, 0.0, 0.3, 0.0, 0.0, 2.0, 1.0)
    x = np.array(s)
    for _ in range(100):
        s = m.rk4_step(s, tau, 0.001)
        x = nm.rk4(x, np.array(tau), 0.001)
    assert np.allclose(s, x, rtol=1e-12, atol=1e-12)
    return _per_call_us(floats, 20000), _per_call_us(numpy, 2000), _per_call_us(deriv, 20000)


def _schedule(p: Plant, t: float) -> None:
    if t < 10:
        p.set_velocity(1.0, 0.3)
    elif t < 20:
        p.set_velocity(0.5, -0.8)
    elif t < 30:
        p.set_wheel_velocities(0.2, 0.9)
    elif t < 40:
        p.set_velocity(0.0, 1.5)
    elif t < 50:
        p.set_velocity(1.5, 0.1)
    else:
        p.set_velocity(0.3, -0.5)


def _closed_loop(dt: float) -> tuple[list[tuple[float, float]], list[tuple[float, float]]]:
    p = Plant(config=PlantConfig(control_period_s=PERIOD_S, physics_dt_s=dt))
    poses, taus = [], []
    for k in range(round(DURATION_S / PERIOD_S)):
        if k % 10 == 0:
            _schedule(p, k * PERIOD_S)
        p.advance(PERIOD_S)
        tr = p.truth()
        taus.append((tr.tau_r_nm, tr.tau_l_nm))
        poses.append((tr.x_a_m, tr.y_a_m))
    return poses, taus


def _open_loop(taus: list[tuple[float, float]], dt: float) -> list[tuple[float, float]]:
    m = DynamicModel(PhysicalParams())
    s = m.state_from_axle(0.0, 0.0, 0.0)
    n = round(PERIOD_S / dt)
    out = []
    for tau in taus:
        for _ in range(n):
            s = m.rk4_step(s, tau, dt)
        xa, ya, _ = m.axle_from_com(s[0], s[1], s[2])
        out.append((xa, ya))
    return out


def _max_err(a: list[tuple[float, float]], b: list[tuple[float, float]]) -> float:
    return max(math.hypot(p[0] - q[0], p[1] - q[1]) for p, q in zip(a, b, strict=True))


def _realtime_factor(config: PlantConfig, seconds: float = 60.0) -> float:
    best = 0.0
    for _ in range(3):
        p = Plant(config=config)
        t0 = time.perf_counter()
        for k in range(int(seconds)):
            p.set_velocity(0.8, 0.3 if k % 4 < 2 else -0.3)
            p.advance(1.0)
        best = max(best, seconds / (time.perf_counter() - t0))
    return best


def main() -> None:
    us_f, us_np, us_d = _bench_step()
    print(f"rk4_step_floats: {us_f:.2f} us")
    print(f"rk4_step_numpy: {us_np:.2f} us")
    print(f"derivative_floats: {us_d:.2f} us")
    print(f"floats_speedup_over_numpy: {us_np / us_f:.1f} x")
    default = PlantConfig()
    rtf = _realtime_factor(default)
    print(f"plant_realtime_factor: {rtf:.0f} x (physics_dt_s={default.physics_dt_s}, "
          f"control_period_s={default.control_period_s})")
    print(f"plant_wall_per_60s: {60.0 / rtf * 1e3:.1f} ms")
    rtf1 = _realtime_factor(PlantConfig(physics_dt_s=0.001))
    print(f"plant_realtime_factor_1ms: {rtf1:.0f} x (physics_dt_s=0.001)")

    ref_poses, ref_taus = _closed_loop(0.001)
    ref_open = _open_loop(ref_taus, 0.001)
    assert _max_err(ref_open, ref_poses) < 1e-9   # the replay reproduces the closed-loop run
    best_open = best_closed = 0.001
    for dt in CANDIDATES_S:
        e_open = _max_err(_open_loop(ref_taus, dt), ref_open)
        e_closed = _max_err(_closed_loop(dt)[0], ref_poses)
        print(f"step_study_open_loop_dt_{dt * 1e3:g}ms: {e_open:.2e} m")
        print(f"step_study_closed_loop_dt_{dt * 1e3:g}ms: {e_closed:.2e} m")
        if e_open < CRITERION_M:
            best_open = max(best_open, dt)
        if e_closed < CRITERION_M:
            best_closed = max(best_closed, dt)
    chosen = min(best_open, best_closed)
    print(f"step_study_largest_dt_meeting_1e-6m: {chosen * 1e3:g} ms (over {DURATION_S:g} s, "
          f"max axle position difference vs 1 ms)")
    print(f"plant_default_physics_dt: {default.physics_dt_s * 1e3:g} ms "
          f"({'matches' if abs(chosen - default.physics_dt_s) < 1e-12 else 'DIFFERS FROM'} "
          "the study)")


if __name__ == "__main__":
    main()
