"""Server→client packets: frozen dataclasses, ``decode_packet`` and the robot-side encoders
(spec §4.1, §5.2, §6.1, §6.2).

Decoding follows ARIA's tolerance: it never raises on short or odd input. Fixed SIP fields past
the end read as 0; each optional SIP tail group and each CONFIG field is read only when data
remains (a field cut in the middle is padded with zero bytes, as ARIA reads past the end as 0),
otherwise it is ``None``. Strings in server packets are NUL-terminated without a length byte
(ARIA ``bufToStr``: stop at NUL or at the end) and are decoded as Latin-1 so any byte survives.

Encoding (robot side): every dataclass can be encoded back to bytes; ``encode_sip`` and
``encode_config`` stop at the first ``None`` field (the SIP's GRIP_STATE…DIGOUT group is written
whole or not at all). Position counters (XPOS, YPOS, THPOS) wrap modulo 2**16 as on the robot;
every other field must fit its width, else :class:`~arcos.errors.ProtocolError`.

Decoded field values are raw wire units; SI conversion lives in :mod:`arcos.units`.
"""

from __future__ import annotations

import operator
import struct
from dataclasses import dataclass
from itertools import chain

from .codec import Packet, encode_packet
from .constants import PacketType
from .errors import ProtocolError
from .frozen import fast_init

__all__ = [
    "CONFIG_LAYOUT",
    "SIP_TAIL_GROUPS",
    "ConfigPacket",
    "EncoderPacket",
    "Identity",
    "RawPacket",
    "ServerPacket",
    "SimLaserPacket",
    "Sip",
    "SyncReply",
    "decode_config",
    "decode_packet",
    "decode_sim_laser",
    "decode_sip",
    "encode_config",
    "encode_encoder",
    "encode_identity",
    "encode_sim_laser",
    "encode_sip",
    "encode_sync_reply",
]

_FMT = {"u8": "<B", "i8": "<b", "u16": "<H", "i16": "<h", "u32": "<I", "i32": "<i"}
_SIZE = {"u8": 1, "i8": 1, "u16": 2, "i16": 2, "u32": 4, "i32": 4}


class _Reader:
    """Sequential little-endian reader that never raises (ARIA ``ArBasePacket`` semantics)."""

    __slots__ = ("data", "pos")

    def __init__(self, data: bytes) -> None:
        self.data = data
        self.pos = 0

    def remaining(self) -> int:
        return max(0, len(self.data) - self.pos)

    def num(self, kind: str) -> int:
        """Read one integer; bytes past the end read as 0."""
        size = _SIZE[kind]
        chunk = self.data[self.pos : self.pos + size]
        self.pos += size
        if len(chunk) < size:
            chunk = chunk + bytes(size - len(chunk))
        value: int = struct.unpack(_FMT[kind], chunk)[0]
        return value

    def string(self) -> str:
        end = self.data.find(b"\x00", self.pos)
        if end < 0:
            s = self.data[self.pos :]
            self.pos = len(self.data)
        else:
            s = self.data[self.pos : end]
            self.pos = end + 1
        return s.decode("latin-1")


def _pack(kind: str, value: int, name: str) -> bytes:
    try:
        return struct.pack(_FMT[kind], value)
    except struct.error:
        lo, hi = _range(kind)
        raise ProtocolError(f"field {name} does not fit {kind}", expected=f"{lo}..{hi}",
                            found=value) from None


def _range(kind: str) -> tuple[int, int]:
    bits = _SIZE[kind] * 8
    if kind.startswith("u"):
        return 0, 2**bits - 1
    return -(2 ** (bits - 1)), 2 ** (bits - 1) - 1


def _cstr(value: str, name: str) -> bytes:
    try:
        data = value.encode("latin-1")
    except UnicodeEncodeError:
        raise ProtocolError(f"string field {name} is not Latin-1", expected="Latin-1 text",
                            found=value) from None
    if b"\x00" in data:
        raise ProtocolError(f"string field {name} contains NUL", expected="no NUL byte",
                            found=value)
    return data + b"\x00"


