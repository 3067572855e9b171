"""control.tuning: seed 001's RMSE gain sweep (model.md §4.5, §7.4 item 22, §7.5).

Small grids only; the full 273-run sweep is ``benchmarks/kanayama_sweep.py``.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from powerbot.control.kanayama import KanayamaGains, rmse
from powerbot.experiments.errors import ExperimentError
from powerbot.experiments.tuning import (
    GridPoint,
    TrialSetup,
    TuningError,
    calibrate_actuator_lag,
    lateral_spectral_radius,
    run_seed001_sweep,
    run_setting,
    seed001_grid,
    simulate_trial,
    sweep,
)

SEED = GridPoint(0.06, 0.003, 0.27)
QUIET = TrialSetup(placement_sigma_m=0.0, placement_sigma_rad=0.0, wheel_gain_sigma=0.0,
                   wheel_noise_sigma=0.0)


def test_seed_robot_and_experiment():
    s = TrialSetup()
    assert s.pulse_m == pytest.approx(0.003927, abs=1e-6)      # 0.3927 cm per pulse
    assert s.speed_m_s == pytest.approx(0.31416, abs=1e-5)     # 80 pulses/s = 31.415 cm/s
    assert s.duration_s == pytest.approx(15.92, abs=0.01)      # 500 cm
    assert SEED.gains == KanayamaGains(0.27, 30.0, 6.0)        # model.md §4.2
    th, ky, kx = seed001_grid()
    assert len(th) * len(ky) * 3 + len(kx) * 3 == 273
    assert (th[0], th[-1], ky[0], ky[-1], kx[0], kx[-1]) == (0.01, 0.1, 0.001, 0.008, 0.25, 0.35)


def test_item22_rmse_definition_and_setting_rmse_uses_it():
    assert rmse([[1.0, -1.0], [2.0, 2.0]]) == pytest.approx(1.5811, abs=1e-4)
    res = run_setting(SEED, runs=2, seed=5)
    trials = [simulate_trial(SEED.gains, TrialSetup(), 5 + i) for i in range(2)]
    per_run = [float(np.mean(tr.e_wheel.ravel() ** 2)) for tr in trials]
    assert res.wheel == pytest.approx(math.sqrt(sum(per_run) / 2), rel=1e-12)
    per_run_w = [float(np.mean(tr.e_omega ** 2)) for tr in trials]
    assert res.omega == pytest.approx(math.sqrt(sum(per_run_w) / 2), rel=1e-12)
    assert res.wheel_r == pytest.approx(rmse([tr.e_wheel[:, 0] for tr in trials]))


def test_trial_is_quantised_and_reaches_80_pulses_per_second():
    tr = simulate_trial(SEED.gains, QUIET, seed=0)
    assert np.array_equal(tr.counts, np.round(tr.counts))
    assert np.array_equal(tr.pulses_s, np.round(tr.pulses_s))   # 1 s window: whole pulses/s
    assert np.array_equal(tr.e_wheel, 80.0 - tr.pulses_s)
    late = tr.pulses_s[tr.t_window > 8.0]
    assert np.all(np.abs(late - 80.0) <= 1.0)                  # quantisation only
    assert tr.pulses_s[0, 0] < 75.0                             # started from rest, lagging
    assert np.array_equal(tr.e_omega, tr.w)                     # w_r = 0 on the line


def test_determinism_and_common_random_numbers():
    a = simulate_trial(SEED.gains, seed=3)
    b = simulate_trial(SEED.gains, seed=3)
    c = simulate_trial(SEED.gains, seed=4)
    assert np.array_equal(a.pose, b.pose) and np.array_equal(a.pulses_s, b.pulses_s)
    assert not np.array_equal(a.pose, c.pose)
    other = simulate_trial(GridPoint(0.1, 0.001, 0.3).gains, seed=3)
    assert np.array_equal(other.pose[0], a.pose[0])             # same placement, any gains
    assert not np.array_equal(other.pose[-1], a.pose[-1])
    s1 = sweep([SEED, GridPoint(0.08, 0.002, 0.27)], runs=2, seed=7)
    s2 = sweep([SEED, GridPoint(0.08, 0.002, 0.27)], runs=2, seed=7)
    assert s1 == s2


def test_bad_gains_rank_worse():
    bad_wedge = GridPoint(0.01, 0.008, 0.27)   # under-damped: the lag makes it oscillate
    beyond = GridPoint(0.10, 0.02, 0.27)       # past the seed's "violent" edge
    res = sweep([bad_wedge, SEED, beyond], runs=3, seed=0)
    best = res.argmin("wheel")
    assert best.point == SEED and best.stable
    assert res.lookup(bad_wedge).wheel > 2 * best.wheel and not res.lookup(bad_wedge).stable
    assert res.lookup(beyond).wheel > 1.5 * best.wheel and not res.lookup(beyond).stable
    assert next(r.point for r in res.ranked("omega")) == SEED


def test_linearised_loop_matches_continuous_poles_and_lag_calibration():
    fine = TrialSetup(control_period_s=0.001, physics_dt_s=0.001, actuator_lag_s=0.0)
    rho = lateral_spectral_radius(SEED.gains, fine)
    assert rho == pytest.approx(math.exp(-0.9425 * 0.001), abs=2e-6)   # model.md §4.3
    tau = calibrate_actuator_lag()
    assert tau == pytest.approx(0.256, abs=0.002)
    at = TrialSetup(actuator_lag_s=tau)
    assert lateral_spectral_radius(GridPoint(0.10, 0.009, 0.27).gains, at) == pytest.approx(
        1.0, abs=1e-6)
    assert lateral_spectral_radius(SEED.gains) < 0.97
    assert lateral_spectral_radius(GridPoint(0.01, 0.008, 0.27).gains) > 1.0


def test_small_two_stage_sweep():
    r = run_seed001_sweep(thetas=(0.04, 0.08), kys=(0.001, 0.006), kxs=(0.25, 0.3), runs=2,
                          n_candidates=2)
    assert r.total_runs == 2 * 4 + 2 * 2
    assert r.chosen in r.candidates and len(r.candidates) == 2
    assert r.chosen.wheel == min(c.wheel for c in r.candidates)
    assert {p.point.k_theta_per_cm for p in r.kx_line.results} == {r.chosen.point.k_theta_per_cm}
    assert r.kx_chosen in r.kx_line.results
    assert r.surface_min.wheel == min(x.wheel for x in r.surface.results)
    text = r.surface.surface(r.thetas, r.kys)
    assert f"**{r.surface_min.wheel:.3f}" in text
    assert r.kx_line.table().count("\n") == 1 + 2


def test_from_s_drops_the_start():
    whole = run_setting(SEED, QUIET, runs=1)
    late = run_setting(SEED, QUIET, runs=1, from_s=8.0)
    assert late.wheel < 0.5 * whole.wheel          # the start from rest dominates


def test_errors_name_what_was_expected():
    with pytest.raises(TuningError, match=r"actuator_lag_s.*>= 0"):
        TrialSetup(actuator_lag_s=-1.0)
    with pytest.raises(TuningError, match="multiple of physics_dt_s"):
        TrialSetup(control_period_s=0.015)
    with pytest.raises(TuningError, match="runs >= 1"):
        run_setting(SEED, runs=0)
    with pytest.raises(TuningError, match="from_s"):
        run_setting(SEED, runs=1, from_s=20.0)
    with pytest.raises(TuningError, match="metric"):
        run_setting(SEED, runs=1).metric("speed")
    assert issubclass(TuningError, ExperimentError)
