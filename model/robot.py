"""The one physics model of the PowerBot: parameters, identification, presets, dynamics.

This module owns (model.md §0–2, seed 000):

* :class:`PhysicalParams` — the physical parameters in SI units, with the presets of
  model.md §1.4 (:func:`preset`) and overrides from a parsed YAML mapping
  (:func:`load_physical_params`; reading the file itself is done by the caller, this
  module does no I/O);
* :func:`identify_from_seed` — the recomputation of model.md §1.2–1.3 (mass centre from the
  two-block split, box and wheel inertia tensors moved with the parallel-axis theorem,
  total mass, yaw inertia, plausibility of the reflected rotor inertia) from the raw data of
  seed 000 (:class:`SeedData`);
* :class:`DynamicModel` — the Euler–Lagrange model with the three nonholonomic constraints
  reduced to wheel-rate coordinates (model.md §2.3–2.4): ``H η̇ + C(φ̇) η + B η = τ_w``.
  The hot path (:meth:`DynamicModel.derivative`, :meth:`DynamicModel.rk4_step`) is written in
  plain floats; the full constrained model with its multipliers λ (§2.2) and the matrices
  ``A(q)``, ``S(q)`` (§2.1) are given in NumPy as a cross-check.

State convention (model.md §2.4): 7 floats ``(x_G, y_G, phi, th_R, th_L, w_R, w_L)``; ``phi`` is
kept unwrapped. Wheel torques ``tau_w = (tau_R, tau_L)`` are wheel-side (after the gearbox).
This module is also the linearizing controller's internal model (model.md §3), evaluated with
possibly perturbed parameters (:meth:`PhysicalParams.perturbed`).
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping
from dataclasses import Field, dataclass, field, fields, replace

import numpy as np

from powerbot.model.errors import ModelError

__all__ = [
    "INERTIAL_FIELDS",
    "KINEMATIC_FIELDS",
    "PRESETS",
    "DynamicModel",
    "Identification",
    "PhysicalParams",
    "PhysicalParamsError",
    "SeedData",
    "State",
    "axle_from_com",
    "body_rates",
    "com_from_axle",
    "constraint_matrix",
    "identify_from_seed",
    "load_physical_params",
    "null_space_basis",
    "preset",
    "wheel_rates",
]

State = tuple[float, float, float, float, float, float, float]


class PhysicalParamsError(ModelError, ValueError):
    """A physical-parameter source holds something unexpected.

    ``source`` names the file (or mapping) and ``key`` the offending entry.
    """

    def __init__(self, source: str, key: str, expected: str, found: object) -> None:
        self.source = source
        self.key = key
        self.expected = expected
        self.found = found
        super().__init__(f"{source}: key {key!r}: expected {expected}, found {found!r}")


# ---------------------------------------------------------------------------------------------
# Parameters
# ---------------------------------------------------------------------------------------------

INERTIAL_FIELDS: tuple[str, ...] = ("mass_kg", "yaw_inertia_kg_m2", "wheel_inertia_kg_m2")
KINEMATIC_FIELDS: tuple[str, ...] = ("wheel_radius_m", "half_track_m", "com_offset_m")
_FIELD_GROUPS: dict[str, tuple[str, ...]] = {
    "inertial": INERTIAL_FIELDS,
    "kinematic": KINEMATIC_FIELDS,
    "all": INERTIAL_FIELDS + KINEMATIC_FIELDS,
}


@dataclass(frozen=True, slots=True)
class PhysicalParams:
    """Physical parameters of the robot (SI). Defaults = model.md §1.4 "default" column.

    ``wheel_inertia_kg_m2`` is the spin inertia of one drive wheel *including* the rotor
    inertia reflected through the gearbox (N² J_r); ``rotor_inertia_kg_m2`` is informative
    only (it is not added again). ``viscous_friction_nm_s`` is B on the wheel side
    (N m s/rad). Wheel torque from motor torque: ``tau_w = gearbox_efficiency · N · tau_m``;
    ``motor_torque_max_nm`` saturates ``|tau_m|``.
    """

    wheel_radius_m: float = 0.135
    half_track_m: float = 0.313
    com_offset_m: float = 0.0717
    lookahead_from_com_m: float = 0.3583
    mass_kg: float = 130.0
    yaw_inertia_kg_m2: float = 12.6
    wheel_inertia_kg_m2: float = 0.0947
    gear_ratio: float = 22.3
    rotor_inertia_kg_m2: float = 8.0e-5
    viscous_friction_nm_s: float = 0.0
    gearbox_efficiency: float = 1.0
    motor_torque_max_nm: float = math.inf

    def __post_init__(self) -> None:
        for name in ("wheel_radius_m", "half_track_m", "mass_kg", "gear_ratio"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
                raise PhysicalParamsError("PhysicalParams", name, "a finite number > 0", value)
        for name in ("yaw_inertia_kg_m2", "wheel_inertia_kg_m2", "rotor_inertia_kg_m2",
                     "viscous_friction_nm_s"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value >= 0):
                raise PhysicalParamsError("PhysicalParams", name, "a finite number >= 0", value)
        if not (0 < self.gearbox_efficiency <= 1):
            raise PhysicalParamsError("PhysicalParams", "gearbox_efficiency", "0 < value <= 1",
                                      self.gearbox_efficiency)
        if not self.motor_torque_max_nm > 0:
            raise PhysicalParamsError("PhysicalParams", "motor_torque_max_nm", "> 0 (inf = none)",
                                      self.motor_torque_max_nm)

    @property
    def lookahead_m(self) -> float:
        """ℓ = d + L_r: distance of the controlled point P ahead of the axle midpoint A."""
        return self.com_offset_m + self.lookahead_from_com_m

    @property
    def wheel_torque_max_nm(self) -> float:
        """Largest wheel-side torque magnitude the motor can produce (inf = unsaturated)."""
        return self.gearbox_efficiency * self.gear_ratio * self.motor_torque_max_nm

    def perturbed(self, factor: float, fields: str | Iterable[str] = "all") -> PhysicalParams:
        """Copy with the chosen fields multiplied by ``factor`` (e.g. 1.1 for +10 %).

        ``fields`` is a group name — ``"inertial"`` (m, I_G, I_w), ``"kinematic"`` (r, b, d),
        ``"all"`` (both groups) — or an iterable of field names (model.md §7.2 item 12).
        """
        if isinstance(fields, str):
            if fields not in _FIELD_GROUPS:
                raise PhysicalParamsError("perturbed", "fields",
                                          f"one of {sorted(_FIELD_GROUPS)} or field names", fields)
            names = _FIELD_GROUPS[fields]
        else:
            names = tuple(fields)
        known = {f.name for f in _dataclass_fields()}
        for name in names:
            if name not in known:
                raise PhysicalParamsError("perturbed", name, "a PhysicalParams field", name)
        return replace(self, **{n: getattr(self, n) * factor for n in names})

    def as_dict(self) -> dict[str, float]:
        return {f.name: getattr(self, f.name) for f in _dataclass_fields()}


def _dataclass_fields() -> tuple[Field[float], ...]:  # the method above shadows ``fields``
    return fields(PhysicalParams)


PRESETS: dict[str, PhysicalParams] = {
    # model.md §1.4, recommended reading of seed 000 (r is the diameter/2, J_r reflected).
    "default": PhysicalParams(),
    # model.md §1.4, the seed's numbers taken literally (r = 0.27 m, J_r = 0.04 kg m² at the
    # rotor, hence I_w = I_axle + N² J_r = 0.2187 + 19.892 = 20.11 kg m²).
    "seed-literal": PhysicalParams(wheel_radius_m=0.27, wheel_inertia_kg_m2=20.11,
                                   rotor_inertia_kg_m2=0.04),
}


def preset(name: str) -> PhysicalParams:
    """Named parameter preset (``default`` or ``seed-literal``, model.md §1.4)."""
    try:
        return PRESETS[name]
    except KeyError:
        raise PhysicalParamsError("preset", "name", f"one of {sorted(PRESETS)}", name) from None


def load_physical_params(data: Mapping[str, object] | None = None, *, source: str = "<mapping>",
                         base: PhysicalParams | str | None = None,
                         **overrides: float) -> PhysicalParams:
    """Build parameters from a parsed YAML mapping plus keyword overrides.

    The mapping may hold ``preset: <name>`` (the base, default ``"default"``) and any
    :class:`PhysicalParams` field name. Unknown keys and non-numeric values raise
    :class:`PhysicalParamsError` naming ``source`` (the file name) and the key. ``base``
    (a preset name or params) is used when the mapping names no preset; keyword
    ``overrides`` are applied last. ``"inf"``/``.inf`` are accepted for the torque limit.
    """
    data = dict(data or {})
    known = {f.name for f in _dataclass_fields()}
    chosen = data.pop("preset", None)
    if chosen is None:
        chosen = base if base is not None else "default"
    if isinstance(chosen, PhysicalParams):
        params = chosen
    elif isinstance(chosen, str) and chosen in PRESETS:
        params = PRESETS[chosen]
    else:
        raise PhysicalParamsError(source, "preset", f"one of {sorted(PRESETS)}", chosen)
    values: dict[str, float] = {}
    for where, mapping in ((source, data), ("overrides", overrides)):
        for key, value in mapping.items():
            if key not in known:
                raise PhysicalParamsError(where, str(key),
                                          f"a physical parameter ({', '.join(sorted(known))})",
                                          value)
            number = value
            if isinstance(value, str):
                try:
                    number = float(value.replace(".inf", "inf"))
                except ValueError:
                    raise PhysicalParamsError(where, key, "a number", value) from None
            if isinstance(number, bool) or not isinstance(number, (int, float)):
                raise PhysicalParamsError(where, key, "a number", number)
            values[key] = float(number)
    try:
        return replace(params, **values)
    except PhysicalParamsError as exc:
        raise PhysicalParamsError(source, exc.key, exc.expected, exc.found) from None


# ---------------------------------------------------------------------------------------------
# Identification from seed 000's raw data (model.md §1.2–1.3)
# ---------------------------------------------------------------------------------------------

@dataclass(frozen=True, slots=True)
class SeedData:
    """Raw physical data of seed 000 (SI), plus the stated assumptions of model.md §1.3.

    x runs along the robot from the battery end O; the batteries occupy [0, L_b], the
    electronics [L_b, L_b + L_e]. Wheel thickness, caster size/placement are assumptions
    (model.md §1.3 [P]); ``wheel_radius_m`` is the recommended reading (0.27 literal).
    """

    length_m: float = 0.832
    width_m: float = 0.626
    height_m: float = 0.48
    electronics_length_m: float = 0.432
    battery_length_m: float = 0.400
    electronics_mass_kg: float = 62.0
    battery_mass_kg: float = 50.0
    drive_wheel_mass_kg: float = 6.0
    caster_mass_kg: float = 3.0
    wheel_radius_m: float = 0.135
    wheel_thickness_m: float = 0.05
    caster_radius_m: float = 0.07
    caster_thickness_m: float = 0.04
    caster_behind_com_m: float = 0.40
    caster_lateral_m: float = 0.20
    half_track_m: float = 0.313
    com_offset_m: float = 0.0717           # the seed's design value d (not reproducible, §1.2)
    gear_ratio: float = 22.3
    rotor_inertia_literal_kg_m2: float = 0.04
    reflected_rotor_kg_m2: float = 0.04    # the plausible reading: N² J_r = 0.04 kg m²


Tensor = tuple[tuple[float, float, float], tuple[float, float, float], tuple[float, float, float]]


@dataclass(frozen=True, slots=True)
class Identification:
    """Result of :func:`identify_from_seed` (SI; tensors about the stated points, axes x/y/z
    = longitudinal/lateral/vertical)."""

    com_from_battery_end_m: float
    com_from_electronics_end_m: float
    electronics_inertia_own: Tensor
    battery_inertia_own: Tensor
    electronics_inertia_about_com: Tensor
    battery_inertia_about_com: Tensor
    platform_inertia_about_com: Tensor
    wheel_inertia_own: Tensor               # axle along y
    wheel_spin_inertia_kg_m2: float         # I_axle = ½ m_w r²
    wheel_diametral_inertia_kg_m2: float    # I_diam = m_w (3 r² + h²)/12
    reflected_rotor_literal_kg_m2: float    # N² J_r with J_r literal
    rotor_literal_implausible: bool
    effective_mass_literal_kg: float        # m + 2 (I_axle + N² J_r literal)/r²
    wheel_inertia_kg_m2: float              # I_axle + reflected reading (the model's I_w)
    effective_mass_kg: float                # m + 2 I_w / r²
    rotor_inertia_kg_m2: float              # J_r implied by the reflected reading
    platform_mass_kg: float
    total_mass_kg: float
    yaw_inertia_platform_wheels_kg_m2: float
    yaw_inertia_kg_m2: float                # including casters
    yaw_inertia_about_axle_kg_m2: float
    notes: tuple[str, ...] = field(default=())

    def to_params(self, base: PhysicalParams | None = None) -> PhysicalParams:
        """Parameters with the identified mass, yaw inertia and wheel inertia."""
        return replace(base or PhysicalParams(), mass_kg=self.total_mass_kg,
                       yaw_inertia_kg_m2=self.yaw_inertia_kg_m2,
                       wheel_inertia_kg_m2=self.wheel_inertia_kg_m2,
                       rotor_inertia_kg_m2=self.rotor_inertia_kg_m2)


def _box_inertia(m: float, a: float, w: float, h: float) -> np.ndarray:
    """Inertia tensor of a homogeneous box (edges a along x, w along y, h along z)."""
    return np.diag([m * (w * w + h * h) / 12, m * (a * a + h * h) / 12, m * (a * a + w * w) / 12])


def _cylinder_inertia_y(m: float, r: float, h: float) -> np.ndarray:
    """Solid cylinder, axis along y (a wheel on a lateral axle)."""
    diam = m * (3 * r * r + h * h) / 12
    return np.diag([diam, 0.5 * m * r * r, diam])


def _parallel_axis(inertia: np.ndarray, m: float, offset: Iterable[float]) -> np.ndarray:
    """Move a tensor about the body's own mass centre to a point at ``-offset`` from it
    (``offset`` = position of the body centre relative to the new point)."""
    p = np.asarray(tuple(offset), dtype=float)
    return inertia + m * (float(p @ p) * np.eye(3) - np.outer(p, p))


def _tensor(a: np.ndarray) -> Tensor:
    # a is 3×3 (an inertia tensor): three rows of three
    return tuple(tuple(float(x) for x in row) for row in a)  # type: ignore[return-value]


def identify_from_seed(seed: SeedData | None = None) -> Identification:
    """Recompute the mass centre and inertias of model.md §1.2–1.3 from seed 000's data."""
    s = seed or SeedData()
    me, mb = s.electronics_mass_kg, s.battery_mass_kg
    m_platform = me + mb
    # §1.2: two homogeneous blocks, x from the battery end.
    x_b = s.battery_length_m / 2
    x_e = s.battery_length_m + s.electronics_length_m / 2
    og = (mb * x_b + me * x_e) / m_platform
    length = s.battery_length_m + s.electronics_length_m
    # §1.3: boxes about their own centres, then about the two-block mass centre.
    ie_own = _box_inertia(me, s.electronics_length_m, s.width_m, s.height_m)
    ib_own = _box_inertia(mb, s.battery_length_m, s.width_m, s.height_m)
    ie_g = _parallel_axis(ie_own, me, (x_e - og, 0.0, 0.0))
    ib_g = _parallel_axis(ib_own, mb, (x_b - og, 0.0, 0.0))
    ip = ie_g + ib_g
    # Drive wheels: solid cylinders on the axle, d behind G, at ±b.
    r, mw = s.wheel_radius_m, s.drive_wheel_mass_kg
    iw_own = _cylinder_inertia_y(mw, r, s.wheel_thickness_m)
    i_axle = float(iw_own[1, 1])
    i_diam = float(iw_own[0, 0])
    n2 = s.gear_ratio ** 2
    n2jr_literal = n2 * s.rotor_inertia_literal_kg_m2
    wheels_g = sum((_parallel_axis(iw_own, mw, (-s.com_offset_m, y, 0.0))
                    for y in (s.half_track_m, -s.half_track_m)), np.zeros((3, 3)))
    # Casters (assumed placement, §1.3 [P]); spin axis lateral like the wheels.
    mc = s.caster_mass_kg
    ic_own = _cylinder_inertia_y(mc, s.caster_radius_m, s.caster_thickness_m)
    casters_g = sum((_parallel_axis(ic_own, mc, (-s.caster_behind_com_m, y, 0.0))
                     for y in (s.caster_lateral_m, -s.caster_lateral_m)), np.zeros((3, 3)))
    m_total = m_platform + 2 * mw + 2 * mc
    i_g_pw = float(ip[2, 2] + wheels_g[2, 2])
    i_g = float(i_g_pw + casters_g[2, 2])
    i_w = i_axle + s.reflected_rotor_kg_m2
    m_eff_literal = m_total + 2 * (i_axle + n2jr_literal) / r ** 2
    implausible = m_eff_literal > 2 * m_total
    notes = []
    if implausible:
        notes.append(
            f"N^2 J_r = {n2jr_literal:.2f} kg m^2 per wheel with J_r = "
            f"{s.rotor_inertia_literal_kg_m2} kg m^2 at the rotor would give an effective mass "
            f"of {m_eff_literal:.0f} kg for a {m_total:.0f} kg robot: implausible; using the "
            f"reflected reading N^2 J_r = {s.reflected_rotor_kg_m2} kg m^2 (model.md §1.3)")
    notes.append(f"mass centre from the two-block split is {og * 100:.2f} cm from the battery "
                 "end; the seed's OG = 47.37 cm is not reproducible (model.md §1.2)")
    return Identification(
        com_from_battery_end_m=og,
        com_from_electronics_end_m=length - og,
        electronics_inertia_own=_tensor(ie_own),
        battery_inertia_own=_tensor(ib_own),
        electronics_inertia_about_com=_tensor(ie_g),
        battery_inertia_about_com=_tensor(ib_g),
        platform_inertia_about_com=_tensor(ip),
        wheel_inertia_own=_tensor(iw_own),
        wheel_spin_inertia_kg_m2=i_axle,
        wheel_diametral_inertia_kg_m2=i_diam,
        reflected_rotor_literal_kg_m2=n2jr_literal,
        rotor_literal_implausible=implausible,
        effective_mass_literal_kg=m_eff_literal,
        wheel_inertia_kg_m2=i_w,
        effective_mass_kg=m_total + 2 * i_w / r ** 2,
        rotor_inertia_kg_m2=s.reflected_rotor_kg_m2 / n2,
        platform_mass_kg=m_platform,
        total_mass_kg=m_total,
        yaw_inertia_platform_wheels_kg_m2=i_g_pw,
        yaw_inertia_kg_m2=i_g,
        yaw_inertia_about_axle_kg_m2=i_g + m_total * s.com_offset_m ** 2,
        notes=tuple(notes),
    )


