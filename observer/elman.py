"""Elman recurrent network with online back-propagation (model.md §5.2, §5.4).

Owns ``ElmanConfig``, ``LearningSchedule`` and ``ElmanNetwork``: the forward pass
(input, context = previous hidden outputs, sigmoid hidden layer, scaled linear output),
truncated back-propagation through time with momentum, deterministic initialisation and the
``.npz`` weights format. numpy only.

Hot path: ``forward`` and ``train`` allocate no arrays. Every buffer is created in the
constructor; each step writes through ``out=`` arguments and preallocated row views. Each
layer is one matrix with its bias as the last column (``[W_s | W_c | b_h]`` times ``[s; c; 1]``,
``[W_o | b_o]`` times ``[h; 1]``), so a step is about 26 numpy calls (45 before issue 15;
the same numbers to rounding, ``benchmarks observer``).

Equations (n_i inputs, n_h hidden, n_o outputs)::

    c_k   = h_{k-1}                 (c_0 = context_init * 1)
    h_k   = sigmoid(W_s s_k + W_c c_k + b_h)
    y_k   = Omega_s * (W_o h_k + b_o)
    E_k   = 1/2 || (y*_k - y_k) / Omega_s ||^2            (y*_k = teacher)

    delta_o       = (y*_k - y_k) / Omega_s               (= -dE/d(W_o h + b_o))
    delta_h,k     = (W_o^T delta_o) . h_k (1 - h_k)
    delta_h,k-j-1 = (W_c^T delta_h,k-j) . h_{k-j-1} (1 - h_{k-j-1})     j < depth - 1
    -dE/dW_o = delta_o h_k^T,  -dE/dW_s = sum_j delta_h,k-j s_{k-j}^T,  (W_c, b_h alike)
    dw_k = alpha_k (-dE/dw) + beta dw_{k-1},   w <- w + dw_k

The truncated gradient is the exact gradient of E_k when the context entering the oldest
step of the window, c_{k-depth+1}, is held constant (see ``window_loss``).
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from powerbot.arcos.jsontypes import JsonObject, JsonValue
from powerbot.observer.errors import ObserverConfigError, WeightsFileError

__all__ = ["WEIGHTS_FORMAT", "ElmanConfig", "ElmanNetwork", "LearningSchedule"]

WEIGHTS_FORMAT = "powerbot-elman-v1"
_PARAM_NAMES = ("W_s", "W_c", "b_h", "W_o", "b_o")
_A_MAX = 500.0  # |pre-activation| bound; sigmoid(500) == 1 in double precision


@dataclass(frozen=True, slots=True)
class LearningSchedule:
    """Learning-rate schedule alpha_k.

    ``kind``:
      * ``"constant"``: alpha_k = alpha (the seed's 0.8).
      * ``"step"``: alpha decays exponentially to ``alpha_floor`` from training step
        ``start_step`` on, with time constant ``decay_steps``.
      * ``"converged"``: the same decay, started the first time the exponential moving
        average (time constant ``ema_steps``) of the training loss E_k falls below
        ``loss_threshold`` ("after convergence").
    """

    kind: str = "constant"
    alpha_floor: float = 0.1
    start_step: int = 0
    decay_steps: float = 100.0
    loss_threshold: float = 1e-4
    ema_steps: float = 50.0

    @classmethod
    def timed(
        cls, alpha_floor: float, start_s: float, decay_s: float, rate_hz: float
    ) -> LearningSchedule:
        """The ``"step"`` schedule expressed in seconds at a sample rate (e.g. 100 Hz, or
        10 Hz for ARCOS SIPs): decay from ``start_s`` with time constant ``decay_s``."""
        if not rate_hz > 0.0:
            raise ObserverConfigError("rate_hz", "> 0", rate_hz)
        return cls(
            kind="step",
            alpha_floor=alpha_floor,
            start_step=round(start_s * rate_hz),
            decay_steps=decay_s * rate_hz,
        )

    def __post_init__(self) -> None:
        if self.kind not in ("constant", "step", "converged"):
            raise ObserverConfigError(
                "schedule.kind", "one of 'constant', 'step', 'converged'", self.kind
            )
        if not self.alpha_floor >= 0.0:
            raise ObserverConfigError("schedule.alpha_floor", ">= 0", self.alpha_floor)
        if not self.decay_steps > 0.0:
            raise ObserverConfigError("schedule.decay_steps", "> 0", self.decay_steps)
        if not self.ema_steps >= 1.0:
            raise ObserverConfigError("schedule.ema_steps", ">= 1", self.ema_steps)
        if self.start_step < 0:
            raise ObserverConfigError("schedule.start_step", ">= 0", self.start_step)


@dataclass(frozen=True, slots=True)
class ElmanConfig:
    """Shape and training constants of an ``ElmanNetwork``.

    Args:
        n_inputs: input size n_i.
        n_hidden: hidden (= context) size, the seed's m (5 recommended, model.md §5.2).
        n_outputs: output size.
        output_scale: Omega_s, one value per output (or one for all), output units per unit
            of the linear layer.
        learning_rate: alpha (seed 0.8).
        momentum: beta (seed 0.3).
        bptt_depth: steps back-propagated through the context (1 = classic Elman).
        context_init: initial context value c_0 (0.5).
        init_std_input, init_std_context: std of the N(0, s^2) initial W_s, W_c.
        init_std_output: std of the initial W_o (0 = start with a zero output).
        seed: seed of the initialisation (numpy default_rng).
        schedule: learning-rate schedule.
    """

    n_inputs: int = 2
    n_hidden: int = 5
    n_outputs: int = 2
    output_scale: tuple[float, ...] = (1.0,)
    learning_rate: float = 0.8
    momentum: float = 0.3
    bptt_depth: int = 1
    context_init: float = 0.5
    init_std_input: float = 0.5
    init_std_context: float = 0.1
    init_std_output: float = 0.0
    seed: int = 0
    schedule: LearningSchedule = LearningSchedule()

    def __post_init__(self) -> None:
        for name in ("n_inputs", "n_hidden", "n_outputs", "bptt_depth"):
            value = getattr(self, name)
            if not isinstance(value, int) or isinstance(value, bool) or value < 1:
                raise ObserverConfigError(name, "an integer >= 1", value)
        scale = tuple(float(x) for x in self.output_scale)
        if len(scale) not in (1, self.n_outputs) or not all(
            math.isfinite(x) and x > 0.0 for x in scale
        ):
            raise ObserverConfigError(
                "output_scale",
                f"1 or {self.n_outputs} finite positive values",
                self.output_scale,
            )
        object.__setattr__(self, "output_scale", scale)
        if not (math.isfinite(self.learning_rate) and self.learning_rate >= 0.0):
            raise ObserverConfigError("learning_rate", "a finite value >= 0", self.learning_rate)
        if not (0.0 <= self.momentum < 1.0):
            raise ObserverConfigError("momentum", "0 <= beta < 1", self.momentum)
        for name in ("init_std_input", "init_std_context", "init_std_output"):
            if not getattr(self, name) >= 0.0:
                raise ObserverConfigError(name, ">= 0", getattr(self, name))

    def to_dict(self) -> JsonObject:
        """JSON-ready form (used inside weights files)."""
        d: JsonObject = dataclasses.asdict(self)
        d["output_scale"] = list(self.output_scale)
        return d

    @classmethod
    def from_dict(cls, d: Mapping[str, JsonValue]) -> ElmanConfig:
        """Inverse of ``to_dict``; unknown keys are an error."""
        kw: dict[str, Any] = dict(d)   # Any: keyword arguments, checked by __post_init__
        known = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(kw) - known)
        if unknown:
            raise ObserverConfigError("ElmanConfig", f"keys among {sorted(known)}", unknown)
        sched = kw.get("schedule")
        if isinstance(sched, dict):
            sknown = {f.name for f in dataclasses.fields(LearningSchedule)}
            bad = sorted(set(sched) - sknown)
            if bad:
                raise ObserverConfigError("schedule", f"keys among {sorted(sknown)}", bad)
            kw["schedule"] = LearningSchedule(**sched)
        if "output_scale" in kw:
            kw["output_scale"] = tuple(kw["output_scale"])
        return cls(**kw)


def _flat_views(shapes: tuple[tuple[int, ...], ...]) -> tuple[np.ndarray, list[np.ndarray]]:
    """One zeroed float64 buffer and a contiguous view of each shape into it, in order."""
    sizes = [math.prod(sh) for sh in shapes]
    flat = np.zeros(sum(sizes))
    views, pos = [], 0
    for sh, n in zip(shapes, sizes, strict=True):
        views.append(flat[pos : pos + n].reshape(sh))
        pos += n
    return flat, views


class ElmanNetwork:
    """Elman network trained online (see the module docstring for the equations).

    Typical step: ``y = net.forward(s)`` (returns an internal buffer, valid until the next
    call) and later, when the teacher for that output is known, ``net.train(target)``.
    ``train`` always refers to the most recent ``forward``.
    """

    def __init__(self, config: ElmanConfig | None = None) -> None:
        self.config = cfg = config if config is not None else ElmanConfig()
        ni, nh, no, depth = cfg.n_inputs, cfg.n_hidden, cfg.n_outputs, cfg.bptt_depth
        nx = ni + nh + 1
        self.scale = np.empty(no)
        self.scale[:] = cfg.output_scale
        self._inv_scale = 1.0 / self.scale
        # parameters, momentum (previous update) and negative gradients: each set is one flat
        # buffer holding two matrices, the hidden layer's W_in = [W_s | W_c | b_h] (n_h x
        # (n_i + n_h + 1)) and the output layer's W_out = [W_o | b_o] (n_o x (n_h + 1)), so
        # a layer is one np.dot of the extended input [s; c; 1] or [h; 1] and its gradient one
        # outer product; W_s, W_c, b_h, W_o, b_o are (strided) views into them, and the update
        # is four element-wise calls over the flat buffer
        shapes = ((nh, nx), (no, nh + 1))
        self._theta, (self._W_in, self._W_out) = _flat_views(shapes)
        self._dtheta, (self._dW_in, self._dW_out) = _flat_views(shapes)
        self._gtheta, (self._gW_in, self._gW_out) = _flat_views(shapes)
        hs, hc, hb = slice(0, ni), slice(ni, ni + nh), ni + nh
        w, dw, g = self._W_in, self._dW_in, self._gW_in
        self.W_s, self.W_c, self.b_h = w[:, hs], w[:, hc], w[:, hb]
        self._dW_s, self._dW_c, self._db_h = dw[:, hs], dw[:, hc], dw[:, hb]
        self._gW_s, self._gW_c, self._gb_h = g[:, hs], g[:, hc], g[:, hb]
        w, dw, g = self._W_out, self._dW_out, self._gW_out
        self.W_o, self.b_o = w[:, :nh], w[:, nh]
        self._dW_o, self._db_o = dw[:, :nh], dw[:, nh]
        self._gW_o, self._gb_o = g[:, :nh], g[:, nh]
        self._tW_in = np.zeros_like(self._W_in)
        # per-step scratch
        self._context = np.empty(nh)  # c for the next forward
        self._a = np.empty(nh)
        self._tmp_h = np.empty(nh)
        # d_h = W_o^T delta_o as delta_o W_out (contiguous; the last entry, the bias
        # column's, is unused), and W_c^T d_h as d_h W_in's context columns: a product with a
        # transposed strided view would copy it each step
        self._dh_ext = np.empty(nh + 1)
        self._delta_h = self._dh_ext[:nh]
        self._back_x = np.empty(nx)
        self._back_c = self._back_x[ni:ni + nh]
        self._z = np.empty(no)
        self._y = np.empty(no)
        self._delta_o = np.empty(no)
        # history ring for BPTT, the last `depth` steps: the extended inputs [s; c; 1] and the
        # extended hidden outputs [h; 1] (the trailing ones are set once, here)
        self._X = np.ones((depth, nx))
        self._HX = np.ones((depth, nh + 1))
        self._S = self._X[:, :ni]
        self._C = self._X[:, ni:ni + nh]
        self._H = self._HX[:, :nh]
        self._X[:, :-1] = 0.0
        self._HX[:, :-1] = 0.0
        self._S_rows = [self._S[i] for i in range(depth)]
        self._C_rows = [self._C[i] for i in range(depth)]
        self._H_rows = [self._H[i] for i in range(depth)]
        self._depth = depth
        # views made once (a .T, a reshape or a tuple per step would allocate); outer
        # products are np.dot of an (n, 1) column view and a (1, m) row view, which writes
        # into ``out`` without temporaries (np.multiply.outer does not)
        self._X_rows2 = [self._X[i : i + 1] for i in range(depth)]
        self._HX_rows2 = [self._HX[i : i + 1] for i in range(depth)]
        self._HX_rows = [self._HX[i] for i in range(depth)]
        self._X_rows = [self._X[i] for i in range(depth)]
        self._delta_o_col = self._delta_o.reshape(no, 1)
        self._delta_h_col = self._delta_h.reshape(nh, 1)
        self._ones_h = np.ones(nh)
        self._a_max = np.array(_A_MAX)
        self._a_min = np.array(-_A_MAX)
        self._alpha = np.array(cfg.learning_rate)
        self._beta = np.array(cfg.momentum)
        self.initialize()

    # ------------------------------------------------------------------ state
    def initialize(self) -> None:
        """Draw fresh initial weights from ``config.seed`` and clear all state."""
        cfg = self.config
        rng = np.random.default_rng(cfg.seed)
        self.W_s[...] = rng.normal(0.0, cfg.init_std_input, self.W_s.shape)
        self.W_c[...] = rng.normal(0.0, cfg.init_std_context, self.W_c.shape)
        self.W_o[...] = rng.normal(0.0, cfg.init_std_output, self.W_o.shape)
        self.b_h[...] = 0.0
        self.b_o[...] = 0.0
        self.train_steps = 0
        self._loss_ema = math.inf
        self._decay_from: int | None = (
            cfg.schedule.start_step if cfg.schedule.kind == "step" else None
        )
        for buf in (self._dW_s, self._dW_c, self._db_h, self._dW_o, self._db_o):
            buf[...] = 0.0
        self.reset_state()

    def reset_state(self) -> None:
        """Forget the sequence (context back to c_0, history cleared); keep the weights."""
        self._context[...] = self.config.context_init
        self._n_hist = 0  # valid entries in the ring
        self._head = -1  # ring index of the most recent step
        self._y[...] = 0.0
        self.last_loss = 0.0

    @property
    def output(self) -> np.ndarray:
        """The most recent output (internal buffer)."""
        return self._y

    @property
    def context(self) -> np.ndarray:
        """The context that the next ``forward`` will use (internal buffer)."""
        return self._context

    def learning_rate_now(self) -> float:
        """alpha for the next training step, from the schedule."""
        cfg = self.config
        if cfg.schedule.kind == "constant" or self._decay_from is None:
            return cfg.learning_rate
        n = self.train_steps - self._decay_from
        if n <= 0:
            return cfg.learning_rate
        floor = cfg.schedule.alpha_floor
        return floor + (cfg.learning_rate - floor) * math.exp(-n / cfg.schedule.decay_steps)

    # ------------------------------------------------------------- hot path
    def forward(self, s: np.ndarray) -> np.ndarray:
        """One step: consume input ``s`` (shape (n_i,)), return the output buffer (n_o,)."""
        head = self._head + 1
        if head == self._depth:
            head = 0
        self._head = head
        if self._n_hist < self._depth:
            self._n_hist += 1
        h_row = self._H_rows[head]
        np.copyto(self._S_rows[head], s)
        np.copyto(self._C_rows[head], self._context)
        a = self._a
        np.dot(self._W_in, self._X_rows[head], out=a)      # W_s s + W_c c + b_h
        # sigmoid in place: h = 1 / (1 + exp(-a)); clipping only avoids exp overflow
        np.minimum(a, self._a_max, out=a)
        np.maximum(a, self._a_min, out=a)
        np.negative(a, out=a)
        np.exp(a, out=a)
        a += 1.0
        np.reciprocal(a, out=h_row)
        np.copyto(self._context, h_row)
        np.dot(self._W_out, self._HX_rows[head], out=self._z)   # W_o h + b_o
        np.multiply(self._z, self.scale, out=self._y)
        return self._y

    def compute_gradients(self, target: np.ndarray) -> float:
        """Negative gradients of E_k for the most recent forward into the internal buffers.

        Returns:
            E_k = 1/2 ||(target - y_k)/Omega_s||^2.
        """
        if self._n_hist == 0:
            raise RuntimeError("compute_gradients() before any forward()")
        d_o = self._delta_o
        np.subtract(target, self._y, out=d_o)
        d_o *= self._inv_scale
        loss = 0.5 * float(np.dot(d_o, d_o))
        head = self._head
        h_row = self._H_rows[head]
        np.dot(self._delta_o_col, self._HX_rows2[head], out=self._gW_out)   # gW_o, gb_o
        d_h = self._delta_h
        d_h_col = self._delta_h_col
        tmp = self._tmp_h
        ones = self._ones_h
        np.dot(d_o, self._W_out, out=self._dh_ext)                 # W_o^T delta_o
        np.subtract(ones, h_row, out=tmp)
        tmp *= h_row
        d_h *= tmp
        n = self._n_hist
        if n == 1:
            np.dot(d_h_col, self._X_rows2[head], out=self._gW_in)   # gW_s, gW_c, gb_h
            return loss
        self._gW_in.fill(0.0)
        idx = head
        for j in range(n):
            np.dot(d_h_col, self._X_rows2[idx], out=self._tW_in)
            self._gW_in += self._tW_in
            if j + 1 >= n:
                break
            # the context row is h of the previous step: push delta back through it
            c_row = self._C_rows[idx]
            np.dot(d_h, self._W_in, out=self._back_x)              # W_c^T d_h
            np.subtract(ones, c_row, out=tmp)
            tmp *= c_row
            np.multiply(self._back_c, tmp, out=d_h)
            idx = idx - 1 if idx > 0 else self._depth - 1
        return loss

    def train(self, target: np.ndarray) -> float:
        """Back-propagate the teacher ``target`` for the most recent output; update weights.

        Returns:
            the training loss E_k before the update.
        """
        loss = self.compute_gradients(target)
        alpha = self._alpha
        alpha.fill(self.learning_rate_now())
        dw, g = self._dtheta, self._gtheta
        dw *= self._beta
        g *= alpha
        dw += g
        self._theta += dw
        self.train_steps += 1
        self.last_loss = loss
        sched = self.config.schedule
        if sched.kind == "converged" and self._decay_from is None:
            if math.isinf(self._loss_ema):
                self._loss_ema = loss
            else:
                self._loss_ema += (loss - self._loss_ema) / sched.ema_steps
            if self.train_steps >= sched.ema_steps and self._loss_ema < sched.loss_threshold:
                self._decay_from = self.train_steps
        return loss

    # ------------------------------------------------------- verification aid
    def gradients(self) -> dict[str, np.ndarray]:
        """Copies of the negative gradients from the last ``compute_gradients``/``train``."""
        return {
            "W_s": self._gW_s.copy(),
            "W_c": self._gW_c.copy(),
            "b_h": self._gb_h.copy(),
            "W_o": self._gW_o.copy(),
            "b_o": self._gb_o.copy(),
        }

    def window_loss(self, target: np.ndarray) -> float:
        """E_k recomputed with the *current* weights over the stored BPTT window.

        Replays the last ``min(depth, steps)`` inputs from the stored context entering the
        oldest of them. Its gradient with respect to the weights is exactly what
        ``compute_gradients`` returns (negated) when the weights have not changed since
        those forwards. Allocates; not for the hot path.
        """
        n = self._n_hist
        idx = [(self._head - j) % self._depth for j in range(n)][::-1]
        c = self._C[idx[0]].copy()
        h = c
        for i in idx:
            a = np.clip(self.W_s @ self._S[i] + self.W_c @ c + self.b_h, -_A_MAX, _A_MAX)
            h = 1.0 / (1.0 + np.exp(-a))
            c = h
        y = self.scale * (self.W_o @ h + self.b_o)
        e = (np.asarray(target, dtype=float) - y) / self.scale
        return 0.5 * float(e @ e)

    # ---------------------------------------------------------------- files
    def save(self, path: str | os.PathLike[str]) -> None:
        """Write weights, momentum, sequence state and the configuration to ``.npz``."""
        arrays: dict[str, np.ndarray] = {
            "format": np.array(WEIGHTS_FORMAT),
            "config": np.array(json.dumps(self.config.to_dict(), sort_keys=True)),
            "train_steps": np.array(self.train_steps),
            "decay_from": np.array(-1 if self._decay_from is None else self._decay_from),
            "context": self._context.copy(),
            "history_s": self._S.copy(),
            "history_c": self._C.copy(),
            "history_h": self._H.copy(),
            "history_pos": np.array([self._n_hist, self._head]),
        }
        for name in _PARAM_NAMES:
            arrays[name] = getattr(self, name).copy()
            arrays["momentum_" + name] = getattr(self, "_d" + name).copy()
        # numpy's stub also matches **arrays against the bool allow_pickle keyword
        np.savez(path, **arrays)  # type: ignore[arg-type]

    @classmethod
    def load(  # noqa: C901 - one check, with its own error, per entry of the weights file
        cls, path: str | os.PathLike[str], expected: ElmanConfig | None = None
    ) -> ElmanNetwork:
        """Read a file written by ``save``.

        Args:
            path: the ``.npz`` file.
            expected: if given, the file's layer sizes and output scale must match it.

        Raises:
            WeightsFileError: unreadable file, wrong format tag, missing array, wrong shape,
                non-finite values, or a mismatch with ``expected``.
        """
        try:
            data = np.load(path, allow_pickle=False)
        except (OSError, ValueError, EOFError) as exc:
            raise WeightsFileError(path, f"expected an .npz weights file, could not read it: {exc}"
                                   ) from exc
        with data:
            if "format" not in data.files:
                raise WeightsFileError(
                    path,
                    f"expected a 'format' entry {WEIGHTS_FORMAT!r}, found entries {data.files}")
            fmt = str(data["format"])
            if fmt != WEIGHTS_FORMAT:
                raise WeightsFileError(path, f"expected format {WEIGHTS_FORMAT!r}, found {fmt!r}")
            try:
                config = ElmanConfig.from_dict(json.loads(str(data["config"])))
            except (KeyError, ValueError, TypeError) as exc:
                raise WeightsFileError(path, f"configuration entry is invalid: {exc}") from exc
            if expected is not None:
                for field in ("n_inputs", "n_hidden", "n_outputs", "output_scale"):
                    want = getattr(expected, field)
                    got = getattr(config, field)
                    if want != got:
                        raise WeightsFileError(
                            path, f"{field}: expected {want!r} (observer), found {got!r} (file)"
                        )
            net = cls(config)
            for name in _PARAM_NAMES:
                for key, target in ((name, getattr(net, name)),
                                    ("momentum_" + name, getattr(net, "_d" + name))):
                    if key not in data.files:
                        raise WeightsFileError(path, f"missing array {key!r}")
                    arr = data[key]
                    if arr.shape != target.shape:
                        raise WeightsFileError(
                            path, f"{key}: expected shape {target.shape}, found {arr.shape}"
                        )
                    if not np.all(np.isfinite(arr)):
                        raise WeightsFileError(path,
                                               f"{key}: expected finite values, found NaN/inf")
                    target[...] = arr
            # sequence state (optional: a file without it loads with a fresh context)
            seq = ("context", "history_s", "history_c", "history_h", "history_pos")
            if all(k in data.files for k in seq) and (
                data["context"].shape == net._context.shape
                and data["history_s"].shape == net._S.shape
                and data["history_c"].shape == net._C.shape
                and data["history_h"].shape == net._H.shape
            ):
                net._context[...] = data["context"]
                net._S[...] = data["history_s"]
                net._C[...] = data["history_c"]
                net._H[...] = data["history_h"]
                net._n_hist, net._head = (int(v) for v in data["history_pos"])
            if "train_steps" in data.files:
                net.train_steps = int(data["train_steps"])
            if "decay_from" in data.files:
                k = int(data["decay_from"])
                net._decay_from = None if k < 0 else k
        return net
