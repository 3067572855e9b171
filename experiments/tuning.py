"""Seed 001's Kanayama gain tuning by RMSE, as a reusable, seeded simulation (model.md §4.5).

Owns: the simulated seed-001 experiment (a small differential-drive robot on seed 001's
500 cm straight line at 80 pulses/s, model.md §4.5), one trial of it, the RMSE of one gain
setting over repeated seeded runs (the three error signals of §4.5: commanded angular
velocity e_w, commanded linear velocity e_u, wheel rotation e = 80 - n pulses/s), a sweep over
any list of settings with its argmin, the full 273-run procedure of the seed (80 (K_theta, K_y)
settings then the K_x line, three runs each) and markdown tables of the results.

Built on the public pieces of :mod:`control.kanayama` only: ``tracking_error``,
``kanayama_law``, ``arc_update`` (the exact arc of §4.4, used as the seed's *predictive model*
and to move the simulated robot) and ``rmse`` (§4.5, §7.4 item 22).

The loop of one trial (every choice is a field of :class:`TrialSetup`, defaults justified in
``docs/kanayama-sweep.md``):

* plant: unicycle on two wheels (radius 5 cm, 80 pulses/rev, so 1 pulse = 0.3927 cm), each
  wheel a first-order lag (``actuator_lag_s``) towards its commanded rate, saturated at
  ``max_wheel_pulses_s``, with a per-run gain error and a coloured (Ornstein-Uhlenbeck)
  speed disturbance; integrated with the arc update at ``physics_dt_s``;
* sensing: integer encoder counts (quantisation, random initial phase);
* predictive model: every ``control_period_s`` the pose estimate is advanced by the arc of
  §4.4 with the wheel speeds measured from the encoder increments of that period;
* law: ``kanayama_law`` on the error between the reference and the *predicted* posture,
  mapped to wheel rates (model.md §4.1) and held for one period;
* speed sampling: pulses counted over the last ``window_s`` (1 s), giving n in pulses/s.

Also here: the linearised sampled lateral loop (:func:`lateral_spectral_radius`) and the
actuator lag that puts its stability edge where seed 001 saw instability
(:func:`calibrate_actuator_lag`).

Gains are :class:`control.kanayama.KanayamaGains` (SI); grid points carry the seed's cm-unit
values in their field names (``k_y_per_cm2``, ``k_theta_per_cm``) because that is the grid the
seed reports. Lengths inside are metres; the wheel-rotation error is in pulses/s.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field, replace

import numpy as np
import structlog

from powerbot.control.kanayama import (
    KanayamaGains,
    arc_update,
    kanayama_law,
    rmse,
    tracking_error,
)
from powerbot.experiments.errors import ExperimentError

__all__ = [
    "METRICS",
    "GridPoint",
    "Seed001Sweep",
    "SettingResult",
    "SweepResult",
    "Trial",
    "TrialSetup",
    "TuningError",
    "calibrate_actuator_lag",
    "lateral_spectral_radius",
    "run_seed001_sweep",
    "run_setting",
    "seed001_grid",
    "simulate_trial",
    "sweep",
]

log = structlog.get_logger(__name__)

#: metric names of :class:`SettingResult` usable for :meth:`SweepResult.argmin`.
METRICS = ("wheel", "wheel_r", "wheel_l", "omega", "u")


class TuningError(ExperimentError, ValueError):
    """A sweep or trial was asked for outside its conditions (what was expected, found)."""


# ------------------------------------------------------------------ the experiment

@dataclass(frozen=True, slots=True)
class TrialSetup:
    """Everything of one simulated seed-001 run except the gains and the random seed (SI).

    Robot (seed 001): ``wheel_radius_m`` 0.05 (10 cm wheels), ``pulses_per_rev`` 80;
    ``half_track_m`` is not given by the seed (0.15 assumed). Experiment (model.md §4.5):
    straight line along +x of ``line_length_m`` 5.0 at ``speed_pulses_s`` 80 (31.415 cm/s),
    the robot at rest at t = 0. Loop: ``control_period_s``, ``physics_dt_s``, ``actuator_lag_s``
    (first-order wheel response), ``max_wheel_pulses_s`` (motor limit), ``window_s`` (speed-sampling
    window). ``actuator_lag_s`` 0.25 is :func:`calibrate_actuator_lag` (0.256 s) rounded: the lag
    that puts the sampled loop's stability edge where the seed saw it (K_theta 0.10, K_y just above
    0.008). Run-to-run variation, drawn from the run's seed: placement error of the robot against
    the reference start (``placement_sigma_m`` along and across the line, ``placement_sigma_rad`` in
    heading; the predictive model starts at the placed pose), per-wheel gain error
    (``wheel_gain_sigma``, relative), a coloured per-wheel speed disturbance (``wheel_noise_sigma``
    relative to the cruise wheel rate, correlation time ``wheel_noise_tau_s``) and the encoders'
    initial phase.
    """

    wheel_radius_m: float = 0.05
    half_track_m: float = 0.15
    pulses_per_rev: int = 80
    line_length_m: float = 5.0
    speed_pulses_s: float = 80.0
    control_period_s: float = 0.1
    physics_dt_s: float = 0.01
    actuator_lag_s: float = 0.25
    max_wheel_pulses_s: float = 160.0
    window_s: float = 1.0
    placement_sigma_m: float = 0.01
    placement_sigma_rad: float = math.radians(2.0)
    wheel_gain_sigma: float = 0.01
    wheel_noise_sigma: float = 0.02
    wheel_noise_tau_s: float = 0.5

    def __post_init__(self) -> None:
        positive = ("wheel_radius_m", "half_track_m", "pulses_per_rev", "line_length_m",
                    "speed_pulses_s", "control_period_s", "physics_dt_s", "max_wheel_pulses_s",
                    "window_s", "wheel_noise_tau_s")
        for name in positive:
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise TuningError(f"TrialSetup.{name}: expected a finite number > 0, found {v!r}")
        for name in ("actuator_lag_s", "placement_sigma_m", "placement_sigma_rad",
                     "wheel_gain_sigma", "wheel_noise_sigma"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v >= 0):
                raise TuningError(f"TrialSetup.{name}: expected a finite number >= 0, "
                                  f"found {v!r}")
        ratio = self.control_period_s / self.physics_dt_s
        if abs(ratio - round(ratio)) > 1e-9 or round(ratio) < 1:
            raise TuningError(f"TrialSetup: expected control_period_s a whole multiple of "
                              f"physics_dt_s, found {self.control_period_s} / "
                              f"{self.physics_dt_s}")
        wr = self.window_s / self.control_period_s
        if abs(wr - round(wr)) > 1e-9:
            raise TuningError(f"TrialSetup: expected window_s a whole multiple of "
                              f"control_period_s, found {self.window_s} / "
                              f"{self.control_period_s}")

    @property
    def pulse_m(self) -> float:
        """Distance rolled per encoder pulse (0.3927 cm for the seed robot)."""
        return 2.0 * math.pi * self.wheel_radius_m / self.pulses_per_rev

    @property
    def speed_m_s(self) -> float:
        """Reference speed v_r (0.31416 m/s at 80 pulses/s)."""
        return self.speed_pulses_s * self.pulse_m

    @property
    def duration_s(self) -> float:
        """Time for the reference to cover the line (15.92 s)."""
        return self.line_length_m / self.speed_m_s

    def with_(self, **changes: float) -> TrialSetup:
        """A copy with some fields changed (for sensitivity studies)."""
        # float values for float fields; mypy's replace() check also matches them against the
        # one int field (pulses_per_rev), which no caller varies
        return replace(self, **changes)  # type: ignore[arg-type]


@dataclass(frozen=True, slots=True)
class Trial:
    """One simulated run (arrays over the control ticks t_k = k T, k = 0..n-1).

    ``pose`` true axle pose (n, 3), ``pose_pred`` the predictive model's (n, 3), ``error``
    (x_e, y_e, th_e) of the reference against the predicted posture (n, 3); ``v``, ``w`` the
    commands of the law (m/s, rad/s) and ``v_r``, ``w_r`` the reference's; ``counts`` encoder
    counts (n, 2: right, left); ``pulses_s`` (M, 2) pulses counted over the last window at
    each tick from t = window_s on, in pulses/s; ``t_window`` their times.
    The three §4.5 error signals are properties.
    """

    t: np.ndarray
    pose: np.ndarray
    pose_pred: np.ndarray
    error: np.ndarray
    v: np.ndarray
    w: np.ndarray
    v_r: float
    w_r: float
    counts: np.ndarray
    t_window: np.ndarray
    pulses_s: np.ndarray
    target_pulses_s: float

    @property
    def e_omega(self) -> np.ndarray:
        """e_w(k) = w(k) - w_r(k), rad/s (seed eq. 17)."""
        return self.w - self.w_r

    @property
    def e_u(self) -> np.ndarray:
        """e_u(k) = u(k) - u_r(k), m/s (seed eq. 18)."""
        return self.v - self.v_r

    @property
    def e_wheel(self) -> np.ndarray:
        """e(k) = 80 - n(k) pulses/s for (right, left), shape (M, 2) (seed's wheel rotation)."""
        return self.target_pulses_s - self.pulses_s


def _ou_noise(rng: np.random.Generator, n: int, dt: float, tau: float, sigma: float
              ) -> np.ndarray:
    """Stationary Ornstein-Uhlenbeck samples (n, 2), exact discretisation."""
    out = np.zeros((n, 2))
    if sigma == 0.0:
        return out
    a = math.exp(-dt / tau)
    q = sigma * math.sqrt(1.0 - a * a)
    xi = rng.standard_normal((n, 2))
    x = sigma * xi[0]
    for k in range(n):
        out[k] = x
        x = a * x + q * xi[k]
    return out


def simulate_trial(gains: KanayamaGains, setup: TrialSetup | None = None, seed: int = 0
                   ) -> Trial:
    """One seed-001 run with the given gains; deterministic in ``seed``.

    The random draws (placement, wheel gains, disturbance, encoder phase) depend on
    ``seed`` and ``setup`` only, never on the gains: runs with the same seed see the same
    disturbances under every gain setting (common random numbers).
    """
    s = setup if setup is not None else TrialSetup()
    rng = np.random.default_rng(seed)
    r, b = s.wheel_radius_m, s.half_track_m
    rad_per_pulse = 2.0 * math.pi / s.pulses_per_rev
    v_r, w_r = s.speed_m_s, 0.0
    cruise = v_r / r                                    # wheel rate, rad/s (2 pi)
    max_rate = s.max_wheel_pulses_s * rad_per_pulse
    dt = s.physics_dt_s
    sub = round(s.control_period_s / dt)
    t_ctl = s.control_period_s
    n_ticks = math.floor(s.duration_s / t_ctl + 1e-9) + 1
    # run-to-run variation, in a fixed order of draws
    place = rng.standard_normal(3) * np.array(
        [s.placement_sigma_m, s.placement_sigma_m, s.placement_sigma_rad])
    gain = 1.0 + s.wheel_gain_sigma * rng.standard_normal(2)
    phase = rng.random(2)                               # encoder phase, in pulses
    noise = _ou_noise(rng, n_ticks * sub, dt, s.wheel_noise_tau_s,
                      s.wheel_noise_sigma * cruise)
    lag = math.exp(-dt / s.actuator_lag_s) if s.actuator_lag_s > 0 else 0.0

    pose = (float(place[0]), float(place[1]), float(place[2]))
    pred = pose                                         # the placement is measured
    rates = [0.0, 0.0]                                  # lagged wheel rates (R, L), rad/s
    angle = [phase[0] * rad_per_pulse, phase[1] * rad_per_pulse]
    counts_prev = [math.floor(a / rad_per_pulse) for a in angle]

    t = np.arange(n_ticks) * t_ctl
    out_pose = np.empty((n_ticks, 3))
    out_pred = np.empty((n_ticks, 3))
    out_err = np.empty((n_ticks, 3))
    out_v = np.empty(n_ticks)
    out_w = np.empty(n_ticks)
    out_counts = np.empty((n_ticks, 2))
    j = 0
    for k in range(n_ticks):
        counts = [math.floor(a / rad_per_pulse) for a in angle]
        if k > 0:   # predictive model: the arc of the speeds measured over the last period
            u_r = (counts[0] - counts_prev[0]) * s.pulse_m / t_ctl
            u_l = (counts[1] - counts_prev[1]) * s.pulse_m / t_ctl
            pred = arc_update(pred, 0.5 * (u_r + u_l), (u_r - u_l) / (2.0 * b), t_ctl)
        counts_prev = counts
        e = tracking_error((v_r * t[k], 0.0, 0.0), pred)
        v, w = kanayama_law(e, v_r, w_r, gains)
        out_pose[k], out_pred[k], out_err[k] = pose, pred, e
        out_v[k], out_w[k] = v, w
        out_counts[k] = counts
        cmd = (min(max((v + b * w) / r, -max_rate), max_rate),
               min(max((v - b * w) / r, -max_rate), max_rate))
        for _ in range(sub):  # plant over one control period
            wr_true = rates[0] * gain[0] + noise[j, 0]
            wl_true = rates[1] * gain[1] + noise[j, 1]
            j += 1
            pose = arc_update(pose, 0.5 * r * (wr_true + wl_true),
                              r * (wr_true - wl_true) / (2.0 * b), dt)
            angle[0] += wr_true * dt
            angle[1] += wl_true * dt
            rates[0] = cmd[0] + (rates[0] - cmd[0]) * lag
            rates[1] = cmd[1] + (rates[1] - cmd[1]) * lag
    wn = round(s.window_s / t_ctl)
    pulses = (out_counts[wn:] - out_counts[:-wn]) / s.window_s
    return Trial(t, out_pose, out_pred, out_err, out_v, out_w, v_r, w_r, out_counts,
                 t[wn:], pulses, s.speed_pulses_s)


# ------------------------------------------------------------------ linear stability

def _expm(a: np.ndarray) -> np.ndarray:
    """Matrix exponential (scaling and squaring of a Taylor series; small matrices)."""
    norm = float(np.linalg.norm(a, 1))
    sq = max(0, math.ceil(math.log2(norm)) + 1) if norm > 0 else 0
    a2 = a / 2.0 ** sq
    out = np.eye(len(a))
    term = np.eye(len(a))
    for k in range(1, 20):
        term = term @ a2 / k
        out = out + term
    for _ in range(sq):
        out = out @ out
    return out


def lateral_spectral_radius(gains: KanayamaGains, setup: TrialSetup | None = None) -> float:
    """Spectral radius of the sampled lateral loop linearised at zero error on the line.

    States: lateral offset y, heading th, actual turn rate w_a (first-order lag
    ``actuator_lag_s`` towards the command); the command w_c = -v_r (K_y y + K_th th) is
    computed every ``control_period_s`` and held (the discrete counterpart of model.md §4.3's
    s^2 + v_r K_th s + v_r^2 K_y). < 1: stable; >= 1: the loop oscillates or diverges. No
    quantisation, noise or saturation.
    """
    s = setup if setup is not None else TrialSetup()
    v_r, tau, t = s.speed_m_s, s.actuator_lag_s, s.control_period_s
    if tau > 0:
        m = np.zeros((4, 4))
        m[0, 1] = v_r
        m[1, 2] = 1.0
        m[2, 2] = -1.0 / tau
        m[2, 3] = 1.0 / tau
        e = _expm(m * t)
        ad, bd = e[:3, :3], e[:3, 3]
    else:   # the turn rate follows the command at once
        m = np.zeros((3, 3))
        m[0, 1] = v_r
        m[1, 2] = 1.0
        e = _expm(m * t)
        ad = np.array([[1.0, v_r * t, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 0.0]])
        bd = np.array([e[0, 2], t, 1.0])
    k = -v_r * np.array([gains.k_y, gains.k_theta, 0.0])
    return float(max(abs(np.linalg.eigvals(ad + np.outer(bd, k)))))


def calibrate_actuator_lag(edge: tuple[float, float] = (0.10, 0.009),
                           setup: TrialSetup | None = None, *, lo_s: float = 0.01,
                           hi_s: float = 1.0) -> float:
    """The actuator lag (s) that puts the linearised loop's stability edge at ``edge``
    = (K_theta per cm, K_y per cm^2): the seed reports K_theta > 0.1 or K_y > 0.008 unstable
    (model.md §4.5), so by default the loop is made marginal at (0.10, 0.009). Bisection on
    :func:`lateral_spectral_radius`."""
    s = setup if setup is not None else TrialSetup()
    g = KanayamaGains.from_cm(0.27, edge[1], edge[0])

    def rho(tau: float) -> float:
        return lateral_spectral_radius(g, s.with_(actuator_lag_s=tau))

    if not (rho(lo_s) < 1.0 <= rho(hi_s)):
        raise TuningError(f"calibrate_actuator_lag: expected the loop at {edge} stable at "
                          f"{lo_s} s and unstable at {hi_s} s, found spectral radii "
                          f"{rho(lo_s):.4f} and {rho(hi_s):.4f}")
    lo, hi = lo_s, hi_s
    for _ in range(50):
        mid = 0.5 * (lo + hi)
        if rho(mid) >= 1.0:
            hi = mid
        else:
            lo = mid
    return 0.5 * (lo + hi)


# ------------------------------------------------------------------ one setting, a sweep

@dataclass(frozen=True, slots=True, order=True)
class GridPoint:
    """A gain setting in seed 001's cm units (K_x 1/s, K_y 1/cm^2, K_theta 1/cm)."""

    k_theta_per_cm: float
    k_y_per_cm2: float
    k_x: float

    @property
    def gains(self) -> KanayamaGains:
        """The same setting in SI (model.md §4.2)."""
        return KanayamaGains.from_cm(self.k_x, self.k_y_per_cm2, self.k_theta_per_cm)

    def label(self) -> str:
        return (f"K_th={self.k_theta_per_cm:g} K_y={self.k_y_per_cm2:g} "
                f"K_x={self.k_x:g}")


@dataclass(frozen=True, slots=True)
class SettingResult:
    """RMSEs of one setting over its runs (seed eq. 16, ``control.kanayama.rmse``).

    ``omega`` rad/s (e_w), ``u`` m/s (e_u), ``wheel_r`` / ``wheel_l`` pulses/s (80 - n per
    wheel), ``wheel`` both wheels pooled; ``max_abs_y_end_m``: the largest |y_e| of the
    predictive model over the last ``settle_s`` of any run; ``peak_pulses_s`` the highest
    windowed wheel count seen; ``stable``: every run ends with |y_e| < 2 cm and |th_e| < 5°.
    """

    point: GridPoint
    runs: int
    omega: float
    u: float
    wheel_r: float
    wheel_l: float
    wheel: float
    max_abs_y_end_m: float
    peak_pulses_s: float
    stable: bool

    def metric(self, name: str) -> float:
        if name not in METRICS:
            raise TuningError(f"metric: expected one of {METRICS}, found {name!r}")
        return float(getattr(self, name))


def _cut(tr: Trial, from_s: float) -> Trial:
    """The trial with its samples before ``from_s`` dropped."""
    if from_s <= 0.0:
        return tr
    k = tr.t >= from_s - 1e-9
    kw = tr.t_window >= from_s - 1e-9
    return replace(tr, t=tr.t[k], pose=tr.pose[k], pose_pred=tr.pose_pred[k],
                   error=tr.error[k], v=tr.v[k], w=tr.w[k], counts=tr.counts[k],
                   t_window=tr.t_window[kw], pulses_s=tr.pulses_s[kw])


def run_setting(point: GridPoint, setup: TrialSetup | None = None, *, runs: int = 3,
                seed: int = 0, settle_s: float = 3.0, from_s: float = 0.0) -> SettingResult:
    """Run ``runs`` trials of one setting (seeds ``seed``, ``seed`` + 1, ...) and their RMSEs.

    ``from_s``: only samples at t >= from_s enter the RMSEs (0: the whole run, start from
    rest included, as in the seed's experiment)."""
    if runs < 1:
        raise TuningError(f"run_setting: expected runs >= 1, found {runs}")
    s = setup if setup is not None else TrialSetup()
    if not (0.0 <= from_s < s.duration_s - s.window_s):
        raise TuningError(f"run_setting: expected 0 <= from_s < {s.duration_s - s.window_s:.2f}"
                          f" s (a full speed window before the end), found {from_s!r}")
    trials = [_cut(simulate_trial(point.gains, s, seed + i), from_s) for i in range(runs)]
    n_end = max(1, round(settle_s / s.control_period_s))
    y_end = max(float(np.max(np.abs(tr.error[-n_end:, 1]))) for tr in trials)
    th_end = max(float(np.max(np.abs(tr.error[-n_end:, 2]))) for tr in trials)
    res = SettingResult(
        point=point, runs=runs,
        omega=rmse([tr.e_omega for tr in trials]),
        u=rmse([tr.e_u for tr in trials]),
        wheel_r=rmse([tr.e_wheel[:, 0] for tr in trials]),
        wheel_l=rmse([tr.e_wheel[:, 1] for tr in trials]),
        wheel=rmse([tr.e_wheel.ravel() for tr in trials]),
        max_abs_y_end_m=y_end,
        peak_pulses_s=max(float(np.max(tr.pulses_s)) for tr in trials),
        stable=bool(y_end < 0.02 and th_end < math.radians(5.0)),
    )
    log.debug("tuning_setting", point=point.label(), wheel=res.wheel, omega=res.omega)
    return res


@dataclass(frozen=True, slots=True)
class SweepResult:
    """The results of :func:`sweep`, in the order of the points given."""

    results: tuple[SettingResult, ...]
    setup: TrialSetup
    seed: int

    @property
    def total_runs(self) -> int:
        return sum(r.runs for r in self.results)

    def argmin(self, metric: str = "wheel") -> SettingResult:
        """The setting with the smallest RMSE of ``metric`` (first of equals)."""
        if not self.results:
            raise TuningError("argmin: expected at least one setting, found none")
        return min(self.results, key=lambda r: r.metric(metric))

    def ranked(self, metric: str = "wheel") -> list[SettingResult]:
        return sorted(self.results, key=lambda r: r.metric(metric))

    def lookup(self, point: GridPoint) -> SettingResult:
        for r in self.results:
            if _same(r.point, point):
                return r
        raise TuningError(f"lookup: expected a swept point, found {point.label()}")

    def table(self) -> str:
        """Markdown table, one row per setting."""
        rows = [("| K_θ (cm⁻¹) | K_y (cm⁻²) | K_x (s⁻¹) | e_ω RMSE (rad/s) | e_u RMSE (cm/s) "
                "| wheel R | wheel L | wheel both (pulses/s) | stable |"),
                "|---|---|---|---|---|---|---|---|---|"]
        for r in self.results:
            p = r.point
            rows.append(f"| {p.k_theta_per_cm:g} | {p.k_y_per_cm2:g} | {p.k_x:g} | "
                        f"{r.omega:.4f} | {100 * r.u:.3f} | {r.wheel_r:.3f} | "
                        f"{r.wheel_l:.3f} | {r.wheel:.3f} | {'yes' if r.stable else 'NO'} |")
        return "\n".join(rows)

    def surface(self, thetas: Sequence[float], kys: Sequence[float], metric: str = "wheel",
                fmt: str = "{:.3f}") -> str:
        """Markdown grid of ``metric`` over (K_theta rows, K_y columns); the minimum bold."""
        best = self.argmin(metric)
        head = "| K_θ \\ K_y | " + " | ".join(f"{k:g}" for k in kys) + " |"
        rows = [head, "|---" * (len(kys) + 1) + "|"]
        for th in thetas:
            cells = []
            for ky in kys:
                m = [r for r in self.results if math.isclose(r.point.k_theta_per_cm, th)
                     and math.isclose(r.point.k_y_per_cm2, ky)]
                if not m:
                    cells.append("–")
                    continue
                txt = fmt.format(m[0].metric(metric)) + ("" if m[0].stable else " ✗")
                cells.append(f"**{txt}**" if m[0] is best else txt)
            rows.append(f"| {th:g} | " + " | ".join(cells) + " |")
        return "\n".join(rows)


def _same(a: GridPoint, b: GridPoint) -> bool:
    return (math.isclose(a.k_theta_per_cm, b.k_theta_per_cm)
            and math.isclose(a.k_y_per_cm2, b.k_y_per_cm2) and math.isclose(a.k_x, b.k_x))


def sweep(points: Iterable[GridPoint], setup: TrialSetup | None = None, *, runs: int = 3,
          seed: int = 0, from_s: float = 0.0) -> SweepResult:
    """Every point, ``runs`` seeded trials each (the same seeds for every point)."""
    s = setup if setup is not None else TrialSetup()
    results = tuple(run_setting(p, s, runs=runs, seed=seed, from_s=from_s) for p in points)
    return SweepResult(results, s, seed)


# ------------------------------------------------------------------ the seed's procedure

def _frange(lo: float, hi: float, step: float) -> tuple[float, ...]:
    n = round((hi - lo) / step)
    return tuple(round(lo + i * step, 10) for i in range(n + 1))


def seed001_grid() -> tuple[tuple[float, ...], tuple[float, ...], tuple[float, ...]]:
    """(K_theta values, K_y values, K_x values) of model.md §4.5 (cm units):
    0.01..0.10 (10), 0.001..0.008 (8), 0.25..0.35 (11)."""
    return _frange(0.01, 0.10, 0.01), _frange(0.001, 0.008, 0.001), _frange(0.25, 0.35, 0.01)


@dataclass(frozen=True, slots=True)
class Seed001Sweep:
    """Result of :func:`run_seed001_sweep`.

    ``surface``: the (K_theta, K_y) stage at ``k_x_stage1``; ``candidates``: its
    ``n_candidates`` best settings by e_w RMSE (the seed's Fig. 4 step); ``chosen``: the
    candidate with the least wheel-rotation RMSE (the seed's Fig. 5 step);
    ``surface_min``: the least wheel-rotation RMSE over the whole surface; ``kx_line``: the
    K_x stage at the chosen (K_theta, K_y); ``kx_chosen`` its wheel-rotation minimum.
    """

    surface: SweepResult
    kx_line: SweepResult
    thetas: tuple[float, ...]
    kys: tuple[float, ...]
    kxs: tuple[float, ...]
    k_x_stage1: float
    candidates: tuple[SettingResult, ...]
    chosen: SettingResult
    surface_min: SettingResult
    kx_chosen: SettingResult
    kx_line_omega_min: SettingResult = field(compare=False)

    @property
    def total_runs(self) -> int:
        return self.surface.total_runs + self.kx_line.total_runs


def run_seed001_sweep(setup: TrialSetup | None = None, *, runs: int = 3, seed: int = 0,
                      k_x_stage1: float = 0.30, n_candidates: int = 4,
                      thetas: Sequence[float] | None = None, kys: Sequence[float] | None = None,
                      kxs: Sequence[float] | None = None, from_s: float = 0.0
                      ) -> Seed001Sweep:
    """The seed's two stages (model.md §4.5): 80 settings x ``runs``, then 11 x ``runs``.

    Stage 1 holds K_x at ``k_x_stage1`` (the seed does not say its value; the middle of its
    later range by default). Stage 2 sweeps K_x at the (K_theta, K_y) chosen in stage 1
    (least wheel-rotation RMSE among the ``n_candidates`` best by e_w RMSE, as the seed does).
    Smaller grids may be passed for tests; ``from_s`` as in :func:`run_setting`.
    """
    g_th, g_ky, g_kx = seed001_grid()
    th = tuple(thetas) if thetas is not None else g_th
    ky = tuple(kys) if kys is not None else g_ky
    kx = tuple(kxs) if kxs is not None else g_kx
    s = setup if setup is not None else TrialSetup()
    surf = sweep([GridPoint(a, c, k_x_stage1) for a in th for c in ky], s, runs=runs, seed=seed,
                 from_s=from_s)
    cands = tuple(surf.ranked("omega")[:max(1, n_candidates)])
    chosen = min(cands, key=lambda r: r.wheel)
    line = sweep([GridPoint(chosen.point.k_theta_per_cm, chosen.point.k_y_per_cm2, k)
                  for k in kx], s, runs=runs, seed=seed, from_s=from_s)
    return Seed001Sweep(surf, line, th, ky, kx, k_x_stage1, cands, chosen, surf.argmin("wheel"),
                        line.argmin("wheel"), line.argmin("u"))
