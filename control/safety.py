"""Safety limits and the gate every velocity command passes through before it is sent.

Owns ``Limits`` (speed and acceleration bounds, SI) and ``SafetyGate`` (clamps a requested
``(v, w)`` to those bounds, counts and logs every clamp, and turns a non-finite request into a
stop logged as a fault). The limits default to the robot's own current ones
(``Limits.from_robot``: ``RobotParams`` and the CONFIG packet's current maxima and
accelerations) and may be raised at most to its absolute ones (``Limits.absolute``: the
param file's MaxVelocity and CONFIG's "Top" values), never above.

The gate limits the *rate* of change between consecutive commands with the same trapezoid the
firmware uses (accelerate with ``accel``, slow towards zero with ``decel``), so what the gate
lets through is what the wheels can follow; the firmware still applies its own ramp.

Imports: stdlib, structlog.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields, replace
from typing import Any

import structlog

__all__ = ["CLAMP_KINDS", "GateResult", "Limits", "SafetyGate"]

log = structlog.get_logger(__name__)

#: every kind of clamp the gate counts
CLAMP_KINDS = ("v_max", "w_max", "accel", "decel", "rot_accel", "rot_decel", "nonfinite")

# Fallbacks when neither params nor CONFIG say anything: ARCOS firmware defaults for a
# PowerBot-class robot (arcos-protocol.md §6.1 MobileSim column, §7 MaxVelocity/MaxRVelocity).
_DEFAULT_V_MAX = 2.0  # m/s (MaxVelocity 2000 mm/s)
_DEFAULT_W_MAX = math.radians(360.0)  # rad/s
_DEFAULT_ACCEL = 0.3  # m/s^2 (TransAccel 300 mm/s^2)
_DEFAULT_ROT_ACCEL = math.radians(100.0)  # rad/s^2


@dataclass(frozen=True, slots=True)
class Limits:
    """Speed and acceleration bounds for commands (all positive, SI).

    Attributes:
        v_max: |v| bound, m/s.
        w_max: |w| bound, rad/s.
        accel, decel: translational speed-up / slow-down rate, m/s^2.
        rot_accel, rot_decel: rotational speed-up / slow-down rate, rad/s^2.
    """

    v_max: float = _DEFAULT_V_MAX
    w_max: float = _DEFAULT_W_MAX
    accel: float = _DEFAULT_ACCEL
    decel: float = _DEFAULT_ACCEL
    rot_accel: float = _DEFAULT_ROT_ACCEL
    rot_decel: float = _DEFAULT_ROT_ACCEL

    def __post_init__(self) -> None:
        for f in fields(self):
            value = getattr(self, f.name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
                raise ValueError(f"Limits.{f.name}: expected a finite number > 0, found {value!r}")

    def capped_to(self, bound: Limits) -> Limits:
        """These limits, with each field lowered to ``bound``'s where it is higher."""
        return Limits(**{f.name: min(getattr(self, f.name), getattr(bound, f.name))
                         for f in fields(self)})

    def exceeding(self, bound: Limits) -> list[str]:
        """Names of the fields that are above ``bound``'s."""
        return [f.name for f in fields(self) if getattr(self, f.name) > getattr(bound, f.name)]

    @classmethod
    def from_robot(cls, params: Any = None, config: Any = None) -> Limits:
        """The robot's own limits, from ``RobotParams`` and/or the CONFIG packet.

        Each field is the smallest positive value any source gives (params' absolute maxima,
        CONFIG's absolute "Top" values and current maxima/accelerations); a field that no
        source gives keeps the class default. Either argument may be ``None``.
        """
        cands: dict[str, list[float]] = {f.name: [] for f in fields(cls)}

        def add(name: str, value: Any, scale: float = 1.0) -> None:
            if isinstance(value, (int, float)) and math.isfinite(value) and value > 0:
                cands[name].append(float(value) * scale)

        if params is not None:
            for name, attrs in _PARAMS_ATTRS.items():
                for attr in attrs:
                    add(name, getattr(params, attr, None))
        if config is not None:
            for name, attrs in _CONFIG_ATTRS.items():
                for attr, scale in attrs:
                    add(name, getattr(config, attr, None), scale)
        base = cls()
        return replace(base, **{k: min(v) for k, v in cands.items() if v})

    @classmethod
    def absolute(cls, params: Any = None, config: Any = None) -> Limits:
        """The robot's absolute limits: what the firmware can be *raised* to.

        From the params' ``MaxVelocity``/``MaxRVelocity`` and CONFIG's "Top" fields
        (``TransVelTop``, ``RotVelTop``, ``TransAccelTop``, ``RotAccelTop``, spec §6.1); a
        field neither gives is the current limit (:meth:`from_robot`).
        """
        cands: dict[str, list[float]] = {f.name: [] for f in fields(cls)}

        def add(name: str, value: Any, scale: float = 1.0) -> None:
            if isinstance(value, (int, float)) and math.isfinite(value) and value > 0:
                cands[name].append(float(value) * scale)

        if params is not None:
            add("v_max", getattr(params, "max_vel_m_s", None))
            add("w_max", getattr(params, "max_rot_vel_rad_s", None))
        if config is not None:
            add("v_max", getattr(config, "trans_vel_top", None), _MM)
            add("w_max", getattr(config, "rot_vel_top", None), _DEG)
            for name in ("accel", "decel"):
                add(name, getattr(config, "trans_accel_top", None), _MM)
            for name in ("rot_accel", "rot_decel"):
                add(name, getattr(config, "rot_accel_top", None), _DEG)
        current = cls.from_robot(params, config)
        return replace(current, **{k: max(min(v), getattr(current, k))
                                   for k, v in cands.items() if v})

    def to_dict(self) -> dict[str, float]:
        return {f.name: getattr(self, f.name) for f in fields(self)}


