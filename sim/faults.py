"""Fault injection for the simulated robot: the spec syntax, the schedule, and the injector.

Owns every deliberate misbehaviour of the simulator (issue 3, "Faults"), usable from the CLI
(``powerbot sim --fault SPEC``, repeatable) and from the API (:meth:`FaultInjector.add` /
:meth:`FaultInjector.inject_now`). Pure: no I/O and no clock of its own; the serving layer
(``sim.serve``) and the lockstep runner (``sim.lockstep``) call it with the current time.

Spec syntax: ``KIND[:VALUE][@START]`` with times in seconds from the start of the run::

    drop:0.05          drop each packet (either direction) with probability 0.05
    corrupt:0.01       flip one bit of a packet with probability 0.01 (checksum then fails)
    delay:0.2          deliver every robot->client packet 0.2 s late
    jitter:0.02        deliver each robot->client packet 0..0.02 s late (uniform, order kept)
    sip-blackout:5@10  send no SIPs from t=10 s for 5 s (sessions stay open)
    hangup@12          hang up the pty / reset the TCP connection at t=12 s (one shot)
    stall-left@3       stall the left wheel from t=3 s (VALUE = duration, default forever)
    stall-right:2@3    stall the right wheel from t=3 s for 2 s
    estop@4            press the e-stop button at t=4 s (VALUE = hold time, default forever)
    battery-low@2      battery reads low from t=2 s (VALUE = volts, default 0.8 x nominal)

``drop``/``corrupt``/``delay``/``jitter`` accept ``@START`` too (active from START on). Every
activation and expiry is logged through structlog with its simulated time (event ``fault``).

Exceptions: :class:`FaultError` (a ``ValueError``) for a malformed spec.
"""

from __future__ import annotations

import math
import random
from dataclasses import dataclass
from typing import Protocol

import structlog

from powerbot.sim.errors import SimError

__all__ = ["KINDS", "FaultError", "FaultInjector", "FaultSpec", "FaultTarget", "parse_fault"]

log = structlog.get_logger(__name__)

#: kind -> meaning of VALUE
KINDS: dict[str, str] = {
    "drop": "probability per packet",
    "corrupt": "probability per packet",
    "delay": "seconds of latency (robot->client)",
    "jitter": "largest extra latency in seconds, uniform per packet (robot->client)",
    "sip-blackout": "duration in seconds",
    "hangup": "(none)",
    "stall-left": "duration in seconds (default: forever)",
    "stall-right": "duration in seconds (default: forever)",
    "estop": "hold time in seconds (default: forever)",
    "battery-low": "volts (default 0.8 x nominal)",
}
_LINK = ("drop", "corrupt", "delay", "jitter")
_PROB = ("drop", "corrupt")


class FaultError(SimError, ValueError):
    """A fault spec that cannot be parsed; names what was expected and what was found."""


@dataclass(frozen=True, slots=True)
class FaultSpec:
    """One scheduled fault: ``kind`` (see :data:`KINDS`), optional ``value``, ``start_s``."""

    kind: str
    value: float | None = None
    start_s: float = 0.0

    def __str__(self) -> str:
        v = "" if self.value is None else f":{self.value:g}"
        return f"{self.kind}{v}@{self.start_s:g}"


def parse_fault(text: str) -> FaultSpec:
    """Parse ``KIND[:VALUE][@START]`` (see module docstring).

    Raises:
        FaultError: unknown kind, non-numeric value/start, probability outside [0, 1].
    """
    s = text.strip()
    start = 0.0
    if "@" in s:
        s, _, st = s.partition("@")
        try:
            start = float(st)
        except ValueError:
            raise FaultError(f"fault {text!r}: expected a start time in seconds after '@', "
                             f"found {st!r}") from None
    kind, sep, val = s.partition(":")
    kind = kind.strip().lower()
    if kind not in KINDS:
        raise FaultError(f"fault {text!r}: expected one of {', '.join(KINDS)}, found {kind!r}")
    value: float | None = None
    if sep:
        try:
            value = float(val)
        except ValueError:
            raise FaultError(f"fault {text!r}: expected a number after ':' ({KINDS[kind]}), "
                             f"found {val!r}") from None
    if kind in _PROB and (value is None or not 0.0 <= value <= 1.0):
        raise FaultError(f"fault {text!r}: expected a probability in [0, 1], found {value!r}")
    if kind in ("delay", "jitter", "sip-blackout") and (value is None or value < 0):
        raise FaultError(f"fault {text!r}: expected a non-negative duration, found {value!r}")
    if start < 0 or not math.isfinite(start):
        raise FaultError(f"fault {text!r}: expected a start time >= 0, found {start!r}")
    return FaultSpec(kind, value, start)


class FaultTarget(Protocol):
    """What the injector drives on the robot (``sim.firmware.Firmware`` implements it)."""

    def set_wheel_stall(self, side: str, stalled: bool) -> None: ...
    def set_estop_button(self, pressed: bool) -> None: ...
    def set_battery_override(self, volts: float | None) -> None: ...
    def set_sip_blackout(self, on: bool) -> None: ...

    @property
    def nominal_battery_v(self) -> float: ...


@dataclass(slots=True)
class _Active:
    spec: FaultSpec
    started: bool = False
    ended: bool = False


