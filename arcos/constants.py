"""Numbers of the ARCOS wire protocol: command numbers, argument types, packet types, framing
limits and the HOSTBAUD code table (spec §1-3, §4.5, §6).

Aliases. Several commands share a number (spec §3): PULSE = SYNC0 = 0, OPEN = SYNC1 = 1,
CLOSE = SYNC2 = 2, and ARIA's own duplicates (SEEKURIMU = IMUREQUEST, POWER_24V = POWER_12V,
ENDSIM = BATTERYINFO, ...). With :class:`enum.IntEnum` the second name becomes an *alias* of the
first: ``Command.PULSE is Command.SYNC0`` and ``Command(0).name == "SYNC0"``. Code should use the
name that fits the intent (``Command.PULSE`` for keep-alive); comparisons and encoding use the
integer, so aliasing never changes the bytes. :func:`command_names` lists every name of a
number. Numbers in the table that are uncertain in the sources (spec §11, e.g. LCDWRITE = 59)
are marked in comments.
"""

from __future__ import annotations

import enum

__all__ = [
    "BAUD_FOR_CODE",
    "DEFAULT_SIP_CYCLE_S",
    "FOOTER_LEN",
    "HEADER",
    "HEADER_LEN",
    "HOSTBAUD_CODES",
    "INT_ARG_MAX",
    "MAX_COUNT",
    "MAX_SEND_PACKET_LEN",
    "MAX_STRING_LEN",
    "MIN_COUNT",
    "SIP_TYPES",
    "SYNC1_BYTE",
    "SYNC2_BYTE",
    "ArgType",
    "Command",
    "PacketType",
    "command_label",
    "command_names",
    "frame_command_names",
    "packet_type_name",
    "send_label",
]

#: the SIP cycle when CONFIG does not say (ARCOS default SipCycle, 100 ms; §4.1, §8)
DEFAULT_SIP_CYCLE_S = 0.1

SYNC1_BYTE = 0xFA
SYNC2_BYTE = 0xFB
HEADER = bytes((SYNC1_BYTE, SYNC2_BYTE))  # §1.1
HEADER_LEN = 3  # FA FB count
FOOTER_LEN = 2  # checksum, big-endian
MIN_COUNT = 3  # bare command: type byte + 2 checksum bytes (§1.1)
MAX_COUNT = 255  # accept any count byte (ARIA's receiver, §1.2)
MAX_SEND_PACKET_LEN = 200  # we emit packets of at most 200 bytes in total (§1.2)
MAX_STRING_LEN = 199  # ARIA refuses longer string arguments (§1.2)
INT_ARG_MAX = 32767  # |value| of an int argument (signed 16-bit via the 0x1B rule, §2)


class ArgType(enum.IntEnum):
    """Command argument type byte (spec §2)."""

    INT = 0x3B  # non-negative int, 2 bytes LE
    NINT = 0x1B  # magnitude of a negative int, 2 bytes LE; receiver negates
    STR = 0x2B  # length byte + bytes


class PacketType(enum.IntEnum):
    """Server→client packet type byte (spec §5.1, §6)."""

    SYNC0 = 0x00
    SYNC1 = 0x01
    SYNC2 = 0x02
    CONFIG = 0x20
    SIP_STOPPED = 0x32
    SIP_MOVING = 0x33
    SIM_LASER = 0x60
    SIM_LASER_EXT = 0x61
    SIMSTAT = 0x62
    SIMINFO = 0x63
    SIM_MAP_CHANGED = 0x66
    ACCELEROMETER = 0x7B
    TORQUE = 0x7C
    ENCODER = 0x90
    HEADING_INFO = 0x95
    GYRO = 0x98
    SEEKUR_IMU = 0x9A
    ARM_STATUS = 0xA0
    ARM_INFO = 0xA1
    SERAUX1 = 0xB0
    SERAUX2 = 0xB8
    COMPASS = 0xC0
    SERAUX3 = 0xC8
    MARC_DEBUG = 0xD3
    ABSOLUTE_MAXES = 0xD5
    WHEEL_INFO = 0xDA
    GRIPPER = 0xE0
    IO = 0xF0
    JOYSTICK = 0xF8
    BATTERY_INFO = 0xFA
    RESET_FE = 0xFE  # microcontroller reset notification: ARIA drops the link (§4.4)
    RESET_FF = 0xFF


