"""ElmanNetwork: back-propagation against finite differences, determinism, schedule, files."""

from __future__ import annotations

import json
import sys
import tracemalloc

import numpy as np
import pytest

from powerbot.observer import ElmanConfig, ElmanNetwork, LearningSchedule
from powerbot.observer.errors import ObserverConfigError, WeightsFileError

PARAMS = ("W_s", "W_c", "b_h", "W_o", "b_o")


def _config(**kw) -> ElmanConfig:
    base = {
        "n_inputs": 3, "n_hidden": 4, "n_outputs": 2, "output_scale": (2.0, 0.5),
        "init_std_input": 0.8, "init_std_context": 0.6, "init_std_output": 0.7, "seed": 3,
    }
    base.update(kw)
    return ElmanConfig(**base)


def _loss_truncated(params, inputs, c0, depth, scale, target):
    """Independent replay: the context entering the last `depth` steps is computed with
    the unperturbed weights (held constant), the window with ``params``."""
    base, pert = params
    c = c0.copy()
    n = len(inputs)
    for k, s in enumerate(inputs):
        p = pert if k >= n - depth else base
        c = 1.0 / (1.0 + np.exp(-(p["W_s"] @ s + p["W_c"] @ c + p["b_h"])))
    y = scale * (pert["W_o"] @ c + pert["b_o"])
    e = (target - y) / scale
    return 0.5 * float(e @ e)


@pytest.mark.parametrize("depth,steps", [(1, 1), (1, 6), (2, 6), (4, 6), (8, 5)])
def test_gradient_matches_finite_differences(depth: int, steps: int) -> None:
    cfg = _config(bptt_depth=depth)
    net = ElmanNetwork(cfg)
    rng = np.random.default_rng(11)
    inputs = [rng.normal(0, 1.0, 3) for _ in range(steps)]
    for s in inputs:
        net.forward(s)
    target = np.array([0.7, -0.4])
    loss = net.compute_gradients(target)
    grads = net.gradients()
    base = {k: getattr(net, k).copy() for k in PARAMS}
    c0 = np.full(cfg.n_hidden, cfg.context_init)
    scale = np.array(cfg.output_scale)
    assert loss == pytest.approx(_loss_truncated((base, base), inputs, c0, depth, scale, target))
    h = 1e-6
    worst = 0.0
    for name in PARAMS:
        for idx in np.ndindex(base[name].shape):
            vals = []
            for sign in (+1, -1):
                pert = {k: v.copy() for k, v in base.items()}
                pert[name][idx] += sign * h
                vals.append(_loss_truncated((base, pert), inputs, c0, depth, scale, target))
                # the network's own window replay agrees with the independent one
                getattr(net, name)[idx] += sign * h
                assert net.window_loss(target) == pytest.approx(vals[-1], rel=1e-12, abs=1e-15)
                getattr(net, name)[idx] -= sign * h
            numeric = -(vals[0] - vals[1]) / (2 * h)  # negative gradient
            analytic = grads[name][idx]
            err = abs(numeric - analytic) / max(1.0, abs(numeric))
            worst = max(worst, err)
    assert worst < 1e-7


def test_deeper_bptt_gives_a_different_gradient() -> None:
    """Depth > 1 really propagates through the context (guards against a silent no-op)."""
    rng = np.random.default_rng(5)
    inputs = [rng.normal(0, 1.0, 3) for _ in range(5)]
    g = {}
    for depth in (1, 3):
        net = ElmanNetwork(_config(bptt_depth=depth))
        for s in inputs:
            net.forward(s)
        net.compute_gradients(np.array([1.0, 1.0]))
        g[depth] = net.gradients()
    np.testing.assert_array_equal(g[1]["W_o"], g[3]["W_o"])
    assert np.max(np.abs(g[1]["W_s"] - g[3]["W_s"])) > 1e-6


def test_training_reduces_the_error_on_a_fixed_mapping() -> None:
    cfg = ElmanConfig(n_inputs=2, n_hidden=5, n_outputs=2, output_scale=(7.4,), seed=0)
    net = ElmanNetwork(cfg)
    rng = np.random.default_rng(0)
    losses = []
    for _ in range(3000):
        s = rng.uniform(-0.5, 0.5, 2)
        net.forward(s)
        target = 7.4 * np.array([s[0] + s[1], s[0] - s[1]])
        losses.append(net.train(target))
    assert np.mean(losses[:100]) > 20 * np.mean(losses[-100:])


