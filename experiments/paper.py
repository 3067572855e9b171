"""Paper mode: the in-process closed loop of seed 000's simulation section, with no protocol.

Owns :func:`run_paper` and its result :class:`PaperRun`. The plant is ``sim.model``'s
``DynamicModel`` with the *true* parameters, integrated with RK4 (optionally in ``substeps``
finer physics steps) while the control is held constant over each control period
(``dt_s``, default 10 ms, model.md §7). The controller sees the measured axle pose (truth plus
optional Gaussian noise) and wheel rates that are either the true ones or an estimator's.

Controllers:

* ``"linearizing"``: :class:`control.linearizing.LinearizingController` with
  ``model_params`` (default: the plant's), torques ``tau = H u + C eta + B eta`` straight into
  the plant (saturated to the plant's motor limit, if any). The tracked point is P.
* ``"kanayama"``: :class:`control.kanayama.KanayamaController`; the tracked point is the axle
  A. ``kanayama_mode="servo"`` (default) turns (v, w) into wheel-rate setpoints and tracks them
  with a computed-torque wheel-speed servo ``u = servo_gain (eta* - eta)`` on the controller's
  model, driving the same plant dynamics; ``"kinematic"`` moves the axle by the exact arc
  update of model.md §4.4 with the commanded (v, w) (seed 001's idealisation; torques 0).

Velocity source: ``"true"`` or an estimator object with ``update(t_s, x_m, y_m, th_rad)``
returning ``(w_r, w_l)`` or an object with ``w_r``/``w_l`` (``observer`` estimators). It is fed
the *measured axle pose* every control period, before the control is computed; its estimate
replaces eta everywhere in the controller (y' = Phi eta, L_f^2 h, C eta; model.md §5.1).

Imports: numpy, ``sim.model``, ``control.references``, ``control.linearizing``,
``control.kanayama``, ``control.safety``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from powerbot.control.kanayama import ControllerError, KanayamaController, KanayamaGains, arc_update
from powerbot.control.linearizing import LinearizingController, LinearizingGains
from powerbot.control.references import InitialPose, Reference
from powerbot.control.safety import Limits
from powerbot.model.robot import DynamicModel, PhysicalParams
from powerbot.observer.base import VelocityEstimator, WheelRates

__all__ = ["PaperRun", "run_paper"]


@dataclass(frozen=True)
class PaperRun:
    """Time series of one paper-mode run (N samples at t_k = k dt, SI).

    Sample k holds the true state at t_k and the control computed from it (applied over
    [t_k, t_k + dt); the last sample's control is computed but not applied).

    Attributes:
        t: (N,) s.
        pose_g, pose_axle: (N, 3) true (x, y, phi) of G and of the axle A; phi unwrapped.
        p, p_ref: (N, 2) true tracked point (P = A + ell_true heading for the linearizing
            controller, A for Kanayama) and the reference position.
        error: (N, 2) e = p - p_ref (the sign of model.md §7.2 item 7); error_norm: (N,).
        p_model, error_model: (N, 2) the tracked point as the controller defines it (its own
            ell = d + L_r from ``model_params``) and its error; equal to ``p``/``error`` with
            exact parameters. Under kinematic parameter errors the steady lag of model.md
            §7.2 item 12 (K_v eps U / K_p) is the lag of ``p_model``; the true P trails it by
            a further ell_model - ell_true along the heading.
        heading: (N,) phi, rad, unwrapped.
        wheel_rates, wheel_rates_est: (N, 2) true eta and the eta the controller used.
        torques: (N, 2) wheel-side torques applied (N m).
        v, w: (N,) true body rates of A.
        v_cmd, w_cmd: (N,) Kanayama's command (NaN for the linearizing controller).
        posture_error: (N, 3) (x_e, y_e, th_e) of the axle against the reference posture.
        saturations: clamps counted by the controller; finished: the reference ended.
        controller, tracked_point: names; dt_s: control period.
    """

    t: np.ndarray
    pose_g: np.ndarray
    pose_axle: np.ndarray
    p: np.ndarray
    p_ref: np.ndarray
    error: np.ndarray
    error_norm: np.ndarray
    p_model: np.ndarray
    error_model: np.ndarray
    heading: np.ndarray
    wheel_rates: np.ndarray
    wheel_rates_est: np.ndarray
    torques: np.ndarray
    v: np.ndarray
    w: np.ndarray
    v_cmd: np.ndarray
    w_cmd: np.ndarray
    posture_error: np.ndarray
    saturations: int
    finished: bool
    controller: str
    tracked_point: str
    dt_s: float
    meta: dict[str, Any] = field(default_factory=dict)

    def window(self, t_from: float, t_to: float | None = None) -> np.ndarray:
        """Boolean mask of samples with t_from <= t (< t_to)."""
        m = self.t >= t_from - 1e-12
        if t_to is not None:
            m &= self.t < t_to - 1e-12
        return m

    def rms_error(self, t_from: float = 0.0, t_to: float | None = None) -> float:
        """RMS of |e| over the window (m)."""
        e = self.error_norm[self.window(t_from, t_to)]
        return float(np.sqrt(np.mean(e * e)))

    def max_error(self, t_from: float = 0.0, t_to: float | None = None) -> float:
        return float(np.max(self.error_norm[self.window(t_from, t_to)]))

    def settling_time(self, tol_m: float) -> float:
        """First t after which |e| stays below ``tol_m`` (inf if it never does)."""
        above = np.nonzero(self.error_norm >= tol_m)[0]
        if above.size == 0:
            return float(self.t[0])
        if above[-1] == len(self.t) - 1:
            return math.inf
        return float(self.t[above[-1] + 1])


def _as_pair(est: WheelRates | tuple[float, float]) -> tuple[float, float]:
    if isinstance(est, WheelRates):
        return (float(est.w_r), float(est.w_l))
    a, b = est
    return (float(a), float(b))


def _initial_axle(reference: Reference,
                  initial_pose: InitialPose | tuple[float, float, float] | None,
                  plant: PhysicalParams,
                  controller: str) -> tuple[float, float, float]:
    if initial_pose is None:
        initial_pose = reference.initial_pose
    if initial_pose is None:  # at rest with the tracked point on the reference start
        s = reference.sample(0.0)
        ell = plant.lookahead_m if controller == "linearizing" else 0.0
        return (s.x_m - ell * math.cos(s.th_rad), s.y_m - ell * math.sin(s.th_rad), s.th_rad)
    if isinstance(initial_pose, InitialPose):
        return initial_pose.axle(plant.com_offset_m)
    x, y, th = initial_pose
    return (float(x), float(y), float(th))


def run_paper(reference: Reference, *, plant_params: PhysicalParams | None = None,
              model_params: PhysicalParams | None = None, controller: str = "linearizing",
              velocity_source: str | VelocityEstimator = "true", duration_s: float | None = None,
              dt_s: float = 0.01, pose_noise_m: float = 0.0, pose_noise_rad: float = 0.0,
              seed: int = 0, initial_pose: InitialPose | tuple[float, float, float] | None = None,
              initial_wheel_rates: tuple[float, float] = (0.0, 0.0), substeps: int = 1,
              linearizing_gains: LinearizingGains | None = None,
              kanayama_gains: KanayamaGains | None = None, limits: Limits | None = None,
              kanayama_mode: str = "servo", servo_gain_s: float = 20.0) -> PaperRun:
    """Run one paper-mode closed loop.

    Args:
        reference: what to track (its ``initial_pose`` is used unless ``initial_pose`` is
            given).
        plant_params: true parameters (default ``PhysicalParams()``).
        model_params: the controller's parameters (default: the plant's; pass e.g.
            ``plant.perturbed(1.1)`` for the seed's 10 % error).
        controller: ``"linearizing"`` or ``"kanayama"``.
        velocity_source: ``"true"`` or an estimator (module docstring).
        duration_s: simulated time (default: the reference's duration).
        dt_s: control period (s). substeps: RK4 physics steps per period.
        pose_noise_m, pose_noise_rad: std of Gaussian noise on the measured axle pose.
        seed: of the noise generator.
        initial_pose: an :class:`InitialPose` or an axle pose ``(x, y, th)``; default the
            reference's, else at rest with the tracked point on the reference start.
        initial_wheel_rates: true (w_R, w_L) at t = 0 (rad/s).
        linearizing_gains, kanayama_gains, limits: passed to the controller.
        kanayama_mode: ``"servo"`` or ``"kinematic"``. servo_gain_s: wheel-servo gain (1/s).

    Returns:
        :class:`PaperRun`.
    """
    if controller not in ("linearizing", "kanayama"):
        raise ControllerError(f"controller: expected 'linearizing' or 'kanayama', "
                              f"found {controller!r}")
    if kanayama_mode not in ("servo", "kinematic"):
        raise ControllerError(f"kanayama_mode: expected 'servo' or 'kinematic', "
                              f"found {kanayama_mode!r}")
    if not (dt_s > 0 and substeps >= 1):
        raise ControllerError(f"dt_s > 0 and substeps >= 1 expected, found {dt_s}, {substeps}")
    plant_p = plant_params if plant_params is not None else PhysicalParams()
    model_p = model_params if model_params is not None else plant_p
    plant = DynamicModel(plant_p)
    estimator = None if isinstance(velocity_source, str) else velocity_source
    if estimator is None and velocity_source != "true":
        raise ControllerError(f"velocity_source: expected 'true' or an estimator object, "
                              f"found {velocity_source!r}")
    kinematic = controller == "kanayama" and kanayama_mode == "kinematic"
    if controller == "linearizing":
        ctrl: Any = LinearizingController(model_p, linearizing_gains, limits=limits)
        ell_true = plant_p.lookahead_m
        ell_model = model_p.lookahead_m
    else:
        ctrl = KanayamaController(kanayama_gains, limits=limits,
                                  wheel_radius_m=model_p.wheel_radius_m,
                                  half_track_m=model_p.half_track_m, on_reverse="warn")
        cmodel = DynamicModel(model_p)
        ell_true = ell_model = 0.0
    dur = reference.duration_s if duration_s is None else float(duration_s)
    n = int(dur / dt_s + 0.5) + 1
    rng = np.random.default_rng(seed)

    axle0 = _initial_axle(reference, initial_pose, plant_p, controller)
    state = plant.state_from_axle(*axle0)
    state = (*state[:5], float(initial_wheel_rates[0]), float(initial_wheel_rates[1]))
    ctrl.reset(0.0, axle0, (state[5], state[6]))

    t = np.arange(n) * dt_s
    pose_g = np.empty((n, 3))
    pose_a = np.empty((n, 3))
    p_ref = np.empty((n, 2))
    eta_true = np.empty((n, 2))
    eta_used = np.empty((n, 2))
    taus = np.zeros((n, 2))
    v_cmd = np.full(n, np.nan)
    w_cmd = np.full(n, np.nan)
    ref_post = np.empty((n, 3))
    h = dt_s / substeps
    axle = axle0
    for k in range(n):
        tk = float(t[k])
        if kinematic:
            x_g, y_g, _ = plant.com_from_axle(*axle)
            state = (x_g, y_g, axle[2], *state[3:])
        else:
            axle = plant.axle_from_com(state[0], state[1], state[2])
        pose_g[k] = state[:3]
        pose_a[k] = axle
        eta = (state[5], state[6])
        eta_true[k] = eta
        meas = axle
        if pose_noise_m > 0 or pose_noise_rad > 0:
            nx, ny = rng.normal(0.0, pose_noise_m, 2) if pose_noise_m > 0 else (0.0, 0.0)
            nt = rng.normal(0.0, pose_noise_rad) if pose_noise_rad > 0 else 0.0
            meas = (axle[0] + float(nx), axle[1] + float(ny), axle[2] + float(nt))
        est = eta if estimator is None else _as_pair(estimator.update(tk, *meas))
        eta_used[k] = est
        ref = reference.sample(tk)
        p_ref[k] = (ref.x_m, ref.y_m)
        ref_post[k] = (ref.x_m, ref.y_m, ref.th_rad)
        if controller == "linearizing":
            tau = plant.saturate_wheel_torque(ctrl.torques(meas, est, ref))
        else:
            v_c, w_c = ctrl.update(tk, dt_s, meas, est, ref)
            v_cmd[k], w_cmd[k] = v_c, w_c
            if kinematic:
                tau = (0.0, 0.0)
            else:
                target = cmodel.wheel_rates(v_c, w_c)
                u = (servo_gain_s * (target[0] - est[0]), servo_gain_s * (target[1] - est[1]))
                phidot = cmodel.c * (est[0] - est[1])
                tau = plant.saturate_wheel_torque(cmodel.computed_torque(est, phidot, u))
        taus[k] = tau
        if k == n - 1:
            break
        if kinematic:
            axle = arc_update(axle, v_c, w_c, dt_s)
            w_r, w_l = plant.wheel_rates(v_c, w_c)
            state = (*state[:3], state[3] + w_r * dt_s, state[4] + w_l * dt_s, w_r, w_l)
        else:
            for _ in range(substeps):
                state = plant.rk4_step(state, tau, h)

    heading = pose_a[:, 2].copy()
    cth, sth = np.cos(heading), np.sin(heading)
    p = pose_a[:, :2] + ell_true * np.stack([cth, sth], axis=1)
    err = p - p_ref
    p_model = pose_a[:, :2] + ell_model * np.stack([cth, sth], axis=1)
    dx = ref_post[:, 0] - pose_a[:, 0]
    dy = ref_post[:, 1] - pose_a[:, 1]
    dth = np.arctan2(np.sin(ref_post[:, 2] - heading), np.cos(ref_post[:, 2] - heading))
    posture = np.stack([cth * dx + sth * dy, -sth * dx + cth * dy, dth], axis=1)
    v = plant.r * (eta_true[:, 0] + eta_true[:, 1]) / 2
    w = plant.c * (eta_true[:, 0] - eta_true[:, 1])
    return PaperRun(t=t, pose_g=pose_g, pose_axle=pose_a, p=p, p_ref=p_ref, error=err,
                    error_norm=np.hypot(err[:, 0], err[:, 1]), p_model=p_model,
                    error_model=p_model - p_ref, heading=heading,
                    wheel_rates=eta_true, wheel_rates_est=eta_used, torques=taus, v=v, w=w,
                    v_cmd=v_cmd, w_cmd=w_cmd, posture_error=posture,
                    saturations=ctrl.saturations, finished=bool(ctrl.finished),
                    controller=controller,
                    tracked_point="lookahead" if controller == "linearizing" else "axle",
                    dt_s=dt_s, meta={"kanayama_mode": kanayama_mode if controller ==
                                     "kanayama" else None, "substeps": substeps})


# ------------------------------------------------------------------ figures for the README

def figures(*, t_from: float = 10.0, duration_s: float = 40.0,
            with_enn: bool = True) -> list[dict[str, Any]]:  # Any: a table row (numbers, names)
    """Paper-mode tracking figures: RMS and max |e| for t >= ``t_from`` on the seed line, both
    seed circles and a figure eight, for both controllers, with exact parameters and with
    every parameter of ``sim.model.KINEMATIC_FIELDS + INERTIAL_FIELDS`` at +-10 % in the
    controller (true velocities), plus the linearizing controller with the ENN observer.

    |e| is measured at the *true* tracked point (P with the plant's ell; the axle for
    Kanayama), so with kinematic errors it includes the ell_model - ell_true offset.
    """
    from powerbot.control.references import (
        FigureEightReference,
        seed000_circle,
        seed000_circle_compact,
        seed000_line,
    )

    plant = PhysicalParams()
    end = duration_s + 1.0
    refs = {"line U=0.3": seed000_line(0.3, end), "circle R=31 U=1": seed000_circle(
        duration_s=end), "circle R=3.1 U=0.3": seed000_circle_compact(end),
        "eight 4x2 m, 40 s": FigureEightReference((0.0, 0.0), 2.0, 40.0, duration_s=end)}
    params = (("exact", plant), ("+10 %", plant.perturbed(1.1)),
              ("-10 %", plant.perturbed(0.9)))
    rows: list[dict[str, Any]] = []
    for ref_name, ref in refs.items():
        sources: list[tuple[str, str]] = [("linearizing", "true"), ("kanayama", "true")]
        if with_enn:
            sources.append(("linearizing", "enn"))
        for ctrl, vs in sources:
            for label, model in params:
                source: str | VelocityEstimator = "true"
                if vs == "enn":
                    from powerbot.observer import EnnObserver

                    source = EnnObserver(model.wheel_radius_m, model.half_track_m, seed=0)
                run = run_paper(ref, plant_params=plant, model_params=model, controller=ctrl,
                                velocity_source=source, duration_s=duration_s)
                rows.append({"reference": ref_name, "controller": ctrl, "velocity": vs,
                             "params": label, "rms_m": run.rms_error(t_from),
                             "max_m": run.max_error(t_from),
                             "settle_1cm_s": run.settling_time(0.01)})
    return rows


def main(argv: list[str] | None = None) -> int:
    """``python -m powerbot.experiments.paper``: print :func:`figures` as a Markdown table."""
    import argparse

    ap = argparse.ArgumentParser(prog="python -m powerbot.experiments.paper",
                                 description=main.__doc__)
    ap.add_argument("--t-from", type=float, default=10.0)
    ap.add_argument("--duration", type=float, default=40.0)
    ap.add_argument("--no-enn", action="store_true")
    args = ap.parse_args(argv)
    rows = figures(t_from=args.t_from, duration_s=args.duration, with_enn=not args.no_enn)
    print(f"| reference | controller | velocity | params | RMS e, t>={args.t_from:g} s (mm) "
          f"| max e (mm) | |e| < 1 cm after (s) |")
    print("|---|---|---|---|---|---|---|")
    for r in rows:
        print(f"| {r['reference']} | {r['controller']} | {r['velocity']} | {r['params']} | "
              f"{1e3 * r['rms_m']:.2f} | {1e3 * r['max_m']:.2f} | {r['settle_1cm_s']:.2f} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
