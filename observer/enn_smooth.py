"""The ENN observer with a smoothed teacher: seed 000's idea under pose noise (issue 15).

Owns ``SmoothedEnnObserver`` (kind ``enn-sg``). Seed 000's ENN (``observer.enn``) learns, on
line, to predict the next interval's wheel rates from the one-step finite difference of the
measured pose; with 1 mm / 1 mrad of pose noise at 100 Hz that difference carries about
1 rad/s of noise (49 % of the line's cruise rate) and the network, at alpha 0.8, passes it
on (58 %, docs/estimators.md). This variant keeps everything that makes the observer the
seed's -- pose-only learning, the same Elman network, the same normalised inputs ``(v, b w)
/ V_s`` and output scale ``V_s / r``, online back-propagation with momentum -- and changes
only what the network hears:

* **Savitzky-Golay teacher and input.** Over the poses of the last ``window_s`` seconds (at
  least ``min_points``), ``x(t)``, ``y(t)`` and the unwrapped heading are fitted by least
  squares with a polynomial of degree ``degree`` in the actual sample times; the fit's
  derivative at the newest sample gives ``(x', y', th')``, hence ``v = x' cos th + y' sin th``
  and ``w = th'`` (an end-point Savitzky-Golay differentiator). Degree 2 is exact under
  constant acceleration, so the smoothing adds no lag on the seed's ramps and circles; its
  noise falls as ``window^-1.5``.
* **Kalman teacher and input at low rates** (``low_rate="kalman"``, the default). A window
  holding fewer than ``min_points`` poses (the wire's 10 Hz SIPs: 3-4 poses in 0.3 s, where a
  fit would be noisier than the difference) hears the ``(v, w)`` of a ``KalmanEstimator``
  fed the same poses (the issue's "ENN fed by the Kalman estimate"). ``low_rate="seed"``
  falls back to the seed's one-step difference instead.
* **Normalised training step** (``normalized=True``, the default). The seed's step (alpha
  0.8) moves the output by about 1.8x its error (``_step_gain``: the bias, the output weights
  and the hidden layer each move it), so the output overshoots the teacher and its error
  alternates from one step to the next (lag-1 autocorrelation -0.7 on the wire): it passes
  3x the finite difference's noise. The step is divided by that gain (normalised LMS), so
  it moves the output alpha of the way to the teacher.
* **Adaptive learning rate** (option ``adaptive``, off by default). ``alpha_k = alpha (f +
  (1 - f) min(1, (|eps| / eps_ref)^2))``: the full rate while the prediction error is large
  (a transient), down to ``f`` = ``rate_floor`` (0.125: 0.8 -> 0.1, model.md §7.5's
  schedule, but driven by the error instead of the clock) while the network predicts within
  the noise. Applied by training on the error scaled by the factor, which is one step at
  that rate. It also acts at 10 Hz (where the window is too short for the fit).

``SmoothedEnnObserver(..., low_rate="seed", normalized=False)`` (adaptive off) is seed
000's ENN exactly (the parent's ``_step``) with ``window_s=0`` or on a 10 Hz stream. The
seed's configuration stays the ``enn`` kind.
"""

from __future__ import annotations

import math
from collections import deque

import numpy as np

from powerbot.observer.baselines import KalmanEstimator
from powerbot.observer.enn import EnnObserver
from powerbot.observer.errors import ObserverConfigError
from powerbot.observer.kinematics import body_finite_difference

__all__ = ["LOW_RATE_MODES", "SmoothedEnnObserver"]

#: what the network hears when the fitting window holds too few poses (a 10 Hz SIP stream)
LOW_RATE_MODES = ("kalman", "seed")


