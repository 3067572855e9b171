"""model.md §7.5, first target, with the daemon's default velocity source (issue 15).

IO-linearizing controller + the default pose-only observer, every parameter of controller and
observer off by +-10 %, and 1 mm / 1 mrad Gaussian pose noise at 100 Hz (paper mode): RMS
output error < 5 mm for t > 10 s and an observer error < 10 %.

Measured where the controller can see it: the output is the look-ahead point of the
controller's own model (``error_model``), and the observer error is against the wheel rates
that the true body motion has in the observer's model ((v +- b_model w) / r_model): a
pose-only observer cannot know the true radius (model.md §7.3 item 14). Beside them, the
true point's error (about 7 mm: a 10 % error on d and L_r puts the true P that far from the
model's) and the error against the raw true wheel rates (the radius bias included) are
printed. Seed 000's exact ENN is run too: it misses the target (that is what the test
catches), and its figures are printed.
"""

from __future__ import annotations

import numpy as np
import pytest

from powerbot.app.config import Config
from powerbot.control.references import seed000_circle, seed000_circle_compact, seed000_line
from powerbot.experiments.paper import run_paper
from powerbot.model.robot import PhysicalParams
from powerbot.observer import make_estimator

PLANT = PhysicalParams()
REFS = {"line": lambda: seed000_line(0.3, 30.0),
        "circle": lambda: seed000_circle(duration_s=30.0),
        "circle-compact": lambda: seed000_circle_compact(30.0)}


def _run(kind: str, ref: str, factor: float):
    model = PLANT.perturbed(factor, "all")
    est = make_estimator(kind, wheel_radius_m=model.wheel_radius_m,
                         half_track_m=model.half_track_m)
    run = run_paper(REFS[ref](), plant_params=PLANT, model_params=model, velocity_source=est,
                    pose_noise_m=1e-3, pose_noise_rad=1e-3, seed=1)
    t = run.t
    trk = t > 10.0
    e_model = np.hypot(run.error_model[trk, 0], run.error_model[trk, 1])
    e_true = np.hypot(run.error[trk, 0], run.error[trk, 1])
    est_t = t >= 5.0
    consistent = np.stack([(run.v + model.half_track_m * run.w) / model.wheel_radius_m,
                           (run.v - model.half_track_m * run.w) / model.wheel_radius_m], 1)
    d = run.wheel_rates_est[est_t] - consistent[est_t]
    d_raw = run.wheel_rates_est[est_t] - run.wheel_rates[est_t]
    return {
        "rms_model_m": float(np.sqrt(np.mean(e_model ** 2))),
        "rms_true_m": float(np.sqrt(np.mean(e_true ** 2))),
        "obs_err": float(np.sqrt(np.mean(d ** 2)) / np.mean(np.abs(consistent[est_t]))),
        "obs_err_raw": float(np.sqrt(np.mean(d_raw ** 2))
                             / np.mean(np.abs(run.wheel_rates[est_t]))),
    }


def _say(kind, ref, factor, m):
    print(f"§7.5 {kind:7s} {ref:15s} params x{factor}: output RMS {m['rms_model_m'] * 1e3:5.2f} mm"
          f" (true point {m['rms_true_m'] * 1e3:5.2f} mm), observer error {m['obs_err']:.1%}"
          f" (against the raw true rates {m['obs_err_raw']:.1%})")


DEFAULT = Config().run.velocity_source


@pytest.mark.parametrize("factor", [1.1, 0.9])
@pytest.mark.parametrize("ref", list(REFS))
def test_section_7_5_with_the_default_source(ref, factor):
    assert DEFAULT == "enn-sg"
    m = _run(DEFAULT, ref, factor)
    _say(DEFAULT, ref, factor, m)
    assert m["rms_model_m"] < 0.005
    assert m["obs_err"] < 0.10
    # the true point: the model's P is ~7 mm from it, no pose-only controller sees that
    assert 0.004 < m["rms_true_m"] < 0.010


def test_seed_enn_is_still_the_seed_and_misses_the_target():
    est = make_estimator("enn", wheel_radius_m=0.135, half_track_m=0.313)
    c = est.config
    assert (c.learning_rate, c.momentum, c.n_hidden, c.bptt_depth) == (0.8, 0.3, 5, 1)
    m = _run("enn", "line", 1.1)
    _say("enn", "line", 1.1, m)
    assert m["obs_err"] > 0.10       # the seed misses the observer target (49 %)
