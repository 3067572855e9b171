"""The simulated robot's body: dynamics integration, firmware-like wheel control, sensing.

This module owns :class:`Plant`, which integrates :class:`sim.model.DynamicModel` with RK4
(fixed physics step, ``PlantConfig.physics_dt_s``) under one of two inputs:

* **wheel control** (what the ARCOS firmware does, spec issue 3 "Physics"): translational and
  rotational setpoints (VEL/RVEL → :meth:`Plant.set_velocity`) or per-wheel setpoints (VEL2 →
  :meth:`Plant.set_wheel_velocities`) go through trapezoidal limits (accel/decel as SETA/SETRA,
  maxima as SETV/SETRV), then a PID on each wheel (P on the angle error to the integrated
  profiled reference, D on the rate error, I on the angle error, like ARCOS' KP/KV/KI, fed by
  a per-wheel observer of the quantised counts, plus acceleration feed-forward through H)
  produces a wheel torque, converted to motor torque, saturated (the amplifier's current
  limit ``PlantConfig.motor_torque_limit_nm`` and the motor's ``PhysicalParams.
  motor_torque_max_nm``) and passed back through the gearbox;
* **paper mode** (:meth:`Plant.set_torques`, seed 000's "torques straight into the plant"):
  wheel-side torques held until the next command, saturated only by the physical motor limit.

The wheel controller runs every ``control_period_s`` (default 10 ms, the firmware tick); the
torque is held over the period (zero-order hold) and integrated with
``control_period_s / physics_dt_s`` RK4 substeps. The default physics step equals the control
period: ``benchmarks/bench_physics.py`` shows the position difference to a 1 ms step stays
below 1e-6 m over 60 s (see its "step study" output), so the larger step is used.

Sensing (what the firmware may read; never the truth): encoder counts quantised by the robot's
DistConvFactor (accumulated without bound, reported wrapped to 32 bits), odometry of the axle
integrated from the count increments with the firmware's own idea of wheel radius and track
(``odometry_radius_scale`` / ``odometry_track_scale`` create a calibration mismatch; optional
encoder-level slip while a torque saturates), measured wheel rim speeds (the observer's rate
estimate from the counts), optional seeded noise, and stall flags (torque saturated while the
wheel does not turn, e.g. under :meth:`Plant.stall_wheel` or against a wall).

Obstacles (:meth:`Plant.set_obstacles`, e.g. ``sim.world.World.body_overlaps_wall``): a tick
whose end pose would make the body overlap an obstacle is refused; the body keeps its pose and
both wheel rates drop to zero (an inelastic, no-slip impact; the obstacle supplies whatever
force holds the robot, as the ground does for :meth:`Plant.stall_wheel`). A tick whose motion
leaves the obstacle is accepted, so the robot can back out. With a ``push_out`` function
(``sim.contact.push_out``: the smallest shove out of the walls) contact slides instead: the
end pose is shoved clear of the wall (the part of the motion into it is removed, a corner that
a turn swings into it is pushed back), the forward wheel speed keeps only its share along the
wall (v (1 - (h.n)^2), h the heading, n the wall normal: zero head-on, so the wheels stop and
stall as before) and the turn rate is kept, so a robot touching a wall turns in place and
slides along it; the body never penetrates. The wheels slip while the wall shoves the body,
so odometry then differs from the truth, as on a real robot. The model itself
(``sim.model``) knows nothing of obstacles; with none set (the default) the tick is unchanged.
Truth (for the truth log and tests) comes from :meth:`Plant.truth` and :meth:`Plant.true_pose`.

Position-control building blocks (:meth:`Plant.set_heading_target`,
:meth:`Plant.set_move_target`) implement HEAD/DHEAD/MOVE-style motion on the plant's own
odometry; the firmware may use them or do the same itself with velocity commands.

No I/O except :func:`load_sim_config`, which reads one YAML file from ``etc/sim/``.
Time is advanced only by :meth:`Plant.advance` / :meth:`Plant.advance_to`.
"""

from __future__ import annotations

import math
import pathlib
import random
from collections import deque
from collections.abc import Callable, Mapping
from dataclasses import dataclass, fields
from typing import Any

import structlog

from powerbot.arcos.angles import wrap_angle as _wrap
from powerbot.arcos.datafiles import find_data_file, list_data_files
from powerbot.arcos.frozen import fast_init
from powerbot.model.robot import (
    DynamicModel,
    PhysicalParams,
    State,
    load_physical_params,
)
from powerbot.sim.errors import SimError

__all__ = [
    "SIM_CONFIG_DIR",
    "Odometry",
    "Plant",
    "PlantConfig",
    "PlantError",
    "Sensing",
    "SimConfig",
    "Truth",
    "load_sim_config",
    "sim_config_names",
]

log = structlog.get_logger(__name__)

#: where physics presets live in the data directory (``powerbot.arcos.datafiles``)
SIM_CONFIG_DIR = "sim"

_INT32 = 2**32


class PlantError(SimError, ValueError):
    """Bad plant configuration or command. ``source``/``key`` name where it came from."""

    def __init__(self, source: str, key: str, expected: str, found: object) -> None:
        self.source, self.key, self.expected, self.found = source, key, expected, found
        super().__init__(f"{source}: key {key!r}: expected {expected}, found {found!r}")