class SmoothedEnnObserver(EnnObserver):
    """``EnnObserver`` with a Savitzky-Golay teacher/input and an adaptive rate.

    Args (beyond ``EnnObserver``'s):
        window_s: length of the fitting window, s (0: no fit, the network hears ``low_rate``).
        degree: polynomial degree of the fit (1 or 2).
        min_points: fewest poses the window must hold for the fit; with fewer (a slow pose
            stream, e.g. 10 Hz SIPs: 3-4 poses in 0.3 s) the network hears ``low_rate``.
        adaptive: tie the learning rate to the prediction error (module docstring).
        error_ref_rad_s: eps_ref of the adaptive rate, rad/s.
        rate_floor: the adaptive rate's smallest factor f.
        low_rate: what a too-short window hears: ``kalman`` (default) or ``seed``.
        kalman_kw: arguments of that ``KalmanEstimator`` (its tuning).
        normalized: divide the training step by its gain on the output (NLMS).
    """

    kind = "enn-sg"

    def __init__(self, wheel_radius_m: float, half_track_m: float, *, window_s: float = 0.3,
                 degree: int = 2, min_points: int = 6, adaptive: bool = False,
                 error_ref_rad_s: float = 1.0, rate_floor: float = 0.125,
                 learning_rate: float = 0.8, low_rate: str = "kalman",
                 normalized: bool = True,
                 kalman_kw: dict[str, float] | None = None, **kw: object) -> None:
        if not (isinstance(window_s, (int, float)) and math.isfinite(window_s)
                and window_s >= 0):
            raise ObserverConfigError("window_s", "a duration >= 0 in seconds", window_s)
        if degree not in (1, 2):
            raise ObserverConfigError("degree", "1 or 2", degree)
        if not (isinstance(min_points, int) and min_points >= degree + 2):
            raise ObserverConfigError("min_points", f"an integer >= {degree + 2}", min_points)
        if not (isinstance(error_ref_rad_s, (int, float)) and error_ref_rad_s > 0):
            raise ObserverConfigError("error_ref_rad_s", "a rate > 0 in rad/s", error_ref_rad_s)
        self.window_s = float(window_s)
        self.degree = int(degree)
        self.min_points = int(min_points)
        self.adaptive = bool(adaptive)
        self.error_ref_rad_s = float(error_ref_rad_s)
        if not (isinstance(rate_floor, (int, float)) and 0 < rate_floor <= 1):
            raise ObserverConfigError("rate_floor", "a factor in (0, 1]", rate_floor)
        self.rate_floor = float(rate_floor)
        if low_rate not in LOW_RATE_MODES:
            raise ObserverConfigError("low_rate", f"one of {LOW_RATE_MODES}", low_rate)
        self.low_rate = low_rate
        self.normalized = bool(normalized)
        self._kalman_kw = dict(kalman_kw or {})
        self._buf: deque[tuple[float, float, float, float]] = deque()
        self._th_unwrapped = 0.0
        self.last_rate_factor = 1.0
        self._kf_built = False   # EnnObserver.__init__ resets the model before the filter exists
        # **kw: EnnObserver's own keyword arguments, which it checks itself
        super().__init__(wheel_radius_m, half_track_m, learning_rate=learning_rate,
                         **kw)  # type: ignore[arg-type]
        self._kf = KalmanEstimator(self.wheel_radius_m, self.half_track_m,
                                   point_offset_m=self.point_offset_m, max_dt_s=self.max_dt_s,
                                   **self._kalman_kw)
        self._kf_built = True
        self.last_source = "seed"
        self._kf_fed = True

    def _reset_model(self) -> None:
        super()._reset_model()
        self._buf = deque()
        if self._kf_built:
            self._kf.reset()

    def _start(self, t_s: float, x_m: float, y_m: float, th_rad: float) -> None:
        super()._start(t_s, x_m, y_m, th_rad)
        if self.low_rate == "kalman":
            self._kf.reset()
            self._kf.update(t_s, x_m, y_m, th_rad)
            self._kf_fed = True
        self._buf = deque([(t_s, x_m, y_m, th_rad)])
        self._th_unwrapped = th_rad

    def _fit(self) -> tuple[float, float] | None:
        """(v, w) of the axle from the polynomial fit's derivative at the newest pose.

        Least squares by the normal equations in plain Python (times scaled to [-1, 0] and
        values taken relative to the newest pose, so they stay well conditioned): for this
        3-column fit over a few dozen poses that is 10x cheaper than ``np.linalg.lstsq``,
        with the same result to rounding.
        """
        buf = self._buf
        n = len(buf)
        if n < self.min_points:
            return None
        t_last, x_last, y_last, th_last = buf[-1]
        scale = max(t_last - buf[0][0], 1e-9)
        inv = 1.0 / scale
        s1 = s2 = s3 = s4 = 0.0
        mx0 = mx1 = mx2 = my0 = my1 = my2 = mt0 = mt1 = mt2 = 0.0
        for t, x_abs, y_abs, th_abs in buf:
            u = (t - t_last) * inv
            u2 = u * u
            x = x_abs - x_last
            y = y_abs - y_last
            th = th_abs - th_last
            s1 += u
            s2 += u2
            s3 += u2 * u
            s4 += u2 * u2
            mx0 += x
            mx1 += x * u
            mx2 += x * u2
            my0 += y
            my1 += y * u
            my2 += y * u2
            mt0 += th
            mt1 += th * u
            mt2 += th * u2
        s0 = float(n)
        if self.degree == 2:
            # inverse of [[s0, s1, s2], [s1, s2, s3], [s2, s3, s4]] by cofactors: rows 0, 1
            c00 = s2 * s4 - s3 * s3
            c01 = s2 * s3 - s1 * s4
            c02 = s1 * s3 - s2 * s2
            c11 = s0 * s4 - s2 * s2
            c12 = s1 * s2 - s0 * s3
            det = s0 * c00 + s1 * c01 + s2 * c02
            k = 1.0 / det
            dx = (c01 * mx0 + c11 * mx1 + c12 * mx2) * k
            dy = (c01 * my0 + c11 * my1 + c12 * my2) * k
            dth = (c01 * mt0 + c11 * mt1 + c12 * mt2) * k
            th0 = (c00 * mt0 + c01 * mt1 + c02 * mt2) * k
        else:
            det = s0 * s2 - s1 * s1
            k = 1.0 / det
            dx = (s0 * mx1 - s1 * mx0) * k
            dy = (s0 * my1 - s1 * my0) * k
            dth = (s0 * mt1 - s1 * mt0) * k
            th0 = (s2 * mt0 - s1 * mt1) * k
        dx *= inv                                # derivative at t = 0 (the newest sample)
        dy *= inv
        dth *= inv
        th = th0 + th_last
        # a point e ahead of the axle moves at v along the heading (and e*w across it)
        v = dx * math.cos(th) + dy * math.sin(th)
        return v, dth

    def _step_gain(self) -> float:
        """How far one training step at rate 1 moves the output, per unit of its error.

        For output i the step changes y_i by alpha * G_i * (error of y_i), with
        G_i = |dz_i/dtheta|^2 (z = the linear layer before the output scale):
        1 (b_o) + |h|^2 (W_o) + sum_j (W_o[i, j] h_j (1 - h_j))^2 (|s|^2 + |c|^2 + 1) (the
        hidden layer, the last step of the window). The seed's step (alpha 0.8, G about 2)
        overshoots its teacher, so its error alternates from one step to the next; dividing
        the rate by max_i G_i (the normalised LMS step) moves the output alpha of the way.
        """
        net = self.net
        head = net._head
        h = net._H_rows[head].tolist()
        ss = 1.0 + sum(x * x for x in net._C_rows[head].tolist()) \
            + sum(x * x for x in net._S_rows[head].tolist())
        hh = 1.0 + sum(x * x for x in h)
        dh = [x * (1.0 - x) for x in h]
        g = 0.0
        for row in net.W_o.tolist():
            acc = 0.0
            for w, d in zip(row, dh, strict=True):
                q = w * d
                acc += q * q
            g = max(g, hh + acc * ss)
        return g

    def _step(self, t_s: float, dt_s: float, x_m: float, y_m: float, th_rad: float,
              dth_rad: float) -> tuple[float, float]:
        self._th_unwrapped += dth_rad
        buf = self._buf
        buf.append((t_s, x_m, y_m, self._th_unwrapped))
        while buf[-1][0] - buf[0][0] > self.window_s + 1e-9:
            buf.popleft()
        fit = self._fit() if self.window_s > 0 else None
        self.last_source = "sg"
        if self.low_rate == "kalman" and (fit is None or self._kf_fed):
            # fed while the window is too short, and one step after (a stream that slows
            # down again finds it warm); on a 100 Hz stream it costs nothing
            self._kf.update(t_s, x_m, y_m, th_rad)
            self._kf_fed = fit is None
        if fit is None and self.low_rate == "kalman":
            # too few poses for the fit: the Kalman filter's (v, w) is what the network hears
            fit = self._kf.body_rates()
            self.last_source = "kalman"
        if fit is None:      # too few poses: the seed's one-step difference
            self.last_source = "seed"
            if not (self.adaptive or self.normalized):
                return super()._step(t_s, dt_s, x_m, y_m, th_rad, dth_rad)
            fit = body_finite_difference(x_m - self._x, y_m - self._y, dth_rad, th_rad, dt_s,
                                         self.half_track_m, self.point_offset_m)
        v, w = fit
        bw = self.half_track_m * w
        r = self.wheel_radius_m
        tgt = self._target
        tgt[0] = (v + bw) / r
        tgt[1] = (v - bw) / r
        self.teacher = (tgt[0], tgt[1])
        net = self.net
        if self._has_output and self.training:
            k = 1.0
            if self.normalized:
                k = 1.0 / self._step_gain()
            if self.adaptive:
                # the gradient of E = 1/2 |eps|^2 is linear in eps: training on the error
                # scaled by k is one step at alpha k (the network's own rate untouched)
                eps = tgt - net.output
                err = float(np.max(np.abs(eps)))
                q = min(1.0, (err / self.error_ref_rad_s) ** 2)
                k *= self.rate_floor + (1.0 - self.rate_floor) * q
            if k != 1.0:
                y_prev = net.output
                self.last_rate_factor = k
                self.last_loss = net.train(y_prev + k * (tgt - y_prev))
            else:
                self.last_loss = net.train(tgt)
        s = self._s
        inv_vs = 1.0 / self.velocity_scale_m_s
        s[0] = v * inv_vs
        s[1] = bw * inv_vs
        y = net.forward(s)
        self._has_output = True
        return float(y[0]), float(y[1])