SIP_TYPES = frozenset((PacketType.SIP_STOPPED, PacketType.SIP_MOVING))


class Command(enum.IntEnum):
    """Client→server command numbers, the whole table of spec §3 (aliases share a number)."""

    SYNC0 = 0
    PULSE = 0  # alias of SYNC0: keep-alive
    SYNC1 = 1
    OPEN = 1  # alias of SYNC1
    SYNC2 = 2
    CLOSE = 2  # alias of SYNC2
    POLLING = 3
    ENABLE = 4
    SETA = 5
    SETV = 6
    SETO = 7
    MOVE = 8
    ROTATE = 9
    SETRV = 10
    VEL = 11
    HEAD = 12
    DHEAD = 13
    SAY = 15
    JOYINFO = 17
    JOYREQUEST = 17
    CONFIG = 18
    ENCODER = 19
    SETRVDIR = 20
    RVEL = 21
    DCHEAD = 22
    SETRA = 23
    IMUREQUEST = 26
    SEEKURIMU = 26
    SONAR = 28
    STOP = 29
    DIGOUT = 30
    TIMER = 31
    SETPBIOPORT = 31
    VEL2 = 32
    GRIPPER = 33
    KICK = 34
    ADSEL = 35
    GRIPPERVAL = 36
    GRIPPERPACREQUEST = 37
    GRIPREQUEST = 37
    GYROCALCW = 38  # manual only (§11)
    GYROCALCCW = 39  # manual only (§11)
    IOREQUEST = 40
    PTUPOS = 41
    TTY2 = 42
    GETAUX = 43
    BUMPSTALL = 44
    TCM2 = 45
    JOYDRIVE = 47
    SONARCYCLE = 48  # manual only (§11)
    MOVINGBLINK = 49
    HOSTBAUD = 50
    AUX1BAUD = 51
    AUX2BAUD = 52
    AUX3BAUD = 53  # manual only (§11)
    ESTOP = 55
    E_STOP = 55
    ESTALL = 56
    M_STALL = 56
    GYRO = 58
    GYROREQUEST = 58
    LCDWRITE = 59  # unverified (§11); MobileSim logs 59 as a message
    TTY4 = 60
    GETAUX3 = 61
    LOADPARAM = 61  # old SRISim meaning
    BATTERYINFO = 62
    ENDSIM = 62  # old SRISim meaning
    LOADWORLD = 63
    STEP = 64
    CALCOMP = 65
    TTY3 = 66
    GETAUX2 = 67
    CHARGE = 68  # manual only (§11)
    SETSIMORIGINTH = 68
    RESETSIMTOORIGIN = 69
    ARM_INFO = 70
    ARM_STATUS = 71
    ARM_INIT = 72
    ARM_CHECK = 73
    ARM_POWER = 74
    ARM_HOME = 75
    ARM_PARK = 76
    ARM_POS = 77
    ARM_SPEED = 78
    ARM_STOP = 79
    ARM_AUTOPARK = 80
    ARM_GRIPPARK = 81
    ROTKP = 82
    ROTKV = 83
    ROTKI = 84
    TRANSKP = 85
    TRANSKV = 86
    TRANSKI = 87
    REVCOUNT = 88  # manual only (§11)
    DRIFTFACTOR = 89  # manual only (§11)
    SOUND = 90
    PLAYLIST = 91
    SOUNDTOG = 92
    TICKSMM = 93  # manual only (§11)
    POWER_PC = 95
    POWER_LRF = 96
    POWER_5V = 97
    POWER_12V = 98
    POWER_24V = 98
    LATVEL = 110
    LATACCEL = 113
    RECENTERWHEELS = 120
    ACCELINFO = 123
    TORQUEINFO = 124
    POWER_AUX_PC = 125
    POWER_TOUCHSCREEN = 126
    POWER_PTZ = 127
    POWER_AUDIO = 128
    POWER_LRF2 = 129
    HEADINGINFO = 149
    ROTVEL_CLOSEDLOOP_ENABLE = 150
    SRECORD = 210
    MARCDEBUG = 211
    WHEEL_LIGHT = 212
    ABSOLUTE_MAXES = 213
    SAFETY_STATE_INFO = 214
    SAFETY_SET_STATE = 215
    SAFETY_DISABLE_POWER_OFF_TIMER = 216
    SAFETY_ZONE_ACTIVE = 217
    WHEELINFO_REQUEST = 218
    MARC_CONFIG_SET = 219
    MARC_CONFIG_GET = 220
    SIM_SET_POSE = 224
    SIM_RESET = 225
    SIM_MODEL_CONFIG = 226
    SIM_LRF_ENABLE = 230
    SIM_LRF_SET_FOV_START = 231
    SIM_LRF_SET_FOV_END = 232
    SIM_LRF_SET_RES = 233
    SIM_CTRL = 236
    SIM_STAT = 237
    SIM_MESSAGE = 238
    SIM_EXIT = 239
    BATTEST = 250
    DIGTEMPTEST = 251
    SPOOFANALOGTEMP = 252
    RESET = 253
    POWERONLIKE_RESET = 253
    MAINTENANCE = 255


