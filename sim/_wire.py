"""Private helpers of ``sim.firmware``: unit conversion to wire units and the plant port.

Owns (a) the conversion from the firmware's SI state to the raw fields ``arcos.packets``
encodes (counts, mm/s, 0.1 V, 0.1 deg/s), with the robot's conversion factors, and (b)
:class:`PlantPort`, the one place that knows the method names of ``sim.plant.Plant``, so the
firmware logic never depends on them directly. No I/O.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING, Protocol

from powerbot.arcos.angles import wrap_angle
from powerbot.arcos.codec import encode_packet
from powerbot.arcos.packets import (
    ConfigPacket,
    EncoderPacket,
    Identity,
    Sip,
    encode_config,
    encode_encoder,
    encode_identity,
    encode_sip,
)

if TYPE_CHECKING:
    from powerbot.arcos.params import RobotParams


class FirmwareConfig(Protocol):
    """What the packet builders read of the firmware's configuration
    (``sim.firmware.FirmwareConfig`` satisfies it; declared here so that this module does
    not import the firmware that imports it). Read-only: the firmware's config is frozen."""

    @property
    def name(self) -> str: ...
    @property
    def robot_class(self) -> str: ...
    @property
    def subclass(self) -> str: ...
    @property
    def serial(self) -> str: ...
    @property
    def firmware_version(self) -> str: ...
    @property
    def sip_cycle_s(self) -> float: ...
    @property
    def watchdog_s(self) -> float: ...
    @property
    def sip_tail(self) -> bool: ...
    @property
    def sip_moving_type(self) -> bool: ...
    @property
    def nominal_battery_v(self) -> float: ...
    @property
    def trans_vel_top_m_s(self) -> float: ...
    @property
    def rot_vel_top_rad_s(self) -> float: ...
    @property
    def trans_accel_top_m_s2(self) -> float: ...
    @property
    def rot_accel_top_rad_s2(self) -> float: ...
    @property
    def autobaud(self) -> int: ...
    @property
    def front_bumps(self) -> int: ...
    @property
    def rear_bumps(self) -> int: ...


class _Session(Protocol):
    """What CONFIG reports of a session's current limits (``sim.firmware._Session``)."""

    trans_vel_max: float
    rot_vel_max: float
    trans_accel: float
    trans_decel: float
    rot_accel: float
    rot_decel: float

__all__ = [
    "Conversions", "Overlaps", "PlantLike", "PlantPort", "PushOut", "Reading", "Sensed",
    "config_packet", "encoder", "identity", "sip",
]


@dataclass(frozen=True, slots=True)
class Conversions:
    """The robot-parameter factors the client will apply (spec §7)."""

    dist_conv_mm: float = 0.5813       # mm per XPOS/YPOS count
    angle_conv_rad: float = 0.00153    # rad per THPOS count (the ARIA file value, §7)
    vel_conv: float = 1.0              # mm/s per L/R VEL unit
    range_conv: float = 1.0            # mm per sonar range unit
    vel2_divisor: float = 20.0         # mm/s per VEL2 byte unit

    @classmethod
    def from_params(cls, params: RobotParams | None) -> Conversions:
        d = cls()
        if params is None:
            return d
        p = params   # a zero factor (never in a loaded file: they are checked positive) keeps d's
        return cls(float(p.dist_conv_mm or d.dist_conv_mm),
                   float(p.angle_conv_rad or d.angle_conv_rad), float(p.vel_conv or d.vel_conv),
                   float(p.range_conv or d.range_conv), float(p.vel2_divisor or d.vel2_divisor))


@dataclass(frozen=True, slots=True)
class Sensed:
    """What the firmware reads from the plant at a SIP (measured, not truth)."""

    left_m_s: float
    right_m_s: float
    w_rad_s: float
    enc_left: int
    enc_right: int
    stall_left: bool
    stall_right: bool


class Reading(Protocol):
    """What the firmware reads of a plant's sensing: ``sim.plant.Sensing``, or :class:`Sensed`
    from a test double."""

    @property
    def left_m_s(self) -> float: ...
    @property
    def right_m_s(self) -> float: ...
    @property
    def w_rad_s(self) -> float: ...
    @property
    def enc_left(self) -> int: ...
    @property
    def enc_right(self) -> int: ...
    @property
    def stall_left(self) -> bool: ...
    @property
    def stall_right(self) -> bool: ...


def _clip16(v: float) -> int:
    return max(-32767, min(32767, round(v)))


def identity(cfg: FirmwareConfig) -> bytes:
    return encode_identity(Identity(cfg.name, cfg.robot_class, cfg.subclass))