# ---------------------------------------------------------------------------------------------
# dataclasses


@fast_init
@dataclass(frozen=True, slots=True)
class SyncReply:
    """Server echo of SYNC0 or SYNC1 (type 0 or 1, no payload), spec §4.1."""

    n: int


@fast_init
@dataclass(frozen=True, slots=True)
class Identity:
    """SYNC2 reply (type 2): robot name, class and subclass, spec §4.1-4.2."""

    name: str
    robot_class: str
    subclass: str


@fast_init
@dataclass(frozen=True, slots=True)
class Sip:
    """Standard SIP (type 0x32 stopped / 0x33 moving), raw wire units, spec §5.2.

    ``xpos``/``ypos`` are the raw 16-bit words (ARIA masks them to 15 bits, see
    :class:`arcos.units.OdometryUnwrapper`); ``th_counts`` is signed. ``sonar`` holds the
    (number, range) pairs of this packet. Tail fields are ``None`` when absent.
    """

    type: int = PacketType.SIP_STOPPED
    xpos: int = 0
    ypos: int = 0
    th_counts: int = 0
    left_vel: int = 0
    right_vel: int = 0
    battery_dv: int = 0
    stall_bumpers: int = 0
    control: int = 0
    flags: int = 0
    compass: int = 0
    sonar: tuple[tuple[int, int], ...] = ()
    grip_state: int | None = None
    anport: int | None = None
    analog: int | None = None
    digin: int | None = None
    digout: int | None = None
    battery_x10: int | None = None
    charge_state: int | None = None
    rotvel_ddeg_s: int | None = None
    fault_flags: int | None = None
    latvel: int | None = None
    temperature: int | None = None
    state_of_charge: int | None = None
    uc_time_us: int | None = None
    flags3: int | None = None


# Fixed part of the SIP (before sonar), in wire order: (field, kind).
_SIP_FIXED = (
    ("xpos", "u16"),
    ("ypos", "u16"),
    ("th_counts", "i16"),
    ("left_vel", "i16"),
    ("right_vel", "i16"),
    ("battery_dv", "u8"),
    ("stall_bumpers", "u16"),
    ("control", "i16"),
    ("flags", "u16"),
    ("compass", "u8"),
)
_SIP_COUNTERS = frozenset(("xpos", "ypos", "th_counts"))

# Optional tail groups after the sonar readings (§5.2 optional-tail rule): each group is read
# only when unread data remains.
SIP_TAIL_GROUPS: tuple[tuple[tuple[str, str], ...], ...] = (
    (("grip_state", "u8"), ("anport", "u8"), ("analog", "u8"), ("digin", "u8"),
     ("digout", "u8")),
    (("battery_x10", "u16"),),
    (("charge_state", "u8"),),
    (("rotvel_ddeg_s", "i16"),),
    (("fault_flags", "u16"),),
    (("latvel", "i16"),),
    (("temperature", "i8"),),
    (("state_of_charge", "i8"),),
    (("uc_time_us", "u32"),),
    (("flags3", "u32"),),
)