@dataclass(frozen=True, slots=True)
class PlantConfig:
    """Wheel controller, limits and sensing of the simulated robot (SI units).

    Limits default to the MobileSim PowerBot-like values of model.md §1.5 (accel 0.3 m/s²,
    decel 0.6 m/s², 1.74 rad/s², 2 m/s, 1.74 rad/s).

    PID gains are wheel-side (N m/rad, N m s/rad, N m/(rad s)); when ``None`` they place a
    triple closed-loop pole at ``-pid_pole_rad_s`` for one wheel of inertia
    ``observer_inertia_kg_m2`` (default: the model's h1, 1.30 kg m² for the default preset,
    i.e. Kp 250, Kd 31, Ki 666). The PID acts on the estimate of a per-wheel observer (angle,
    rate, load torque; triple pole at ``-observer_pole_rad_s``) fed by the quantised counts,
    which removes the torque noise a count-difference speed would inject.
    ``pid_feedforward`` adds H·(profiled wheel acceleration) with the plant's own H (an
    idealised, perfectly calibrated firmware), so ramps are followed without lag or
    overshoot. Once both wheel references are zero and the full PID has brought both wheels
    back to rest (estimated rate < 0.02 rad/s, within a count of the reference), the wheels
    hold position with a PD (natural frequency ``hold_pole_rad_s``, no integrator, light D)
    on the centre of the encoder count cell that holds the reference: an equilibrium the
    quantised observer can see (a target on a count edge makes the wheel hunt across it).

    The amplifier is a voltage-mode (PWM) drive: the motor's back-EMF damps the wheel by
    ``back_emf_damping_nm_s`` (wheel side, B = Kt·Ke·N²/R) about the profiled reference speed,
    whose back-EMF the firmware feeds forward, so applied torque = demand + B·(ω_ref − ω).
    While moving this only stiffens the speed loop; at rest it is what stops a frictionless
    wheel below one count, where the encoder cannot see it (without it the hold limit-cycles
    across a count edge and the SIP reads ±11 mm/s). ``None`` = 3 s⁻¹ × the observer
    inertia (3.9 N m s/rad for the default preset, 0.008 N m s/rad at the motor: e.g. Kt = Ke
    = 0.03 N m/A, R = 0.115 Ω). The current limiter acts on the total.

    ``motor_torque_limit_nm`` is the amplifier's limit on |τ_m| in wheel-control mode (None =
    only the physical motor limit). ``saturation_slip_ratio`` (default 0) makes a wheel whose
    torque saturates slip by that fraction of its rotation as seen by its encoder (driving:
    ahead of the ground; braking: behind), so odometry drifts under hard acceleration or an
    e-stop; the body's motion keeps the no-slip model. Disabled motors give no drive torque,
    only a light dynamic brake ``disabled_damping_nm_s`` per wheel and the wheel's rolling
    resistance ``disabled_rolling_nm`` (Coulomb friction, wheel side, linear below
    ``_ROLL_EPS_RAD_S`` so the integrator stays smooth): a coasting robot comes to a stop in
    finite time instead of creeping on for seconds at a few mm/s, as the viscous brake alone
    made it do. While the motors are on the wheel PID masters the friction.

    Robot variants (``sim.variants``, docs/sim.md "Robot variants"):
    ``command_delay_s`` holds every motion command (VEL/RVEL/VEL2/STOP/HEAD/MOVE setpoints)
    that long before the profile sees it (rounded to whole control periods; E-stop, ENABLE
    and paper-mode torques act at once): the command-to-response latency of a robot whose
    firmware reacts later than ours. ``kinematic`` removes the dynamics as a MobileSim-like
    simulator does: the wheels turn at the profiled references exactly (no PID, no torque,
    no inertia); the pose is integrated with the same model's kinematics (``model.robot``)
    and sensed through the same encoders.
    """

    control_period_s: float = 0.01
    physics_dt_s: float = 0.01
    max_vel_m_s: float = 2.0
    max_rot_vel_rad_s: float = 1.74
    accel_m_s2: float = 0.3
    decel_m_s2: float = 0.6
    rot_accel_rad_s2: float = 1.74
    rot_decel_rad_s2: float = 1.74
    pid_pole_rad_s: float = 8.0
    pid_feedforward: bool = True
    hold_pole_rad_s: float = 8.0
    back_emf_damping_nm_s: float | None = None
    pid_kp: float | None = None
    pid_kd: float | None = None
    pid_ki: float | None = None
    observer_pole_rad_s: float = 25.0
    observer_inertia_kg_m2: float | None = None
    motor_torque_limit_nm: float | None = 2.0
    dist_conv_mm: float = 0.5813
    odometry_radius_scale: float = 1.0
    odometry_track_scale: float = 1.0
    speed_noise_std_m_s: float = 0.0
    encoder_noise_std_counts: float = 0.0
    saturation_slip_ratio: float = 0.0
    seed: int = 0
    stall_time_s: float = 0.1
    stall_speed_m_s: float = 0.01
    disabled_damping_nm_s: float = 0.5
    disabled_rolling_nm: float = 0.5
    heading_gain_s: float = 2.0
    move_gain_s: float = 2.0
    heading_tolerance_rad: float = math.radians(0.5)
    move_tolerance_m: float = 0.002
    command_delay_s: float = 0.0
    kinematic: bool = False

    def __post_init__(self) -> None:
        positive = ("control_period_s", "physics_dt_s", "max_vel_m_s", "max_rot_vel_rad_s",
                    "accel_m_s2", "decel_m_s2", "rot_accel_rad_s2", "rot_decel_rad_s2",
                    "dist_conv_mm", "odometry_radius_scale", "odometry_track_scale",
                    "stall_time_s", "heading_gain_s", "move_gain_s", "observer_pole_rad_s",
                    "pid_pole_rad_s", "hold_pole_rad_s")
        for name in positive:
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not (
                    math.isfinite(v) and v > 0):
                raise PlantError("PlantConfig", name, "a finite number > 0", v)
        for name in ("speed_noise_std_m_s", "command_delay_s",
                     "encoder_noise_std_counts", "saturation_slip_ratio", "stall_speed_m_s",
                     "disabled_damping_nm_s", "disabled_rolling_nm",
                     "heading_tolerance_rad", "move_tolerance_m"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not (
                    math.isfinite(v) and v >= 0):
                raise PlantError("PlantConfig", name, "a finite number >= 0", v)
        if self.motor_torque_limit_nm is not None and not self.motor_torque_limit_nm > 0:
            raise PlantError("PlantConfig", "motor_torque_limit_nm", "> 0 or None",
                             self.motor_torque_limit_nm)
        for name in ("pid_kp", "pid_kd", "pid_ki"):
            v = getattr(self, name)
            if v is not None and (isinstance(v, bool) or not isinstance(v, (int, float))
                                  or not (math.isfinite(v) and v >= 0)):
                raise PlantError("PlantConfig", name, "a finite number >= 0 or None", v)
        v = self.back_emf_damping_nm_s
        if v is not None and (isinstance(v, bool) or not isinstance(v, (int, float))
                              or not (math.isfinite(v) and v >= 0)):
            raise PlantError("PlantConfig", "back_emf_damping_nm_s",
                             "a finite number >= 0 or None", v)
        if self.observer_inertia_kg_m2 is not None and not self.observer_inertia_kg_m2 > 0:
            raise PlantError("PlantConfig", "observer_inertia_kg_m2", "> 0 or None",
                             self.observer_inertia_kg_m2)
        n = self.control_period_s / self.physics_dt_s
        if abs(n - round(n)) > 1e-9 or round(n) < 1:
            raise PlantError("PlantConfig", "physics_dt_s",
                             f"a divisor of control_period_s ({self.control_period_s})",
                             self.physics_dt_s)


@dataclass(frozen=True, slots=True)
class SimConfig:
    """A parsed ``etc/sim/*.yaml``: the physical parameters and the plant configuration."""

    physical: PhysicalParams
    plant: PlantConfig


def sim_config_names() -> list[str]:
    """Names of the physics presets in the data directories (``etc/sim/*.yaml``)."""
    return list(list_data_files(SIM_CONFIG_DIR))


def load_sim_config(path: str | pathlib.Path | None = None,  # noqa: C901 - a check per key
                    data: Mapping[str, object] | None = None) -> SimConfig:
    """Read a simulator YAML (``preset:``, ``physical: {...}``, ``plant: {...}``).

    ``path`` may be a file or a bare name of a file in ``etc/sim/`` (``"default"``,
    ``"seed-literal"``, found through ``powerbot.arcos.datafiles``; a missing one raises
    ``DataFileError``); ``data`` is an already-parsed mapping (then ``path`` only names the
    source in errors). Unknown keys raise an error naming the file and the key.
    """
    source = "<mapping>"
    if data is None:
        import yaml

        p = pathlib.Path(path) if path is not None else None
        if p is None or (not p.suffix and not p.exists() and len(p.parts) == 1):
            # a preset name: found by the one data locator (user dir, $POWERBOT_ETC, shipped)
            name = p.name if p is not None else "default"
            found = find_data_file(f"{SIM_CONFIG_DIR}/{name}.yaml")
            source = str(found.path)
            text = found.read_text()
        else:
            source = str(p)
            try:
                text = p.read_text(encoding="utf-8")
            except OSError as exc:
                raise PlantError(source, "<file>", "a readable YAML file", str(exc)) from None
        data = yaml.safe_load(text) or {}
    elif path is not None:
        source = str(path)
    if not isinstance(data, Mapping):
        raise PlantError(source, "<top>", "a mapping", type(data).__name__)
    allowed = {"preset", "physical", "plant", "description"}
    for key in data:
        if key not in allowed:
            raise PlantError(source, str(key), f"one of {sorted(allowed)}", data[key])
    phys = data.get("physical") or {}
    if not isinstance(phys, Mapping):
        raise PlantError(source, "physical", "a mapping", phys)
    physical = load_physical_params({"preset": data.get("preset", "default"), **phys},
                                    source=source)
    plant_data = data.get("plant") or {}
    if not isinstance(plant_data, Mapping):
        raise PlantError(source, "plant", "a mapping", plant_data)
    known = {f.name: f for f in fields(PlantConfig)}
    values: dict[str, Any] = {}
    for key, value in plant_data.items():
        if key not in known:
            raise PlantError(source, f"plant.{key}", f"a PlantConfig field ({', '.join(known)})",
                             value)
        if key in ("pid_feedforward", "kinematic"):
            if not isinstance(value, bool):
                raise PlantError(source, f"plant.{key}", "true or false", value)
        elif key == "seed":
            if isinstance(value, bool) or not isinstance(value, int):
                raise PlantError(source, "plant.seed", "an integer", value)
        elif value is None and key in ("motor_torque_limit_nm", "observer_inertia_kg_m2",
                                       "pid_kp", "pid_kd", "pid_ki", "back_emf_damping_nm_s"):
            pass
        elif isinstance(value, bool) or not isinstance(value, (int, float)):
            raise PlantError(source, f"plant.{key}", "a number", value)
        values[key] = value
    try:
        plant = PlantConfig(**values)
    except PlantError as exc:
        raise PlantError(source, f"plant.{exc.key}", exc.expected, exc.found) from None
    return SimConfig(physical, plant)


@fast_init
@dataclass(frozen=True, slots=True)
class Sensing:
    """What the firmware measures (never truth). Speeds are wheel rim speeds (m/s)."""

    left_m_s: float
    right_m_s: float
    w_rad_s: float
    enc_left: int          # wrapped to signed 32 bits
    enc_right: int
    stall_left: bool
    stall_right: bool


@fast_init
@dataclass(frozen=True, slots=True)
class Odometry:
    """Axle pose dead-reckoned from the encoders (world frame at start; heading unwrapped)."""

    x_m: float
    y_m: float
    th_rad: float


@fast_init
@dataclass(frozen=True, slots=True)
class Truth:
    """Ground truth at ``t_s`` (for the truth log and tests)."""

    t_s: float
    x_g_m: float
    y_g_m: float
    phi_rad: float
    x_a_m: float
    y_a_m: float
    th_r_rad: float
    th_l_rad: float
    w_r_rad_s: float
    w_l_rad_s: float
    v_m_s: float
    w_rad_s: float
    tau_r_nm: float          # wheel side, as applied
    tau_l_nm: float
    tau_m_r_nm: float        # motor side
    tau_m_l_nm: float
    saturated_r: bool
    saturated_l: bool
    blocked_r: bool
    blocked_l: bool
    wall_blocked: bool = False   # an obstacle refused the last tick's motion

    def as_dict(self) -> dict[str, float | bool]:
        return {f.name: getattr(self, f.name) for f in fields(Truth)}


def _ramp(cur: float, target: float, up: float, down: float, dt: float) -> float:
    """Trapezoidal rate limit: ``up`` while the magnitude grows, ``down`` while it shrinks
    (through zero: decelerate to 0 first)."""
    if cur == target:
        return cur
    if cur * target < 0:  # reversing: brake to zero first
        nxt = cur - math.copysign(down * dt, cur)
        return 0.0 if nxt * cur <= 0 else nxt
    rate = up if abs(target) > abs(cur) else down
    step = rate * dt
    if target > cur:
        return min(target, cur + step)
    return max(target, cur - step)


def _clamp(x: float, lim: float) -> float:
    return lim if x > lim else max(x, -lim)


_SIDES = ("right", "left")
# entering the hold: both wheels' estimated rates below this (rad/s, 2.7 mm/s at the rim) and
# within this many counts of their reference; until then the full PID brings them back
_SETTLE_W_RAD_S = 0.02
_SETTLE_COUNTS = 1.0
_ROLL_EPS_RAD_S = 0.02     # rolling resistance is linear below this wheel rate (smooth at rest)


class Plant:
    """The simulated robot body. See the module docstring.

    Args:
        params: true physical parameters (default preset when omitted).
        config: :class:`PlantConfig`.
        initial_pose: ``(x, y, th)`` of the axle midpoint A (``pose_point="axle"``) or of the
            mass centre G (``pose_point="com"``). The odometry starts equal to the true axle
            pose (odometry frame = world frame at start).
        start_s: the plant's initial time.
    """

    def __init__(self, params: PhysicalParams | None = None, config: PlantConfig | None = None,
                 *, initial_pose: tuple[float, float, float] = (0.0, 0.0, 0.0),
                 pose_point: str = "axle", start_s: float = 0.0) -> None:
        self.params = p = params or PhysicalParams()
        self.config = c = config or PlantConfig()
        self.model = DynamicModel(p)
        if pose_point == "axle":
            xa, ya, th = initial_pose
        elif pose_point == "com":
            xa, ya, th = self.model.axle_from_com(*initial_pose)
        else:
            raise PlantError("Plant", "pose_point", "'axle' or 'com'", pose_point)
        self._state = self.model.state_from_axle(xa, ya, th)
        self._start = float(start_s)
        self._clock = self._start
        self._ticks = 0
        self._nsub = round(c.control_period_s / c.physics_dt_s)
        self._rng = random.Random(c.seed)
        # firmware geometry (may differ from truth: calibration mismatch)
        self._r_fw = p.wheel_radius_m * c.odometry_radius_scale
        self._b_fw = p.half_track_m * c.odometry_track_scale
        self._dc = c.dist_conv_mm / 1000.0
        self._cpr = self._r_fw / self._dc            # counts per wheel radian
        # limits (mutable through set_limits)
        self._vmax = c.max_vel_m_s
        self._wmax = c.max_rot_vel_rad_s
        self._wheel_top = math.inf    # absolute caps (Plant.set_absolute_limits)
        self._w_top = math.inf
        self.abs_limit_ticks = 0      # ticks whose wheel references the caps cut
        self._acc = c.accel_m_s2
        self._dec = c.decel_m_s2
        self._racc = c.rot_accel_rad_s2
        self._rdec = c.rot_decel_rad_s2
        self._tau_m_lim = min(p.motor_torque_max_nm, c.motor_torque_limit_nm
                              if c.motor_torque_limit_nm is not None else math.inf)
        self._k_gear = p.gearbox_efficiency * p.gear_ratio
        # command state
        self._mode = "body"               # "body" | "wheels" | "torque"
        self._v_cmd = self._w_cmd = 0.0
        self._l_cmd = self._r_cmd = 0.0
        self._v_sp = self._w_sp = 0.0
        self._l_sp = self._r_sp = 0.0      # wheel-mode rim speed setpoints
        self._tau_cmd = (0.0, 0.0)
        self._head_goal: float | None = None
        self._move: tuple[float, float, float, float] | None = None  # x0, y0, th0, dist
        self._enabled = True
        self._braking = False
        self._holding = False
        # per-wheel controller state, index 0 = right, 1 = left
        self._ref = [0.0, 0.0]            # wheel reference angle (firmware radians)
        self._integ = [0.0, 0.0]
        self._w_ref_prev = (0.0, 0.0)
        # per-wheel state observer (angle, rate, disturbance torque) on the quantised counts
        self._th_hat = [0.5 / self._cpr, 0.5 / self._cpr]
        self._w_hat = [0.0, 0.0]
        self._d_hat = [0.0, 0.0]
        j_obs = c.observer_inertia_kg_m2 or self.model.h1
        # PID gains: a triple closed-loop pole at -pid_pole for one wheel of inertia j_obs
        pp = c.pid_pole_rad_s
        self._kp = c.pid_kp if c.pid_kp is not None else 3 * j_obs * pp * pp
        self._kd = c.pid_kd if c.pid_kd is not None else 3 * j_obs * pp
        self._ki = c.pid_ki if c.pid_ki is not None else j_obs * pp ** 3
        hp = c.hold_pole_rad_s
        # hold PD: natural frequency hold_pole; a light D on the observer rate (it jumps at
        # each count edge, and a full-damping D kicks the wheel back across the edge): most
        # of the damping is the drive's back-EMF below (together ζ ≈ 0.5 for the defaults)
        self._kp_hold = j_obs * hp * hp
        self._kd_hold = 0.6 * j_obs * hp
        self._b_emf = (c.back_emf_damping_nm_s if c.back_emf_damping_nm_s is not None
                       else 3.0 * j_obs)
        self._obs_f, self._obs_l = _observer_gains(j_obs, c.control_period_s,
                                                   c.observer_pole_rad_s)
        # sensing
        self._counts = [0, 0]             # right, left (unbounded ints)
        self._noise_counts = [0, 0]
        self._slip = [0.0, 0.0]           # encoder-visible extra wheel angle from slip
        self._th_prev = [0.0, 0.0]
        self._odo = [xa, ya, th]
        self._stall_timer = [0.0, 0.0]
        self._stall = [False, False]
        self._blocked = [False, False]
        self._overlaps: Callable[[float, float, float], bool] | None = None
        self._push_out: Callable[[float, float, float], tuple[float, float] | None] | None = None
        self._inside = False              # the current pose already overlaps an obstacle
        self._wall_blocked = False
        self._sat = [False, False]
        self._tau_w = (0.0, 0.0)
        self._tau_m = (0.0, 0.0)
        self._meas = [0.0, 0.0]           # reported rim speeds (m/s), right, left
        # command latency (robot variant): (due tick, command, args), applied in _tick
        self._delay_ticks = round(c.command_delay_s / c.control_period_s)
        self._pending: deque[tuple[int, Callable[..., None], tuple[float, ...]]] = deque()
        self._replaying = False

    # ------------------------------------------------------------------------- time
    @property
    def time_s(self) -> float:
        return self._start + self._ticks * self.config.control_period_s

    def advance(self, dt: float) -> None:
        """Advance by ``dt`` seconds (whole control periods; a remainder is carried)."""
        self.advance_to(self._clock + dt)

    def advance_to(self, t_s: float) -> None:
        """Advance to the last control-period boundary at or before ``t_s`` (the requested
        time is remembered, so successive short advances add up)."""
        self._clock = max(self._clock, t_s)
        period = self.config.control_period_s
        n = math.floor((self._clock - self._start) / period + 1e-9) - self._ticks
        for _ in range(n):
            self._tick()

    # ------------------------------------------------------------------------- commands
    def set_velocity(self, v_m_s: float, w_rad_s: float) -> None:
        """VEL + RVEL: body speed and yaw rate setpoints (clamped to the maxima)."""
        if self._defer(self.set_velocity, (v_m_s, w_rad_s)):
            return
        self._enter_body()
        self._v_cmd, self._w_cmd = float(v_m_s), float(w_rad_s)
        self._head_goal = None
        self._move = None

    def set_trans_velocity(self, v_m_s: float) -> None:
        """VEL alone (the rotational channel keeps its mode)."""
        if self._defer(self.set_trans_velocity, (v_m_s,)):
            return
        self._enter_body()
        self._v_cmd = float(v_m_s)
        self._move = None

    def set_rot_velocity(self, w_rad_s: float) -> None:
        """RVEL / ROTATE alone (the translational channel keeps its mode)."""
        if self._defer(self.set_rot_velocity, (w_rad_s,)):
            return
        self._enter_body()
        self._w_cmd = float(w_rad_s)
        self._head_goal = None

    def set_wheel_velocities(self, left_m_s: float, right_m_s: float) -> None:
        """VEL2: per-wheel rim speed setpoints (each profiled with the trans accel/decel)."""
        if self._defer(self.set_wheel_velocities, (left_m_s, right_m_s)):
            return
        if self._mode != "wheels":
            if self._mode == "torque":
                self._reset_controller()
            b = self._b_fw
            self._l_sp = self._v_sp - b * self._w_sp
            self._r_sp = self._v_sp + b * self._w_sp
            self._mode = "wheels"
        self._l_cmd, self._r_cmd = float(left_m_s), float(right_m_s)
        self._head_goal = None
        self._move = None

    def set_heading_target(self, th_rad: float) -> None:
        """HEAD: turn to an absolute odometry heading (rotational position mode)."""
        if self._defer(self.set_heading_target, (th_rad,)):
            return
        self._enter_body()
        self._head_goal = float(th_rad)

    def set_delta_heading(self, dth_rad: float) -> None:
        """DHEAD: turn by ``dth_rad`` relative to the current odometry heading."""
        self.set_heading_target(self._odo[2] + dth_rad)

    def set_move_target(self, d_m: float) -> None:
        """MOVE: translate ``d_m`` along the current heading (translational position mode)."""
        if self._defer(self.set_move_target, (d_m,)):
            return
        self._enter_body()
        x, y, th = self._odo
        self._move = (x, y, th, float(d_m))

    def _defer(self, command: Callable[..., None], args: tuple[float, ...]) -> bool:
        """Queue a motion command for ``command_delay_s`` (True: queued, do nothing now)."""
        if self._delay_ticks <= 0 or self._replaying:
            return False
        self._pending.append((self._ticks + self._delay_ticks, command, args))
        return True

    def _release_due(self) -> None:
        """Apply the queued motion commands whose latency has passed (start of a tick)."""
        pending = self._pending
        while pending and pending[0][0] <= self._ticks:
            _, command, args = pending.popleft()
            self._replaying = True
            try:
                command(*args)
            finally:
                self._replaying = False

    @property
    def motion_done(self) -> bool:
        """True when no MOVE/HEAD goal is pending beyond its tolerance."""
        c = self.config
        if self._move is not None and abs(self._move_remaining()) > c.move_tolerance_m:
            return False
        return self._head_goal is None or abs(_wrap(self._head_goal - self._odo[2])) <= \
            c.heading_tolerance_rad

    def stop(self) -> None:
        """STOP: all setpoints to zero, decelerating at the configured decel."""
        if self._defer(self.stop, ()):
            return
        if self._mode == "wheels":
            self._l_cmd = self._r_cmd = 0.0
        else:
            self._enter_body()
            self._v_cmd = self._w_cmd = 0.0
        self._head_goal = None
        self._move = None

    def emergency_stop(self) -> None:
        """E_STOP: drop the profile to zero at once; the wheels brake as hard as the torque
        limit allows (pure speed control until at rest, no position catch-up)."""
        self._pending.clear()   # commands still in the latency pipeline never act
        self._enter_body()
        self._v_cmd = self._w_cmd = self._v_sp = self._w_sp = 0.0
        self._l_cmd = self._r_cmd = self._l_sp = self._r_sp = 0.0
        self._head_goal = None
        self._move = None
        self._braking = True

    def set_motors_enabled(self, on: bool) -> None:
        """ENABLE. Disabled: no drive torque; the shorted motors give a light viscous brake
        (``disabled_damping_nm_s`` per wheel) so the robot coasts to rest. Commands and
        setpoints are cleared, so enabling again never lurches."""
        on = bool(on)
        if on == self._enabled:
            return
        self._enabled = on
        self._pending.clear()
        self._v_cmd = self._w_cmd = self._v_sp = self._w_sp = 0.0
        self._l_cmd = self._r_cmd = self._l_sp = self._r_sp = 0.0
        self._head_goal = None
        self._move = None
        self._braking = False
        if self._mode == "torque":
            self._mode = "body"
            self._tau_cmd = (0.0, 0.0)
        self._reset_controller()

    @property
    def motors_enabled(self) -> bool:
        return self._enabled

    def set_torques(self, tau_r_nm: float, tau_l_nm: float) -> None:
        """Paper mode: wheel-side torques, held until the next command (bypasses the wheel
        controller and the amplifier limit; the physical motor limit still applies)."""
        self._mode = "torque"
        self._tau_cmd = (float(tau_r_nm), float(tau_l_nm))
        self._head_goal = None
        self._move = None

    def set_limits(self, *, max_v_m_s: float | None = None, max_w_rad_s: float | None = None,
                   accel_m_s2: float | None = None, decel_m_s2: float | None = None,
                   rot_accel_rad_s2: float | None = None,
                   rot_decel_rad_s2: float | None = None) -> None:
        """SETV, SETRV, SETA (accel / decel), SETRA. ``None`` keeps a value."""
        def check(name: str, v: float | None, cur: float) -> float:
            if v is None:
                return cur
            if not (math.isfinite(v) and v > 0):
                raise PlantError("Plant.set_limits", name, "a finite number > 0", v)
            return float(v)
        self._vmax = check("max_v_m_s", max_v_m_s, self._vmax)
        self._wmax = check("max_w_rad_s", max_w_rad_s, self._wmax)
        self._acc = check("accel_m_s2", accel_m_s2, self._acc)
        self._dec = check("decel_m_s2", decel_m_s2, self._dec)
        self._racc = check("rot_accel_rad_s2", rot_accel_rad_s2, self._racc)
        self._rdec = check("rot_decel_rad_s2", rot_decel_rad_s2, self._rdec)

    def set_absolute_limits(self, wheel_m_s: float, w_rad_s: float) -> None:
        """The firmware's absolute caps, applied to the profiled wheel references in every
        mode: no wheel faster than ``wheel_m_s``, no yaw rate above ``w_rad_s``. Both wheels
        are scaled by the same factor, so the path's curvature is kept (issue 10, §3)."""
        for name, v in (("wheel_m_s", wheel_m_s), ("w_rad_s", w_rad_s)):
            if not (v > 0):
                raise PlantError("Plant.set_absolute_limits", name, "a number > 0", v)
        self._wheel_top, self._w_top = float(wheel_m_s), float(w_rad_s)

    def _cap(self, right: float, left: float) -> tuple[float, float]:
        k = 1.0
        m = max(abs(right), abs(left))
        if m > self._wheel_top:
            k = self._wheel_top / m
        w = abs(right - left) / (2 * self._b_fw)
        if w * k > self._w_top:
            k = self._w_top / w
        if k >= 1.0:
            return right, left
        self.abs_limit_ticks += 1
        return right * k, left * k

    @property
    def limits(self) -> dict[str, float]:
        return {"max_v_m_s": self._vmax, "max_w_rad_s": self._wmax, "accel_m_s2": self._acc,
                "decel_m_s2": self._dec, "rot_accel_rad_s2": self._racc,
                "rot_decel_rad_s2": self._rdec}

    # ------------------------------------------------------------------------- faults
    def stall_wheel(self, side: str, on: bool) -> None:
        """Fault: block a wheel (``'left'``/``'right'``) as if jammed against an obstacle.
        The wheel cannot turn; the robot can only pivot about it. Reported as a stall once
        the controller saturates against it for ``stall_time_s``."""
        if side not in _SIDES:
            raise PlantError("Plant.stall_wheel", "side", "'left' or 'right'", side)
        i = _SIDES.index(side)
        if on and not self._blocked[i]:
            s = list(self._state)
            s[5 + i] = 0.0
            self._state = tuple(s)  # type: ignore[assignment]  # the 7 floats, one rate zeroed
        self._blocked[i] = bool(on)
        log.info("wheel_blocked", side=side, on=bool(on), t_s=round(self.time_s, 4))

    set_wheel_blocked = stall_wheel  # the name sim.firmware's PlantPort uses

    def set_obstacles(self, overlaps: Callable[[float, float, float], bool] | None,
                      push_out: Callable[[float, float, float], tuple[float, float] | None]
                      | None = None) -> None:
        """Solid obstacles: ``overlaps(x_m, y_m, th_rad)`` says whether the body at that TRUE
        axle pose touches or overlaps one (``sim.world.World.body_overlaps_wall``); ``None``
        (the default) is free space. ``push_out(x_m, y_m, th_rad)`` (optional) gives the
        smallest (dx, dy) that takes the body clear, or None: contact then slides. See the
        module docstring for the contact rule. A body that already overlaps an obstacle is
        not constrained until it is clear of it."""
        self._overlaps = overlaps
        self._push_out = push_out if overlaps is not None else None
        self._wall_blocked = False
        self._inside = overlaps is not None and overlaps(*self.true_pose())
        if self._inside:
            log.warning("body_overlaps_obstacle", pose=[round(v, 4) for v in self.true_pose()],
                        t_s=round(self.time_s, 4))

    @property
    def wall_blocked(self) -> bool:
        """True while an obstacle refuses the robot's motion (the last tick was refused)."""
        return self._wall_blocked

    def reset_odometry(self, x_m: float = 0.0, y_m: float = 0.0, th_rad: float = 0.0) -> None:
        """Set the dead-reckoned pose (the encoder counters keep running)."""
        self._odo = [float(x_m), float(y_m), float(th_rad)]

    # ------------------------------------------------------------------------- sensing
    def sense(self) -> Sensing:
        """Measured wheel rim speeds, yaw rate, encoder counters (int32) and stall flags."""
        v_r, v_l = self._meas
        return Sensing(v_l, v_r, (v_r - v_l) / (2 * self._b_fw), _wrap32(self._counts[1]),
                       _wrap32(self._counts[0]), self._stall[1], self._stall[0])

    def encoder_counts(self) -> tuple[int, int]:
        """(left, right) encoder counters, wrapped to signed 32 bits."""
        return _wrap32(self._counts[1]), _wrap32(self._counts[0])

    def odometry(self) -> tuple[float, float, float]:
        """Dead-reckoned axle pose (x_m, y_m, th_rad), heading unwrapped."""
        return self._odo[0], self._odo[1], self._odo[2]

    def measured_wheel_speeds(self) -> tuple[float, float]:
        """(left, right) measured rim speeds (m/s)."""
        return self._meas[1], self._meas[0]

    @property
    def stall_flags(self) -> tuple[bool, bool]:
        """(left, right) stall flags."""
        return self._stall[1], self._stall[0]

    def at_rest(self) -> bool:
        return abs(self._meas[0]) < 1e-3 and abs(self._meas[1]) < 1e-3

    @property
    def is_moving(self) -> bool:
        """Setpoints non-zero or wheels measurably turning (SIP 0x33 vs 0x32)."""
        return bool(self._v_sp or self._w_sp or self._l_sp or self._r_sp
                    or (self._mode == "torque" and any(self._tau_cmd)) or not self.at_rest())

    # ------------------------------------------------------------------------- truth
    @property
    def state(self) -> tuple[float, ...]:
        """The 7-float model state (x_G, y_G, phi, th_R, th_L, w_R, w_L)."""
        return self._state

    def true_pose(self, point: str = "axle") -> tuple[float, float, float]:
        """True pose of the axle midpoint (default) or of the mass centre (``"com"``)."""
        x, y, phi = self._state[0], self._state[1], self._state[2]
        if point == "com":
            return x, y, phi
        return self.model.axle_from_com(x, y, phi)

    def truth(self) -> Truth:
        s = self._state
        xa, ya, _ = self.model.axle_from_com(s[0], s[1], s[2])
        v, w = self.model.body_rates(s[5], s[6])
        return Truth(self.time_s, s[0], s[1], s[2], xa, ya, s[3], s[4], s[5], s[6], v, w,
                     self._tau_w[0], self._tau_w[1], self._tau_m[0], self._tau_m[1],
                     self._sat[0], self._sat[1], self._blocked[0], self._blocked[1],
                     self._wall_blocked)

    # ------------------------------------------------------------------------- internals
    def _enter_body(self) -> None:
        if self._mode == "body":
            return
        if self._mode == "wheels":
            b = self._b_fw
            self._v_sp = 0.5 * (self._r_sp + self._l_sp)
            self._w_sp = (self._r_sp - self._l_sp) / (2 * b)
            self._v_cmd, self._w_cmd = self._v_sp, self._w_sp
        else:  # from torque mode: start the profile at the measured motion
            v_r, v_l = self._meas
            self._v_sp = self._v_cmd = 0.5 * (v_r + v_l)
            self._w_sp = self._w_cmd = (v_r - v_l) / (2 * self._b_fw)
            self._reset_controller()
        self._mode = "body"

    def _reset_controller(self) -> None:
        self._holding = False     # the next hold snaps its target to a count-cell centre
        for i in (0, 1):
            self._ref[i] = self._th_hat[i]
            self._integ[i] = 0.0
        self._w_ref_prev = (self._w_hat[0], self._w_hat[1])

    def _move_remaining(self) -> float:
        assert self._move is not None
        x0, y0, th0, dist = self._move
        done = (self._odo[0] - x0) * math.cos(th0) + (self._odo[1] - y0) * math.sin(th0)
        return dist - done

    def _targets(self, dt: float) -> tuple[float, float]:
        """Profile the setpoints one tick; return the wheel rim-speed references (R, L)."""
        c = self.config
        if self._mode == "wheels":
            lim = self._vmax
            self._r_sp = _ramp(self._r_sp, _clamp(self._r_cmd, lim), self._acc, self._dec, dt)
            self._l_sp = _ramp(self._l_sp, _clamp(self._l_cmd, lim), self._acc, self._dec, dt)
            return self._cap(self._r_sp, self._l_sp)
        v_t = _clamp(self._v_cmd, self._vmax)
        w_t = _clamp(self._w_cmd, self._wmax)
        if self._move is not None:
            rem = self._move_remaining()
            mag = min(self._vmax, math.sqrt(2 * self._dec * abs(rem)), c.move_gain_s * abs(rem))
            v_t = math.copysign(mag, rem) if abs(rem) > 0.25 * c.move_tolerance_m else 0.0
        if self._head_goal is not None:
            err = _wrap(self._head_goal - self._odo[2])
            mag = min(self._wmax, math.sqrt(2 * self._rdec * abs(err)),
                      c.heading_gain_s * abs(err))
            w_t = math.copysign(mag, err) if abs(err) > 0.25 * c.heading_tolerance_rad else 0.0
        self._v_sp = _ramp(self._v_sp, v_t, self._acc, self._dec, dt)
        self._w_sp = _ramp(self._w_sp, w_t, self._racc, self._rdec, dt)
        b = self._b_fw
        return self._cap(self._v_sp + b * self._w_sp, self._v_sp - b * self._w_sp)

    def _tick(self) -> None:  # noqa: C901 - the motor controller's modes, inlined (hot path)
        c = self.config
        dt = c.control_period_s
        if self._pending:
            self._release_due()
        if c.kinematic and self._mode != "torque":
            self._tick_kinematic(dt)
            return
        model = self.model
        lim = self._tau_m_lim
        kg = self._k_gear
        sat = [False, False]
        if self._mode == "torque":
            plim = self.params.wheel_torque_max_nm
            tr, tl = self._tau_cmd
            tau = [_clamp(tr, plim), _clamp(tl, plim)]
            sat = [abs(tr) > plim, abs(tl) > plim]
        elif not self._enabled:
            damp, roll = c.disabled_damping_nm_s, c.disabled_rolling_nm
            w_r, w_l = self._state[5], self._state[6]
            tau = [-damp * w_r - roll * max(-1.0, min(1.0, w_r / _ROLL_EPS_RAD_S)),
                   -damp * w_l - roll * max(-1.0, min(1.0, w_l / _ROLL_EPS_RAD_S))]
        else:
            refs = self._targets(dt)
            tau = [0.0, 0.0]
            kp, kd, ki = self._kp, self._kd, self._ki
            tw_lim = lim * kg
            braking = self._braking
            th_hat, w_hat = self._th_hat, self._w_hat
            w_refs = (refs[0] / self._r_fw, refs[1] / self._r_fw)
            if c.pid_feedforward and not braking:
                a_r = (w_refs[0] - self._w_ref_prev[0]) / dt
                a_l = (w_refs[1] - self._w_ref_prev[1]) / dt
                ff = (model.h1 * a_r + model.h2 * a_l, model.h2 * a_r + model.h1 * a_l)
            else:
                ff = (0.0, 0.0)
            holding = (not braking and w_refs[0] == 0.0 and w_refs[1] == 0.0
                       and self._w_ref_prev[0] == 0.0 and self._w_ref_prev[1] == 0.0)
            if holding and not self._holding and not all(
                    abs(w_hat[i]) < _SETTLE_W_RAD_S
                    and abs(self._ref[i] - th_hat[i]) * self._cpr < _SETTLE_COUNTS
                    for i in (0, 1)):
                holding = False       # the full PID first brings the wheels back to rest
            if holding and not self._holding:
                # entering the hold: aim at the centre of the count cell holding the reference
                cpr = self._cpr
                for i in (0, 1):
                    self._ref[i] = (math.floor(self._ref[i] * cpr) + 0.5) / cpr
            self._holding = holding
            b_emf = self._b_emf
            w_true = (self._state[5], self._state[6])
            self._w_ref_prev = w_refs
            ref, integ = self._ref, self._integ
            copysign = math.copysign
            for i in (0, 1):
                w_ref = w_refs[i]
                if braking:
                    ref[i] = th_hat[i]
                    integ[i] = 0.0
                else:
                    ref[i] += w_ref * dt
                e = ref[i] - th_hat[i]
                # anti-windup: the reference never runs further ahead than the torque limit
                if kp > 0 and abs(e) * kp > tw_lim:
                    e = copysign(tw_lim / kp, e)
                    ref[i] = th_hat[i] + e
                if holding:
                    # holding still: PD on the cell centre, no integrator (no load at rest)
                    integ[i] = 0.0
                    demand = self._kp_hold * e - self._kd_hold * w_hat[i]
                else:
                    integ[i] += e * dt
                    if ki > 0 and abs(integ[i]) * ki > tw_lim:
                        integ[i] = copysign(tw_lim / ki, integ[i])
                    demand = kp * e + kd * (w_ref - w_hat[i]) + ki * integ[i] + ff[i]
                # voltage drive: back-EMF about the fed-forward reference speed (see PlantConfig)
                demand += b_emf * (w_ref - w_true[i])
                tau_m = demand / kg
                if tau_m >= lim or tau_m <= -lim:
                    sat[i] = True
                    tau[i] = (lim if tau_m > 0 else -lim) * kg
                else:
                    tau[i] = demand
            if braking and abs(w_hat[0]) < 0.02 and abs(w_hat[1]) < 0.02:
                self._braking = False
                self._reset_controller()
        self._tau_w = (tau[0], tau[1])
        self._tau_m = (tau[0] / kg, tau[1] / kg)
        self._sat = sat
        # --- physics: zero-order hold over the control period
        h = c.physics_dt_s
        state = self._state
        if self._blocked[0] or self._blocked[1]:
            for _ in range(self._nsub):
                state = self._rk4_blocked(state, self._tau_w, h)
        else:
            step = model.rk4_step
            tw = self._tau_w
            for _ in range(self._nsub):
                state = step(state, tw, h)
        if self._overlaps is not None:
            state = self._collide(state)
        self._state = state
        self._ticks += 1
        self._sense(dt)

    def _tick_kinematic(self, dt: float) -> None:
        """``kinematic``: the wheels turn at the profiled references (firmware radians) over
        the tick; the pose follows the model's own kinematics (its derivative with the wheel
        rates held, RK4); no torque, no inertia, no PID."""
        if self._enabled:
            refs = self._targets(dt)
            if self._braking:       # E-stop: a kinematic robot stops at once
                self._braking = False
            w_r, w_l = refs[0] / self._r_fw, refs[1] / self._r_fw
        else:
            w_r = w_l = 0.0
        if self._blocked[0]:
            w_r = 0.0
        if self._blocked[1]:
            w_l = 0.0
        self._tau_w = self._tau_m = (0.0, 0.0)
        self._sat = [False, False]
        x0 = self._state
        s0 = (x0[0], x0[1], x0[2], x0[3], x0[4], w_r, w_l)
        deriv = self.model.derivative
        h = self.config.physics_dt_s
        state: tuple[float, ...] = s0
        for _ in range(self._nsub):
            def f(x: tuple[float, ...]) -> tuple[float, ...]:
                d = deriv((*x[:5], w_r, w_l), (0.0, 0.0))
                return (d[0], d[1], d[2], d[3], d[4], 0.0, 0.0)
            k1 = f(state)
            k2 = f(tuple(a + 0.5 * h * b for a, b in zip(state, k1, strict=True)))
            k3 = f(tuple(a + 0.5 * h * b for a, b in zip(state, k2, strict=True)))
            k4 = f(tuple(a + h * b for a, b in zip(state, k3, strict=True)))
            state = tuple(a + h / 6 * (p + 2 * q + 2 * r + w)
                          for a, p, q, r, w in zip(state, k1, k2, k3, k4, strict=True))
        end: State = (state[0], state[1], state[2], state[3], state[4], state[5], state[6])
        if self._overlaps is not None:
            end = self._collide(end)
        self._state = end
        self._ticks += 1
        self._sense(dt)

    def _collide(self, new: State) -> State:
        """The contact rule: refuse a tick that ends overlapping an obstacle (see the module
        docstring). ``self._state`` is the start of the tick, ``new`` its free end."""
        assert self._overlaps is not None
        m = self.model
        hit = self._overlaps(*m.axle_from_com(new[0], new[1], new[2]))
        if not hit or self._inside:
            self._inside = hit          # an overlapping start is free until clear
            if self._wall_blocked:
                self._wall_blocked = False
                log.debug("wall_contact", blocked=False, t_s=round(self.time_s, 4))
            return new
        if not self._wall_blocked:
            self._wall_blocked = True
            log.debug("wall_contact", blocked=True, t_s=round(self.time_s, 4))
        old = self._state
        if self._push_out is not None:
            slid = self._slide(old, new)
            if slid is not None:
                return slid
        return (old[0], old[1], old[2], old[3], old[4], 0.0, 0.0)

    def _slide(self, old: State, new: State) -> State | None:
        """The sliding contact: the free end pose shoved clear of the wall, the forward speed
        into the wall removed (see the module docstring); None if no small shove clears it."""
        assert self._push_out is not None
        m = self.model
        xa, ya, th = m.axle_from_com(new[0], new[1], new[2])
        push = self._push_out(xa, ya, th)
        if push is None:
            return None
        dx, dy = push
        n = math.hypot(dx, dy)
        v, w = m.body_rates(new[5], new[6])
        if n > 0:
            hn = (math.cos(th) * dx + math.sin(th) * dy) / n
            if v * hn < 0:                       # driving into the wall
                v *= 1.0 - hn * hn
        r, b = self.params.wheel_radius_m, self.params.half_track_m
        w_r, w_l = (v + b * w) / r, (v - b * w) / r
        h = 0.5 * self.config.control_period_s
        return (new[0] + dx, new[1] + dy, new[2], old[3] + h * (old[5] + w_r),
                old[4] + h * (old[6] + w_l), w_r, w_l)

    def _rk4_blocked(self, s: State, tau: tuple[float, float], h: float) -> State:
        """RK4 with one or both wheels held at zero rate (the obstacle supplies the torque)."""
        m = self.model
        br, bl = self._blocked

        def deriv(x: tuple[float, ...]) -> tuple[float, ...]:
            x = (*x[:5], 0.0 if br else x[5], 0.0 if bl else x[6])
            d = list(m.derivative(x, tau))
            if br and bl:
                d[5] = d[6] = 0.0
            elif br:   # ω_R ≡ 0: h1 ω̇_L = τ_L − B ω_L (the Coriolis term vanishes with ω_R)
                d[5] = 0.0
                d[6] = (tau[1] - m.viscous * x[6]) / m.h1
            else:
                d[6] = 0.0
                d[5] = (tau[0] - m.viscous * x[5]) / m.h1
            return tuple(d)

        k1 = deriv(s)
        k2 = deriv(tuple(a + 0.5 * h * b for a, b in zip(s, k1, strict=True)))
        k3 = deriv(tuple(a + 0.5 * h * b for a, b in zip(s, k2, strict=True)))
        k4 = deriv(tuple(a + h * b for a, b in zip(s, k3, strict=True)))
        out = [a + h / 6 * (p + 2 * q + 2 * r + w)
               for a, p, q, r, w in zip(s, k1, k2, k3, k4, strict=True)]
        if br:
            out[5] = 0.0
        if bl:
            out[6] = 0.0
        x_g, y_g, phi, th_r, th_l, w_r, w_l = out
        return (x_g, y_g, phi, th_r, th_l, w_r, w_l)

    def _sense(self, dt: float) -> None:
        # hot path (every tick): the lists and constants as locals; each wheel's observer,
        # measured speed and stall test in one pass (same arithmetic and RNG order as before)
        c = self.config
        s = self._state
        cpr = self._cpr
        dc = self._dc
        sat, slip, th_prev = self._sat, self._slip, self._th_prev
        counts, noise_counts = self._counts, self._noise_counts
        slip_ratio = c.saturation_slip_ratio
        enc_noise = c.encoder_noise_std_counts
        floor = math.floor
        inc0 = inc1 = 0
        for i in (0, 1):
            th = s[3 + i]
            if slip_ratio and sat[i]:
                # saturated torque: the tyre slips; driving it spins ahead of the ground,
                # braking it lags behind (encoder-level slip: the body keeps the no-slip model)
                d_th = th - th_prev[i]
                slip[i] += slip_ratio * abs(d_th) * (
                    1.0 if self._tau_w[i] * s[5 + i] > 0 else -1.0)
            th_prev[i] = th
            raw = floor((th + slip[i]) * cpr)
            if enc_noise:
                noise_counts[i] += round(self._rng.gauss(0.0, enc_noise))
            new = raw + noise_counts[i]
            if i:
                inc1 = new - counts[1]
            else:
                inc0 = new - counts[0]
            counts[i] = new
        # odometry of the axle from the increments (midpoint heading)
        odo = self._odo
        sr, sl = inc0 * dc, inc1 * dc
        ds = 0.5 * (sr + sl)
        dth = (sr - sl) / (2 * self._b_fw)
        mid = odo[2] + 0.5 * dth
        odo[0] += ds * math.cos(mid)
        odo[1] += ds * math.sin(mid)
        odo[2] += dth
        # observer: predict with the applied torque, correct with the count (cell centre);
        # measured wheel rim speeds: the observer's rate estimate (+ optional seeded noise);
        # stall: torque saturated while the wheel (nearly) does not turn
        (f01, f02, f12, g0, g1), (l0, l1, l2) = self._obs_f, self._obs_l
        th_hat, w_hat, d_hat = self._th_hat, self._w_hat, self._d_hat
        tau_w, meas, r_fw = self._tau_w, self._meas, self._r_fw
        stall_timer, stall = self._stall_timer, self._stall
        noise = c.speed_noise_std_m_s
        stall_speed, stall_time = c.stall_speed_m_s, c.stall_time_s - 1e-12
        for i in (0, 1):
            tq = tau_w[i]
            th = th_hat[i] + f01 * w_hat[i] + f02 * d_hat[i] + g0 * tq
            w = w_hat[i] + f12 * d_hat[i] + g1 * tq
            eps = (counts[i] + 0.5) / cpr - th
            th_hat[i] = th + l0 * eps
            w_hat[i] = w_i = w + l1 * eps
            d_hat[i] += l2 * eps
            m = w_i * r_fw
            if noise:
                m += self._rng.gauss(0.0, noise)
            meas[i] = m
            if sat[i] and abs(m) < stall_speed:
                stall_timer[i] += dt
            else:
                stall_timer[i] = 0.0
            stalled = stall_timer[i] >= stall_time
            if stalled != stall[i]:
                log.info("wheel_stall", side=_SIDES[i], stalled=stalled,
                         t_s=round(self.time_s, 4))
                stall[i] = stalled

def _observer_gains(j: float, dt: float, pole_rad_s: float
                    ) -> tuple[tuple[float, float, float, float, float],
                               tuple[float, float, float]]:
    """Discrete observer for θ̇ = ω, ω̇ = (τ + d)/J, ḋ = 0 with a triple pole at
    exp(−pole·dt) (Ackermann, predictor–corrector form). Returns the transition entries
    (F01, F02, F12, G0, G1) and the gains (L0, L1, L2)."""
    import numpy as np

    f = np.array([[1.0, dt, dt * dt / (2 * j)], [0.0, 1.0, dt / j], [0.0, 0.0, 1.0]])
    c = np.array([[1.0, 0.0, 0.0]]) @ f
    a = math.exp(-pole_rad_s * dt)
    phi = (f - a * np.eye(3)) @ (f - a * np.eye(3)) @ (f - a * np.eye(3))
    obs = np.vstack([c, c @ f, c @ f @ f])
    gains = phi @ np.linalg.solve(obs, np.array([0.0, 0.0, 1.0]))
    return ((dt, dt * dt / (2 * j), dt / j, dt * dt / (2 * j), dt / j),
            (float(gains[0]), float(gains[1]), float(gains[2])))


def _wrap32(n: int) -> int:
    n %= _INT32
    return n - _INT32 if n >= 2**31 else n


def plant_from_config(cfg: SimConfig | str | pathlib.Path | None = None, *,
                      initial_pose: tuple[float, float, float] = (0.0, 0.0, 0.0),
                      pose_point: str = "axle", start_s: float = 0.0) -> Plant:
    """Convenience: a :class:`Plant` from a :class:`SimConfig` or an ``etc/sim`` name/path
    (the keywords are :class:`Plant`'s)."""
    if not isinstance(cfg, SimConfig):
        cfg = load_sim_config(cfg)
    return Plant(cfg.physical, cfg.plant, initial_pose=initial_pose, pose_point=pose_point,
                 start_s=start_s)


__all__.append("plant_from_config")
