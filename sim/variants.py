"""Robot variants: documented, composable ways in which the simulated robot differs from the model.

A real PowerBot is not ``model.robot``'s default robot: its latency, motor dynamics and mass are
unknown until it drives. A *variant* changes the simulated robot (never the controller's
model) so that robustness can be tested. Every variant is a parameter of the one physics
model (``model.robot.PhysicalParams``), of the plant (``sim.plant.PlantConfig``) or of the link
(a ``sim.faults`` spec); there is no second model.

Spec syntax ``KIND[:VALUE]`` (``--robot-variant``, repeatable, or comma-separated), applied
in the order given; the same field set twice keeps the last:

=================  ======================================================================
``latency:N``      command latency of N SIP cycles (0..3, default 2): a command acts N SIP
                   cycles later than on our firmware (``PlantConfig.command_delay_s``)
``reaction:S``     extra firmware reaction time before a command acts, s (default 0.05)
``kinematic``      MobileSim-like plant with no dynamics (``PlantConfig.kinematic``)
``mobilesim``      ``kinematic`` + ``latency:2`` (a command shows in the 3rd SIP, as measured
                   on MobileSim)
``payload:P``      mass and yaw inertia x (1 + P/100), P in -30..+30 (default +30)
``wheel-radius:P`` true wheel radius x (1 + P/100), P in -5..+5 (default +5); the firmware's
                   odometry keeps the nominal radius (a calibration error)
``track:P``        true half track x (1 + P/100), P in -5..+5 (default +5); odometry keeps
                   the nominal one
``torque-limit:N`` amplifier limit on the motor torque, N m (default 1.0; nominal 2.0)
``slow-pid:P``     wheel PID closed-loop pole, rad/s (default 3; nominal 8)
``encoder-noise:C`` encoder count noise, counts rms per tick (default 0.5; a random walk, as
                   ``PlantConfig.encoder_noise_std_counts``) plus 5 mm/s rms speed noise
``sip-jitter:S``   each SIP delivered 0..S s late, uniform, order kept (default 0.02;
                   ``sim.faults`` ``jitter``)
=================  ======================================================================

:data:`MATRIX` is the set the CI matrix and ``benchmarks/robot_variants.py`` run.

Pure: no I/O. Exceptions: :class:`VariantError` (a ``ValueError``) for a bad spec.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

from powerbot.model.robot import PhysicalParams
from powerbot.sim.errors import SimError
from powerbot.sim.plant import PlantConfig

__all__ = ["KINDS", "MATRIX", "RobotVariant", "VariantBuild", "VariantError", "apply_variants",
           "parse_variants"]

#: kind -> (meaning of VALUE, default VALUE or None when it takes none, allowed range)
KINDS: dict[str, tuple[str, float | None, tuple[float, float]]] = {
    "latency": ("command latency in SIP cycles (0..3)", 2.0, (0.0, 3.0)),
    "reaction": ("firmware reaction time before a command acts, s", 0.05, (0.0, 0.5)),
    "kinematic": ("MobileSim-like plant without dynamics (no value)", None, (0.0, 0.0)),
    "mobilesim": ("kinematic + latency:2 (no value)", None, (0.0, 0.0)),
    "payload": ("mass and yaw-inertia change, percent (-30..+30)", 30.0, (-30.0, 30.0)),
    "wheel-radius": ("true wheel-radius error, percent (-5..+5)", 5.0, (-5.0, 5.0)),
    "track": ("true track error, percent (-5..+5)", 5.0, (-5.0, 5.0)),
    "torque-limit": ("motor torque limit of the amplifier, N m", 1.0, (0.2, 10.0)),
    "slow-pid": ("wheel PID closed-loop pole, rad/s (nominal 8)", 3.0, (0.5, 8.0)),
    "encoder-noise": ("encoder noise, counts rms per tick", 0.5, (0.0, 5.0)),
    "sip-jitter": ("largest extra SIP delivery latency, s", 0.02, (0.0, 0.1)),
}

#: the variants the CI matrix runs (one column each; "nominal" = no variant)
MATRIX: dict[str, tuple[str, ...]] = {
    "nominal": (),
    "latency:1": ("latency:1",),
    "latency:3": ("latency:3",),
    "reaction": ("reaction:0.05",),
    "mobilesim": ("mobilesim",),
    "payload:+30": ("payload:30",),
    "payload:-30": ("payload:-30",),
    "wheel-radius:+5": ("wheel-radius:5",),
    "wheel-radius:-5": ("wheel-radius:-5",),
    "track:+5": ("track:5",),
    "track:-5": ("track:-5",),
    "torque-limit+slow-pid": ("torque-limit:1.0", "slow-pid:3"),
    "encoder-noise+sip-jitter": ("encoder-noise:0.5", "sip-jitter:0.02"),
}


class VariantError(SimError, ValueError):
    """A robot-variant spec that cannot be used; names what was expected and what was found."""


@dataclass(frozen=True, slots=True)
class RobotVariant:
    """One variant: ``kind`` (see :data:`KINDS`) and its ``value`` (None: takes none)."""

    kind: str
    value: float | None = None

    def __str__(self) -> str:
        return self.kind if self.value is None else f"{self.kind}:{self.value:g}"


@dataclass(frozen=True, slots=True)
class VariantBuild:
    """What a list of variants makes of the nominal robot."""

    physical: PhysicalParams
    plant: PlantConfig
    faults: tuple[str, ...]
    variants: tuple[RobotVariant, ...]

    def describe(self) -> list[str]:
        return [str(v) for v in self.variants]


def _parse_one(text: str) -> RobotVariant:
    kind, sep, val = text.strip().partition(":")
    kind = kind.strip().lower()
    if kind not in KINDS:
        raise VariantError(f"robot variant {text!r}: expected one of {', '.join(KINDS)}, "
                           f"found {kind!r}")
    meaning, default, (lo, hi) = KINDS[kind]
    if default is None:
        if sep:
            raise VariantError(f"robot variant {text!r}: {kind} takes no value, found {val!r}")
        return RobotVariant(kind)
    if not sep:
        return RobotVariant(kind, default)
    try:
        value = float(val)
    except ValueError:
        raise VariantError(f"robot variant {text!r}: expected a number after ':' ({meaning}), "
                           f"found {val!r}") from None
    if not (math.isfinite(value) and lo <= value <= hi):
        raise VariantError(f"robot variant {text!r}: expected {meaning} in [{lo:g}, {hi:g}], "
                           f"found {value!r}")
    if kind == "latency" and value != round(value):
        raise VariantError(f"robot variant {text!r}: expected a whole number of SIP cycles, "
                           f"found {value!r}")
    return RobotVariant(kind, value)


def parse_variants(specs: str | list[str] | tuple[str, ...]) -> tuple[RobotVariant, ...]:
    """Parse variant specs (each may hold several, comma-separated).

    Raises:
        VariantError: unknown kind, missing/extra value, value out of range.
    """
    items = [specs] if isinstance(specs, str) else list(specs)
    out: list[RobotVariant] = []
    for item in items:
        for part in item.split(","):
            if part.strip():
                out.append(_parse_one(part))
    return tuple(out)


def apply_variants(variants: str | list[str] | tuple[str, ...] | tuple[RobotVariant, ...],
                   physical: PhysicalParams, plant: PlantConfig, *,
                   sip_cycle_s: float = 0.1) -> VariantBuild:
    """The robot with ``variants`` applied to the nominal ``physical`` and ``plant``.

    Args:
        variants: specs or parsed :class:`RobotVariant` values.
        physical: the true physical parameters before the variants.
        plant: the plant configuration before the variants.
        sip_cycle_s: the firmware's SIP cycle (``latency`` counts in it).
    """
    if isinstance(variants, str) or any(isinstance(v, str) for v in variants):
        parsed = parse_variants([str(v) for v in variants] if not isinstance(variants, str)
                                else variants)
    else:
        parsed = tuple(v for v in variants if isinstance(v, RobotVariant))
    p, c = physical, plant
    faults: list[str] = []
    latency_cycles = 0.0
    reaction_s = 0.0
    delay_set = False
    for v in parsed:
        value = v.value if v.value is not None else 0.0
        if v.kind == "latency":
            latency_cycles, delay_set = value, True
        elif v.kind == "reaction":
            reaction_s, delay_set = value, True
        elif v.kind == "kinematic":
            c = dataclasses.replace(c, kinematic=True)
        elif v.kind == "mobilesim":
            c = dataclasses.replace(c, kinematic=True)
            latency_cycles, delay_set = 2.0, True
        elif v.kind == "payload":
            f = 1.0 + value / 100.0
            p = dataclasses.replace(p, mass_kg=physical.mass_kg * f,
                                    yaw_inertia_kg_m2=physical.yaw_inertia_kg_m2 * f)
        elif v.kind == "wheel-radius":
            f = 1.0 + value / 100.0
            p = dataclasses.replace(p, wheel_radius_m=physical.wheel_radius_m * f)
            c = dataclasses.replace(c, odometry_radius_scale=plant.odometry_radius_scale / f)
        elif v.kind == "track":
            f = 1.0 + value / 100.0
            p = dataclasses.replace(p, half_track_m=physical.half_track_m * f)
            c = dataclasses.replace(c, odometry_track_scale=plant.odometry_track_scale / f)
        elif v.kind == "torque-limit":
            c = dataclasses.replace(c, motor_torque_limit_nm=value)
        elif v.kind == "slow-pid":
            c = dataclasses.replace(c, pid_pole_rad_s=value)
        elif v.kind == "encoder-noise":
            c = dataclasses.replace(c, encoder_noise_std_counts=value,
                                    speed_noise_std_m_s=0.005 if value > 0 else 0.0)
        elif v.kind == "sip-jitter" and value > 0:
            faults.append(f"jitter:{value:g}")
    if delay_set:
        c = dataclasses.replace(c, command_delay_s=latency_cycles * sip_cycle_s + reaction_s)
    return VariantBuild(p, c, tuple(faults), parsed)


def help_text() -> str:
    """One line per kind, for ``--help``."""
    rows = []
    for kind, (meaning, default, _) in KINDS.items():
        d = "" if default is None else f" (default {default:g})"
        rows.append(f"{kind}: {meaning}{d}")
    return "; ".join(rows)
