"""The Kanayama kinematic tracking controller (seed 001; model.md §4).

Owns: the posture error of §4.1, the control law, its gains in SI (§4.2), the stability
conditions (§4.3), the Lyapunov function and the poles of the linearised error dynamics
(§4.3, model.md §7.4 item 21), the RMSE of §4.5, the exact arc update of §4.4 and a
kinematic closed-loop simulator built on it, plus :class:`KanayamaController`, the loop-facing
object (``reset`` / ``update -> (v, w)``, pinned in ``docs/interfaces.md``).

The tracked point is the axle midpoint A (seed 001's posture is the robot's rotation
centre). The law itself is unit-agnostic: gains in cm units with lengths in cm give the same
motion as SI gains with lengths in m (model.md §7.4 item 23).

Imports: numpy, structlog, ``control.safety`` (limits), ``control.references`` (``RefSample``).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Protocol

import numpy as np
import numpy.typing as npt
import structlog

from powerbot.arcos.angles import wrap_angle
from powerbot.control.errors import ControlError
from powerbot.control.references import RefSample
from powerbot.control.safety import Limits, SafetyGate

if TYPE_CHECKING:
    from powerbot.control.loop import Reference

__all__ = [
    "ControllerError",
    "GainsConfig",
    "KanayamaController",
    "KanayamaGains",
    "KinematicRun",
    "arc_update",
    "damping_ratio",
    "kanayama_law",
    "linearization_poles",
    "lyapunov",
    "natural_frequency",
    "rmse",
    "simulate_kinematic",
    "tracking_error",
    "wrap_angle",
]

log = structlog.get_logger(__name__)

Pose = tuple[float, float, float]


class ControllerError(ControlError, ValueError):
    """A controller was built or driven outside its conditions (what was expected, what
    was found). Shared by the Kanayama and linearizing controllers."""


class GainsConfig(Protocol):
    """The gains as the configuration holds them (``app.config.KanayamaGains``; control does
    not import the application)."""

    @property
    def kx(self) -> float: ...
    @property
    def ky(self) -> float: ...
    @property
    def kth(self) -> float: ...


@dataclass(frozen=True, slots=True)
class KanayamaGains:
    """Gains of the law (units in SI; model.md §4.2 converts seed 001's cm values).

    Attributes:
        k_x: longitudinal gain, 1/s (seed 0.27).
        k_y: lateral gain, 1/m^2 (seed 0.003 cm^-2 = 30 m^-2).
        k_theta: heading gain, 1/m (seed 0.06 cm^-1 = 6 m^-1).

    Kanayama's stability result needs all three > 0 (model.md §4.3): checked here.
    """

    k_x: float = 0.27
    k_y: float = 30.0
    k_theta: float = 6.0

    def __post_init__(self) -> None:
        for name in ("k_x", "k_y", "k_theta"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise ControllerError(f"KanayamaGains.{name}: expected a finite number > 0 "
                                      f"(Kanayama's stability condition), found {v!r}")

    @classmethod
    def from_cm(cls, k_x: float = 0.27, k_y_per_cm2: float = 0.003,
                k_theta_per_cm: float = 0.06) -> KanayamaGains:
        """Gains given in seed 001's cm units, converted to SI."""
        return cls(k_x, k_y_per_cm2 * 1e4, k_theta_per_cm * 1e2)

    def in_length_unit(self, metres_per_unit: float) -> KanayamaGains:
        """The same gains for lengths measured in a unit of ``metres_per_unit`` m (0.01: cm)."""
        s = metres_per_unit
        return KanayamaGains(self.k_x, self.k_y * s * s, self.k_theta * s)

    @classmethod
    def from_config(cls, cfg: GainsConfig) -> KanayamaGains:
        """From ``control.config.KanayamaGains`` (fields ``kx, ky, kth``)."""
        return cls(float(cfg.kx), float(cfg.ky), float(cfg.kth))


# ------------------------------------------------------------------ equations of §4

def tracking_error(ref_pose: Pose, pose: Pose) -> Pose:
    """Posture error (x_e, y_e, th_e) in the robot frame (model.md §4.1)."""
    xr, yr, thr = ref_pose
    xc, yc, thc = pose
    dx, dy = xr - xc, yr - yc
    c, s = math.cos(thc), math.sin(thc)
    return (c * dx + s * dy, -s * dx + c * dy, wrap_angle(thr - thc))


def kanayama_law(error: Pose, v_r: float, w_r: float, gains: KanayamaGains
                 ) -> tuple[float, float]:
    """v = v_r cos th_e + K_x x_e; w = w_r + v_r (K_y y_e + K_th sin th_e) (model.md §4.1)."""
    x_e, y_e, th_e = error
    v = v_r * math.cos(th_e) + gains.k_x * x_e
    w = w_r + v_r * (gains.k_y * y_e + gains.k_theta * math.sin(th_e))
    return v, w


def lyapunov(error: Pose, k_y: float) -> float:
    """V = (x_e^2 + y_e^2)/2 + (1 - cos th_e)/K_y (model.md §4.3)."""
    x_e, y_e, th_e = error
    return 0.5 * (x_e * x_e + y_e * y_e) + (1.0 - math.cos(th_e)) / k_y


def linearization_poles(gains: KanayamaGains, v_r: float) -> tuple[complex, complex, complex]:
    """Poles of the error dynamics linearised at zero error, constant v_r, w_r = 0:
    -K_x and the roots of s^2 + v_r K_th s + v_r^2 K_y (model.md §4.3, §7.4 item 21)."""
    a, b = v_r * gains.k_theta, v_r * v_r * gains.k_y
    disc = complex(a * a - 4 * b) ** 0.5
    return (complex(-gains.k_x), (-a + disc) / 2, (-a - disc) / 2)


def natural_frequency(gains: KanayamaGains, v_r: float) -> float:
    """omega_n = v_r sqrt(K_y) of the lateral pair, rad/s."""
    return abs(v_r) * math.sqrt(gains.k_y)


def damping_ratio(gains: KanayamaGains) -> float:
    """zeta = K_th / (2 sqrt(K_y)), independent of v_r; 1 at K_y = K_th^2/4."""
    return gains.k_theta / (2.0 * math.sqrt(gains.k_y))


def rmse(runs: Sequence[npt.ArrayLike]) -> float:
    """Seed 001's RMSE over m repeated runs (model.md §4.5):
    sqrt( (1/m) sum_i (1/N_i) sum_k e_i(k)^2 )."""
    if len(runs) == 0:
        raise ValueError("rmse: expected at least one run, found none")
    means = []
    for i, run in enumerate(runs):
        e = np.asarray(run, dtype=float)
        if e.size == 0:
            raise ValueError(f"rmse: run {i} is empty")
        means.append(float(np.mean(e * e)))
    return math.sqrt(sum(means) / len(means))


def arc_update(pose: Pose, v: float, w: float, dt: float) -> Pose:
    """Exact pose after ``dt`` at constant (v, w): the arc of model.md §4.4.

    Written as the chord, x += v dt sinc(dth/2) cos(th + dth/2) (same for y with sin),
    which equals x0 + R [sin(th0 + dth) - sin th0] with R = v/w but has no cancellation for
    small w and needs no straight-line branch. Heading is not wrapped.
    """
    x, y, th = pose
    half = 0.5 * w * dt
    sinc = 1.0 - half * half / 6.0 if abs(half) < 1e-4 else math.sin(half) / half
    chord = v * dt * sinc
    mid = th + half
    return (x + chord * math.cos(mid), y + chord * math.sin(mid), th + 2.0 * half)


@dataclass(frozen=True, slots=True)
class KinematicRun:
    """Result of :func:`simulate_kinematic` (lengths in the caller's unit).

    Arrays of n + 1 samples: ``t``; ``pose`` (n+1, 3) axle posture; ``ref`` (n+1, 3);
    ``error`` (n+1, 3) = (x_e, y_e, th_e); ``v``, ``w`` the commands applied over
    [t_k, t_k+1) (last sample: the command that would follow); ``lyapunov``.
    """

    t: np.ndarray
    pose: np.ndarray
    ref: np.ndarray
    error: np.ndarray
    v: np.ndarray
    w: np.ndarray
    lyapunov: np.ndarray


def simulate_kinematic(reference: Reference, pose0: Pose, gains: KanayamaGains, *, dt_s: float,
                       duration_s: float) -> KinematicRun:
    """Closed loop of the law on a unicycle, integrated with the exact arc update.

    The command is computed at t_k from the error at t_k and held over [t_k, t_k + dt]
    (seed 001's predictive model, model.md §4.4). ``reference`` is a
    ``control.loop.Reference``; the units are whatever the reference and gains use.
    """
    n = int(duration_s / dt_s + 0.5)
    t = np.arange(n + 1) * dt_s
    pose = np.empty((n + 1, 3))
    ref = np.empty((n + 1, 3))
    err = np.empty((n + 1, 3))
    v = np.empty(n + 1)
    w = np.empty(n + 1)
    lyap = np.empty(n + 1)
    p = (float(pose0[0]), float(pose0[1]), float(pose0[2]))
    for k in range(n + 1):
        s = reference.sample(float(t[k]))
        e = tracking_error((s.x_m, s.y_m, s.th_rad), p)
        vk, wk = kanayama_law(e, s.v_m_s, s.w_rad_s, gains)
        pose[k] = p
        ref[k] = (s.x_m, s.y_m, s.th_rad)
        err[k] = e
        v[k], w[k] = vk, wk
        lyap[k] = lyapunov(e, gains.k_y)
        p = arc_update(p, vk, wk, dt_s)
    return KinematicRun(t, pose, ref, err, v, w, lyap)


# ------------------------------------------------------------------ loop-facing controller

class KanayamaController:
    """Kanayama tracking of a reference posture by the axle midpoint; outputs (v, w).

    Args:
        gains: SI gains (default: seed 001's, converted).
        limits: optional :class:`arcos.limits.Limits`; each command is clamped to the
            speed bounds and rate-limited against the previous command with them, every
            clamp counted (``saturations``) and logged (``control.safety.SafetyGate``).
            ``None``: no clamping here (the loop's own gate still applies).
        wheel_radius_m, half_track_m: for :meth:`wheel_setpoints` only.
        on_reverse: what to do when the reference asks for v_r < 0, where the law loses its
            stability guarantee (model.md §4.3): ``"error"`` raises
            :class:`ControllerError`, ``"warn"`` logs once and carries on.

    The controller is kinematic: ``update`` ignores ``wheel_rates`` (kept for the common
    interface). When the reference reports ``finished`` it returns (0, 0) and sets
    ``finished``.
    """

    kind = "kanayama"

    def __init__(self, gains: KanayamaGains | None = None, *, limits: Limits | None = None,
                 wheel_radius_m: float = 0.135, half_track_m: float = 0.313,
                 on_reverse: str = "error") -> None:
        if on_reverse not in ("error", "warn"):
            raise ControllerError(f"on_reverse: expected 'error' or 'warn', found {on_reverse!r}")
        self.gains = gains if gains is not None else KanayamaGains()
        self.limits = limits
        self._gate = SafetyGate(limits) if limits is not None else None
        self.wheel_radius_m = float(wheel_radius_m)
        self.half_track_m = float(half_track_m)
        self.on_reverse = on_reverse
        self.finished = False
        self.last_error: Pose = (0.0, 0.0, 0.0)
        self.last_command: tuple[float, float] = (0.0, 0.0)
        #: the last update's command before this controller's own clamp, and the clamps
        self.last_request: tuple[float, float] = (0.0, 0.0)
        self.last_clamps: tuple[str, ...] = ()
        self._warned_reverse = False
        self._warned_rest = False

    @property
    def saturations(self) -> int:
        """Number of clamps applied so far (all kinds)."""
        return self._gate.total if self._gate is not None else 0

    @property
    def saturation_counts(self) -> dict[str, int]:
        return dict(self._gate.counts) if self._gate is not None else {}

    def reset(self, t_s: float, pose: Pose, wheel_rates: tuple[float, float]) -> None:
        """Start (or restart) tracking; the previous command is taken as the robot's
        current body rates (for the rate limits)."""
        self.finished = False
        r, b = self.wheel_radius_m, self.half_track_m
        v0 = r * (wheel_rates[0] + wheel_rates[1]) / 2
        w0 = r * (wheel_rates[0] - wheel_rates[1]) / (2 * b)
        if self._gate is not None:
            self._gate.reset(v0, w0)
        self.last_command = (v0, w0)

    def command(self, pose: Pose, ref: RefSample) -> tuple[float, float]:
        """The unclamped law at one instant (no state change except diagnostics)."""
        e = tracking_error((ref.x_m, ref.y_m, ref.th_rad), pose)
        self.last_error = e
        return kanayama_law(e, ref.v_m_s, ref.w_rad_s, self.gains)

    def update(self, t_s: float, dt_s: float, pose: Pose, wheel_rates: tuple[float, float],
               ref: RefSample) -> tuple[float, float]:
        """One control step: (v, w) in m/s, rad/s for the axle pose and reference."""
        if ref.finished:
            if not self.finished:
                log.info("reference_finished", controller=self.kind, t_s=t_s)
            self.finished = True
            if self._gate is not None:
                self._gate.reset()
            self.last_command = (0.0, 0.0)
            self.last_request, self.last_clamps = (0.0, 0.0), ()
            return (0.0, 0.0)
        if ref.v_m_s < 0:
            if self.on_reverse == "error":
                raise ControllerError(f"Kanayama law: expected v_r >= 0 (forward motion, "
                                      f"model.md §4.3), found v_r = {ref.v_m_s!r} at t = {t_s}")
            if not self._warned_reverse:
                log.warning("kanayama_reverse_reference", v_r=ref.v_m_s, t_s=t_s)
                self._warned_reverse = True
        elif ref.v_m_s == 0 and not self._warned_rest:
            log.info("kanayama_reference_at_rest", t_s=t_s,
                     note="v_r = 0: lateral error is not corrected")
            self._warned_rest = True
        v, w = self.command(pose, ref)
        self.last_request, self.last_clamps = (v, w), ()
        if self._gate is not None:
            res = self._gate.apply(v, w, dt_s)
            v, w = res.v, res.w
            self.last_clamps = res.clamps
        self.last_command = (v, w)
        return (v, w)

    def controlled_point(self, pose: Pose) -> tuple[float, float]:
        """The point tracked: the axle midpoint itself (for tick records)."""
        return (pose[0], pose[1])

    def command_sent(self, v_m_s: float, w_rad_s: float) -> None:
        """What was actually sent; the rate limits continue from it. Optional for callers."""
        if self._gate is not None:
            self._gate.reset(v_m_s, w_rad_s)
        self.last_command = (v_m_s, w_rad_s)

    def wheel_setpoints(self, v: float, w: float) -> tuple[float, float]:
        """(w_R, w_L) = ((v + b w)/r, (v - b w)/r) (model.md §4.1)."""
        r, b = self.wheel_radius_m, self.half_track_m
        return ((v + b * w) / r, (v - b * w) / r)
