"""``enn-sg`` (``observer.enn_smooth.SmoothedEnnObserver``), the daemon's default source
(issue 15): seed 000's network with a smoothed teacher. At 100 Hz it hears a Savitzky-Golay
fit; on a 10 Hz SIP stream, where that window holds too few poses, the Kalman filter's
``(v, w)``; its training step is normalised (NLMS), where the seed's alpha 0.8 overshot its
teacher. The seed's exact observer stays the ``enn`` kind, and ``enn-sg`` can be set back
to it. Over the wire its error against the true wheel rates stays within 1.5x the finite
difference's (the seed's: 3.3x) while it keeps the ENN's tracking advantage.
"""

from __future__ import annotations

import numpy as np
import pytest

from powerbot.observer import make_estimator
from powerbot.observer.enn_smooth import SmoothedEnnObserver
from powerbot.observer.errors import ObserverConfigError


def _est(kit, kind, **kw):
    return make_estimator(kind, wheel_radius_m=kit.R, half_track_m=kit.B, **kw)


def _err(kit, track, wr, wl, t_from=5.0):
    m = track.t >= t_from
    d = np.concatenate([wr[m] - track.w_r[m], wl[m] - track.w_l[m]])
    return float(np.sqrt(np.mean(d * d)))


@pytest.mark.parametrize("rate_hz", [10.0, 100.0])
def test_seed_configuration_is_the_seed_enn_exactly(kit, rate_hz):
    track = kit.figure_eight(kit.times(12.0, rate_hz)).noisy(1e-3, 1e-3)
    seed = kit.run(_est(kit, "enn"), track)
    sg = kit.run(_est(kit, "enn-sg", window_s=0.0, low_rate="seed", normalized=False), track)
    assert np.array_equal(seed[0], sg[0]) and np.array_equal(seed[1], sg[1])


def test_what_the_network_hears_depends_on_the_pose_rate(kit):
    est = _est(kit, "enn-sg")
    kit.run(est, kit.line(kit.times(2.0, 100.0)))
    assert est.last_source == "sg"
    est = _est(kit, "enn-sg")
    kit.run(est, kit.line(kit.times(2.0, 10.0)))
    assert est.last_source == "kalman"
    est = _est(kit, "enn-sg", low_rate="seed")
    kit.run(est, kit.line(kit.times(2.0, 10.0)))
    assert est.last_source == "seed"


def test_bad_low_rate_mode_is_refused(kit):
    with pytest.raises(ObserverConfigError, match="low_rate"):
        SmoothedEnnObserver(kit.R, kit.B, low_rate="median")


def test_normalised_step_moves_the_output_alpha_of_the_way(kit):
    """One training step at the normalised rate moves the output for the same input and
    context by about alpha (0.8) of its error; the seed's step moves it by about 1.8 (it
    overshoots the teacher, so its error alternates from step to step)."""
    moved = {}
    for normalized in (True, False):
        est = _est(kit, "enn-sg", normalized=normalized)
        kit.run(est, kit.line(kit.times(3.0, 10.0)))
        net = est.net
        s = net._S_rows[net._head].copy()
        c = net._C_rows[net._head].copy()
        y0 = net.output.copy()
        target = y0 + np.array([0.05, -0.03])
        k = 1.0 / est._step_gain() if normalized else 1.0
        net.train(y0 + k * (target - y0))
        net._context[...] = c
        y1 = net.forward(s).copy()
        moved[normalized] = float(np.max(np.abs((y1 - y0) / (target - y0))))
    assert moved[True] == pytest.approx(0.8, abs=0.1)
    assert moved[False] > 1.4


def test_noisy_10hz_stream_estimate_within_1_5x_of_the_finite_difference(kit):
    track = kit.figure_eight(kit.times(30.0, 10.0)).noisy(1e-3, 1.5e-3)
    fd = _err(kit, track, *kit.run(_est(kit, "finite-difference"), track))
    sg = _err(kit, track, *kit.run(_est(kit, "enn-sg"), track))
    seed = _err(kit, track, *kit.run(_est(kit, "enn"), track))
    print(f"10 Hz eight, 1 mm noise: finite difference {fd:.3f}, enn-sg {sg:.3f}, "
          f"seed enn {seed:.3f} rad/s RMS")
    assert sg < 1.5 * fd
    assert seed > 2.0 * fd          # what the normalised, Kalman-fed step removes