@dataclass(frozen=True, slots=True)
class ConfigPacket:
    """CONFIG reply (type 0x20), every field of spec §6.1 in ARIA's read order.

    Fields missing from a short packet are ``None``. Units are raw: deg/s, mm/s, ms, 0.1 V,
    baud codes.
    """

    robot_class: str | None = None
    subclass: str | None = None
    serial: str | None = None
    four_mots: int | None = None
    rot_vel_top: int | None = None
    trans_vel_top: int | None = None
    rot_accel_top: int | None = None
    trans_accel_top: int | None = None
    pwm_max: int | None = None
    name: str | None = None
    sip_cycle_ms: int | None = None
    host_baud: int | None = None
    aux1_baud: int | None = None
    has_gripper: int | None = None
    front_sonar: int | None = None
    rear_sonar: int | None = None
    low_battery_dv: int | None = None
    rev_count: int | None = None
    watchdog_ms: int | None = None
    normal_mpacs: int | None = None
    stall_val: int | None = None
    stall_count: int | None = None
    joy_vel: int | None = None
    joy_rot_vel: int | None = None
    rot_vel_max: int | None = None
    trans_vel_max: int | None = None
    rot_accel: int | None = None
    rot_decel: int | None = None
    rot_kp: int | None = None
    rot_kv: int | None = None
    rot_ki: int | None = None
    trans_accel: int | None = None
    trans_decel: int | None = None
    trans_kp: int | None = None
    trans_kv: int | None = None
    trans_ki: int | None = None
    front_bumps: int | None = None
    rear_bumps: int | None = None
    charger: int | None = None
    sonar_cycle_ms: int | None = None
    auto_baud: int | None = None
    has_gyro: int | None = None
    drift_factor: int | None = None
    aux2_baud: int | None = None
    aux3_baud: int | None = None
    ticks_mm: int | None = None
    shutdown_voltage_dv: int | None = None
    firmware_version: str | None = None
    gyro_cw: int | None = None
    gyro_ccw: int | None = None
    kinematics_delay_ms: int | None = None
    lat_vel_top: int | None = None
    lat_accel_top: int | None = None
    lat_vel_max: int | None = None
    lat_accel: int | None = None
    lat_decel: int | None = None
    powerbot_charge_threshold: int | None = None
    pdb_port: int | None = None
    gyro_rate_limit: int | None = None
    high_temperature_shutdown: int | None = None
    power_bits: int | None = None
    battery_type: int | None = None
    state_of_charge_low: int | None = None
    state_of_charge_shutdown: int | None = None
    bootloader_version: str | None = None
    config_flags: int | None = None
    gyro_fw_version: int | None = None


# (field, kind) in ARIA's read order (§6.1 rows 1-67); kind "str" = NUL-terminated string.
CONFIG_LAYOUT: tuple[tuple[str, str], ...] = (
    ("robot_class", "str"), ("subclass", "str"), ("serial", "str"), ("four_mots", "u8"),
    ("rot_vel_top", "u16"), ("trans_vel_top", "u16"), ("rot_accel_top", "u16"),
    ("trans_accel_top", "u16"), ("pwm_max", "u16"), ("name", "str"), ("sip_cycle_ms", "u8"),
    ("host_baud", "u8"), ("aux1_baud", "u8"), ("has_gripper", "u16"), ("front_sonar", "u16"),
    ("rear_sonar", "u8"), ("low_battery_dv", "u16"), ("rev_count", "u16"),
    ("watchdog_ms", "u16"), ("normal_mpacs", "u8"), ("stall_val", "u16"),
    ("stall_count", "u16"), ("joy_vel", "u16"), ("joy_rot_vel", "u16"), ("rot_vel_max", "u16"),
    ("trans_vel_max", "u16"), ("rot_accel", "u16"), ("rot_decel", "u16"), ("rot_kp", "u16"),
    ("rot_kv", "u16"), ("rot_ki", "u16"), ("trans_accel", "u16"), ("trans_decel", "u16"),
    ("trans_kp", "u16"), ("trans_kv", "u16"), ("trans_ki", "u16"), ("front_bumps", "u8"),
    ("rear_bumps", "u8"), ("charger", "u8"), ("sonar_cycle_ms", "u8"), ("auto_baud", "u8"),
    ("has_gyro", "u8"), ("drift_factor", "i16"), ("aux2_baud", "u8"), ("aux3_baud", "u8"),
    ("ticks_mm", "u16"), ("shutdown_voltage_dv", "u16"), ("firmware_version", "str"),
    ("gyro_cw", "u16"), ("gyro_ccw", "u16"), ("kinematics_delay_ms", "u8"),
    ("lat_vel_top", "u16"), ("lat_accel_top", "u16"), ("lat_vel_max", "u16"),
    ("lat_accel", "u16"), ("lat_decel", "u16"), ("powerbot_charge_threshold", "u16"),
    ("pdb_port", "u8"), ("gyro_rate_limit", "u16"), ("high_temperature_shutdown", "i8"),
    ("power_bits", "u16"), ("battery_type", "u8"), ("state_of_charge_low", "u16"),
    ("state_of_charge_shutdown", "u16"), ("bootloader_version", "str"),
    ("config_flags", "u32"), ("gyro_fw_version", "i16"),
)


