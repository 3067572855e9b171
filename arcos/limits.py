"""The robot's command limits, in SI: the one ``Limits`` class and the one policy that fills it.

Policy (ARIA's, arcos-protocol.md §6.1, "How ARIA uses it"):

- **Absolute maxima** (``*_top``: what the firmware can be raised to) come from CONFIG's
  *Top* fields (TransVelTop, RotVelTop, TransAccelTop, RotAccelTop). Without a CONFIG, the
  parameter file's MaxVelocity/MaxRVelocity and ARIA's defaults of 1000 mm/s² and 100 °/s²
  for the accelerations. Velocities never exceed what the wire can carry (int16 mm/s).
- **Current maxima and accelerations** come from CONFIG's TransVelMax, RotVelMax,
  TransAccel, TransDecel, RotAccel, RotDecel; a **non-zero parameter-file value overrides**
  CONFIG's (all 0 in the shipped PowerBot and P3-DX files); a field neither gives is its top
  (speeds) or the firmware default (accelerations, §6.1 MobileSim column).
- A client's own settings (SETV, SETRV, SETA, SETRA) override the current values.
- Every current value is capped at its top.

Consumers: ``ArcosClient`` clamps every command to these (``client.limits``); the control
loop's safety gate takes the same object and may only *tighten* it
(:meth:`Limits.tightened`), never re-derive it from raw CONFIG fields.

Imports: stdlib only (the packet and parameter types for annotations).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields, replace
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from .packets import ConfigPacket
    from .params import RobotParams

__all__ = ["CURRENT_FIELDS", "Limits", "compute_limits"]

VEL_WIRE_MAX_M_S = 32.767  # int16 mm/s (§2)
DEFAULT_ACCEL_TOP_M_S2 = 1.0  # ARIA's absolute accel when no CONFIG arrives (§6.1)
DEFAULT_ROT_ACCEL_TOP_RAD_S2 = math.radians(100.0)
# firmware defaults for the current accelerations (§6.1 MobileSim column: 300 mm/s², 100 °/s²)
DEFAULT_ACCEL_M_S2 = 0.3
DEFAULT_ROT_ACCEL_RAD_S2 = math.radians(100.0)
_MM = 1e-3

#: the current (tightenable) fields, each with the top that caps it
CURRENT_FIELDS: dict[str, str] = {
    "v_max_m_s": "v_top_m_s",
    "w_max_rad_s": "w_top_rad_s",
    "accel_m_s2": "accel_top_m_s2",
    "decel_m_s2": "accel_top_m_s2",
    "rot_accel_rad_s2": "rot_accel_top_rad_s2",
    "rot_decel_rad_s2": "rot_accel_top_rad_s2",
}


@dataclass(frozen=True, slots=True)
class Limits:
    """Command limits in SI (every field finite and > 0).

    Attributes:
        v_top_m_s, w_top_rad_s: absolute speed maxima.
        accel_top_m_s2, rot_accel_top_rad_s2: absolute acceleration maxima.
        v_max_m_s, w_max_rad_s: current speed maxima (|v|, |w| of a command).
        accel_m_s2, decel_m_s2: translational speed-up / slow-down rates.
        rot_accel_rad_s2, rot_decel_rad_s2: rotational speed-up / slow-down rates.
        wheel_max_m_s: one wheel's speed bound for VEL2 (``min(v_max, 127 × Vel2Divisor)``).
    """

    v_top_m_s: float = 2.0
    v_max_m_s: float = 2.0
    w_top_rad_s: float = math.radians(360.0)
    w_max_rad_s: float = math.radians(360.0)
    accel_top_m_s2: float = DEFAULT_ACCEL_TOP_M_S2
    rot_accel_top_rad_s2: float = DEFAULT_ROT_ACCEL_TOP_RAD_S2
    accel_m_s2: float = DEFAULT_ACCEL_M_S2
    decel_m_s2: float = DEFAULT_ACCEL_M_S2
    rot_accel_rad_s2: float = DEFAULT_ROT_ACCEL_RAD_S2
    rot_decel_rad_s2: float = DEFAULT_ROT_ACCEL_RAD_S2
    wheel_max_m_s: float = 2.0

    def __post_init__(self) -> None:
        for f in fields(self):
            value = getattr(self, f.name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
                raise ValueError(f"Limits.{f.name}: expected a finite number > 0, "
                                 f"found {value!r}")

    def current(self) -> dict[str, float]:
        """The current (tightenable) fields by name."""
        return {name: getattr(self, name) for name in CURRENT_FIELDS}

    def above_top(self, **wanted: float) -> list[str]:
        """Names of the ``wanted`` current fields that exceed their top."""
        return [name for name, value in wanted.items()
                if value > getattr(self, CURRENT_FIELDS[name])]

    def tightened(self, **wanted: float) -> Limits:
        """These limits with the given current fields set, each capped at its top.

        Raises:
            ValueError: an unknown field name, or a value that is not finite and > 0.
        """
        unknown = sorted(set(wanted) - set(CURRENT_FIELDS))
        if unknown:
            raise ValueError(f"Limits.tightened: expected fields among "
                             f"{sorted(CURRENT_FIELDS)}, found {unknown}")
        capped = {name: min(float(value), getattr(self, CURRENT_FIELDS[name]))
                  for name, value in wanted.items()}
        out = replace(self, **capped)
        if "v_max_m_s" in capped:
            out = replace(out, wheel_max_m_s=min(out.wheel_max_m_s, out.v_max_m_s))
        return out

    def at_tops(self) -> Limits:
        """These limits with every current field raised to its absolute top."""
        return self.tightened(**{name: getattr(self, top)
                                 for name, top in CURRENT_FIELDS.items()})

    def to_dict(self) -> dict[str, float]:
        return {f.name: getattr(self, f.name) for f in fields(self)}


def _pos(value: float | int | None, scale: float = 1.0) -> float:
    """A source value in SI, or 0.0 when the source does not give one (None or <= 0)."""
    if value is None or not math.isfinite(value) or value <= 0:
        return 0.0
    return float(value) * scale


def compute_limits(config: ConfigPacket | None, params: RobotParams | None, *,
                   user: dict[str, float] | None = None,
                   vel2_divisor: float | None = None) -> Limits:
    """Limits by the module's policy from CONFIG, the parameter file and the user's settings.

    Args:
        config: the robot's CONFIG packet (raw units), or ``None`` if it never answered.
        params: the robot parameters in use, or ``None``.
        user: current fields the client set itself (SETV, SETRV, SETA, SETRA), SI.
        vel2_divisor: mm/s per VEL2 unit; ``None`` → the parameter file's, else 20.
    """
    c, p = config, params
    rad = math.radians
    v_top = (_pos(c.trans_vel_top if c else None, _MM)
             or _pos(p.max_vel_m_s if p else None) or VEL_WIRE_MAX_M_S)
    w_top = (rad(_pos(c.rot_vel_top if c else None))
             or _pos(p.max_rot_vel_rad_s if p else None) or math.pi)
    a_top = _pos(c.trans_accel_top if c else None, _MM) or DEFAULT_ACCEL_TOP_M_S2
    ra_top = rad(_pos(c.rot_accel_top if c else None)) or DEFAULT_ROT_ACCEL_TOP_RAD_S2
    v_top = min(v_top, VEL_WIRE_MAX_M_S)

    def cur(par: float | None, cfg: float) -> float:
        return _pos(par) or cfg

    current = {
        "v_max_m_s": cur(p.trans_vel_max_m_s if p else None,
                         _pos(c.trans_vel_max if c else None, _MM)) or v_top,
        "w_max_rad_s": cur(p.rot_vel_max_rad_s if p else None,
                           rad(_pos(c.rot_vel_max if c else None))) or w_top,
        "accel_m_s2": cur(p.trans_accel_m_s2 if p else None,
                          _pos(c.trans_accel if c else None, _MM)) or DEFAULT_ACCEL_M_S2,
        "decel_m_s2": cur(p.trans_decel_m_s2 if p else None,
                          _pos(c.trans_decel if c else None, _MM)) or DEFAULT_ACCEL_M_S2,
        "rot_accel_rad_s2": cur(p.rot_accel_rad_s2 if p else None,
                                rad(_pos(c.rot_accel if c else None)))
        or DEFAULT_ROT_ACCEL_RAD_S2,
        "rot_decel_rad_s2": cur(p.rot_decel_rad_s2 if p else None,
                                rad(_pos(c.rot_decel if c else None)))
        or DEFAULT_ROT_ACCEL_RAD_S2,
    }
    current.update(user or {})
    tops = {"v_top_m_s": v_top, "w_top_rad_s": w_top, "accel_top_m_s2": a_top,
            "rot_accel_top_rad_s2": ra_top}
    capped = {name: min(value, tops[CURRENT_FIELDS[name]]) for name, value in current.items()}
    divisor = vel2_divisor if vel2_divisor else (p.vel2_divisor if p else 0.0) or 20.0
    wheel = min(capped["v_max_m_s"], 127 * divisor * _MM)
    return Limits(**tops, **capped, wheel_max_m_s=wheel)
