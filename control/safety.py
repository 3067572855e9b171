"""The safety gate every velocity command passes through before it is sent.

Owns ``SafetyGate`` (clamps a requested ``(v, w)`` to the limits, counts and logs every
clamp, and turns a non-finite request into a stop logged as a fault) and ``limits_for`` (the
run's limits: the robot's, tightened by the run's config). The limits themselves are
``arcos.limits.Limits``, the one class with the one policy (docs/interfaces.md): the robot's
current limits come from the connected client (``client.limits``), and control may only
*tighten* them (``Limits.tightened``), never re-derive them from raw CONFIG fields.

The gate limits the *rate* of change between consecutive commands with the same trapezoid the
firmware uses (accelerate with ``accel``, slow towards zero with ``decel``), so what the gate
lets through is what the wheels can follow; the firmware still applies its own ramp.

Imports: ``arcos.limits``, stdlib, structlog.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Protocol, runtime_checkable

import structlog

from powerbot.arcos.limits import CURRENT_FIELDS, Limits

__all__ = ["CLAMP_KINDS", "GateResult", "Limits", "ReportsClamps", "SafetyGate", "limits_for"]

log = structlog.get_logger(__name__)

#: every kind of clamp the gate counts
CLAMP_KINDS = ("v_max", "w_max", "accel", "decel", "rot_accel", "rot_decel", "nonfinite")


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


@runtime_checkable
class ReportsClamps(Protocol):
    """A controller that clamps its own command (it was given limits) and reports, after each
    ``update``, the command it computed before that clamp and the clamp kinds applied, so tick
    records show the value before and after every clamp."""

    last_request: tuple[float, float]
    last_clamps: tuple[str, ...]


def _rate_limit(target: float, prev: float, up: float, down: float, dt: float
                ) -> tuple[float, str | None]:
    """Move from ``prev`` towards ``target`` by at most the trapezoid allows in ``dt``.

    Speeding up (|target| > |prev|, same sign) uses ``up``; slowing down, or crossing zero,
    uses ``down`` until zero and ``up`` beyond it. Returns (value, kind or None) where kind is
    ``"up"`` or ``"down"`` when the rate bound cut the step.
    """
    if target == prev:
        return target, None
    slack = 1e-9 * (abs(target) + abs(prev)) + 1e-12  # rounding, not a clamp
    if prev == 0.0 or ((target > 0.0) == (prev > 0.0) and abs(target) > abs(prev)):
        # pure speed-up (possibly from rest)
        step = up * dt
        if abs(target - prev) <= step + slack:
            return target, None
        return prev + math.copysign(step, target - prev), "up"
    # slowing down towards zero (and maybe past it)
    step = down * dt
    towards_zero = target if (target > 0.0) == (prev > 0.0) and target != 0.0 else 0.0
    if abs(prev - towards_zero) > step + slack:
        return prev + math.copysign(step, towards_zero - prev), "down"
    if towards_zero == target:
        return target, None
    # reached zero inside this step; spend the rest of dt speeding up the other way
    t_left = dt - abs(prev) / down
    step_up = up * t_left
    if abs(target) <= step_up + slack:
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
        self.counts: dict[str, int] = dict.fromkeys(CLAMP_KINDS, 0)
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
        if abs(v) > lim.v_max_m_s:
            v = math.copysign(lim.v_max_m_s, v)
            kinds.append("v_max")
        if abs(w) > lim.w_max_rad_s:
            w = math.copysign(lim.w_max_rad_s, w)
            kinds.append("w_max")
        if self.rate_limit:
            dt = max(dt, 0.0)
            v, kv = _rate_limit(v, self._prev_v, lim.accel_m_s2, lim.decel_m_s2, dt)
            if kv is not None:
                kinds.append("accel" if kv == "up" else "decel")
            w, kw = _rate_limit(w, self._prev_w, lim.rot_accel_rad_s2, lim.rot_decel_rad_s2,
                                dt)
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


class LimitsSettings(Protocol):
    """The run's configured limits (``app.config.LimitsConfig``): each field or ``None``."""

    def any_set(self) -> bool: ...
    def values(self) -> dict[str, float | None]: ...


def limits_for(limits_cfg: LimitsSettings | None, robot: Limits | None) -> Limits | None:
    """The run's limits: the robot's (``robot``, as the connected client derived them) with
    every field that ``limits_cfg`` sets, each capped at the robot's absolute top (a warning
    names the fields that were higher). ``None`` when the config sets nothing: the loop and
    controllers then keep the robot's limits and send nothing. Without a robot (not
    connected yet) the defaults of ``Limits`` stand in for it.
    """
    if limits_cfg is None or not limits_cfg.any_set():
        return None
    base = robot if robot is not None else Limits()
    wanted = {name: value for name, value in limits_cfg.values().items() if value is not None}
    high = base.above_top(**wanted)
    if high and robot is not None:
        log.warning("limits_capped", fields=high, requested=wanted,
                    robot={name: getattr(base, CURRENT_FIELDS[name]) for name in high})
    return base.tightened(**wanted)