@fast_init
@dataclass(frozen=True, slots=True)
class EncoderPacket:
    """ENCODER packet (type 0x90): left and right encoder counts, i32 LE each (§6.2, §11)."""

    left_counts: int
    right_counts: int


@fast_init
@dataclass(frozen=True, slots=True)
class SimLaserPacket:
    """Simulated laser readings, type 0x60 (``extended=False``) or 0x61 (extended), §9.5.

    One packet carries ``len(ranges_mm)`` (<= 32 from MobileSim) consecutive readings of a scan
    of ``total`` readings, starting at reading ``first``; reading i lies at the client's start
    angle + i x increment. 0x60 leads with the robot pose ``x``, ``y``, ``th`` (i16 each,
    ignored by ARIA); 0x61 gives each reading a reflectance byte (plus two reserved zero
    bytes) and ends with ``laser_index`` and ``flags`` (bit 0: the robot was moved).
    Fields a type does not carry are ``None`` / empty.
    """

    extended: bool
    total: int
    first: int
    ranges_mm: tuple[int, ...]
    reflectance: tuple[int, ...] = ()
    x: int | None = None
    y: int | None = None
    th: int | None = None
    laser_index: int | None = None
    flags: int | None = None


@fast_init
@dataclass(frozen=True, slots=True)
class RawPacket:
    """Any packet type we do not decode (kept, never an error)."""

    type: int
    payload: bytes


ServerPacket = (SyncReply | Identity | Sip | ConfigPacket | EncoderPacket | SimLaserPacket
                | RawPacket)


# ---------------------------------------------------------------------------------------------
# decoding


def decode_packet(pkt: Packet) -> ServerPacket:
    """Decode a server packet by its type byte; never raises.

    Types 0/1 → :class:`SyncReply`; 2 → :class:`Identity` (empty strings when bare);
    0x32/0x33 → :class:`Sip`; 0x20 → :class:`ConfigPacket`; 0x90 → :class:`EncoderPacket`;
    anything else → :class:`RawPacket`.
    """
    t = pkt.type
    payload = bytes(pkt.payload)
    if t in _SIP_TYPE_BYTES:  # the steady stream first
        return decode_sip(t, payload)
    if t in {0, 1}:
        return SyncReply(t)
    if t == 2:
        r = _Reader(payload)
        return Identity(r.string(), r.string(), r.string())
    if t in (PacketType.SIP_STOPPED, PacketType.SIP_MOVING):
        return decode_sip(t, payload)
    if t == PacketType.CONFIG:
        return decode_config(payload)
    if t == PacketType.ENCODER:
        r = _Reader(payload)
        return EncoderPacket(r.num("i32"), r.num("i32"))
    if t in (PacketType.SIM_LASER, PacketType.SIM_LASER_EXT):
        return decode_sim_laser(t, payload)
    return RawPacket(t, payload)


