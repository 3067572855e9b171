"""The Elman-network velocity observer (model.md §5), seed 000's "ENN observer".

Owns ``EnnObserver``: measured poses in, estimated wheel rates out, trained online with no
velocity measurement.

Per step k (pose p_k arrives at t_k, dt = t_k - t_{k-1}, actual not nominal):

1. Teacher: the least-squares body-frame finite difference over [t_{k-1}, t_k]
   (``kinematics.body_finite_difference``; exact arc form) mapped to wheel rates,
   eta_fd,k = S_bar^+ dp / dt. The training error of the previous output is
   eps = eta_fd,k - eta_hat_{k-1}, which is G_{k-1} e_k of model.md §5.3: the pose
   prediction error e_k = p_k - p_hat_k (p_hat_k = p_{k-1} advanced by eta_hat_{k-1}
   over dt with the same arc kinematics) mapped to wheel-rate units by the weighted
   pseudo-inverse G = (S_bar^T W S_bar)^-1 S_bar^T W / dt, W = diag(1, 1, b^2).
   So the network is trained to *predict* the wheel rates over the next interval from
   what it has seen so far, and no velocity sensor is involved.
2. Back-propagation with momentum on E = 1/2 ||eps / Omega_s||^2 (``ElmanNetwork.train``).
3. Input s_k = (v_bar, b omega_bar) / V_s from the same finite difference (model.md §5.2,
   "recommended input"); forward -> eta_hat_k = (omega_R, omega_L), the estimate at t_k.
   Output scaling Omega_s = V_s / r.

The first pose after a reset (or a gap longer than ``max_dt_s``) only starts the chain;
the second gives the first estimate; training starts with the third.
"""

from __future__ import annotations

import os

import numpy as np

from powerbot.observer.base import PoseStreamEstimator
from powerbot.observer.elman import ElmanConfig, ElmanNetwork, LearningSchedule
from powerbot.observer.errors import ObserverConfigError
from powerbot.observer.kinematics import body_finite_difference

__all__ = ["EnnObserver"]


class EnnObserver(PoseStreamEstimator):
    """Velocity observer built on an online-trained ``ElmanNetwork``.

    Args:
        wheel_radius_m: r of the observer's model, m.
        half_track_m: b of the observer's model, m.
        point_offset_m: measured point ahead of the axle, m (0 = ARCOS axle pose).
        n_hidden: hidden neurons (seed's m; 5 recommended).
        learning_rate: alpha (0.8, seed).
        momentum: beta (0.3, seed).
        bptt_depth: truncation depth of back-propagation through the context (1).
        schedule: learning-rate schedule (default constant alpha).
        seed: initialisation seed.
        velocity_scale_m_s: V_s, the input and output normalisation speed (1 m/s).
        max_dt_s: gap threshold (see ``PoseStreamEstimator``).
        train: False freezes the weights (pure inference, e.g. after a warm start).
        network: use this network instead of building one (its sizes must fit: 2 in, 2 out).
        weights_path: warm-start from a file written by ``save_weights``.
    """

    kind = "enn"

    def __init__(
        self,
        wheel_radius_m: float,
        half_track_m: float,
        *,
        point_offset_m: float = 0.0,
        n_hidden: int = 5,
        learning_rate: float = 0.8,
        momentum: float = 0.3,
        bptt_depth: int = 1,
        schedule: LearningSchedule | None = None,
        seed: int = 0,
        velocity_scale_m_s: float = 1.0,
        max_dt_s: float = 1.0,
        train: bool = True,
        network: ElmanNetwork | None = None,
        weights_path: str | os.PathLike[str] | None = None,
    ) -> None:
        super().__init__(
            wheel_radius_m, half_track_m, point_offset_m=point_offset_m, max_dt_s=max_dt_s
        )
        if not (isinstance(velocity_scale_m_s, (int, float)) and velocity_scale_m_s > 0.0):
            raise ObserverConfigError("velocity_scale_m_s", "a speed > 0 in m/s",
                                      velocity_scale_m_s)
        self.velocity_scale_m_s = float(velocity_scale_m_s)
        omega_s = self.velocity_scale_m_s / self.wheel_radius_m
        self.config = ElmanConfig(
            n_inputs=2,
            n_hidden=n_hidden,
            n_outputs=2,
            output_scale=(omega_s, omega_s),
            learning_rate=learning_rate,
            momentum=momentum,
            bptt_depth=bptt_depth,
            seed=seed,
            schedule=schedule if schedule is not None else LearningSchedule(),
        )
        if network is not None and weights_path is not None:
            raise ObserverConfigError("network/weights_path", "at most one of them", "both")
        if weights_path is not None:
            network = ElmanNetwork.load(weights_path, expected=self.config)
        if network is not None:
            c = network.config
            if (c.n_inputs, c.n_outputs) != (2, 2):
                raise ObserverConfigError(
                    "network", "2 inputs and 2 outputs", (c.n_inputs, c.n_outputs)
                )
            self.config = c
        self.net = network if network is not None else ElmanNetwork(self.config)
        self.training = bool(train)
        self._s = np.zeros(2)
        self._target = np.zeros(2)
        self.reset()

    def _reset_model(self) -> None:
        self.net.reset_state()
        self._has_output = False
        self.teacher = (0.0, 0.0)
        self.last_loss = 0.0

    def reinitialize(self) -> None:
        """Fresh initial weights (from the seed) and a reset stream."""
        self.net.initialize()
        self.reset()

    def _start(self, t_s: float, x_m: float, y_m: float, th_rad: float) -> None:
        # a new chain: the next finite difference has no predecessor output to train
        self.net.reset_state()
        self._has_output = False

    def _step(
        self, t_s: float, dt_s: float, x_m: float, y_m: float, th_rad: float, dth_rad: float
    ) -> tuple[float, float]:
        v, w = body_finite_difference(
            x_m - self._x, y_m - self._y, dth_rad, th_rad, dt_s,
            self.half_track_m, self.point_offset_m,
        )
        bw = self.half_track_m * w
        r = self.wheel_radius_m
        tgt = self._target
        tgt[0] = (v + bw) / r
        tgt[1] = (v - bw) / r
        self.teacher = (tgt[0], tgt[1])
        net = self.net
        if self._has_output and self.training:
            self.last_loss = net.train(tgt)
        s = self._s
        inv_vs = 1.0 / self.velocity_scale_m_s
        s[0] = v * inv_vs
        s[1] = bw * inv_vs
        y = net.forward(s)
        self._has_output = True
        return float(y[0]), float(y[1])

    # ---------------------------------------------------------------- files
    def save_weights(self, path: str | os.PathLike[str]) -> None:
        """Write the network (weights, momentum, configuration) to ``.npz``."""
        self.net.save(path)

    def load_weights(self, path: str | os.PathLike[str]) -> None:
        """Replace the network by the one in ``path`` (sizes and scaling must match)."""
        self.net = ElmanNetwork.load(path, expected=self.config)
        self.config = self.net.config
        self.reset()
