"""model.md §7.3 items 13-16: the ENN observer driving the linearizing controller.

Paper mode (``control.paper.run_paper``): default parameters (model.md §1.4, preset
``default``), T_s = 10 ms, RK4, the ENN fed the measured axle pose every period and its
estimate replacing eta everywhere in the controller. alpha 0.8, beta 0.3, n_h 5.

Under kinematic parameter errors (item 14) the tracking error is that of the point the
controller tracks, P_model = A + ell_model heading (``PaperRun.error_model``): ell = d + L_r
changes with d, so the true P sits a constant (ell_model - ell_true) along the heading from
it; model.md's [Sim] figures (7.94 / 7.69 s) are those of P_model.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from powerbot.control.references import seed000_circle, seed000_line
from powerbot.experiments.paper import run_paper
from powerbot.model.robot import PhysicalParams
from powerbot.observer import EnnObserver

PLANT = PhysicalParams()


def _enn(model: PhysicalParams, seed: int = 0) -> EnnObserver:
    return EnnObserver(model.wheel_radius_m, model.half_track_m, seed=seed)


def _settle(t: np.ndarray, err: np.ndarray, tol: float = 0.01) -> float:
    n = np.hypot(err[:, 0], err[:, 1])
    above = np.nonzero(n >= tol)[0]
    if above.size == 0:
        return float(t[0])
    if above[-1] == len(t) - 1:
        return math.inf
    return float(t[above[-1] + 1])


def _est_err(run) -> np.ndarray:
    return np.max(np.abs(run.wheel_rates_est - run.wheel_rates), axis=1)


@pytest.mark.slow
def test_item13_line_noise_free_ten_initialisations() -> None:
    ref = seed000_line(0.3, 20.0)
    for seed in range(10):
        run = run_paper(ref, velocity_source=_enn(PLANT, seed))
        err = _est_err(run)
        assert err[run.t >= 4.0].max() < 0.05, seed
        rel = err / np.max(np.abs(run.wheel_rates), axis=1).clip(1e-9)
        assert rel[run.t >= 5.0].max() < 0.01, seed
        assert _settle(run.t, run.error) < 8.5, seed
        assert abs(math.degrees(run.heading[-1]) - 45.0) < 0.05, seed


@pytest.mark.parametrize("factor", [1.1, 0.9])
@pytest.mark.parametrize("shape", ["line", "circle"])
def test_item14_all_parameters_off_by_ten_percent(shape: str, factor: float) -> None:
    ref = seed000_line(0.3, 25.0) if shape == "line" else seed000_circle(duration_s=25.0)
    model = PLANT.perturbed(factor, "all")
    run = run_paper(ref, plant_params=PLANT, model_params=model, velocity_source=_enn(model))
    assert _settle(run.t, run.error_model) < 9.0
    # the estimate is consistent with the controller's model: w_hat / w -> r_true / r_model
    m = run.t >= 15.0
    ratio = run.wheel_rates_est[m] / run.wheel_rates[m]
    assert np.all(np.abs(ratio / (1.0 / factor) - 1.0) < 0.005)
    # with the true velocities instead, the same controller keeps the ~7 cm lag (§7.2 item 12)
    if shape == "line":
        true_run = run_paper(ref, plant_params=PLANT, model_params=model)
        assert _settle(true_run.t, true_run.error_model) == math.inf


def test_item15_circle() -> None:
    run = run_paper(seed000_circle(duration_s=20.0), velocity_source=_enn(PLANT))
    assert _settle(run.t, run.error) < 8.0
    assert _est_err(run)[run.t >= 2.0].max() < 0.01


@pytest.mark.parametrize("shape", ["line", "circle"])
def test_item16_pose_noise(shape: str) -> None:
    ref = seed000_line(0.3, 25.0) if shape == "line" else seed000_circle(duration_s=25.0)
    run = run_paper(ref, velocity_source=_enn(PLANT), pose_noise_m=1e-4, pose_noise_rad=1e-4,
                    seed=7)
    assert _settle(run.t, run.error) < 9.0
    m = run.t > 15.0
    for j in (0, 1):
        e = run.wheel_rates_est[m, j] - run.wheel_rates[m, j]
        rms = math.sqrt(float(np.mean(e * e)))
        assert rms < 0.10 * float(np.mean(np.abs(run.wheel_rates[m, j])))
