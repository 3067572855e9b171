"""Raw ARCOS units ↔ SI: the SI ``RobotState``, ARIA's odometry unwrap and ``sip_to_state``
(spec §5.2-5.3, §7), plus the SI → wire helpers the command encoders and the simulated
firmware use.

Odometry (§5.3). XPOS/YPOS are 15-bit counters (``& 0x7FFF``). :class:`OdometryUnwrapper`
follows ARIA: later deltas ``d = x - last_x`` are unwrapped by subtracting 0x8000 when
``d > 0x1000`` and adding 0x8000 when ``d < -0x1000`` (so the robot must not move more than
4096 counts between SIPs). Unlike ARIA's *global* pose (which starts at 0, 0, 0), our pose starts
at the server's odometry: the first sample is read as a signed 15-bit value (``x ≥ 0x4000`` →
``x − 0x8000``), so a robot sitting at small negative odometry is not reported 19 m away.
Heading: each THPOS delta is converted with AngleConvFactor and normalised to [−π, π) before
accumulation (ARIA adds it with angle normalisation), which absorbs the counter's wrap whatever
its range (±2048, 0…4095). ``RobotState.th_rad`` is the accumulated heading normalised to
[−π, π); ``th_unwrapped_rad`` is the continuous one.

Velocities: ``v = (L + R)/2 × VelConv``; ``w`` from ROTVEL (0.1 °/s) when the SIP carries it,
else ARIA's rule ``w = (R − L)/2 × DiffConvFactor`` (rad/s, with L, R in mm/s).
"""

from __future__ import annotations

import math
from collections.abc import Collection
from dataclasses import dataclass, field
from typing import Protocol

from .frozen import fast_init
from .packets import Sip

__all__ = [
    "OdometryUnwrapper",
    "RobotState",
    "battery_to_dv",
    "deg_from_rad",
    "deg_s_from_rad_s",
    "line_load",
    "mm_from_m",
    "normalize_angle",
    "rotvel_to_ddeg_s",
    "sip_to_state",
    "th_to_counts",
    "vel_to_raw",
    "xy_to_counts",
]

_TWO_PI = 2.0 * math.pi
_PI = math.pi
_DEFAULT_ANGLE_CONV = _TWO_PI / 4096.0


class _Params(Protocol):  # the attributes of arcos.params.RobotParams used here (read-only)
    @property
    def dist_conv_mm(self) -> float: ...
    @property
    def angle_conv_rad(self) -> float: ...
    @property
    def vel_conv(self) -> float: ...
    @property
    def range_conv(self) -> float: ...
    @property
    def diff_conv(self) -> float: ...
    @property
    def sonar_numbers(self) -> Collection[int] | None:
        """The sonar numbers the robot has (the others are dropped), None: keep all."""
        ...


#: bits on the line per byte of an 8N1 serial frame (start bit, 8 data bits, stop bit)
SERIAL_BITS_PER_BYTE = 10


def line_load(baud: int, frame_bytes: int, period_s: float) -> float:
    """Fraction of a serial line's capacity that one ``frame_bytes`` packet every
    ``period_s`` seconds takes (8N1). 1.0 is a full line: a 137-byte PowerBot SIP every
    100 ms needs 13 700 bit/s, 1.43 of a 9600-baud line and 0.36 of 38400 (spec §4.5; the peer
    survey: 115200 baud carries about 84 such SIPs per second)."""
    if baud <= 0 or period_s <= 0:
        raise ValueError(f"line_load: expected baud > 0 and period_s > 0, "
                         f"found baud={baud!r}, period_s={period_s!r}")
    return frame_bytes * SERIAL_BITS_PER_BYTE / period_s / baud


def normalize_angle(a: float) -> float:
    """Wrap an angle to [−π, π)."""
    return (a + math.pi) % _TWO_PI - math.pi


# --- SI → wire helpers (floats; the caller rounds and range-checks) ------------------------


def mm_from_m(x_m: float) -> float:
    return x_m * 1000.0


def deg_from_rad(th_rad: float) -> float:
    return math.degrees(th_rad)


def deg_s_from_rad_s(w_rad_s: float) -> float:
    return math.degrees(w_rad_s)


def xy_to_counts(x_m: float, params: _Params) -> int:
    """Position (m) → XPOS/YPOS counts, wrapped to the 15-bit counter (robot side, §5.3)."""
    return round(x_m * 1000.0 / params.dist_conv_mm) & 0x7FFF


def th_to_counts(th_rad: float, params: _Params) -> int:
    """Heading (rad) → THPOS counts in −π…π (signed; robot side, §5.3)."""
    return round(normalize_angle(th_rad) / params.angle_conv_rad)


def vel_to_raw(v_m_s: float, params: _Params) -> int:
    """Wheel speed (m/s) → L/R VEL field (mm/s ÷ VelConv)."""
    return round(v_m_s * 1000.0 / params.vel_conv)


def rotvel_to_ddeg_s(w_rad_s: float) -> int:
    """Rotational speed (rad/s) → ROTVEL field (0.1 °/s)."""
    return round(math.degrees(w_rad_s) * 10.0)


def battery_to_dv(volts: float) -> int:
    """Battery voltage (V) → BATTERY / BATTERYX10 field (0.1 V)."""
    return round(volts * 10.0)


# --- odometry ---------------------------------------------------------------------------