def config_packet(cfg: FirmwareConfig, s: _Session, conv: Conversions) -> bytes:
    """CONFIG (0x20) in ARIA's read order with non-zero Top and Max values (§6.1, §9.6 item 4)."""
    deg = math.degrees
    return encode_config(ConfigPacket(
        robot_class=cfg.robot_class, subclass=cfg.subclass, serial=cfg.serial, four_mots=0,
        rot_vel_top=round(deg(cfg.rot_vel_top_rad_s)),
        trans_vel_top=round(cfg.trans_vel_top_m_s * 1000),
        rot_accel_top=round(deg(cfg.rot_accel_top_rad_s2)),
        trans_accel_top=round(cfg.trans_accel_top_m_s2 * 1000),
        pwm_max=500, name=cfg.name, sip_cycle_ms=round(cfg.sip_cycle_s * 1000), host_baud=0,
        aux1_baud=0, has_gripper=0, front_sonar=1, rear_sonar=1,
        low_battery_dv=round(cfg.nominal_battery_v * 0.85 * 10), rev_count=0,
        watchdog_ms=min(65535, round(cfg.watchdog_s * 1000)), normal_mpacs=0, stall_val=0,
        stall_count=0,
        joy_vel=0, joy_rot_vel=0,
        rot_vel_max=round(deg(s.rot_vel_max)), trans_vel_max=round(s.trans_vel_max * 1000),
        rot_accel=round(deg(s.rot_accel)), rot_decel=round(deg(s.rot_decel)),
        rot_kp=0, rot_kv=0, rot_ki=0,
        trans_accel=round(s.trans_accel * 1000), trans_decel=round(s.trans_decel * 1000),
        trans_kp=0, trans_kv=0, trans_ki=0,
        front_bumps=cfg.front_bumps, rear_bumps=cfg.rear_bumps, charger=0, sonar_cycle_ms=0,
        auto_baud=cfg.autobaud, has_gyro=0, drift_factor=0, aux2_baud=0, aux3_baud=0,
        ticks_mm=0, shutdown_voltage_dv=0,
        firmware_version=cfg.firmware_version, gyro_cw=0, gyro_ccw=0, kinematics_delay_ms=0,
        lat_vel_top=0, lat_accel_top=0, lat_vel_max=0, lat_accel=0, lat_decel=0,
        powerbot_charge_threshold=0,
    ))


def sip(cfg: FirmwareConfig, conv: Conversions, *, x: float, y: float, th: float, left: float,
        right: float, w: float, battery_v: float, stall_left: bool, stall_right: bool,
        flags: int, sonar: list[tuple[int, float]], bumpers: int = 0, digin: int = 0xFF,
        digout: int = 0xFF) -> bytes:
    """One standard SIP (§5.2) from SI values; counters are wrapped by the encoder."""
    left_raw = _clip16(left * 1000.0 / conv.vel_conv)
    right_raw = _clip16(right * 1000.0 / conv.vel_conv)
    moving = max(abs(left), abs(right)) >= PlantPort.REST_M_S   # quantisation/noise is not motion
    typ = 0x33 if (moving and cfg.sip_moving_type) else 0x32
    th_counts = _clip16(wrap_angle(th) / conv.angle_conv_rad)
    rc = conv.range_conv
    # clamped to the u16 range; the same expression per reading as ever (bit-identical)
    pairs = tuple([(n, v if 0 <= (v := round(r * 1000.0 / rc)) <= 65535
                    else (0 if v < 0 else 65535)) for n, r in sonar])
    stall = (0x0001 if stall_left else 0) | (0x0100 if stall_right else 0) | (bumpers & 0xFEFE)
    batt = max(0.0, battery_v)
    dc = conv.dist_conv_mm
    # positional, in Sip's field order (keywords through a dict cost more per SIP)
    head = (typ, round(x * 1000.0 / dc) & 0x7FFF, round(y * 1000.0 / dc) & 0x7FFF, th_counts,
            left_raw, right_raw, min(255, round(batt * 10)), stall, th_counts, flags, 0, pairs)
    if not cfg.sip_tail:
        return encode_sip(Sip(*head))
    soc = max(0, min(100, round(100 * (batt / cfg.nominal_battery_v - 0.8) / 0.2)))
    # tail: grip_state, anport, analog, digin, digout, battery_x10, charge_state,
    # rotvel_ddeg_s, fault_flags, latvel, temperature, state_of_charge
    return encode_sip(Sip(*head, 0, 0, 0, digin, digout, min(65535, round(batt * 10)), 0,
                          _clip16(math.degrees(w) * 10), 0, 0, -127, soc))


IO_PACKET_TYPE = 0xF0