def test_momentum_update_rule() -> None:
    """w <- w + alpha g + beta dw_prev, checked on two steps."""
    cfg = _config(learning_rate=0.8, momentum=0.3)
    net = ElmanNetwork(cfg)
    s = np.array([0.1, -0.2, 0.3])
    t = np.array([0.5, 0.1])
    w0 = net.W_o.copy()
    net.forward(s)
    net.compute_gradients(t)
    g1 = net.gradients()["W_o"]
    net.train(t)
    dw1 = 0.8 * g1
    np.testing.assert_allclose(net.W_o, w0 + dw1, rtol=1e-12)
    w1 = net.W_o.copy()
    net.forward(s)
    net.compute_gradients(t)
    g2 = net.gradients()["W_o"]
    net.train(t)
    np.testing.assert_allclose(net.W_o, w1 + 0.8 * g2 + 0.3 * dw1, rtol=1e-12)


def test_seed_determinism() -> None:
    a, b, c = (ElmanNetwork(_config(seed=s)) for s in (7, 7, 8))
    for name in PARAMS:
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name))
    assert not np.array_equal(a.W_s, c.W_s)


def test_default_initialisation_follows_model_md() -> None:
    net = ElmanNetwork(ElmanConfig(n_hidden=5))
    assert np.all(net.W_o == 0) and np.all(net.b_o == 0) and np.all(net.b_h == 0)
    assert np.all(net.context == 0.5)
    assert np.all(net.forward(np.array([0.3, 0.1])) == 0.0)


def test_hot_path_allocates_no_arrays() -> None:
    """forward + train write through preallocated buffers: no temporary array per step.

    tracemalloc sees numpy's allocations; a single 5-element temporary costs > 500 bytes
    (object + data), the only per-step allocation left is the loss as a Python float.
    """
    if sys.gettrace() is not None:  # coverage's line tracer allocates on every line
        pytest.skip("a line tracer (make coverage) is running")
    net = ElmanNetwork(ElmanConfig(bptt_depth=3))
    s = np.array([0.3, 0.05])
    t = np.array([2.0, 2.1])
    y0 = net.forward(s)
    for _ in range(5):
        net.forward(s)
        net.train(t)
    tracemalloc.start()
    try:
        before = tracemalloc.get_traced_memory()[0]
        worst = 0
        for _ in range(500):
            cur = tracemalloc.get_traced_memory()[0]
            tracemalloc.reset_peak()
            y = net.forward(s)
            net.train(t)
            worst = max(worst, tracemalloc.get_traced_memory()[1] - cur)
        after = tracemalloc.get_traced_memory()[0]
    finally:
        tracemalloc.stop()
    assert y is y0
    assert worst < 300, worst
    assert after - before < 1024


def test_step_schedule_decays_to_the_floor() -> None:
    sched = LearningSchedule(kind="step", alpha_floor=0.1, start_step=10, decay_steps=5.0)
    net = ElmanNetwork(ElmanConfig(schedule=sched))
    s = np.zeros(2)
    alphas = []
    for _ in range(100):
        alphas.append(net.learning_rate_now())
        net.forward(s)
        net.train(np.zeros(2))
    assert alphas[0] == alphas[10] == 0.8
    assert 0.1 < alphas[15] < 0.8
    assert alphas[-1] == pytest.approx(0.1, abs=1e-6)


def test_timed_schedule_converts_seconds_to_steps() -> None:
    s = LearningSchedule.timed(0.1, start_s=5.0, decay_s=2.0, rate_hz=10.0)
    assert (s.kind, s.start_step, s.decay_steps, s.alpha_floor) == ("step", 50, 20.0, 0.1)
    with pytest.raises(ObserverConfigError, match="rate_hz"):
        LearningSchedule.timed(0.1, 5.0, 2.0, 0.0)