class OdometryUnwrapper:
    """Turns successive raw (XPOS, YPOS, THPOS) into continuous counts / heading (§5.3)."""

    __slots__ = ("_last_th", "_last_x", "_last_y", "samples", "th_rad", "x_counts", "y_counts")

    def __init__(self) -> None:
        self.reset()

    def reset(self) -> None:
        """Forget the baseline (call on reconnect); the next sample is read as absolute."""
        self._last_x: int | None = None
        self._last_y = 0
        self._last_th = 0
        self.x_counts = 0
        self.y_counts = 0
        self.th_rad = 0.0
        self.samples = 0

    @staticmethod
    def _signed15(v: int) -> int:
        v &= 0x7FFF
        return v - 0x8000 if v >= 0x4000 else v

    @staticmethod
    def _delta(new: int, last: int) -> int:
        d = new - last
        if d > 0x1000:
            d -= 0x8000
        elif d < -0x1000:
            d += 0x8000
        return d

    def update(self, xpos: int, ypos: int, th_counts: int,
               angle_conv_rad: float = _DEFAULT_ANGLE_CONV) -> tuple[int, int, float]:
        """Feed one SIP's raw fields; return (x counts, y counts, continuous heading rad)."""
        x = xpos & 0x7FFF
        y = ypos & 0x7FFF
        th = th_counts
        if self._last_x is None:
            self.x_counts = self._signed15(x)
            self.y_counts = self._signed15(y)
            self.th_rad = th * angle_conv_rad
        else:
            self.x_counts += self._delta(x, self._last_x)
            self.y_counts += self._delta(y, self._last_y)
            self.th_rad += normalize_angle((th - self._last_th) * angle_conv_rad)
        self._last_x, self._last_y, self._last_th = x, y, th
        self.samples += 1
        return self.x_counts, self.y_counts, self.th_rad


# --- state --------------------------------------------------------------------------------


@fast_init
@dataclass(frozen=True, slots=True)
class RobotState:
    """One SIP in SI units. Pose is the axle midpoint in the odometry frame (§5.3).

    ``bumpers_front`` / ``bumpers_rear`` are segment bit masks (bit i = segment i; non-zero
    means triggered). ``flags`` is the raw FLAGS word; ``sonar_m`` maps sonar number → range.
    """

    t_s: float
    x_m: float
    y_m: float
    th_rad: float
    v_m_s: float
    w_rad_s: float
    left_m_s: float
    right_m_s: float
    battery_v: float
    stall_left: bool
    stall_right: bool
    bumpers_front: int
    bumpers_rear: int
    motors_enabled: bool
    estop: bool
    flags: int
    sonar_m: dict[int, float] = field(default_factory=dict)
    sip: Sip | None = None
    th_unwrapped_rad: float = 0.0
    sonar_enabled: bool = False
    moving: bool = False


class _NumbersCache:
    """The last params object's ``sonar_numbers`` (a property building a frozenset), so it is
    computed once per robot, not once per SIP. Params are frozen, so identity is enough."""

    __slots__ = ("numbers", "params")

    def __init__(self) -> None:
        self.params: object = None
        self.numbers: Collection[int] | None = None

    def of(self, params: _Params) -> Collection[int] | None:
        if self.params is not params:
            self.numbers = params.sonar_numbers
            self.params = params
        return self.numbers


_sonar_numbers = _NumbersCache().of


def sip_to_state(sip: Sip, params: _Params, unwrapper: OdometryUnwrapper,
                 t_s: float) -> RobotState:
    """Convert a decoded SIP with the robot's parameters (updates ``unwrapper``)."""
    xc, yc, th = unwrapper.update(sip.xpos, sip.ypos, sip.th_counts, params.angle_conv_rad)
    dist_m = params.dist_conv_mm / 1000.0
    left_mm_s = sip.left_vel * params.vel_conv
    right_mm_s = sip.right_vel * params.vel_conv
    if sip.rotvel_ddeg_s is not None:
        w = math.radians(sip.rotvel_ddeg_s / 10.0)
    else:
        w = (right_mm_s - left_mm_s) / 2.0 * params.diff_conv
    if sip.battery_x10 is not None and sip.battery_x10 > 0:
        battery_v = sip.battery_x10 / 10.0
    else:
        battery_v = sip.battery_dv / 10.0
    sb = sip.stall_bumpers & 0xFFFF
    low, high = sb & 0xFF, sb >> 8
    numbers = _sonar_numbers(params)
    rng_m = params.range_conv / 1000.0
    if numbers is None:
        sonar_m = {n: r * rng_m for n, r in sip.sonar}
    else:
        sonar_m = {n: r * rng_m for n, r in sip.sonar if n in numbers}
    flags = sip.flags & 0xFFFF
    # positional, in field order (t_s, x_m, y_m, th_rad, v_m_s, w_rad_s, left_m_s, right_m_s,
    # battery_v, stall_left, stall_right, bumpers_front, bumpers_rear, motors_enabled, estop,
    # flags, sonar_m, sip, th_unwrapped_rad, sonar_enabled, moving): keywords cost more here
    return RobotState(
        t_s, xc * dist_m, yc * dist_m, (th + _PI) % _TWO_PI - _PI,
        (left_mm_s + right_mm_s) / 2000.0, w, left_mm_s / 1000.0, right_mm_s / 1000.0,
        battery_v, bool(low & 1), bool(high & 1), high >> 1, low >> 1, bool(flags & 0x0001),
        bool(flags & 0x0020), flags, sonar_m, sip, th, bool(flags & 0x001E), sip.type == 0x33)
