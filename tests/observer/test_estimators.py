"""Estimators on synthetic pose streams: model.md §7.3 open-loop criteria and stream handling.

Tracks come from exact unicycle kinematics (conftest.py), r = 0.135 m, b = 0.313 m.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from powerbot.observer import (
    EnnObserver,
    FiniteDifferenceEstimator,
    KalmanEstimator,
    WheelRates,
    make_estimator,
)
from powerbot.observer.errors import ObserverConfigError, ObserverInputError, WeightsFileError

KINDS = ("enn", "kalman", "finite-difference")


def _est(kit, kind: str, **kw):
    return make_estimator(kind, wheel_radius_m=kit.R, half_track_m=kit.B, **kw)


def _err(kit, track, wr, wl, mask) -> np.ndarray:
    return np.maximum(np.abs(wr - track.w_r), np.abs(wl - track.w_l))[mask]


# ---------------------------------------------------------------- §7.3 numbers
@pytest.mark.parametrize("rate_hz", [100.0, 10.0])
def test_enn_converges_on_the_line_over_ten_initialisations(kit, rate_hz) -> None:
    """§7.3 item 13 (open loop): max |w_hat - w| < 0.05 rad/s for t >= 4 s, noise-free."""
    track = kit.line(kit.times(10.0, rate_hz), speed=0.3)
    for seed in range(10):
        wr, wl = kit.run(_est(kit, "enn", seed=seed), track)
        err = _err(kit, track, wr, wl, track.t >= 4.0)
        assert err.max() < 0.05, (seed, err.max())
        # relative error < 1 % for t >= 5 s
        assert (_err(kit, track, wr, wl, track.t >= 5.0) / 2.222).max() < 0.01


def test_enn_estimate_starts_at_zero_and_leaves_it(kit) -> None:
    track = kit.line(kit.times(4.0, 100.0))
    wr, _ = kit.run(_est(kit, "enn"), track)
    assert wr[0] == 0.0 and wr[1] == 0.0  # no estimate before two poses, W_o = 0 after
    assert abs(wr[-1] - 2.2222) < 0.05


@pytest.mark.parametrize("rate_hz", [100.0, 10.0])
def test_enn_circle_error_below_0p01_after_2s(kit, rate_hz) -> None:
    """§7.3 item 15 (open loop): circle R 31 m at 1 m/s."""
    track = kit.circle(kit.times(10.0, rate_hz))
    for seed in range(3):
        wr, wl = kit.run(_est(kit, "enn", seed=seed), track)
        err = _err(kit, track, wr, wl, track.t >= 2.0)
        assert err.max() < 0.01, (seed, err.max())


@pytest.mark.parametrize("shape", ["line", "circle"])
def test_enn_noise_rms_below_ten_percent(kit, shape) -> None:
    """§7.3 item 16 (open loop): sigma 0.1 mm / 0.1 mrad at 100 Hz, RMS over t > 15 s."""
    make = kit.line if shape == "line" else kit.circle
    track = make(kit.times(25.0, 100.0))
    noisy = track.noisy(1e-4, 1e-4, seed=4)
    wr, wl = kit.run(_est(kit, "enn"), noisy)
    m = track.t > 15.0
    for est, true in ((wr, track.w_r), (wl, track.w_l)):
        rms = math.sqrt(np.mean((est[m] - true[m]) ** 2))
        assert rms < 0.10 * np.mean(np.abs(true[m])), (rms, np.mean(np.abs(true[m])))


def test_alpha_schedule_filters_noise_better_than_constant_alpha(kit) -> None:
    """The configurable schedule (alpha 0.8 -> 0.1 after 5 s) is what §7.5 asks for."""
    from powerbot.observer import LearningSchedule

    track = kit.line(kit.times(25.0, 100.0))
    noisy = track.noisy(1e-3, 1e-3, seed=2)
    m = track.t > 15.0
    rms = {}
    for name, sched in (
        ("constant", None),
        ("decay", LearningSchedule(kind="step", alpha_floor=0.1, start_step=500, decay_steps=100)),
    ):
        wr, _ = kit.run(_est(kit, "enn", schedule=sched), noisy)
        rms[name] = math.sqrt(np.mean((wr[m] - track.w_r[m]) ** 2))
    assert rms["decay"] < 0.6 * rms["constant"], rms


@pytest.mark.parametrize("kind", ["kalman", "finite-difference"])
@pytest.mark.parametrize("shape", ["line", "circle"])
def test_baselines_are_exact_on_constant_twist_tracks(kit, kind, shape) -> None:
    make = kit.line if shape == "line" else kit.circle
    track = make(kit.times(10.0, 100.0))
    wr, wl = kit.run(_est(kit, kind), track)
    assert _err(kit, track, wr, wl, track.t >= 2.0).max() < 1e-6


@pytest.mark.parametrize(("rate_hz", "tol"), [(100.0, 0.02), (10.0, 0.06)])
@pytest.mark.parametrize("kind", KINDS)
def test_figure_eight_is_followed(kit, kind, rate_hz, tol) -> None:
    track = kit.figure_eight(kit.times(45.0, rate_hz))
    wr, wl = kit.run(_est(kit, kind), track)
    # wheel rates swing by about +-1 rad/s around 2 rad/s; the finite difference lags dt/2
    assert _err(kit, track, wr, wl, track.t >= 5.0).max() < tol


# -------------------------------------------------------------- stream handling
@pytest.mark.parametrize("kind", KINDS)
def test_irregular_sampling_uses_actual_dt(kit, kind) -> None:
    rng = np.random.default_rng(8)
    t = np.cumsum(rng.uniform(0.005, 0.015, 1000))  # 100 Hz +-50 % jitter
    track = kit.circle(t)
    wr, wl = kit.run(_est(kit, kind), track)
    assert _err(kit, track, wr, wl, t >= 4.0).max() < 0.01


@pytest.mark.parametrize("kind", KINDS)
def test_missed_sips_double_the_step_without_a_glitch(kit, kind) -> None:
    t = kit.times(12.0, 10.0)  # 100 ms SIPs
    keep = np.ones(len(t), bool)
    keep[[40, 55, 56, 90]] = False  # one, two consecutive and one more missed
    track = kit.circle(t[keep])
    wr, wl = kit.run(_est(kit, kind), track)
    assert _err(kit, track, wr, wl, track.t >= 3.0).max() < 0.01


@pytest.mark.parametrize("kind", KINDS)
def test_duplicate_timestamp_returns_the_last_estimate_and_does_not_train(kit, kind) -> None:
    track = kit.line(kit.times(3.0, 100.0))
    est = _est(kit, kind)
    twin = _est(kit, kind)
    for i in range(len(track.t)):
        args = (float(track.t[i]), float(track.x[i]), float(track.y[i]), float(track.th[i]))
        a = est.update(*args)
        b = twin.update(*args)
        if i % 7 == 3:
            # the same time again with a (bogus) different pose: ignored
            c = est.update(args[0], args[1] + 0.05, args[2], args[3] + 0.1)
            assert c == a
        assert a == b
    assert est.skipped_duplicates == len([i for i in range(len(track.t)) if i % 7 == 3])


@pytest.mark.parametrize("kind", KINDS)
def test_heading_wrap_wrapped_and_unwrapped_streams_agree(kit, kind) -> None:
    # 30 s on a tight circle: the heading passes +-pi several times
    track = kit.circle(kit.times(30.0, 100.0), radius=2.0, speed=0.8)
    assert track.th.max() - track.th.min() > 3 * math.pi
    wrapped = kit.Track(
        track.t, track.x, track.y, (track.th + math.pi) % (2 * math.pi) - math.pi,
        track.v, track.w,
    )
    shifted = kit.Track(track.t, track.x, track.y, track.th + 6 * math.pi, track.v, track.w)
    r1 = kit.run(_est(kit, kind), track)
    r2 = kit.run(_est(kit, kind), wrapped)
    r3 = kit.run(_est(kit, kind), shifted)
    # identical up to float rounding of the wrap; no spike where the heading jumps by 2 pi
    for other in (r2, r3):
        assert np.max(np.abs(r1[0] - other[0])) < 1e-6
        assert np.max(np.abs(r1[1] - other[1])) < 1e-6
    assert _err(kit, track, *r1, track.t >= 4.0).max() < 0.01


@pytest.mark.parametrize("kind", KINDS)
def test_gap_longer_than_max_dt_restarts_the_chain(kit, kind) -> None:
    t = np.r_[kit.times(3.0, 100.0), 10.0 + kit.times(5.0, 100.0)]
    track = kit.circle(t)
    est = _est(kit, kind, max_dt_s=0.5)
    wr, wl = kit.run(est, track)
    assert est.gaps == 1
    # the 7 s jump is not read as a velocity
    assert np.all(np.abs(wr[t >= 10.0]) < 10.0)
    assert _err(kit, track, wr, wl, t >= 13.0).max() < 0.01


@pytest.mark.parametrize("kind", KINDS)
def test_bad_measurements_raise(kit, kind) -> None:
    est = _est(kit, kind)
    est.update(1.0, 0.0, 0.0, 0.0)
    with pytest.raises(ObserverInputError, match="non-decreasing time"):
        est.update(0.5, 0.0, 0.0, 0.0)
    with pytest.raises(ObserverInputError, match="finite"):
        est.update(2.0, float("nan"), 0.0, 0.0)


@pytest.mark.parametrize("kind", KINDS)
def test_pose_of_a_point_ahead_of_the_axle(kit, kind) -> None:
    """A pose sensor at G (d = 0.0717 m ahead of the axle): same wheel rates."""
    d = 0.0717
    track = kit.circle(kit.times(10.0, 100.0), radius=3.0, speed=0.5)
    at_g = kit.Track(
        track.t, track.x + d * np.cos(track.th), track.y + d * np.sin(track.th),
        track.th, track.v, track.w,
    )
    wr, wl = kit.run(_est(kit, kind, point_offset_m=d), at_g)
    assert _err(kit, track, wr, wl, track.t >= 3.0).max() < 0.01
    if kind == "kalman":
        # the EKF's measurement model needs the offset: without it the filter sees a
        # lateral motion its unicycle cannot make and its estimate is off
        wr0, wl0 = kit.run(_est(kit, kind), at_g)
        assert _err(kit, track, wr0, wl0, track.t >= 3.0).max() > 10 * _err(
            kit, track, wr, wl, track.t >= 3.0).max()


@pytest.mark.parametrize("kind", KINDS)
def test_reset_forgets_the_stream(kit, kind) -> None:
    track = kit.line(kit.times(3.0, 100.0))
    est = _est(kit, kind)
    kit.run(est, track)
    est.reset()
    assert est.last == WheelRates(0.0, 0.0)
    assert est.update(100.0, 5.0, 5.0, 1.0) == WheelRates(0.0, 0.0)


def test_derived_outputs(kit) -> None:
    track = kit.circle(kit.times(5.0, 100.0), radius=3.0, speed=0.5)
    est = _est(kit, "finite-difference")
    kit.run(est, track)
    v, w = est.body_rates()
    assert v == pytest.approx(0.5, abs=1e-9) and w == pytest.approx(0.5 / 3.0, abs=1e-9)
    ell = 0.43
    vx, vy = est.lookahead_velocity(ell)
    th = track.th[-1]
    assert vx == pytest.approx(0.5 * math.cos(th) - ell * w * math.sin(th), abs=1e-9)
    assert vy == pytest.approx(0.5 * math.sin(th) + ell * w * math.cos(th), abs=1e-9)


# ------------------------------------------------------------------ ENN specifics
def test_enn_seed_determinism(kit) -> None:
    track = kit.figure_eight(kit.times(5.0, 100.0)).noisy(1e-4, 1e-4)
    a = kit.run(_est(kit, "enn", seed=3), track)
    b = kit.run(_est(kit, "enn", seed=3), track)
    c = kit.run(_est(kit, "enn", seed=4), track)
    np.testing.assert_array_equal(a[0], b[0])
    assert not np.array_equal(a[0], c[0])


def test_enn_save_load_round_trip_and_warm_start(kit, tmp_path) -> None:
    track = kit.circle(kit.times(12.0, 100.0)).noisy(1e-4, 1e-4)
    n = 600
    est = _est(kit, "enn", bptt_depth=2)
    head = kit.Track(*(a[:n] for a in (track.t, track.x, track.y, track.th, track.v, track.w)))
    tail = kit.Track(*(a[n:] for a in (track.t, track.x, track.y, track.th, track.v, track.w)))
    kit.run(est, head)
    path = tmp_path / "enn.npz"
    est.save_weights(path)
    warm = _est(kit, "enn", bptt_depth=2, weights_path=path)
    # identical outputs from a fresh stream (both reset), with training continuing
    est.reset()
    a = kit.run(est, tail)
    b = kit.run(warm, tail)
    np.testing.assert_array_equal(a[0], b[0])
    np.testing.assert_array_equal(a[1], b[1])
    # a network trained on clean data and frozen is right from its first estimate
    clean = _est(kit, "enn", bptt_depth=2)
    kit.run(clean, kit.circle(kit.times(6.0, 100.0)))
    clean.save_weights(path)
    frozen = _est(kit, "enn", bptt_depth=2, weights_path=path, train=False)
    short = kit.circle(kit.times(1.0, 100.0))
    wr, wl = kit.run(frozen, short)
    err = _err(kit, short, wr, wl, short.t > 0.0)
    assert err[0] < 0.2  # first estimate within 1.5 % (the context starts at c_0)
    assert err[4:].max() < 1e-3


def test_enn_rejects_mismatched_weights(kit, tmp_path) -> None:
    path = tmp_path / "w.npz"
    _est(kit, "enn", n_hidden=5).save_weights(path)
    with pytest.raises(WeightsFileError, match="n_hidden: expected 7"):
        _est(kit, "enn", n_hidden=7, weights_path=path)
    # a network trained for another wheel radius has another output scale
    with pytest.raises(WeightsFileError, match="output_scale"):
        EnnObserver(0.27, kit.B, weights_path=path)


def test_kalman_noise_tuning_trades_lag_for_noise(kit) -> None:
    track = kit.line(kit.times(20.0, 100.0))
    noisy = track.noisy(1e-3, 1e-3, seed=5)
    m = track.t > 10.0
    rms = []
    for q in (100.0, 1.0, 0.01):
        wr, _ = kit.run(KalmanEstimator(kit.R, kit.B, accel_psd=q, yaw_accel_psd=q), noisy)
        rms.append(math.sqrt(np.mean((wr[m] - track.w_r[m]) ** 2)))
    assert rms[0] > rms[1] > rms[2]


def test_make_estimator_kinds_and_errors(kit) -> None:
    assert isinstance(_est(kit, "enn"), EnnObserver)
    assert isinstance(_est(kit, "kalman"), KalmanEstimator)
    assert isinstance(_est(kit, "finite-difference"), FiniteDifferenceEstimator)
    with pytest.raises(ObserverConfigError, match=r"kind: expected one of "
                       r"\['enn', 'enn-sg', 'finite-difference', 'kalman'\], found 'sip'"):
        _est(kit, "sip")
    with pytest.raises(ObserverConfigError, match="bogus"):
        _est(kit, "kalman", bogus=1)
    with pytest.raises(ObserverConfigError, match="wheel_radius_m"):
        make_estimator("enn", wheel_radius_m=0.0, half_track_m=0.3)


def test_kalman_gain_inverse_is_the_inverse():
    from powerbot.observer.baselines import _inv3

    rng = np.random.default_rng(2)
    a = rng.normal(size=(3, 3))
    s = a @ a.T + 1e-6 * np.eye(3)          # an innovation covariance: SPD
    np.testing.assert_allclose(_inv3(s.tolist()) @ s, np.eye(3), atol=1e-9)
