"""Ground truth of the simulated robot: the snapshot and its JSON-lines log.

Owns :func:`truth_snapshot` (plant truth — true pose, wheel rates, torques — plus the
firmware's session state, as one flat dict of SI floats; while a client streams the simulated
laser, the first record after each scan also carries it as ``laser``: true laser pose, first
angle and increment relative to the laser heading, true ranges in m) and :class:`TruthLog`,
the writer
behind ``powerbot sim --truth-log PATH`` and ``LockstepRobot(on_truth=...)``. One JSON object
per line, flushed per line, schema tag ``"schema": "powerbot.truth/1"`` on the first line.
"""

from __future__ import annotations

import dataclasses
import json
import math
import operator
import sys
from collections.abc import Callable, Mapping
from typing import IO, TYPE_CHECKING, cast

if TYPE_CHECKING:
    from .firmware import Firmware

__all__ = ["SCHEMA", "TruthLog", "truth_snapshot"]

SCHEMA = "powerbot.truth/1"


def _plain(v: object) -> object:
    if isinstance(v, float):
        return v if math.isfinite(v) else None
    if isinstance(v, (tuple, list)):
        return [_plain(x) for x in v]
    item = getattr(v, "item", None)  # a numpy scalar
    if callable(item):
        return _plain(item())
    return v


#: the values of a truth dataclass's fields, in field order
_Get = Callable[[object], tuple[object, ...]]
#: dataclass type -> (field names, their getter): looked up once per type, not per tick
_GETTERS: dict[type, tuple[tuple[str, ...], _Get]] = {}
#: typed for any value: a non-number raises TypeError, which truth_snapshot catches
_isfinite = cast("Callable[[object], bool]", math.isfinite)


def _getter(cls: type) -> tuple[tuple[str, ...], _Get]:
    g = _GETTERS.get(cls)
    if g is None:
        names = tuple(f.name for f in dataclasses.fields(cls))
        get = operator.attrgetter(*names)
        g = _GETTERS[cls] = (names, (lambda o: (get(o),)) if len(names) == 1 else get)
    return g


def truth_snapshot(firmware: Firmware) -> dict[str, object]:
    """Plant truth + firmware state at ``firmware.now`` (flat dict, SI units)."""
    snap: dict[str, object] = {"t_s": firmware.now}
    t = firmware.plant.plant.truth()
    g = _GETTERS.get(type(t))   # a dataclass type seen before: skip the checks
    if g is not None or (dataclasses.is_dataclass(t) and not isinstance(t, type)):
        names, get = g or _getter(type(t))
        values = get(t)
        try:  # the usual case: every value a finite float or a bool, taken as it is
            plain = all(map(_isfinite, values))
        except TypeError:  # a str, tuple, numpy scalar...: value by value
            plain = False
        if plain:
            snap.update(zip(names, values, strict=True))
        else:
            snap.update({k: _plain(v) for k, v in zip(names, values, strict=True)})
    elif isinstance(t, dict):
        snap.update({k: _plain(v) for k, v in t.items()})
    snap.update(t_s=firmware.now, motors_enabled=firmware.motors_enabled,
                session=firmware.state.value, watchdog=firmware.watchdog_tripped,
                estop=firmware.estop_pressed)
    return snap


# no circular-reference check: a snapshot is a flat dict of numbers built here (issue 14)
_ENCODE = json.JSONEncoder(separators=(",", ":"), check_circular=False).encode


class TruthLog:
    """Writes a truth snapshot every ``period_s`` of simulated time as JSON lines.

    Use as the firmware's ``on_tick`` hook: ``firmware.on_tick = truth_log.on_tick``.
    """

    def __init__(self, stream: IO[str], period_s: float = 0.01) -> None:
        self.stream = stream
        self.period_s = period_s
        self._next = -math.inf
        self._laser_t: float | None = None
        self.lines = 0
        #: the first write error (a full disk): the log then stops, the robot does not
        self.error: OSError | None = None

    @classmethod
    def open(cls, path: str, period_s: float = 0.01) -> TruthLog:
        return cls(open(path, "w", encoding="utf-8"), period_s)

    def write(self, snap: Mapping[str, object]) -> None:
        if self.error is not None:
            return
        if self.lines == 0:
            snap = {"schema": SCHEMA, **snap}
        try:
            self.stream.write(_ENCODE(snap) + "\n")
            self.stream.flush()
        except OSError as exc:  # never let the log stop the simulated robot
            self.error = exc
            print(f"powerbot: truth log: write failed ({exc.strerror or exc}); "
                  "no more truth records", file=sys.stderr, flush=True)
            return
        self.lines += 1

    def on_tick(self, t_s: float, firmware: Firmware) -> None:
        if t_s + 1e-9 >= self._next:
            self._next = t_s + self.period_s
            snap = truth_snapshot(firmware)
            scan = firmware.laser.last_scan if firmware.laser is not None else None
            if scan is not None and scan.t_s != self._laser_t:
                # each new simulated-laser scan once, with the record that follows it
                self._laser_t = scan.t_s
                a = scan.angles_rad
                snap["laser"] = {"t_s": scan.t_s, "pose": [round(v, 6) for v in scan.pose],
                                 "start_rad": round(float(a[0]), 6),
                                 "increment_rad": round(float(a[1] - a[0]), 8) if len(a) > 1
                                 else 0.0,
                                 "ranges_m": [round(r, 4) for r in scan.ranges_m.tolist()]}
            self.write(snap)

    def close(self) -> None:
        try:
            self.stream.close()
        except OSError as exc:
            if self.error is None:
                self.error = exc