def decode_sim_laser(packet_type: int, payload: bytes) -> SimLaserPacket:
    """Decode a 0x60/0x61 payload as ARIA's ``ArSimulatedLaser`` reads it (§9.5); readings
    cut off by the end of the packet are dropped, never an error."""
    r = _Reader(payload)
    extended = packet_type == PacketType.SIM_LASER_EXT
    x = y = th = None
    if not extended:
        x, y, th = r.num("i16"), r.num("i16"), r.num("i16")
    total, first, count = r.num("u16"), r.num("u16"), r.num("u8")
    width = 5 if extended else 2
    ranges: list[int] = []
    refl: list[int] = []
    for _ in range(count):
        if r.remaining() < width:
            break
        ranges.append(r.num("u16"))
        if extended:
            refl.append(r.num("u8"))
            r.num("u8")
            r.num("u8")
    index = flags = None
    if extended:
        index, flags = r.num("u8"), r.num("u8")
    return SimLaserPacket(extended, total, first, tuple(ranges), tuple(refl), x, y, th, index,
                          flags)


def decode_sip(sip_type: int, payload: bytes) -> Sip:
    """Decode a SIP payload (bytes after the type byte) as ARIA's ``processMotorPacket``."""
    n_payload = len(payload)
    if n_payload >= _SIP_FIXED_SIZE:
        # Fast path, the same values as the field-by-field reader below: the fixed part and
        # the sonar pairs with precompiled structs, then the tail groups that are whole.
        fixed = _SIP_FIXED_STRUCT.unpack_from(payload)
        n = fixed[-1]
        pos = _SIP_FIXED_SIZE
        end = pos + 3 * n
        if end <= n_payload:
            sonar = tuple(_SONAR_PAIR.iter_unpack(memoryview(payload)[pos:end]))
            pos = end
            rest = n_payload - pos
            # positional, in field order (the fast path); mypy can't count a *tuple[Any, ...]
            if rest == 0:
                return Sip(sip_type, *fixed[:-1], sonar)  # type: ignore[call-arg]
            k = _TAIL_WHOLE.get(rest)
            if k is not None:
                return Sip(sip_type, *fixed[:-1], sonar,  # type: ignore[call-arg]
                           *_TAIL_STRUCTS[k].unpack_from(payload, pos))
    return _decode_sip_slow(sip_type, payload)


def _decode_sip_slow(sip_type: int, payload: bytes) -> Sip:
    r = _Reader(payload)
    values: dict[str, object] = {"type": sip_type}
    for name, kind in _SIP_FIXED:
        values[name] = r.num(kind)
    n = r.num("u8")
    pairs = []
    for _ in range(n):
        if r.remaining() <= 0:
            break
        pairs.append((r.num("u8"), r.num("u16")))
    values["sonar"] = tuple(pairs)
    for group in SIP_TAIL_GROUPS:
        if r.remaining() <= 0:
            break
        for name, kind in group:
            values[name] = r.num(kind)
    # built field by field from the layout, so each value has its field's type
    return Sip(**values)  # type: ignore[arg-type]


_STRUCT_CODE = {"u8": "B", "i8": "b", "u16": "H", "i16": "h", "u32": "I", "i32": "i"}
#: fixed SIP fields + the sonar count byte
_SIP_FIXED_STRUCT = struct.Struct("<" + "".join(_STRUCT_CODE[k] for _, k in _SIP_FIXED) + "B")
_SIP_FIXED_SIZE = _SIP_FIXED_STRUCT.size
#: the first k tail groups, for k = 1..len(SIP_TAIL_GROUPS)
_TAIL_STRUCTS: dict[int, struct.Struct] = {
    k: struct.Struct("<" + "".join(_STRUCT_CODE[kind] for g in SIP_TAIL_GROUPS[:k]
                                   for _, kind in g))
    for k in range(1, len(SIP_TAIL_GROUPS) + 1)}
#: bytes after the sonar readings -> how many whole tail groups they are (exact sizes only)
_TAIL_WHOLE: dict[int, int] = {st.size: k for k, st in _TAIL_STRUCTS.items()}
_SONAR_PAIR = struct.Struct("<BH")  # (number u8, range u16)
_SONAR_STRUCTS: dict[int, struct.Struct] = {}