# ---------------------------------------------------------------------------------------------
# Kinematic helpers (model.md §0)
# ---------------------------------------------------------------------------------------------

_DEFAULT = PhysicalParams()


def axle_from_com(x_G: float, y_G: float, phi: float,
                  params: PhysicalParams | None = None) -> tuple[float, float, float]:
    """Axle pose (x_A, y_A, phi) from the mass-centre pose; A is d behind G."""
    d = (params or _DEFAULT).com_offset_m
    return x_G - d * math.cos(phi), y_G - d * math.sin(phi), phi


def com_from_axle(x_A: float, y_A: float, phi: float,
                  params: PhysicalParams | None = None) -> tuple[float, float, float]:
    """Mass-centre pose (x_G, y_G, phi) from the axle pose; G is d ahead of A."""
    d = (params or _DEFAULT).com_offset_m
    return x_A + d * math.cos(phi), y_A + d * math.sin(phi), phi


def wheel_rates(v: float, w: float, params: PhysicalParams | None = None) -> tuple[float, float]:
    """(w_R, w_L) wheel angular rates from body speed v (m/s) and yaw rate w (rad/s)."""
    p = params or _DEFAULT
    r, b = p.wheel_radius_m, p.half_track_m
    return (v + b * w) / r, (v - b * w) / r