def io_packet(digin: bytes, digout: bytes, analog: tuple[int, ...]) -> bytes:
    """IO packet (0xF0) in ARIA's ``processIOPacket`` layout (§6.3): u8 count + digital input
    bytes, u8 count + digital output bytes, u8 count + analog channels as u16 LE."""
    body = bytearray((IO_PACKET_TYPE, len(digin)))
    body += digin
    body.append(len(digout))
    body += digout
    body.append(len(analog))
    for a in analog:
        body += int(a).to_bytes(2, "little")
    return encode_packet(bytes(body))


def encoder(left: int, right: int) -> bytes:
    lim = 2**31 - 1
    return encode_encoder(EncoderPacket(max(-lim, min(lim, left)), max(-lim, min(lim, right))))


#: ``overlaps(x, y, th)``: the body at that pose meets a solid wall
Overlaps = Callable[[float, float, float], bool]
#: ``push_out(x, y, th)``: the position that takes the body out of a wall, or None
PushOut = Callable[[float, float, float], "tuple[float, float] | None"]


class PlantLike(Protocol):
    """Everything the firmware asks of its physics: ``sim.plant.Plant`` satisfies it, and so
    must a test double (``tests/sim/_kinplant.py``). Every capability is required, so nothing
    is probed at run time; a plant without a feature implements it as a no-op or as a
    zero-velocity setpoint."""

    def set_limits(self, *, max_v_m_s: float, max_w_rad_s: float, accel_m_s2: float,
                   decel_m_s2: float, rot_accel_rad_s2: float,
                   rot_decel_rad_s2: float) -> None: ...
    def set_absolute_limits(self, wheel_m_s: float, w_rad_s: float) -> None: ...
    def set_obstacles(self, overlaps: Overlaps | None, push_out: PushOut | None = None) -> None: ...
    def set_velocity(self, v_m_s: float, w_rad_s: float) -> None: ...
    def set_wheel_velocities(self, left_m_s: float, right_m_s: float) -> None: ...
    def set_motors_enabled(self, on: bool) -> None: ...
    def emergency_stop(self) -> None: ...
    def set_wheel_blocked(self, side: str, blocked: bool) -> None: ...
    def advance(self, dt: float) -> None: ...
    def odometry(self) -> tuple[float, float, float]: ...
    def true_pose(self) -> tuple[float, float, float]: ...
    def sense(self) -> Reading: ...
    def truth(self) -> object:
        """The ground truth for the truth log: a dataclass (``sim.plant.Truth``) or a dict."""
        ...


class PlantPort:
    """Adapter from the firmware's needs to a :class:`PlantLike` (``sim.plant.Plant``; the
    only place naming its methods)."""

    __slots__ = ("plant",)

    def __init__(self, plant: PlantLike) -> None:
        self.plant = plant

    def set_obstacles(self, overlaps: Overlaps | None, push_out: PushOut | None = None) -> None:
        self.plant.set_obstacles(overlaps, push_out)

    def set_limits(self, v_max: float, w_max: float, accel: float, decel: float,
                   rot_accel: float, rot_decel: float) -> None:
        self.plant.set_limits(max_v_m_s=v_max, max_w_rad_s=w_max, accel_m_s2=accel,
                              decel_m_s2=decel, rot_accel_rad_s2=rot_accel,
                              rot_decel_rad_s2=rot_decel)

    def set_absolute_limits(self, wheel_m_s: float, w_rad_s: float) -> None:
        self.plant.set_absolute_limits(wheel_m_s, w_rad_s)

    def set_velocity(self, v: float, w: float) -> None:
        self.plant.set_velocity(v, w)

    def set_wheel_velocities(self, left: float, right: float) -> None:
        self.plant.set_wheel_velocities(left, right)

    def set_motors_enabled(self, on: bool) -> None:
        self.plant.set_motors_enabled(on)

    def emergency_stop(self) -> None:
        self.plant.emergency_stop()

    def set_wheel_blocked(self, side: str, blocked: bool) -> None:
        self.plant.set_wheel_blocked(side, blocked)

    def advance(self, dt: float) -> None:
        self.plant.advance(dt)

    def odometry(self) -> tuple[float, float, float]:
        return self.plant.odometry()

    def true_pose(self) -> tuple[float, float, float]:
        return self.plant.true_pose()

    #: measured rim speed below which a wheel counts as stopped (m/s). Generous on purpose:
    #: encoder quantisation (one count per window) and optional noise show in the measured speed.
    REST_M_S = 0.02

    def at_rest(self) -> bool:
        s = self.sense()
        return abs(s.left_m_s) < self.REST_M_S and abs(s.right_m_s) < self.REST_M_S

    def sense(self) -> Reading:
        return self.plant.sense()
