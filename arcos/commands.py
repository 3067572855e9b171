"""Client command encoding (client side) and decoding (server side), spec §2-3.

Client side: :func:`encode_command` frames any command number with an int (0x3B/0x1B rule),
string (ARIA ``comStr`` form) or bytes argument, and one typed encoder per command of the §3
table takes *physical* units (SI) and rounds to the wire unit (mm, mm/s, deg, deg/s, ...).
Server side: :func:`decode_command` turns a received :class:`~arcos.codec.Packet` into a
:class:`ClientCommand` with the sign applied, and :func:`split_2bytes` recovers the two signed
bytes of VEL2/DIGOUT/PTUPOS-style arguments (ARIA ``com2Bytes``).

Rounding is Python's ``round`` (half to even) applied once, at the wire boundary.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from .codec import Packet, encode_packet
from .constants import (
    HOSTBAUD_CODES,
    INT_ARG_MAX,
    MAX_STRING_LEN,
    ArgType,
    Command,
)
from .errors import CommandError
from .units import deg_from_rad, mm_from_m

__all__ = [
    "ClientCommand",
    "adsel",
    "aux1baud",
    "aux2baud",
    "aux3baud",
    "batteryinfo",
    "battest",
    "bumpstall",
    "calcomp",
    "charge",
    "close",
    "config_request",
    "dchead",
    "decode_command",
    "dhead",
    "digout",
    "enable",
    "encode_command",
    "encoder",
    "estall",
    "estop",
    "getaux",
    "getaux2",
    "getaux3",
    "gripper",
    "gripper_request",
    "gripperval",
    "gyro",
    "head",
    "hostbaud",
    "imurequest",
    "int_command",
    "iorequest",
    "join_2bytes",
    "joydrive",
    "joyinfo",
    "lataccel",
    "latvel",
    "move",
    "movingblink",
    "open_",
    "pbioport",
    "polling",
    "power",
    "ptupos",
    "pulse",
    "rad_to_deg_int",
    "rotate",
    "rvel",
    "say",
    "seta",
    "seto",
    "setra",
    "setrv",
    "setrvdir",
    "setv",
    "sim_exit",
    "sim_laser_request",
    "sim_message",
    "sim_reset",
    "sim_set_pose",
    "sim_stat",
    "sonar",
    "sonarcycle",
    "split_2bytes",
    "stop",
    # typed encoders
    "sync0",
    "sync1",
    "sync2",
    "tcm2",
    "to_wire_int",
    "tty2",
    "tty3",
    "tty4",
    "vel",
    "vel2",
]


@dataclass(frozen=True, slots=True)
class ClientCommand:
    """A command as a server sees it: number and argument.

    ``value`` is the signed int for 0x3B/0x1B arguments, the string bytes (as many as the length
    byte says) for 0x2B, and ``None`` for a bare command or an unknown argument type.
    """

    cmd: int
    value: int | bytes | None

    @property
    def name(self) -> str:
        try:
            return Command(self.cmd).name
        except ValueError:
            return f"UNKNOWN_{self.cmd}"


# ---------------------------------------------------------------------------------------------
# generic framing


def to_wire_int(cmd: int, value: float, *, unit: str = "") -> int:
    """Round ``value`` to an int and range-check it against ±32767 (spec §2)."""
    if isinstance(value, float) and not math.isfinite(value):
        raise CommandError("argument is not finite", command=_cmd(cmd),
                           expected=f"|value| <= {INT_ARG_MAX}{unit}", found=value)
    iv = int(round(value))  # int(): numpy floats round to floats
    if abs(iv) > INT_ARG_MAX:
        raise CommandError("argument out of range", command=_cmd(cmd),
                           expected=f"-{INT_ARG_MAX}..{INT_ARG_MAX}{unit}", found=iv)
    return iv


def _cmd(cmd: int) -> int | Command:
    try:
        return Command(cmd)
    except ValueError:
        return cmd


def encode_command(cmd: int, arg: int | bytes | bytearray | str | None = None) -> bytes:
    """Frame one client command (spec §2).

    * ``None`` → bare command (count 3).
    * ``int`` → ``0x3B`` + value if ≥ 0, else ``0x1B`` + magnitude (ARIA ``comInt``); the
      value must satisfy ``|v| ≤ 32767`` else :class:`CommandError`.
    * ``str`` → ARIA ``comStr``: ``0x2B``, length byte, chars, trailing NUL (not counted).
    * ``bytes`` → ARIA ``comStrN``: ``0x2B``, length byte, exactly those bytes (no NUL).
    """
    if not 0 <= int(cmd) <= 255:
        raise CommandError("command number out of range", command=cmd, expected="0..255",
                           found=cmd)
    c = int(cmd)
    if arg is None:
        return encode_packet(bytes((c,)))
    if isinstance(arg, bool):
        arg = int(arg)
    if isinstance(arg, int):
        v = to_wire_int(c, arg)
        if v >= 0:
            return encode_packet(bytes((c, ArgType.INT, v & 0xFF, v >> 8)))
        m = -v
        return encode_packet(bytes((c, ArgType.NINT, m & 0xFF, m >> 8)))
    if isinstance(arg, str):
        try:
            data = arg.encode("ascii")
        except UnicodeEncodeError:
            raise CommandError("string argument must be ASCII", command=_cmd(c),
                               expected="ASCII text", found=arg) from None
        _check_len(c, data)
        return encode_packet(bytes((c, ArgType.STR, len(data))) + data + b"\x00")
    if isinstance(arg, (bytes, bytearray, memoryview)):
        data = bytes(arg)
        _check_len(c, data)
        return encode_packet(bytes((c, ArgType.STR, len(data))) + data)
    raise CommandError("unsupported argument type", command=_cmd(c),
                       expected="None, int, str or bytes", found=type(arg).__name__)


def _check_len(cmd: int, data: bytes) -> None:
    if len(data) > MAX_STRING_LEN:
        raise CommandError("string argument too long", command=_cmd(cmd),
                           expected=f"<= {MAX_STRING_LEN} bytes", found=len(data))


def join_2bytes(cmd: int, high: int, low: int) -> int:
    """ARIA ``com2Bytes``: the signed 16-bit word ``(high&0xFF)<<8 | (low&0xFF)``.

    ``high``/``low`` must each fit a byte (−128..255) else :class:`CommandError`. The word
    −32768 (high byte 0x80, low 0) is sent as ARIA does: NINTARG with magnitude 0x8000.
    """
    for label, b in (("high byte", high), ("low byte", low)):
        if not -128 <= b <= 255:
            raise CommandError(f"{label} out of range", command=_cmd(cmd),
                               expected="-128..255", found=b)
    word = ((high & 0xFF) << 8) | (low & 0xFF)
    return word - 0x10000 if word >= 0x8000 else word


def _encode_word(cmd: int, word: int) -> bytes:
    """``comInt`` of a signed 16-bit word, including −32768 (magnitude 0x8000, as ARIA)."""
    if word >= 0:
        return encode_packet(bytes((int(cmd), ArgType.INT, word & 0xFF, word >> 8)))
    m = -word
    return encode_packet(bytes((int(cmd), ArgType.NINT, m & 0xFF, m >> 8)))


def split_2bytes(value: int) -> tuple[int, int]:
    """Server side of ``com2Bytes``: signed int → (high, low) as signed 8-bit values."""
    word = value & 0xFFFF
    high, low = word >> 8, word & 0xFF
    return (high - 256 if high >= 128 else high, low - 256 if low >= 128 else low)


def decode_command(pkt: Packet) -> ClientCommand:
    """Server side: a received command packet → :class:`ClientCommand` (never raises).

    Int arguments get the sign of their type byte (0x1B → negative); reading past the end of
    a short packet yields 0 bytes as ARIA does. String arguments trust the length byte and
    ignore trailing bytes (ARIA sends a NUL after the counted chars); a length longer than
    the packet is cut to what is present. Unknown type bytes → ``value=None``.
    """
    p = pkt.payload
    if not p:
        return ClientCommand(pkt.type, None)
    t = p[0]
    if t in (ArgType.INT, ArgType.NINT):
        lo = p[1] if len(p) > 1 else 0
        hi = p[2] if len(p) > 2 else 0
        mag = lo | (hi << 8)
        return ClientCommand(pkt.type, -mag if t == ArgType.NINT else mag)
    if t == ArgType.STR:
        n = p[1] if len(p) > 1 else 0
        return ClientCommand(pkt.type, bytes(p[2 : 2 + n]))
    return ClientCommand(pkt.type, None)


# ---------------------------------------------------------------------------------------------
# unit helpers (SI → wire)


def rad_to_deg_int(cmd: int, rad: float) -> int:
    """rad (or rad/s, rad/s²) → whole degrees for ``cmd``, range-checked."""
    return to_wire_int(cmd, deg_from_rad(rad), unit=" deg")


def _m_to_mm(cmd: int, m: float) -> int:
    return to_wire_int(cmd, mm_from_m(m), unit=" mm")


def int_command(cmd: int, value: int) -> bytes:
    """Encode any int-argument command of the table (the generic path)."""
    return encode_command(cmd, int(value))


def _flag(on: bool | int) -> int:
    return 1 if on else 0


# ---------------------------------------------------------------------------------------------
# typed encoders, in §3 table order (SI in; rounded to the wire unit)


def sync0() -> bytes:
    """SYNC0, bare (handshake step 0)."""
    return encode_command(Command.SYNC0)


def sync1() -> bytes:
    """SYNC1, bare."""
    return encode_command(Command.SYNC1)


def sync2() -> bytes:
    """SYNC2, bare; the server answers with its identity strings."""
    return encode_command(Command.SYNC2)


def pulse() -> bytes:
    """PULSE keep-alive (bare; the same bytes as SYNC0)."""
    return encode_command(Command.PULSE)


def open_(arg: int | None = 1) -> bytes:
    """OPEN; ARIA sends it with int 1 (``arg=None`` gives the manual's bare form)."""
    return encode_command(Command.OPEN, arg)


def close(arg: int | None = 1) -> bytes:
    """CLOSE; ARIA sends it with int 1 (``arg=None`` gives the bare form)."""
    return encode_command(Command.CLOSE, arg)


def polling(sequence: bytes) -> bytes:
    """POLLING: sonar polling sequence, one byte per sonar number."""
    return encode_command(Command.POLLING, bytes(sequence))


def enable(on: bool = True) -> bytes:
    """ENABLE 1/0: enable or disable the motors."""
    return encode_command(Command.ENABLE, _flag(on))


def seta(a_m_s2: float) -> bytes:
    """SETA: + translational acceleration, − deceleration (m/s² → mm/s²)."""
    return encode_command(Command.SETA, _m_to_mm(Command.SETA, a_m_s2))


def setv(v_m_s: float) -> bytes:
    """SETV: maximum translational velocity (m/s → mm/s)."""
    return encode_command(Command.SETV, _m_to_mm(Command.SETV, v_m_s))


def seto() -> bytes:
    """SETO (bare): reset the odometry origin to 0, 0, 0."""
    return encode_command(Command.SETO)


def move(d_m: float) -> bytes:
    """MOVE: translate by ± distance (m → mm)."""
    return encode_command(Command.MOVE, _m_to_mm(Command.MOVE, d_m))


def rotate(w_rad_s: float) -> bytes:
    """ROTATE: rotational velocity (rad/s → deg/s); duplicate of RVEL."""
    return encode_command(Command.ROTATE, rad_to_deg_int(Command.ROTATE, w_rad_s))


def setrv(w_rad_s: float) -> bytes:
    """SETRV: maximum rotational velocity (rad/s → deg/s)."""
    return encode_command(Command.SETRV, rad_to_deg_int(Command.SETRV, w_rad_s))


def vel(v_m_s: float) -> bytes:
    """VEL: translational velocity (m/s → mm/s)."""
    return encode_command(Command.VEL, _m_to_mm(Command.VEL, v_m_s))


def head(th_rad: float) -> bytes:
    """HEAD: absolute heading in the server's raw frame (rad → deg, ARIA sends −180..180)."""
    return encode_command(Command.HEAD, rad_to_deg_int(Command.HEAD, th_rad))


def dhead(dth_rad: float) -> bytes:
    """DHEAD: heading change relative to the current heading (rad → deg)."""
    return encode_command(Command.DHEAD, rad_to_deg_int(Command.DHEAD, dth_rad))


def say(notes: bytes | list[tuple[int, int]] | tuple[tuple[int, int], ...] | str) -> bytes:
    """SAY: buzzer; up to 20 (duration in 20 ms units, tone) byte pairs.

    A ``str`` is sent ARIA-``comStr`` style (length, chars, NUL); ``bytes`` or a list of pairs
    are sent as length + bytes.
    """
    if isinstance(notes, str):
        return encode_command(Command.SAY, notes)
    if isinstance(notes, (bytes, bytearray)):
        data = bytes(notes)
    else:
        try:
            data = bytes(b for pair in notes for b in pair)
        except ValueError:
            raise CommandError("note bytes out of range", command=Command.SAY,
                               expected="pairs of 0..255", found=notes) from None
    if len(data) > 40:
        raise CommandError("too many notes", command=Command.SAY,
                           expected="<= 20 (duration, tone) pairs", found=len(data) // 2)
    return encode_command(Command.SAY, data)


def joyinfo(mode: int) -> bytes:
    """JOYINFO: 0 stop, 1 one, 2 continuous joystick packets."""
    return int_command(Command.JOYINFO, mode)


def config_request(arg: int | None = 1) -> bytes:
    """CONFIG as ARIA sends it (int 1); the server answers with a 0x20 packet."""
    return encode_command(Command.CONFIG, arg)


def encoder(mode: int) -> bytes:
    """ENCODER: 0 stop, 1 one, ≥ 2 continuous 0x90 packets."""
    return int_command(Command.ENCODER, mode)


def setrvdir(w_rad_s: float) -> bytes:
    """SETRVDIR: per-direction max rotational velocity (rad/s → deg/s, signed)."""
    return encode_command(Command.SETRVDIR, rad_to_deg_int(Command.SETRVDIR, w_rad_s))


def rvel(w_rad_s: float) -> bytes:
    """RVEL: rotational velocity, + = CCW (rad/s → deg/s)."""
    return encode_command(Command.RVEL, rad_to_deg_int(Command.RVEL, w_rad_s))


def dchead(dth_rad: float) -> bytes:
    """DCHEAD: Colbert relative heading setpoint (rad → deg)."""
    return encode_command(Command.DCHEAD, rad_to_deg_int(Command.DCHEAD, dth_rad))


def setra(a_rad_s2: float) -> bytes:
    """SETRA: + rotational acceleration, − deceleration (rad/s² → deg/s²)."""
    return encode_command(Command.SETRA, rad_to_deg_int(Command.SETRA, a_rad_s2))


def imurequest(mode: int) -> bytes:
    """IMUREQUEST: Seekur IMU packets (0 stop, 1 one, 2 continuous)."""
    return int_command(Command.IMUREQUEST, mode)


def sonar(on: bool | int = True) -> bytes:
    """SONAR: 1 enable / 0 disable (an int is passed through as an array mask)."""
    return encode_command(Command.SONAR, on if type(on) is int else _flag(on))


def stop() -> bytes:
    """STOP (bare): stop translation and rotation."""
    return encode_command(Command.STOP)


def digout(mask: int, values: int) -> bytes:
    """DIGOUT: high byte = mask of ports to change, low byte = new values (``com2Bytes``)."""
    return _encode_word(Command.DIGOUT, join_2bytes(Command.DIGOUT, mask, values))


def pbioport(port: int, on: bool | int) -> bytes:
    """Command 31 (PowerBot IO-port power switch): high byte port, low byte on/off."""
    return _encode_word(Command.SETPBIOPORT,
                          join_2bytes(Command.SETPBIOPORT, port, int(on)))


def vel2(left_m_s: float, right_m_s: float, vel2_divisor: float = 20) -> bytes:
    """VEL2: independent wheel velocities, high byte LEFT, low byte RIGHT (spec §2-3).

    Each wheel speed (m/s → mm/s) is divided by ``vel2_divisor`` and rounded to a signed 8-bit
    value (−128..127, else :class:`CommandError`); the bytes are packed with ARIA's
    ``com2Bytes`` (signed 16-bit word, NINTARG of the whole word when it is negative).
    """
    if vel2_divisor <= 0:
        raise CommandError("Vel2Divisor must be positive", command=Command.VEL2,
                           expected="> 0", found=vel2_divisor)
    wheels = []
    for label, v in (("left", left_m_s), ("right", right_m_s)):
        if not math.isfinite(v):
            raise CommandError(f"{label} wheel speed not finite", command=Command.VEL2,
                               expected="finite m/s", found=v)
        b = int(round(v * 1000.0 / vel2_divisor))
        if not -128 <= b <= 127:
            raise CommandError(f"{label} wheel speed out of range", command=Command.VEL2,
                               expected=f"-128..127 x {vel2_divisor} mm/s",
                               found=f"{b} x {vel2_divisor} mm/s")
        wheels.append(b)
    return _encode_word(Command.VEL2, join_2bytes(Command.VEL2, wheels[0], wheels[1]))


def gripper(cmd: int) -> bytes:
    """GRIPPER: gripper server command."""
    return int_command(Command.GRIPPER, cmd)


def adsel(port: int) -> bytes:
    """ADSEL: select the analog port reported in the SIP."""
    return int_command(Command.ADSEL, port)


def gripperval(value: int) -> bytes:
    """GRIPPERVAL: gripper value."""
    return int_command(Command.GRIPPERVAL, value)


def gripper_request(mode: int) -> bytes:
    """GRIPPERPACREQUEST: 0 stop, 1 one, > 1 stream of 0xE0 packets."""
    return int_command(Command.GRIPPERPACREQUEST, mode)


def iorequest(mode: int) -> bytes:
    """IOREQUEST: 0 stop, 1 one, > 1 continuous 0xF0 packets."""
    return int_command(Command.IOREQUEST, mode)


def ptupos(port: int, pulse_width: int) -> bytes:
    """PTUPOS: high byte port, low byte pulse width (``com2Bytes``)."""
    return _encode_word(Command.PTUPOS, join_2bytes(Command.PTUPOS, port, pulse_width))


def tty2(data: bytes | str) -> bytes:
    """TTY2: send bytes out of the AUX1 serial port."""
    return encode_command(Command.TTY2, data)


def getaux(n: int) -> bytes:
    """GETAUX: request 1-200 bytes from AUX1 (0 = flush)."""
    return int_command(Command.GETAUX, n)


def bumpstall(mode: int) -> bytes:
    """BUMPSTALL: 0 none, 1 front, 2 rear, 3 both bump rings cause a stall."""
    return int_command(Command.BUMPSTALL, mode)


def tcm2(cmd: int) -> bytes:
    """TCM2 compass module command 0-7."""
    return int_command(Command.TCM2, cmd)


def joydrive(on: bool = True) -> bytes:
    """JOYDRIVE: 1 = allow on-board joystick driving while connected."""
    return encode_command(Command.JOYDRIVE, _flag(on))


def sonarcycle(cycle_s: float) -> bytes:
    """SONARCYCLE: sonar cycle time (s → ms)."""
    return encode_command(Command.SONARCYCLE,
                          to_wire_int(Command.SONARCYCLE, cycle_s * 1000.0, unit=" ms"))


def movingblink(on: bool = True) -> bytes:
    """MOVINGBLINK: PatrolBot lamp blink before moving."""
    return encode_command(Command.MOVINGBLINK, _flag(on))


def _baud_code(cmd: int, baud: int) -> int:
    if baud in HOSTBAUD_CODES:
        return HOSTBAUD_CODES[baud]
    raise CommandError("unsupported baud rate", command=_cmd(cmd),
                       expected=f"one of {sorted(HOSTBAUD_CODES)}", found=baud)


def hostbaud(baud: int) -> bytes:
    """HOSTBAUD: switch the host port (9600→0 … 115200→4, §4.5)."""
    return encode_command(Command.HOSTBAUD, _baud_code(Command.HOSTBAUD, baud))


def aux1baud(baud: int) -> bytes:
    """AUX1BAUD (same codes as HOSTBAUD)."""
    return encode_command(Command.AUX1BAUD, _baud_code(Command.AUX1BAUD, baud))


def aux2baud(baud: int) -> bytes:
    """AUX2BAUD (same codes as HOSTBAUD)."""
    return encode_command(Command.AUX2BAUD, _baud_code(Command.AUX2BAUD, baud))


def aux3baud(baud: int) -> bytes:
    """AUX3BAUD (same codes as HOSTBAUD)."""
    return encode_command(Command.AUX3BAUD, _baud_code(Command.AUX3BAUD, baud))


def estop(arg: int | None = None) -> bytes:
    """ESTOP: emergency stop with maximum deceleration (bare by default; ARIA may add an int)."""
    return encode_command(Command.ESTOP, arg)


def estall(on: bool = True) -> bytes:
    """ESTALL: 0/1 disable/enable the E-stall behaviour."""
    return encode_command(Command.ESTALL, _flag(on))


def gyro(on: bool = True) -> bytes:
    """GYRO: 1 enables 0x98 gyro packets, 0 disables."""
    return encode_command(Command.GYRO, _flag(on))


def tty4(data: bytes | str) -> bytes:
    """TTY4: send bytes to AUX3."""
    return encode_command(Command.TTY4, data)


def getaux3(n: int) -> bytes:
    """GETAUX3: read AUX3 (reply 0xC8)."""
    return int_command(Command.GETAUX3, n)


def batteryinfo(mode: int = 1) -> bytes:
    """BATTERYINFO: 0 stop, 1 one, 2 continuous 0xFA packets (ARIA sends 1 after connecting)."""
    return int_command(Command.BATTERYINFO, mode)


def calcomp(cmd: int) -> bytes:
    """CALCOMP: compass calibration command."""
    return int_command(Command.CALCOMP, cmd)


def tty3(data: bytes | str) -> bytes:
    """TTY3: send bytes to AUX2."""
    return encode_command(Command.TTY3, data)


def getaux2(n: int) -> bytes:
    """GETAUX2: read AUX2 (reply 0xB8)."""
    return int_command(Command.GETAUX2, n)


def charge(deploy: bool = True) -> bytes:
    """CHARGE: 1 deploy / 0 release auto-charge docking."""
    return encode_command(Command.CHARGE, _flag(deploy))


def power(output: int, on: bool = True) -> bytes:
    """POWER_* (95-98, 125-129): switch a power output on or off."""
    if int(output) not in {95, 96, 97, 98, 125, 126, 127, 128, 129}:
        raise CommandError("not a POWER_* command", command=_cmd(output),
                           expected="95-98 or 125-129", found=int(output))
    return encode_command(output, _flag(on))


def latvel(v_m_s: float) -> bytes:
    """LATVEL: lateral velocity (m/s → mm/s), Seekur."""
    return encode_command(Command.LATVEL, _m_to_mm(Command.LATVEL, v_m_s))


def lataccel(a_m_s2: float) -> bytes:
    """LATACCEL: + lateral acceleration, − deceleration (m/s² → mm/s²)."""
    return encode_command(Command.LATACCEL, _m_to_mm(Command.LATACCEL, a_m_s2))


def sim_set_pose(x_m: float, y_m: float, th_rad: float) -> bytes:
    """SIM_SET_POSE: move the simulated robot (3 × i32 LE after a STR type byte; mm, mm, deg)."""
    vals = (round(x_m * 1000.0), round(y_m * 1000.0), round(math.degrees(th_rad)))
    for v in vals:
        if not -(2**31) <= v < 2**31:
            raise CommandError("pose out of range", command=Command.SIM_SET_POSE,
                               expected="32-bit mm/deg", found=vals)
    data = b"".join(int(v).to_bytes(4, "little", signed=True) for v in vals)
    return encode_packet(bytes((Command.SIM_SET_POSE, ArgType.STR)) + data)


def sim_reset() -> bytes:
    """SIM_RESET (bare): reset the simulated robot and its odometry."""
    return encode_command(Command.SIM_RESET)


def sim_message(text: str) -> bytes:
    """SIM_MESSAGE: log a message in the simulator."""
    return encode_command(Command.SIM_MESSAGE, text)


def sim_exit(code: int = 0) -> bytes:
    """SIM_EXIT: exit the simulator with ``code``."""
    return int_command(Command.SIM_EXIT, code)


def sim_stat(mode: int = 1) -> bytes:
    """SIM_STAT: request SIMSTAT 0x62 (2 = continuous)."""
    return int_command(Command.SIM_STAT, mode)


def sim_laser_request(start_deg: float = -90.0, end_deg: float = 90.0,
                      increment_deg: float = 1.0, extended: bool = True) -> list[bytes]:
    """The old SRISim laser set-up ARIA's ``ArSimulatedLaser`` sends (spec §9.5): 36 start
    angle, 37 end angle (deg), 38 increment x 100, then 35 enable (2 = extended 0x61 packets,
    1 = 0x60). Only a simulator answers; on a real ARCOS these are ADSEL/gripper/gyro numbers."""
    return [int_command(36, round(start_deg)), int_command(37, round(end_deg)),
            int_command(38, round(increment_deg * 100.0)), int_command(35, 2 if extended else 1)]


def battest(volts: float) -> bytes:
    """BATTEST: fake battery voltage (V → 0.1 V; 0 = real)."""
    return encode_command(Command.BATTEST,
                          to_wire_int(Command.BATTEST, volts * 10.0, unit=" x0.1 V"))