def _sonar_struct(n: int) -> struct.Struct:
    """``n`` sonar pairs in one struct (cached per count)."""
    st = _SONAR_STRUCTS.get(n)
    if st is None:
        st = _SONAR_STRUCTS[n] = struct.Struct("<" + "BH" * n)
    return st


_SIP_TYPE_BYTES = frozenset((int(PacketType.SIP_STOPPED), int(PacketType.SIP_MOVING)))
#: type byte + fixed fields (counters as u16, wrapped by the caller) + sonar count
_SIP_HEAD_STRUCT = struct.Struct(
    "<B" + "".join("H" if name in _SIP_COUNTERS else _STRUCT_CODE[k] for name, k in _SIP_FIXED)
    + "B")
_TAIL_NAMES = tuple(name for g in SIP_TAIL_GROUPS for name, _ in g)
_tail_values = operator.attrgetter(*_TAIL_NAMES)
#: fields in the first k tail groups
_TAIL_LEN = {k: sum(len(g) for g in SIP_TAIL_GROUPS[:k])
             for k in range(1, len(SIP_TAIL_GROUPS) + 1)}


def decode_config(payload: bytes) -> ConfigPacket:
    """Decode a CONFIG payload in ARIA's field order; missing trailing fields are ``None``."""
    r = _Reader(payload)
    values: dict[str, object] = {}
    for name, kind in CONFIG_LAYOUT:
        if r.remaining() <= 0:
            break
        values[name] = r.string() if kind == "str" else r.num(kind)
    # built field by field from CONFIG_LAYOUT, so each value has its field's type
    return ConfigPacket(**values)  # type: ignore[arg-type]


# ---------------------------------------------------------------------------------------------
# encoding (robot side)


def encode_sync_reply(n: int) -> bytes:
    """Bare echo of SYNC0/SYNC1 (``FA FB 03 0n 00 0n``)."""
    if n not in (0, 1, 2):
        raise ProtocolError("sync reply number out of range", expected="0, 1 or 2", found=n)
    return encode_packet(bytes((n,)))


def encode_identity(identity: Identity) -> bytes:
    """SYNC2 reply: type 2 + name, class, subclass as NUL-terminated strings."""
    body = bytes((PacketType.SYNC2,)) + b"".join(
        _cstr(v, k) for k, v in (("name", identity.name), ("robot_class", identity.robot_class),
                                 ("subclass", identity.subclass)))
    return encode_packet(body)


def encode_sip(sip: Sip, max_sonar: int | None = None) -> bytes:
    """Robot side: encode a SIP; stops at the first ``None`` tail field (§5.2).

    At most ``max_sonar`` sonar pairs are packed (default: all); the count byte is always the
    number of pairs actually packed.
    """
    pairs = sip.sonar if max_sonar is None else sip.sonar[: max(0, max_sonar)]
    if sip.type in _SIP_TYPE_BYTES and len(pairs) <= 255:
        # Fast path: precompiled structs. Any value that does not fit (struct.error) goes
        # through the field-by-field encoder below, which names the field.
        try:
            out = [_SIP_HEAD_STRUCT.pack(sip.type, sip.xpos & 0xFFFF, sip.ypos & 0xFFFF,
                                         sip.th_counts & 0xFFFF, sip.left_vel, sip.right_vel,
                                         sip.battery_dv, sip.stall_bumpers, sip.control,
                                         sip.flags, sip.compass, len(pairs))]
            if pairs:
                out.append(_sonar_struct(len(pairs)).pack(*chain.from_iterable(pairs)))
            tail = _tail_values(sip)
            for k in range(len(SIP_TAIL_GROUPS), 0, -1):
                vals = tail[: _TAIL_LEN[k]]
                if None not in vals:
                    out.append(_TAIL_STRUCTS[k].pack(*vals))
                    break
            return encode_packet(b"".join(out))
        except struct.error:
            pass
    return _encode_sip_slow(sip, pairs)