def body_rates(w_R: float, w_L: float,
               params: PhysicalParams | None = None) -> tuple[float, float]:
    """(v, w) body speed of A and yaw rate from the wheel angular rates."""
    p = params or _DEFAULT
    r, b = p.wheel_radius_m, p.half_track_m
    return r * (w_R + w_L) / 2, r * (w_R - w_L) / (2 * b)


def constraint_matrix(phi: float, params: PhysicalParams | None = None) -> np.ndarray:
    """A(q) (3×5) of model.md §2.1, q = (x_G, y_G, phi, th_R, th_L); A(q) q̇ = 0."""
    p = params or _DEFAULT
    r, b, d = p.wheel_radius_m, p.half_track_m, p.com_offset_m
    s, c = math.sin(phi), math.cos(phi)
    return np.array([[-s, c, -d, 0.0, 0.0],
                     [c, s, b, -r, 0.0],
                     [c, s, -b, 0.0, -r]])


def null_space_basis(phi: float, params: PhysicalParams | None = None) -> np.ndarray:
    """S(q) (5×2) of model.md §2.1: q̇ = S(q) η, A(q) S(q) = 0."""
    p = params or _DEFAULT
    r, b, d = p.wheel_radius_m, p.half_track_m, p.com_offset_m
    k = r / (2 * b)
    s, c = math.sin(phi), math.cos(phi)
    return np.array([[k * (b * c - d * s), k * (b * c + d * s)],
                     [k * (b * s + d * c), k * (b * s - d * c)],
                     [k, -k],
                     [1.0, 0.0],
                     [0.0, 1.0]])


