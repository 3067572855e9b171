"""The safety supervisor: what the robot reports that must stop the run (issue 10, §1).

Owns :class:`SafetySupervisor`, which the control loop consults on every tick *before* the
controller runs (``control.loop.ControlLoop(supervisor=...)``), and :class:`Trip`, what it
returns when the robot must stop. It reads the SIP's bits in SI form
(``arcos.units.RobotState``) and the loop's tracking error; it never sends anything itself
(the loop brakes, the daemon applies the policy, ``control.daemon``).

What trips, and how the daemon reacts (``safety.*`` in ``etc/powerbot.yaml``):

=================  ==========================================  =========================
kind               condition                                   action
=================  ==========================================  =========================
``bumper``         any front/rear bumper segment bit           ``safety.policy``
``stall``          a wheel's stall bit (left/right)            ``safety.policy``
``estop``          FLAGS e-stop bit (the robot's button)       stop, never re-enable
``motors_off``     motors disabled from the robot's side       stop, never re-enable
``battery``        battery below ``safety.battery_stop_v``     stop
                   for ``safety.battery_debounce_s``
``divergence``     tracking error above ``safety.divergence_m``  stop
                   for longer than ``safety.divergence_s``
=================  ==========================================  =========================

``policy: stop`` (the default) ends the run (exit code 6, ``EXIT_SAFETY``); ``policy: hold``
brakes, waits until :meth:`SafetySupervisor.clear` is true for the state *and* the operator
asks to resume (SIGUSR1), then continues the reference from where it stopped. A battery
below ``safety.battery_warn_v`` (default: the CONFIG packet's ``LowBattery``) is a warning,
once per crossing.

Imports: stdlib only (the settings are a Protocol; ``app.config.SafetyConfig`` is one).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Protocol

__all__ = ["HOLDABLE", "SafetySettings", "SafetySupervisor", "StateBits", "Trip",
           "battery_thresholds"]

#: trip kinds that follow ``safety.policy``; every other kind always ends the run
HOLDABLE = ("bumper", "stall")

#: a motors-off report is believed only after the motors were seen enabled, or this long after
#: the loop started (the SIP in flight when ENABLE 1 went out may still say "off")
MOTORS_GRACE_S = 1.0


class SafetySettings(Protocol):
    """The ``safety`` section of the daemon's config (``app.config.SafetyConfig``)."""

    @property
    def policy(self) -> str: ...
    @property
    def bumpers(self) -> bool: ...
    @property
    def stalls(self) -> bool: ...
    @property
    def battery_warn_v(self) -> float | None: ...
    @property
    def battery_stop_v(self) -> float | None: ...
    @property
    def battery_debounce_s(self) -> float: ...
    @property
    def divergence_m(self) -> float | None: ...
    @property
    def divergence_s(self) -> float: ...


class StateBits(Protocol):
    """What the supervisor reads from a state (``arcos.units.RobotState`` has all of it)."""

    @property
    def t_s(self) -> float: ...
    @property
    def v_m_s(self) -> float: ...
    @property
    def w_rad_s(self) -> float: ...
    @property
    def battery_v(self) -> float: ...
    @property
    def stall_left(self) -> bool: ...
    @property
    def stall_right(self) -> bool: ...
    @property
    def bumpers_front(self) -> int: ...
    @property
    def bumpers_rear(self) -> int: ...
    @property
    def motors_enabled(self) -> bool: ...
    @property
    def estop(self) -> bool: ...
    @property
    def flags(self) -> int: ...


@dataclass(frozen=True, slots=True)
class Trip:
    """A reason to stop: ``kind`` (see the module table), a sentence, and the robot's bits."""

    kind: str
    message: str
    holdable: bool
    bits: dict[str, float | int | bool] = field(default_factory=dict)


def state_bits(st: StateBits) -> dict[str, float | int | bool]:
    """The SIP fields a ``fault`` record carries."""
    return {"bumpers_front": int(st.bumpers_front), "bumpers_rear": int(st.bumpers_rear),
            "stall_left": bool(st.stall_left), "stall_right": bool(st.stall_right),
            "estop": bool(st.estop), "motors_enabled": bool(st.motors_enabled),
            "flags": int(st.flags), "battery_v": round(float(st.battery_v), 3),
            "v_m_s": round(float(st.v_m_s), 4), "w_rad_s": round(float(st.w_rad_s), 4),
            "sip_t_s": round(float(st.t_s), 6)}


def battery_thresholds(cfg: SafetySettings, low_battery_v: float | None
                       ) -> tuple[float | None, float | None]:
    """(warn, stop) volts: the configured values, else CONFIG's ``LowBattery`` to warn and
    95 % of the warning level to stop; ``None`` where nothing is known."""
    warn = cfg.battery_warn_v
    if warn is None and low_battery_v is not None and math.isfinite(low_battery_v) and \
            low_battery_v > 0:
        warn = float(low_battery_v)
    stop = cfg.battery_stop_v
    if stop is None and warn is not None:
        stop = 0.95 * warn
    return warn, stop