_DEG = math.pi / 180.0
_MM = 1e-3
# SI attribute names a RobotParams may carry for each limit (first found wins per name;
# all found are min-combined).
_PARAMS_ATTRS: dict[str, tuple[str, ...]] = {
    "v_max": ("max_vel_m_s", "trans_vel_max_m_s"),
    "w_max": ("max_rot_vel_rad_s", "rot_vel_max_rad_s"),
    "accel": ("trans_accel_m_s2", "accel_m_s2", "max_accel_m_s2"),
    "decel": ("trans_decel_m_s2", "decel_m_s2", "max_decel_m_s2"),
    "rot_accel": ("rot_accel_rad_s2", "max_rot_accel_rad_s2"),
    "rot_decel": ("rot_decel_rad_s2", "max_rot_decel_rad_s2"),
}
# CONFIG packet fields (raw wire units inside arcos; converted here) and SI aliases.
_CONFIG_ATTRS: dict[str, tuple[tuple[str, float], ...]] = {
    "v_max": (("trans_vel_top_mm_s", _MM), ("trans_vel_max_mm_s", _MM),
              ("trans_vel_top", _MM), ("trans_vel_max", _MM), ("v_max_m_s", 1.0)),
    "w_max": (("rot_vel_top_deg_s", _DEG), ("rot_vel_max_deg_s", _DEG),
              ("rot_vel_top", _DEG), ("rot_vel_max", _DEG), ("w_max_rad_s", 1.0)),
    "accel": (("trans_accel_mm_s2", _MM), ("trans_accel", _MM),
              ("trans_accel_top_mm_s2", _MM), ("trans_accel_top", _MM)),
    "decel": (("trans_decel_mm_s2", _MM), ("trans_decel", _MM),
              ("trans_accel_top_mm_s2", _MM), ("trans_accel_top", _MM)),
    "rot_accel": (("rot_accel_deg_s2", _DEG), ("rot_accel", _DEG),
                  ("rot_accel_top_deg_s2", _DEG), ("rot_accel_top", _DEG)),
    "rot_decel": (("rot_decel_deg_s2", _DEG), ("rot_decel", _DEG),
                  ("rot_accel_top_deg_s2", _DEG), ("rot_accel_top", _DEG)),
}


@dataclass(frozen=True, slots=True)
class GateResult:
    """The command the gate lets through.

    Attributes:
        v, w: command to send, m/s and rad/s.
        clamps: kinds of clamp applied (see ``CLAMP_KINDS``), in the order applied.
        fault: the request was not finite; ``(v, w)`` is a stop.
    """

    v: float
    w: float
    clamps: tuple[str, ...] = ()
    fault: bool = False


def _rate_limit(target: float, prev: float, up: float, down: float, dt: float
                ) -> tuple[float, str | None]:
    """Move from ``prev`` towards ``target`` by at most the trapezoid allows in ``dt``.

    Speeding up (|target| > |prev|, same sign) uses ``up``; slowing down, or crossing zero,
    uses ``down`` until zero and ``up`` beyond it. Returns (value, kind or None) where kind is
    ``"up"`` or ``"down"`` when the rate bound cut the step.
    """
    if target == prev:
        return target, None
    if prev == 0.0 or (target > 0.0) == (prev > 0.0) and abs(target) > abs(prev):
        # pure speed-up (possibly from rest)
        step = up * dt
        if abs(target - prev) <= step:
            return target, None
        return prev + math.copysign(step, target - prev), "up"
    # slowing down towards zero (and maybe past it)
    step = down * dt
    towards_zero = target if (target > 0.0) == (prev > 0.0) and target != 0.0 else 0.0
    if abs(prev - towards_zero) > step:
        return prev + math.copysign(step, towards_zero - prev), "down"
    if towards_zero == target:
        return target, None
    # reached zero inside this step; spend the rest of dt speeding up the other way
    t_left = dt - abs(prev) / down
    step_up = up * t_left
    if abs(target) <= step_up:
        return target, None
    return math.copysign(step_up, target), "up"