# ---------------------------------------------------------------------------------------------
# Dynamics (model.md §2.2–2.4)
# ---------------------------------------------------------------------------------------------

class DynamicModel:
    """Reduced Euler–Lagrange dynamics ``H η̇ + C(φ̇) η + B η = τ_w`` (model.md §2.3).

    ``H = [[h1, h2], [h2, h1]]``, ``C = coriolis_k · φ̇ · [[0, 1], [-1, 0]]``, ``B = b_visc I``.
    Floats only on the hot path; nothing mutates an instance after construction.
    """

    __slots__ = (
        "_det",
        "_half_r",
        "_hi11",
        "_hi12",
        "b",
        "c",
        "coriolis_k",
        "d",
        "h1",
        "h2",
        "i_g",
        "i_w",
        "m",
        "params",
        "r",
        "viscous",
    )

    def __init__(self, params: PhysicalParams | None = None) -> None:
        p = params or PhysicalParams()
        self.params = p
        self.r = p.wheel_radius_m
        self.b = p.half_track_m
        self.d = p.com_offset_m
        self.c = self.r / (2 * self.b)
        self.m = p.mass_kg
        self.i_g = p.yaw_inertia_kg_m2
        self.i_w = p.wheel_inertia_kg_m2
        c2 = self.c * self.c
        self.h1 = self.i_w + c2 * (self.m * (self.b ** 2 + self.d ** 2) + self.i_g)
        self.h2 = c2 * (self.m * (self.b ** 2 - self.d ** 2) - self.i_g)
        self.coriolis_k = self.r ** 2 * self.m * self.d / (2 * self.b)
        self.viscous = p.viscous_friction_nm_s
        self._det = self.h1 * self.h1 - self.h2 * self.h2
        if not self._det > 0:
            raise PhysicalParamsError("DynamicModel", "params", "a positive-definite H",
                                      (self.h1, self.h2))
        self._hi11 = self.h1 / self._det      # H⁻¹ = [[hi11, hi12], [hi12, hi11]]
        self._hi12 = -self.h2 / self._det
        self._half_r = self.r / 2

    # -- matrices ------------------------------------------------------------------------------
    def inertia_matrix(self) -> np.ndarray:
        """H (2×2)."""
        return np.array([[self.h1, self.h2], [self.h2, self.h1]])

    def coriolis_matrix(self, phidot: float) -> np.ndarray:
        """C(φ̇) (2×2), skew-symmetric."""
        k = self.coriolis_k * phidot
        return np.array([[0.0, k], [-k, 0.0]])

    def mass_matrix(self) -> np.ndarray:
        """M = diag(m, m, I_G, I_w, I_w) of the unreduced model (§2.2)."""
        return np.diag([self.m, self.m, self.i_g, self.i_w, self.i_w])

    # -- reduced dynamics ----------------------------------------------------------------------
    def forward(self, eta: tuple[float, float], phidot: float,
                tau_w: tuple[float, float]) -> tuple[float, float]:
        """η̇ = H⁻¹ (τ_w − C(φ̇) η − B η)."""
        w_r, w_l = eta
        kc = self.coriolis_k * phidot
        f_r = tau_w[0] - kc * w_l - self.viscous * w_r
        f_l = tau_w[1] + kc * w_r - self.viscous * w_l
        return (self._hi11 * f_r + self._hi12 * f_l, self._hi12 * f_r + self._hi11 * f_l)

    def computed_torque(self, eta: tuple[float, float], phidot: float,
                        u: tuple[float, float]) -> tuple[float, float]:
        """τ_w = H u + C(φ̇) η + B η (gives η̇ = u on a model with these parameters)."""
        w_r, w_l = eta
        kc = self.coriolis_k * phidot
        return (self.h1 * u[0] + self.h2 * u[1] + kc * w_l + self.viscous * w_r,
                self.h2 * u[0] + self.h1 * u[1] - kc * w_r + self.viscous * w_l)

    def derivative(self, state: State | tuple[float, ...],
                   tau_w: tuple[float, float]) -> State:
        """ẋ of the 7-state ODE (model.md §2.4)."""
        _, _, phi, _, _, w_r, w_l = state
        v = self._half_r * (w_r + w_l)
        w = self.c * (w_r - w_l)
        cphi, sphi = math.cos(phi), math.sin(phi)
        dw = self.d * w
        kc = self.coriolis_k * w
        f_r = tau_w[0] - kc * w_l - self.viscous * w_r
        f_l = tau_w[1] + kc * w_r - self.viscous * w_l
        return (v * cphi - dw * sphi, v * sphi + dw * cphi, w, w_r, w_l,
                self._hi11 * f_r + self._hi12 * f_l, self._hi12 * f_r + self._hi11 * f_l)

    def rk4_step(self, state: State | tuple[float, ...], tau_w: tuple[float, float],
                 dt: float) -> State:
        """One classical RK4 step of length ``dt`` with ``tau_w`` held constant."""
        # Hand-inlined derivative: this is the simulator's hot path (see bench_physics).
        half_r, c, d, kcor, bv = self._half_r, self.c, self.d, self.coriolis_k, self.viscous
        a, bb = self._hi11, self._hi12
        t_r, t_l = tau_w
        cos, sin = math.cos, math.sin
        x, y, phi, th_r, th_l, w_r, w_l = state

        # k1
        v = half_r * (w_r + w_l); w = c * (w_r - w_l); kc = kcor * w
        f_r = t_r - kc * w_l - bv * w_r; f_l = t_l + kc * w_r - bv * w_l
        cp, sp = cos(phi), sin(phi); dw = d * w
        k1x = v * cp - dw * sp; k1y = v * sp + dw * cp; k1p = w
        k1r = w_r; k1l = w_l
        k1wr = a * f_r + bb * f_l; k1wl = bb * f_r + a * f_l
        h = 0.5 * dt
        # k2
        p2 = phi + h * k1p; wr2 = w_r + h * k1wr; wl2 = w_l + h * k1wl
        v = half_r * (wr2 + wl2); w = c * (wr2 - wl2); kc = kcor * w
        f_r = t_r - kc * wl2 - bv * wr2; f_l = t_l + kc * wr2 - bv * wl2
        cp, sp = cos(p2), sin(p2); dw = d * w
        k2x = v * cp - dw * sp; k2y = v * sp + dw * cp; k2p = w
        k2wr = a * f_r + bb * f_l; k2wl = bb * f_r + a * f_l
        # k3
        p3 = phi + h * k2p; wr3 = w_r + h * k2wr; wl3 = w_l + h * k2wl
        v = half_r * (wr3 + wl3); w = c * (wr3 - wl3); kc = kcor * w
        f_r = t_r - kc * wl3 - bv * wr3; f_l = t_l + kc * wr3 - bv * wl3
        cp, sp = cos(p3), sin(p3); dw = d * w
        k3x = v * cp - dw * sp; k3y = v * sp + dw * cp; k3p = w
        k3wr = a * f_r + bb * f_l; k3wl = bb * f_r + a * f_l
        # k4
        p4 = phi + dt * k3p; wr4 = w_r + dt * k3wr; wl4 = w_l + dt * k3wl
        v = half_r * (wr4 + wl4); w = c * (wr4 - wl4); kc = kcor * w
        f_r = t_r - kc * wl4 - bv * wr4; f_l = t_l + kc * wr4 - bv * wl4
        cp, sp = cos(p4), sin(p4); dw = d * w
        k4x = v * cp - dw * sp; k4y = v * sp + dw * cp; k4p = w
        k4wr = a * f_r + bb * f_l; k4wl = bb * f_r + a * f_l

        s6 = dt / 6.0
        return (x + s6 * (k1x + 2 * k2x + 2 * k3x + k4x),
                y + s6 * (k1y + 2 * k2y + 2 * k3y + k4y),
                phi + s6 * (k1p + 2 * k2p + 2 * k3p + k4p),
                th_r + s6 * (k1r + 2 * wr2 + 2 * wr3 + wr4),
                th_l + s6 * (k1l + 2 * wl2 + 2 * wl3 + wl4),
                w_r + s6 * (k1wr + 2 * k2wr + 2 * k3wr + k4wr),
                w_l + s6 * (k1wl + 2 * k2wl + 2 * k3wl + k4wl))

    # -- energy, (v, ω) form, full model -------------------------------------------------------
    def kinetic_energy(self, state: State | tuple[float, ...]) -> float:
        """½ ηᵀ H η (equals ½ m |v_G|² + ½ I_G φ̇² + ½ I_w (ω_R² + ω_L²))."""
        w_r, w_l = state[5], state[6]
        return 0.5 * (self.h1 * (w_r * w_r + w_l * w_l) + 2 * self.h2 * w_r * w_l)

    def motor_to_wheel_torque(self, tau_m: tuple[float, float]) -> tuple[float, float]:
        """Wheel-side torques from motor torques, saturating |τ_m| first (§2.2, §1.4)."""
        lim = self.params.motor_torque_max_nm
        k = self.params.gearbox_efficiency * self.params.gear_ratio
        return (k * min(lim, max(-lim, tau_m[0])), k * min(lim, max(-lim, tau_m[1])))

    def wheel_to_motor_torque(self, tau_w: tuple[float, float]) -> tuple[float, float]:
        """Motor torques needed for the wheel-side torques (no saturation)."""
        k = self.params.gearbox_efficiency * self.params.gear_ratio
        return (tau_w[0] / k, tau_w[1] / k)

    def saturate_wheel_torque(self, tau_w: tuple[float, float]) -> tuple[float, float]:
        """Clip wheel-side torques to what the saturated motors can deliver."""
        lim = self.params.wheel_torque_max_nm
        return (min(lim, max(-lim, tau_w[0])), min(lim, max(-lim, tau_w[1])))

    def full_dynamics(self, q: Iterable[float], qdot: Iterable[float],
                      tau_w: tuple[float, float]) -> tuple[np.ndarray, np.ndarray]:
        """Unreduced constrained model (§2.2): returns (q̈, λ) for M q̈ = E τ − Bη − Aᵀ λ.

        ``q = (x_G, y_G, phi, th_R, th_L)``; ``qdot`` must satisfy A(q) q̇ = 0.
        """
        q = np.asarray(tuple(q), dtype=float)
        qd = np.asarray(tuple(qdot), dtype=float)
        phi, phidot = float(q[2]), float(qd[2])
        a_mat = constraint_matrix(phi, self.params)
        s, c = math.sin(phi), math.cos(phi)
        a_dot = phidot * np.array([[-c, -s, 0, 0, 0], [-s, c, 0, 0, 0], [-s, c, 0, 0, 0]])
        m_inv = np.diag(1.0 / np.diag(self.mass_matrix()))
        force = np.array([0.0, 0.0, 0.0, tau_w[0] - self.viscous * qd[3],
                          tau_w[1] - self.viscous * qd[4]])
        lam = np.linalg.solve(a_mat @ m_inv @ a_mat.T, a_mat @ m_inv @ force + a_dot @ qd)
        qdd = m_inv @ (force - a_mat.T @ lam)
        return qdd, lam

    def reduced_acceleration(self, state: State | tuple[float, ...],
                             tau_w: tuple[float, float]) -> np.ndarray:
        """q̈ = S(q) η̇ + Ṡ(q) η from the reduced model (to compare with :meth:`full_dynamics`)."""
        phi, w_r, w_l = state[2], state[5], state[6]
        phidot = self.c * (w_r - w_l)
        eta_dot = np.array(self.forward((w_r, w_l), phidot, tau_w))
        s_mat = null_space_basis(phi, self.params)
        r, b, d = self.r, self.b, self.d
        k = r / (2 * b)
        sn, cs = math.sin(phi), math.cos(phi)
        s_dot = phidot * np.array([[k * (-b * sn - d * cs), k * (-b * sn + d * cs)],
                                   [k * (b * cs - d * sn), k * (b * cs + d * sn)],
                                   [0, 0], [0, 0], [0, 0]])
        qdd: np.ndarray = s_mat @ eta_dot + s_dot @ np.array([w_r, w_l])
        return qdd

    # -- helpers bound to this model's parameters ----------------------------------------------
    def wheel_rates(self, v: float, w: float) -> tuple[float, float]:
        return (v + self.b * w) / self.r, (v - self.b * w) / self.r

    def body_rates(self, w_r: float, w_l: float) -> tuple[float, float]:
        return self._half_r * (w_r + w_l), self.c * (w_r - w_l)

    def axle_from_com(self, x_g: float, y_g: float, phi: float) -> tuple[float, float, float]:
        return axle_from_com(x_g, y_g, phi, self.params)

    def com_from_axle(self, x_a: float, y_a: float, phi: float) -> tuple[float, float, float]:
        return com_from_axle(x_a, y_a, phi, self.params)

    def state_from_axle(self, x_a: float, y_a: float, phi: float, v: float = 0.0,
                        w: float = 0.0) -> State:
        """7-state at an axle pose moving with body rates (v, w); wheel angles 0."""
        x_g, y_g, _ = self.com_from_axle(x_a, y_a, phi)
        w_r, w_l = self.wheel_rates(v, w)
        return (x_g, y_g, phi, 0.0, 0.0, w_r, w_l)