WarnHook = Callable[[str, str, dict[str, float | int | bool]], None]


class SafetySupervisor:
    """Checks every state before the controller runs; returns a :class:`Trip` to stop.

    Args:
        cfg: the ``safety`` section of the config.
        low_battery_v: the robot's CONFIG ``LowBattery`` level (V), or None.
        stale_s: states older than this are not tracked (the divergence timer restarts).
        on_warning: ``(kind, message, fields)`` for a battery warning.
    """

    def __init__(self, cfg: SafetySettings, *, low_battery_v: float | None = None,
                 stale_s: float = 0.5, on_warning: WarnHook | None = None) -> None:
        self.cfg = cfg
        self.warn_v, self.stop_v = battery_thresholds(cfg, low_battery_v)
        self.stale_s = float(stale_s)
        self.on_warning = on_warning
        self.trip: Trip | None = None
        self._battery_warned = False
        self.reset(0.0)

    def reset(self, now: float) -> None:
        """Start watching afresh (a new loop on this or a new connection)."""
        self.trip = None
        self._t_start = now
        self._motors_seen = False
        self._low_since: float | None = None
        self._over_since: float | None = None

    # ---------------------------------------------------------------- per tick
    def check(self, st: StateBits, now: float) -> Trip | None:
        """The robot's own bits; called before the controller on every tick."""
        cfg = self.cfg
        bits = state_bits(st)
        if st.estop:
            return self._trip("estop", "the robot's e-stop is pressed: stopped commanding; "
                              "the motors are not re-enabled by the daemon", bits)
        if st.motors_enabled:
            self._motors_seen = True
        elif self._motors_seen or now - self._t_start >= MOTORS_GRACE_S:
            return self._trip("motors_off", "the robot reports its motors disabled: stopped "
                              "commanding; the motors are not re-enabled by the daemon", bits)
        if cfg.bumpers and (st.bumpers_front or st.bumpers_rear):
            return self._trip("bumper", f"bumper contact (front 0x{st.bumpers_front:02x}, "
                              f"rear 0x{st.bumpers_rear:02x}): robot stopped", bits)
        if cfg.stalls and (st.stall_left or st.stall_right):
            side = " and ".join(s for s, on in (("left", st.stall_left),
                                                ("right", st.stall_right)) if on)
            return self._trip("stall", f"{side} wheel stalled: robot stopped", bits)
        return self._battery(st, now, bits)

    def _battery(self, st: StateBits, now: float, bits: dict[str, float | int | bool]
                 ) -> Trip | None:
        v = float(st.battery_v)
        if not (math.isfinite(v) and v > 0):  # not reported
            return None
        if self.warn_v is not None:
            if v < self.warn_v and not self._battery_warned:
                self._battery_warned = True
                if self.on_warning is not None:
                    self.on_warning("battery_low", f"battery {v:.1f} V is below the warning "
                                    f"level {self.warn_v:.1f} V (stop at {self.stop_v:.1f} V)"
                                    if self.stop_v is not None else
                                    f"battery {v:.1f} V is below {self.warn_v:.1f} V",
                                    {"battery_v": round(v, 3), "warn_v": self.warn_v})
            elif v >= self.warn_v + 0.2:  # hysteresis: warn again after a recovery
                self._battery_warned = False
        if self.stop_v is None or v >= self.stop_v:
            self._low_since = None
            return None
        if self._low_since is None:
            self._low_since = now
        if now - self._low_since >= self.cfg.battery_debounce_s - 1e-9:
            return self._trip("battery", f"battery {v:.1f} V below safety.battery_stop_v "
                              f"{self.stop_v:.1f} V for {self.cfg.battery_debounce_s:g} s: "
                              "robot stopped", bits)
        return None

    def track(self, st: StateBits, now: float, e_track: float) -> Trip | None:
        """The divergence guard; called with each tick's tracking error."""
        bound, hold = self.cfg.divergence_m, self.cfg.divergence_s
        if bound is None or now - st.t_s > self.stale_s or not math.isfinite(e_track) or \
                e_track <= bound:
            self._over_since = None
            return None
        if self._over_since is None:
            self._over_since = now
        if now - self._over_since > hold:
            bits = state_bits(st)
            bits["e_track_m"] = round(e_track, 4)
            return self._trip("divergence", f"tracking error {e_track:.2f} m above "
                              f"safety.divergence_m = {bound:g} m for more than "
                              f"safety.divergence_s = {hold:g} s: robot stopped", bits)
        return None

    def _trip(self, kind: str, message: str, bits: dict[str, float | int | bool]) -> Trip:
        self.trip = Trip(kind, message, kind in HOLDABLE, bits)
        return self.trip

    # ---------------------------------------------------------------- hold
    def clear(self, st: StateBits) -> bool:
        """True when nothing that trips is present in ``st`` (a held run may resume)."""
        return not (st.estop or not st.motors_enabled
                    or (self.cfg.bumpers and (st.bumpers_front or st.bumpers_rear))
                    or (self.cfg.stalls and (st.stall_left or st.stall_right)))