def _wire(ref_name, kind, **kw):
    from benchmarks.compare_estimators import _wire_references, _wire_run

    ref = dict(_wire_references())[ref_name]
    m = _wire_run(ref, kind, kw, 0.1)
    print(f"wire {ref_name:15s} {kind:18s} estimate {m['est_rms'] / m['w_mean']:6.2%}  "
          f"tracking {m['trk_rms'] * 1e3:5.2f} mm RMS")
    return m


@pytest.mark.parametrize("ref_name", ["eight", "circle R 3.1 m"])
def test_over_the_wire_within_1_5x_of_the_finite_difference_and_tracking_better(ref_name):
    """The issue's criterion on the full ARCOS path (lockstep PowerBot, 100 ms SIPs, quantised
    odometry, benchmarks.compare_estimators): the estimate error against the true wheel rates
    at most 1.5x the finite difference's, and the tracking at least as good as the seed
    ENN's (on the eight, where the ENN's look-ahead matters, better than the difference's)."""
    fd = _wire(ref_name, "finite-difference")
    sg = _wire(ref_name, "enn-sg")
    assert sg["est_rms"] < 1.5 * fd["est_rms"]
    if ref_name == "eight":
        seed = _wire(ref_name, "enn")
        assert seed["est_rms"] > 2.5 * fd["est_rms"]      # the seed's 3.3x
        assert sg["trk_rms"] <= seed["trk_rms"] < fd["trk_rms"]
    else:
        assert sg["trk_rms"] < fd["trk_rms"] + 2e-4


@pytest.mark.parametrize("degree", [1, 2])
def test_fit_by_normal_equations_equals_lstsq(kit, degree):
    """The plain-Python fit is the least-squares polynomial fit ``np.linalg.lstsq`` gives."""
    rng = np.random.default_rng(5)
    est = SmoothedEnnObserver(kit.R, kit.B, degree=degree)
    t = np.sort(rng.uniform(0.0, 0.3, 31)) + 100.0
    xyz = np.stack([3.0 + 0.3 * (t - 100) + rng.normal(0, 1e-3, t.size),
                    -2.0 + 0.1 * (t - 100) ** 2 + rng.normal(0, 1e-3, t.size),
                    1.0 + 0.5 * (t - 100) + rng.normal(0, 1e-3, t.size)], 1)
    est._buf.extend(zip(t, *xyz.T, strict=True))
    v, w = est._fit()
    u = (t - t[-1]) / (t[-1] - t[0])
    vand = np.stack([u ** k for k in range(degree + 1)], 1)
    coef = np.linalg.lstsq(vand, xyz, rcond=None)[0]
    dx, dy, dth = coef[1] / (t[-1] - t[0])
    th = coef[0][2]
    assert v == pytest.approx(dx * np.cos(th) + dy * np.sin(th), rel=1e-9, abs=1e-12)
    assert w == pytest.approx(dth, rel=1e-9, abs=1e-12)


@pytest.mark.parametrize("kw", [{"window_s": 0.0, "low_rate": "seed"}, {"low_rate": "seed"}])
def test_normalised_step_applies_to_the_one_step_difference_too(kit, kw):
    """``normalized`` is not dropped where the network hears the seed's one-step difference
    (no window, or a 10 Hz stream with ``low_rate="seed"``): it used to fall through to the
    seed's own step there, the option silently ignored."""
    track = kit.figure_eight(kit.times(6.0, 10.0)).noisy(1e-3, 1e-3)
    seed = kit.run(_est(kit, "enn-sg", normalized=False, **kw), track)
    nlms = kit.run(_est(kit, "enn-sg", normalized=True, **kw), track)
    assert not np.allclose(seed[0], nlms[0])
    assert _err(kit, track, *nlms, t_from=2.0) < _err(kit, track, *seed, t_from=2.0)
