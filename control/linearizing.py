"""The input-output linearizing controller of seed 000 (model.md §3).

Owns: the look-ahead output y = P (ell = d + L_r ahead of the axle), its decoupling matrix
Phi and drift term Phi_dot*eta (§3.1), the outer loop w = y_r'' + K_v (y_r' - y') + K_p (y_r - y)
and the wheel accelerations u = Phi^-1 (w - Phi_dot eta) (§3.2), the computed torque
tau = H u + C eta + B eta through ``sim.model.DynamicModel`` (§2.4) for paper mode, and the
*dynamic extension* that integrates u into wheel-rate setpoints for the ARCOS path.

Parameters: the controller's own ``PhysicalParams`` (possibly perturbed, model.md §7.2 item
12) -- the same physics code as the plant, never a second model.

Outputs:

* ``torques(pose, wheel_rates, ref) -> (tau_R, tau_L)`` wheel-side N m (paper mode);
* ``accelerations(pose, wheel_rates, ref) -> (u_R, u_L)`` rad/s^2;
* ``reset(t, pose, wheel_rates)`` / ``update(t, dt, pose, wheel_rates, ref) -> (v, w)``: the
  loop interface of ``docs/interfaces.md``. The extension state xi = (w_R*, w_L*) starts at
  the measured wheel rates and integrates xi += u dt each tick; (v, w) are xi's body rates,
  sent as VEL + RVEL (wire resolution 1 mm/s and 1 deg/s = 0.0175 rad/s; 1 mm/s is 0.3 % of
  the seed's 0.3 m/s cruise). VEL2 (per-wheel rim speeds in Vel2Divisor = 20 mm/s steps on a
  PowerBot, arcos-protocol.md) is the alternative: use
  :meth:`LinearizingController.wheel_speed_setpoints`; its 20 mm/s step is 6.7 % of that
  cruise speed, so expect visibly coarser tracking (not measured here).

Which wheel rates feed the law in ``update`` is chosen by ``velocity_feedback``:
``"measured"`` (default; the ``wheel_rates`` argument, i.e. the pluggable velocity source) or
``"extension"`` (the setpoints xi themselves, the classical dynamic extension that assumes
the firmware tracks its setpoints; the measured rates are then ignored).

Pose: every method takes the *axle* pose ``(x_A, y_A, th)``; P = A + ell (cos th, sin th).

Imports: ``sim.model``, ``control.safety``, ``control.references``, ``control.kanayama``
(for ``ControllerError``), structlog.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import structlog

from powerbot.control.kanayama import ControllerError
from powerbot.control.references import RefSample
from powerbot.control.safety import Limits, SafetyGate
from powerbot.model.robot import DynamicModel, PhysicalParams

__all__ = [
    "LinearizingController",
    "LinearizingGains",
    "decoupling_matrix",
    "decoupling_matrix_inverse",
    "drift_term",
    "output_point",
]

log = structlog.get_logger(__name__)

Pose = tuple[float, float, float]
Vec2 = tuple[float, float]

#: kinds of acceleration clamp counted in torque mode (the (v, w) path uses SafetyGate's)
ACCEL_CLAMP_KINDS = ("v_max", "w_max", "accel", "decel", "rot_accel", "rot_decel")


@dataclass(frozen=True, slots=True)
class LinearizingGains:
    """Outer-loop gains (model.md §3.2): k_p in 1/s^2, k_v in 1/s (seed: 3 and 7)."""

    k_p: float = 3.0
    k_v: float = 7.0

    def __post_init__(self) -> None:
        for name in ("k_p", "k_v"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise ControllerError(f"LinearizingGains.{name}: expected a finite number > 0 "
                                      f"(Hurwitz s^2 + k_v s + k_p), found {v!r}")

    @property
    def poles(self) -> tuple[float, float]:
        """Roots of s^2 + k_v s + k_p (real when k_v^2 >= 4 k_p): -0.4586, -6.5414 (seed)."""
        disc = math.sqrt(max(self.k_v ** 2 - 4 * self.k_p, 0.0))
        return ((-self.k_v + disc) / 2, (-self.k_v - disc) / 2)


# ------------------------------------------------------------------ equations of §3.1

def output_point(pose: Pose, ell: float) -> Vec2:
    """P = A + ell (cos th, sin th) from the axle pose."""
    x, y, th = pose
    return (x + ell * math.cos(th), y + ell * math.sin(th))


def decoupling_matrix(phi: float, alpha: float, beta: float
                      ) -> tuple[tuple[float, float], tuple[float, float]]:
    """Phi(phi) = L_g L_f h (model.md §3.1); alpha = c ell, beta = c b."""
    c, s = math.cos(phi), math.sin(phi)
    return ((beta * c - alpha * s, beta * c + alpha * s),
            (beta * s + alpha * c, beta * s - alpha * c))


def decoupling_matrix_inverse(phi: float, alpha: float, beta: float
                              ) -> tuple[tuple[float, float], tuple[float, float]]:
    """Closed-form Phi^-1 = 1/(2 alpha beta) [[a c - b s, a s + b c], [a c + b s, a s - b c]]."""
    c, s = math.cos(phi), math.sin(phi)
    k = 1.0 / (2 * alpha * beta)
    return ((k * (alpha * c - beta * s), k * (alpha * s + beta * c)),
            (k * (alpha * c + beta * s), k * (alpha * s - beta * c)))


def drift_term(phi: float, eta: Vec2, alpha: float, beta: float, c: float) -> Vec2:
    """L_f^2 h = Phi_dot(phi, phi_dot) eta with phi_dot = c (w_R - w_L) (model.md §3.1)."""
    w_r, w_l = eta
    phidot = c * (w_r - w_l)
    cs, sn = math.cos(phi), math.sin(phi)
    return (phidot * ((-beta * sn - alpha * cs) * w_r + (-beta * sn + alpha * cs) * w_l),
            phidot * ((beta * cs - alpha * sn) * w_r + (beta * cs + alpha * sn) * w_l))


# ------------------------------------------------------------------ controller

class LinearizingController:
    """Input-output linearization of the look-ahead point (model.md §3.2).

    Args:
        params: the controller's physical parameters (its internal model; may differ from
            the plant's). Default ``PhysicalParams()``.
        gains: outer-loop gains (default K_p = 3, K_v = 7).
        limits: optional :class:`arcos.limits.Limits`. In ``update`` every (v, w) command
            passes a :class:`control.safety.SafetyGate` (speed bounds, then rate bounds
            against the previous command); when it clamps, the extension state is reset to
            the clamped command (back-calculation, no wind-up). In ``accelerations`` /
            ``torques`` the body accelerations implied by u are clamped to the rate bounds
            and zeroed where they would push past a speed bound. Every clamp is counted
            (``saturations``, ``saturation_counts``) and logged.
        velocity_feedback: ``"measured"`` or ``"extension"`` (module docstring).
        stop_gain_s: after the reference has finished, ``accelerations`` brakes the wheels
            with u = -stop_gain * eta (``update`` returns (0, 0)).
    """

    kind = "linearizing"

    def __init__(self, params: PhysicalParams | None = None,
                 gains: LinearizingGains | None = None, *, limits: Limits | None = None,
                 velocity_feedback: str = "measured", stop_gain_s: float = 7.0) -> None:
        if velocity_feedback not in ("measured", "extension"):
            raise ControllerError(f"velocity_feedback: expected 'measured' or 'extension', "
                                  f"found {velocity_feedback!r}")
        self.params = params if params is not None else PhysicalParams()
        self.gains = gains if gains is not None else LinearizingGains()
        self.model = DynamicModel(self.params)
        self.ell = self.params.lookahead_m
        if not self.ell > 0:
            raise ControllerError(f"look-ahead ell = d + L_r: expected > 0 (Phi is singular "
                                  f"at ell = 0, model.md §3.1), found {self.ell!r}")
        self.r = self.params.wheel_radius_m
        self.b = self.params.half_track_m
        self.c = self.r / (2 * self.b)
        self.alpha = self.c * self.ell
        self.beta = self.c * self.b
        self.limits = limits
        self.velocity_feedback = velocity_feedback
        self.stop_gain_s = float(stop_gain_s)
        self._gate = SafetyGate(limits) if limits is not None else None
        self.accel_clamps: dict[str, int] = dict.fromkeys(ACCEL_CLAMP_KINDS, 0)
        self.finished = False
        self._xi: Vec2 = (0.0, 0.0)
        self.last_output_error: Vec2 = (0.0, 0.0)
        #: the last update's command before this controller's own clamp, and the clamps
        self.last_request: Vec2 = (0.0, 0.0)
        self.last_clamps: tuple[str, ...] = ()

    # -- diagnostics ---------------------------------------------------------------------------
    @property
    def saturations(self) -> int:
        """All clamps so far: the (v, w) gate's plus the torque-mode acceleration clamps."""
        return (self._gate.total if self._gate is not None else 0) + sum(
            self.accel_clamps.values())

    @property
    def saturation_counts(self) -> dict[str, int]:
        counts = dict(self._gate.counts) if self._gate is not None else {}
        for k, n in self.accel_clamps.items():
            counts[f"u_{k}"] = n
        return counts

    @property
    def setpoints(self) -> Vec2:
        """The dynamic extension's wheel-rate setpoints xi (rad/s)."""
        return self._xi

    # -- the law -------------------------------------------------------------------------------
    def output(self, pose: Pose) -> Vec2:
        """The controlled point P (m) for an axle pose, with this controller's ell."""
        return output_point(pose, self.ell)

    def output_rate(self, pose: Pose, wheel_rates: Vec2) -> Vec2:
        """y' = Phi(phi) eta (m/s)."""
        (p11, p12), (p21, p22) = decoupling_matrix(pose[2], self.alpha, self.beta)
        w_r, w_l = wheel_rates
        return (p11 * w_r + p12 * w_l, p21 * w_r + p22 * w_l)

    def outer_loop(self, pose: Pose, wheel_rates: Vec2, ref: RefSample) -> Vec2:
        """w = y_r'' + K_v (y_r' - y') + K_p (y_r - y) (m/s^2)."""
        y1, y2 = self.output(pose)
        yd1, yd2 = self.output_rate(pose, wheel_rates)
        kp, kv = self.gains.k_p, self.gains.k_v
        e1, e2 = ref.x_m - y1, ref.y_m - y2
        self.last_output_error = (-e1, -e2)  # e = y - y_r, the sign of model.md §7.2 item 7
        return (ref.ax_m_s2 + kv * (ref.vx_m_s - yd1) + kp * e1,
                ref.ay_m_s2 + kv * (ref.vy_m_s - yd2) + kp * e2)

    def _raw_accelerations(self, pose: Pose, wheel_rates: Vec2, ref: RefSample) -> Vec2:
        if ref.finished:
            if not self.finished:
                log.info("reference_finished", controller=self.kind, t_s=ref.t)
            self.finished = True
            k = self.stop_gain_s
            return (-k * wheel_rates[0], -k * wheel_rates[1])
        w1, w2 = self.outer_loop(pose, wheel_rates, ref)
        f1, f2 = drift_term(pose[2], wheel_rates, self.alpha, self.beta, self.c)
        (q11, q12), (q21, q22) = decoupling_matrix_inverse(pose[2], self.alpha, self.beta)
        a1, a2 = w1 - f1, w2 - f2
        return (q11 * a1 + q12 * a2, q21 * a1 + q22 * a2)

    def _clamp_accelerations(self, u: Vec2, wheel_rates: Vec2) -> Vec2:
        lim = self.limits
        if lim is None:
            return u
        r, b = self.r, self.b
        v, w = self.model.body_rates(*wheel_rates)
        vd, wd = r * (u[0] + u[1]) / 2, r * (u[0] - u[1]) / (2 * b)
        kinds: list[str] = []

        def clamp(rate: float, speed: float, vmax: float, up: float, down: float,
                  names: tuple[str, str, str]) -> float:
            if abs(speed) >= vmax and rate * speed > 0:
                kinds.append(names[0])
                return 0.0
            slowing = rate * speed < 0
            bound = down if slowing else up
            if abs(rate) > bound:
                kinds.append(names[2] if slowing else names[1])
                return math.copysign(bound, rate)
            return rate

        vd = clamp(vd, v, lim.v_max_m_s, lim.accel_m_s2, lim.decel_m_s2,
                   ("v_max", "accel", "decel"))
        wd = clamp(wd, w, lim.w_max_rad_s, lim.rot_accel_rad_s2, lim.rot_decel_rad_s2,
                   ("w_max", "rot_accel", "rot_decel"))
        if not kinds:
            return u
        for k in kinds:
            self.accel_clamps[k] += 1
        log.warning("clamp", controller=self.kind, kinds=kinds, stage="accelerations")
        return ((vd + b * wd) / r, (vd - b * wd) / r)

    def accelerations(self, pose: Pose, wheel_rates: Vec2, ref: RefSample) -> Vec2:
        """u = (w_R', w_L') = Phi^-1 (w - Phi_dot eta) in rad/s^2, clamped to the limits."""
        u = self._raw_accelerations(pose, wheel_rates, ref)
        return self._clamp_accelerations(u, wheel_rates)

    def torques(self, pose: Pose, wheel_rates: Vec2, ref: RefSample) -> Vec2:
        """Computed torque tau = H u + C(phi') eta + B eta (wheel side, N m; model.md §2.4),
        with H, C, B of this controller's parameters."""
        u = self.accelerations(pose, wheel_rates, ref)
        phidot = self.c * (wheel_rates[0] - wheel_rates[1])
        return self.model.computed_torque(wheel_rates, phidot, u)

    # -- loop interface (dynamic extension) ----------------------------------------------------
    def reset(self, t_s: float, pose: Pose, wheel_rates: Vec2) -> None:
        """Start the extension at the measured wheel rates."""
        self.finished = False
        self._xi = (float(wheel_rates[0]), float(wheel_rates[1]))
        if self._gate is not None:
            self._gate.reset(*self.model.body_rates(*self._xi))

    def update(self, t_s: float, dt_s: float, pose: Pose, wheel_rates: Vec2,
               ref: RefSample) -> tuple[float, float]:
        """One tick: integrate u over ``dt_s`` into the setpoints; return their (v, w)."""
        if ref.finished:
            if not self.finished:
                log.info("reference_finished", controller=self.kind, t_s=t_s)
            self.finished = True
            self._xi = (0.0, 0.0)
            self.last_request, self.last_clamps = (0.0, 0.0), ()
            if self._gate is not None:
                self._gate.reset()
            return (0.0, 0.0)
        eta = wheel_rates if self.velocity_feedback == "measured" else self._xi
        u = self._raw_accelerations(pose, eta, ref)
        xi = (self._xi[0] + u[0] * dt_s, self._xi[1] + u[1] * dt_s)
        v, w = self.model.body_rates(*xi)
        self.last_request, self.last_clamps = (v, w), ()
        if self._gate is not None:
            res = self._gate.apply(v, w, dt_s)
            self.last_clamps = res.clamps
            if res.clamps:
                v, w = res.v, res.w
                xi = self.model.wheel_rates(v, w)  # back-calculation: no wind-up
        self._xi = xi
        return (v, w)

    def command_sent(self, v_m_s: float, w_rad_s: float) -> None:
        """Tell the extension what was actually sent (e.g. after the loop's own safety gate
        clamped it): the setpoints become that command, so a clamp outside the controller
        cannot wind the integrator up either. Optional for callers."""
        if not self.finished:
            self._xi = self.model.wheel_rates(v_m_s, w_rad_s)

    def controlled_point(self, pose: Pose) -> Vec2:
        """The point this controller tracks the reference with: P (for tick records)."""
        return self.output(pose)

    def wheel_speed_setpoints(self) -> Vec2:
        """(left, right) rim speeds of the setpoints, m/s -- for VEL2 (20 mm/s steps)."""
        return (self.r * self._xi[1], self.r * self._xi[0])