class FaultInjector:
    """Applies a fault schedule: state faults to a :class:`FaultTarget`, link faults to bytes.

    Args:
        specs: faults to schedule (strings in the spec syntax or :class:`FaultSpec`).
        seed: seed of the private RNG used for ``drop``/``corrupt`` (deterministic runs).
        t0: the time the schedule's ``START`` values count from (default: first call's time).
    """

    def __init__(self, specs: tuple[FaultSpec | str, ...] | list[FaultSpec | str] = (), *,
                 seed: int = 0, t0: float | None = None) -> None:
        self._rng = random.Random(seed)
        self._t0 = t0
        self._faults: list[_Active] = []
        self._hangups_due = 0
        self.counts: dict[str, int] = {"dropped": 0, "corrupted": 0, "delayed": 0, "hangups": 0}
        self._last_due = -math.inf      # latest delivery time handed out (jitter keeps order)
        for s in specs:
            self.add(s)

    # -- schedule -------------------------------------------------------------------------
    def add(self, spec: FaultSpec | str) -> FaultSpec:
        """Schedule one more fault (relative to the schedule's t0)."""
        fs = parse_fault(spec) if isinstance(spec, str) else spec
        self._faults.append(_Active(fs))
        return fs

    def inject_now(self, kind: str, value: float | None = None) -> FaultSpec:
        """Schedule a fault starting at the next :meth:`update` (API use in tests/demos)."""
        fs = FaultSpec(kind, value, -math.inf)
        if kind not in KINDS:
            raise FaultError(f"fault kind: expected one of {', '.join(KINDS)}, found {kind!r}")
        self._faults.append(_Active(fs))
        return fs

    @property
    def specs(self) -> tuple[FaultSpec, ...]:
        return tuple(a.spec for a in self._faults)

    def _rel(self, now: float) -> float:
        if self._t0 is None:
            self._t0 = now
        return now - self._t0

    def _duration(self, spec: FaultSpec) -> float:
        if spec.kind in ("battery-low", "hangup") or spec.kind in _LINK:
            return math.inf
        return math.inf if spec.value is None else spec.value

    # -- state faults ---------------------------------------------------------------------
    def update(self, now: float, target: FaultTarget | None) -> None:
        """Start and end state faults due at ``now``; queue hangups (see :meth:`take_hangup`)."""
        t = self._rel(now)
        for a in self._faults:
            spec = a.spec
            if a.ended:
                continue
            if not a.started and t >= spec.start_s:
                a.started = True
                log.warning("fault", fault=str(spec), action="start", t_s=round(t, 4))
                if spec.kind == "hangup":
                    self._hangups_due += 1
                    a.ended = True
                    continue
                self._set(spec, target, True)
            if a.started and not a.ended and t >= spec.start_s + self._duration(spec):
                a.ended = True
                log.warning("fault", fault=str(spec), action="end", t_s=round(t, 4))
                self._set(spec, target, False)

    def _set(self, spec: FaultSpec, target: FaultTarget | None, on: bool) -> None:
        if target is None or spec.kind in _LINK:
            return
        if spec.kind == "sip-blackout":
            target.set_sip_blackout(on)
        elif spec.kind == "stall-left":
            target.set_wheel_stall("left", on)
        elif spec.kind == "stall-right":
            target.set_wheel_stall("right", on)
        elif spec.kind == "estop":
            target.set_estop_button(on)
        elif spec.kind == "battery-low":
            volts = spec.value if spec.value is not None else 0.8 * target.nominal_battery_v
            target.set_battery_override(volts if on else None)

    def next_event_time(self) -> float:
        """Absolute time of the next scheduled start/end (inf if none or t0 unknown)."""
        if self._t0 is None:
            return math.inf
        best = math.inf
        for a in self._faults:
            if a.ended:
                continue
            t = a.spec.start_s if not a.started else a.spec.start_s + self._duration(a.spec)
            best = min(best, self._t0 + t)
        return best

    def take_hangup(self) -> bool:
        """True once per due ``hangup`` fault (the I/O layer then drops the link)."""
        if self._hangups_due:
            self._hangups_due -= 1
            self.counts["hangups"] += 1
            return True
        return False

    # -- link faults ----------------------------------------------------------------------
    def _link_value(self, kind: str, t: float) -> float:
        v = 0.0
        for a in self._faults:
            if a.spec.kind == kind and t >= a.spec.start_s and a.spec.value is not None:
                v = max(v, a.spec.value)
        return v

    def _mangle(self, packet: bytes, t: float, direction: str) -> bytes | None:
        p_drop = self._link_value("drop", t)
        if p_drop and self._rng.random() < p_drop:
            self.counts["dropped"] += 1
            log.info("fault", fault="drop", direction=direction, t_s=round(t, 4),
                     nbytes=len(packet))
            return None
        p_cor = self._link_value("corrupt", t)
        if p_cor and packet and self._rng.random() < p_cor:
            i = self._rng.randrange(len(packet))
            b = bytearray(packet)
            b[i] ^= 1 << self._rng.randrange(8)
            self.counts["corrupted"] += 1
            log.info("fault", fault="corrupt", direction=direction, t_s=round(t, 4), offset=i)
            return bytes(b)
        return packet

    def outgoing(self, packets: list[bytes], now: float) -> list[tuple[float, bytes]]:
        """Robot->client packets: returns ``(deliver_at, bytes)`` after drop/corrupt/delay."""
        t = self._rel(now)
        delay = self._link_value("delay", t)
        jitter = self._link_value("jitter", t)
        out = []
        for p in packets:
            q = self._mangle(p, t, "tx")
            if q is None:
                continue
            if delay:
                self.counts["delayed"] += 1
            due = now + delay
            if jitter:
                # a random extra latency, never overtaking an earlier packet (a byte stream)
                due = max(due + self._rng.uniform(0.0, jitter), self._last_due)
                self.counts["jittered"] = self.counts.get("jittered", 0) + 1  # only if used
            self._last_due = max(self._last_due, due)
            out.append((due, q))
        return out

    def incoming(self, data: bytes, now: float) -> bytes:
        """Client->robot bytes (one read/write chunk): drop or corrupt as a whole."""
        if not data:
            return data
        q = self._mangle(data, self._rel(now), "rx")
        return b"" if q is None else q