def command_names(number: int) -> tuple[str, ...]:
    """Every name of a command number (canonical first), e.g. ``0 → ('SYNC0', 'PULSE')``."""
    return tuple(name for name, member in Command.__members__.items() if member == number)


def command_label(number: int) -> str:
    """Every name of a command number joined by ``/`` (``SYNC0/PULSE``), else ``0x..``."""
    return _COMMAND_LABELS.get(number, f"0x{number:02x}")


def packet_type_name(ptype: int) -> str:
    """``PacketType`` name of a server packet type byte, else ``0x..``."""
    return _PACKET_NAMES.get(ptype, f"0x{ptype:02x}")


#: the names the connection and the client give their writes (``Send.what``) that are not
#: command names; a name with arguments (``ENABLE 1``) is the command's (``ENABLE``)
_SEND_WORDS = {"velocity": "VEL+RVEL", "stop": "VEL+RVEL", "STOP": "VEL+RVEL"}


def send_label(what: str) -> str:
    """The wire label of one write from the name its sender gave it (``Send.what``), as the
    field log's ``tx`` records write it: every name of each command number joined by ``/``,
    ``+`` between the packets of one write (``velocity`` → ``VEL+RVEL``, ``PULSE`` →
    ``SYNC0/PULSE``, ``ENABLE 1`` → ``ENABLE``). A name that is no command is kept as it is
    (``WMS2``, the serial wake-up string, or a tool's ``raw``). Equal to
    :func:`frame_command_names` of the bytes for every write the client and the connection
    make (tests/arcos/test_send_label.py), without parsing them."""
    label = _SEND_WORDS.get(what)
    if label is not None:
        return label
    parts = []
    for part in what.split("+"):
        member = Command.__members__.get(part.split(" ", 1)[0])
        if member is None:
            return what
        parts.append(_COMMAND_LABELS[int(member)])
    return "+".join(parts)


def frame_command_names(raw: bytes) -> str:
    """:func:`send_label`'s labels read from the bytes of a recorded write
    (``FA FB count cmd ...``), for a write whose sender's name was not kept (the conform
    bench's wire records); ``short`` when it holds no whole header."""
    names = []
    i = 0
    while i + 3 < len(raw) and raw[i] == 0xFA and raw[i + 1] == 0xFB:
        names.append(command_label(raw[i + 3]))
        i += 3 + raw[i + 2]
    return "+".join(names) if names else "short"


_PACKET_NAMES = {int(p): p.name for p in PacketType}
_COMMAND_LABELS = {int(c): "/".join(command_names(int(c))) for c in Command}


# HOSTBAUD / AUXnBAUD codes (§4.5): baud → code and code → baud.
HOSTBAUD_CODES: dict[int, int] = {9600: 0, 19200: 1, 38400: 2, 57600: 3, 115200: 4}
BAUD_FOR_CODE: dict[int, int] = {code: baud for baud, code in HOSTBAUD_CODES.items()}