def _encode_sip_slow(sip: Sip, pairs: tuple[tuple[int, int], ...]) -> bytes:
    if sip.type not in (PacketType.SIP_STOPPED, PacketType.SIP_MOVING):
        raise ProtocolError("SIP type must be 0x32 or 0x33 (§5.1)", expected="0x32 or 0x33",
                            found=sip.type)
    out = bytearray((sip.type,))
    for name, kind in _SIP_FIXED:
        value = getattr(sip, name)
        if name in _SIP_COUNTERS:
            out += struct.pack("<H", value & 0xFFFF)
        else:
            out += _pack(kind, value, name)
    if len(pairs) > 255:
        raise ProtocolError("too many sonar readings for one SIP", expected="<= 255",
                            found=len(pairs))
    out.append(len(pairs))
    for num, rng in pairs:
        out += _pack("u8", num, "sonar number") + _pack("u16", rng, "sonar range")
    for group in SIP_TAIL_GROUPS:
        vals = [getattr(sip, name) for name, _ in group]
        if any(v is None for v in vals):
            break
        for (name, kind), v in zip(group, vals, strict=True):
            out += _pack(kind, v, name)
    return encode_packet(bytes(out))


def encode_config(config: ConfigPacket) -> bytes:
    """Robot side: encode a CONFIG packet in ARIA's field order, stopping at the first ``None``."""
    out = bytearray((PacketType.CONFIG,))
    for name, kind in CONFIG_LAYOUT:
        v = getattr(config, name)
        if v is None:
            break
        out += _cstr(v, name) if kind == "str" else _pack(kind, v, name)
    return encode_packet(bytes(out))


def encode_encoder(enc: EncoderPacket) -> bytes:
    """Robot side: ENCODER packet (0x90), two i32 LE."""
    return encode_packet(bytes((PacketType.ENCODER,)) + _pack("i32", enc.left_counts, "left")
                         + _pack("i32", enc.right_counts, "right"))


def encode_sim_laser(pkt: SimLaserPacket) -> bytes:
    """Robot side: a 0x60 or 0x61 simulated-laser packet (§9.5). Absent 0x60 pose fields and
    0x61 reflectances/index/flags are written as 0."""
    n = len(pkt.ranges_mm)
    if n > 255:
        raise ProtocolError("too many laser readings for one packet", expected="<= 255",
                            found=n)
    if pkt.extended and pkt.reflectance and len(pkt.reflectance) != n:
        raise ProtocolError("one reflectance per laser reading", expected=n,
                            found=len(pkt.reflectance))
    out = bytearray((PacketType.SIM_LASER_EXT if pkt.extended else PacketType.SIM_LASER,))
    if not pkt.extended:
        for name in ("x", "y", "th"):
            v = getattr(pkt, name)
            out += _pack("i16", 0 if v is None else v, name)
    out += _pack("u16", pkt.total, "total") + _pack("u16", pkt.first, "first")
    out.append(n)
    if any(not 0 <= r <= 0xFFFF for r in pkt.ranges_mm):
        raise ProtocolError("laser range does not fit u16", expected="0..65535",
                            found=max(pkt.ranges_mm, key=abs))
    if pkt.extended:
        refl = pkt.reflectance or (0,) * n
        if any(not 0 <= v <= 0xFF for v in refl):
            raise ProtocolError("reflectance does not fit u8", expected="0..255",
                                found=max(refl, key=abs))
        flat = [v for pair in zip(pkt.ranges_mm, refl, strict=False) for v in pair]
        out += struct.pack("<" + "HBxx" * n, *flat)
    else:
        out += struct.pack(f"<{n}H", *pkt.ranges_mm)
    if pkt.extended:
        out += _pack("u8", pkt.laser_index or 0, "laser index")
        out += _pack("u8", pkt.flags or 0, "flags")
    return encode_packet(bytes(out))