class SafetyGate:
    """Clamps every command to ``Limits``; counts and logs each clamp by kind.

    Order per command: refuse non-finite (→ stop, fault), speed bounds (``v_max``,
    ``w_max``), then rate bounds against the previously *sent* command (``accel``/``decel``,
    ``rot_accel``/``rot_decel``). A fault command is not rate limited: a stop request from a
    broken controller goes out at once (the firmware decelerates the wheels itself).

    Args:
        limits: the bounds.
        rate_limit: apply the acceleration bounds (off: speed bounds only).
    """

    def __init__(self, limits: Limits | None = None, *, rate_limit: bool = True) -> None:
        self.limits = limits if limits is not None else Limits()
        self.rate_limit = rate_limit
        self.counts: dict[str, int] = {k: 0 for k in CLAMP_KINDS}
        self._prev_v = 0.0
        self._prev_w = 0.0

    @property
    def total(self) -> int:
        """All clamps so far (faults included)."""
        return sum(self.counts.values())

    def reset(self, v: float = 0.0, w: float = 0.0) -> None:
        """Forget the previous command (e.g. after a stop or reconnect)."""
        self._prev_v = float(v)
        self._prev_w = float(w)

    def apply(self, v: float, w: float, dt: float) -> GateResult:
        """Clamp a requested command.

        Args:
            v: requested forward speed, m/s.
            w: requested yaw rate, rad/s.
            dt: time since the previous command, s (rate bounds use it; <= 0 → no change
                allowed beyond the previous command).

        Returns:
            The command to send, with the clamps applied.
        """
        lim = self.limits
        v, w = float(v), float(w)
        if not (math.isfinite(v) and math.isfinite(w)):
            self.counts["nonfinite"] += 1
            log.error("fault", kind="nonfinite", v_req=v, w_req=w, action="stop")
            self.reset()
            return GateResult(0.0, 0.0, ("nonfinite",), fault=True)
        kinds: list[str] = []
        v_req, w_req = v, w
        if abs(v) > lim.v_max:
            v = math.copysign(lim.v_max, v)
            kinds.append("v_max")
        if abs(w) > lim.w_max:
            w = math.copysign(lim.w_max, w)
            kinds.append("w_max")
        if self.rate_limit:
            dt = max(dt, 0.0)
            v, kv = _rate_limit(v, self._prev_v, lim.accel, lim.decel, dt)
            if kv is not None:
                kinds.append("accel" if kv == "up" else "decel")
            w, kw = _rate_limit(w, self._prev_w, lim.rot_accel, lim.rot_decel, dt)
            if kw is not None:
                kinds.append("rot_accel" if kw == "up" else "rot_decel")
        for kind in kinds:
            self.counts[kind] += 1
        if kinds:
            # info, not warning: each clamp is still logged (and every tick record lists its
            # clamps), but a saturated run must not flood the console
            log.info("clamp", kinds=list(kinds), v_req=v_req, w_req=w_req, v=v, w=w)
        self._prev_v, self._prev_w = v, w
        return GateResult(v, w, tuple(kinds))


#: LimitsConfig field -> Limits field
_CONFIG_FIELDS = {"v_max_m_s": "v_max", "w_max_rad_s": "w_max", "accel_m_s2": "accel",
                  "decel_m_s2": "decel", "rot_accel_rad_s2": "rot_accel",
                  "rot_decel_rad_s2": "rot_decel"}


def limits_for(limits_cfg: Any, client: Any) -> Limits | None:
    """The run's limits on a connected ``client``: the robot's current limits
    (:meth:`Limits.from_robot`) with every field that ``limits_cfg`` (a ``LimitsConfig``)
    sets replaced. ``None`` when nothing is set (then the loop and controllers keep the
    robot's current limits and send nothing). The loop caps the result at
    :meth:`Limits.absolute`.
    """
    if limits_cfg is None or not limits_cfg.any_set():
        return None
    params = getattr(client, "params", None) if client is not None else None
    config = getattr(client, "config", None) if client is not None else None
    base = Limits.from_robot(params, config)
    chosen = {lim: getattr(limits_cfg, key) for key, lim in _CONFIG_FIELDS.items()
              if getattr(limits_cfg, key) is not None}
    wanted = replace(base, **chosen)
    return wanted.capped_to(Limits.absolute(params, config)) if client is not None else wanted