def test_converged_schedule_starts_when_the_loss_is_small() -> None:
    sched = LearningSchedule(kind="converged", alpha_floor=0.05, decay_steps=10.0,
                             loss_threshold=1e-6, ema_steps=5.0)
    net = ElmanNetwork(ElmanConfig(schedule=sched))
    s = np.array([0.2, 0.0])
    for _ in range(20):  # large persistent error: no decay
        net.forward(s)
        net.train(np.array([50.0, -50.0]))
    assert net.learning_rate_now() == 0.8
    net2 = ElmanNetwork(ElmanConfig(schedule=sched))
    for _ in range(200):  # target equals the (zero) output: loss 0
        net2.forward(s)
        net2.train(np.zeros(2))
    assert net2.learning_rate_now() == pytest.approx(0.05, abs=1e-3)


@pytest.mark.parametrize(
    "kw",
    [{"n_hidden": 0}, {"bptt_depth": 0}, {"output_scale": (1.0, 2.0, 3.0)},
     {"output_scale": (-1.0,)}, {"momentum": 1.0}, {"learning_rate": float("nan")},
     {"n_inputs": 2.5}],
)
def test_bad_config_names_the_field(kw) -> None:
    with pytest.raises(ObserverConfigError) as info:
        ElmanConfig(**kw)
    assert next(iter(kw)) in str(info.value)


def _trained(tmp_path, depth=2):
    net = ElmanNetwork(_config(bptt_depth=depth))
    rng = np.random.default_rng(2)
    for _ in range(50):
        net.forward(rng.normal(0, 1, 3))
        net.train(rng.normal(0, 1, 2))
    path = tmp_path / "w.npz"
    net.save(path)
    return net, path


def test_save_load_round_trip_gives_identical_outputs(tmp_path) -> None:
    net, path = _trained(tmp_path)
    net2 = ElmanNetwork.load(path, expected=net.config)
    assert net2.config == net.config
    rng = np.random.default_rng(9)
    for _ in range(30):
        s = rng.normal(0, 1, 3)
        t = rng.normal(0, 1, 2)
        y1 = net.forward(s).copy()
        y2 = net2.forward(s).copy()
        np.testing.assert_array_equal(y1, y2)
        assert net.train(t) == net2.train(t)


def _rewrite(path, out, **changes):
    with np.load(path) as d:
        arrays = {k: d[k] for k in d.files}
    for k, v in changes.items():
        if v is None:
            del arrays[k]
        else:
            arrays[k] = v
    np.savez(out, **arrays)
    return out


def test_bad_files_fail_loudly_naming_the_problem(tmp_path) -> None:
    _net, path = _trained(tmp_path)
    junk = tmp_path / "junk.npz"
    junk.write_bytes(b"not a zip file")
    with pytest.raises(WeightsFileError, match=r"expected an \.npz"):
        ElmanNetwork.load(junk)
    with pytest.raises(WeightsFileError, match=r"expected an \.npz"):
        ElmanNetwork.load(tmp_path / "missing.npz")
    bad = _rewrite(path, tmp_path / "fmt.npz", format=np.array("other-v9"))
    with pytest.raises(WeightsFileError, match="other-v9"):
        ElmanNetwork.load(bad)
    bad = _rewrite(path, tmp_path / "miss.npz", W_c=None)
    with pytest.raises(WeightsFileError, match="missing array 'W_c'"):
        ElmanNetwork.load(bad)
    bad = _rewrite(path, tmp_path / "shape.npz", W_o=np.zeros((2, 7)))
    with pytest.raises(WeightsFileError, match=r"W_o: expected shape \(2, 4\), found \(2, 7\)"):
        ElmanNetwork.load(bad)
    bad = _rewrite(path, tmp_path / "nan.npz", b_h=np.full(4, np.nan))
    with pytest.raises(WeightsFileError, match="b_h: expected finite"):
        ElmanNetwork.load(bad)
    cfg = json.loads(str(np.load(path)["config"]))
    cfg["flavour"] = 1
    bad = _rewrite(path, tmp_path / "cfg.npz", config=np.array(json.dumps(cfg)))
    with pytest.raises(WeightsFileError, match="flavour"):
        ElmanNetwork.load(bad)
    with pytest.raises(WeightsFileError, match=r"n_hidden: expected 6 \(observer\), found 4"):
        ElmanNetwork.load(path, expected=_config(n_hidden=6))
