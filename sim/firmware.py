"""Sans-IO emulation of the ARCOS robot controller, over a :class:`sim.plant.Plant`.

Owns the robot side of the wire (spec arcos-protocol §4.1, §5, §6.1, §8, §9): the sync
handshake, sessions (OPEN/CLOSE), the SIP stream, CONFIG and ENCODER replies, every motion
and housekeeping command, the watchdog and the e-stop. It never reads, writes or sleeps: bytes
and time go in (:meth:`Firmware.receive`), bytes come out (:meth:`Firmware.poll`). Advancing
time (either call) first steps the plant in fixed firmware ticks, so the same object runs in
real time (``sim.serve``) and on a virtual clock (``sim.lockstep``).

Deliberate choices (each one a place where the sources leave room, spec §9.6/§11):

* **Identity.** Name ``"PowerBotSim"``, class ``"Pioneer"``, subclass ``"powerbot"``, CONFIG
  serial ``"PBSIM"``. Neither the name ``"MobileSim"`` nor the serial ``"SIM"``, so real ARIA
  does *not* take its simulator code paths (§4.6): those would make an application with a
  laser wait 30 s for simulated-laser packets we do not send. Pass
  ``FirmwareConfig(name="MobileSim")`` (CLI ``--name MobileSim``) to get them.
* **Conversion factors** are the robot parameters ARIA loads for the subclass
  (``arcos.params``): XPOS/YPOS = odometry / DistConvFactor, THPOS = heading /
  AngleConvFactor with the *file* value (0.00153 for powerbot, §7 subtlety), so ARIA's
  reported heading equals ours and HEAD is read in the frame THPOS reports (§5.3).
* **SIP type** 0x32 always by default, as MobileSim (§5.1: ARIA parses 0x32 and 0x33 alike).
  Reason: ARIA's reconnect path (§4.2 step 2) sends CLOSE only on a 0x32 reply to SYNC0; a
  robot still moving when a client comes back would answer 0x33 and never be closed.
  ``FirmwareConfig(sip_moving_type=True)`` sends 0x33 while a wheel turns (>= 20 mm/s).
* **Handshake** (``sim.handshake``, docs/sim.md): strict SYNC0 -> SYNC1 -> SYNC2
  progression; only a bare packet 2 right after an echoed SYNC1 is answered with the
  identity; any other packet 2 during the handshake is a client's CLOSE (no reply, the
  handshake starts over). Once synced (identity sent, not yet open) packet 0 restarts the
  handshake (echo), packet 1 with or without an argument is OPEN, CLOSE with an argument
  returns to the wait state and a bare packet 2 (a SYNC2 retry whose reply was in flight, or
  a bare CLOSE) is ignored. While open, 0 is PULSE, 1 is OPEN (ignored) and 2 is CLOSE, bare
  or not. ``FirmwareConfig.handshake`` (:class:`sim.handshake.HandshakeRules`) selects the
  rules (MobileSim's lenient reading for a quirk option).
* **Watchdog** (default 2 s without any valid client packet while open): the robot stops
  (plant setpoints 0, decelerating at the session decel) and
  :attr:`Firmware.watchdog_tripped` is set; the SIPs show zero wheel speeds, which is the state
  ARIA reads (there is no watchdog bit in FLAGS, §5.2). Motion resumes with the stored setpoints on
  the next client command that is not a bare PULSE (a PULSE only feeds the watchdog; the safer
  reading of "the next command" in §4.1, since SYNC0 of a reconnecting client is a PULSE).
* **Motors** are disabled after every OPEN until ENABLE 1; on ENABLE 1 the setpoints are
  zeroed so an old VEL never jumps the robot.
* **E-stop.** E_STOP (55) and 57 brake as hard as the motor torque limit allows
  (``Plant.emergency_stop``) and ignore motion commands until the robot is at rest
  (MobileSim, §9.3). The e-stop *button* (fault API) sets FLAGS bit 5 and clears bit 0 at
  once, brakes the same way, then cuts motor power at rest; ENABLE is refused while pressed
  and the motors stay off after release until ENABLE 1.
* **Sessions.** A client that disappears leaves the session open: SIPs keep flowing, so a
  reconnecting ARIA sees a 0x32 reply to its SYNC0 and sends CLOSE (§4.4). CLOSE at any time
  disables the motors, stops the SIPs and returns to the sync wait. After CLOSE the session
  limits return to their defaults (§3, "FLASH defaults").
* **IO packets** (IOREQUEST 40: 0 stop, 1 one, >= 2 a stream): a 0xF0 packet right after the
  SIP in ARIA's layout (§6.3): 1 digital-input byte, 1 digital-output byte, 8 analog channels
  (u16, 10-bit counts of 0-5 V). Inputs and analog values come from the robot's state
  (:meth:`Firmware.set_digital_inputs`, :meth:`Firmware.set_analog_input`; idle inputs read
  0xFF, pulled up); DIGOUT (30: high byte = mask, low byte = values) sets the outputs, which
  the IO packet and the SIP's DIGOUT byte report. Outputs are hardware state: they keep their
  value across sessions.
* **Sonar arrays.** SONAR (28): bit 0 = on/off, bits 1-4 = the arrays to change (none = all),
  the same bits as FLAGS bits 1-4 (the manual's "array bit masks", §3; SONAR 0/1 are all
  off/on on every reading). Array k holds transducers 8(k-1) .. 8k-1. FLAGS shows the new
  state in the next SIP, and only enabled arrays' readings are sent. Every OPEN turns all
  arrays on (ARIA assumes sonar on after connecting, §5.4).
* **Bump stall.** BUMPSTALL (44: 0 none, 1 front, 2 rear, 3 both; session default
  ``FirmwareConfig.bump_stall``): when a configured bumper ring touches while the drive pushes
  towards it (commanded or measured), the motors brake at the torque limit, the setpoints are
  dropped and motion commands are ignored until at rest (as E_STOP); both stall bits are set
  in the SIP until the ring is clear or a motion command is accepted (re-checked next tick:
  pushing on stalls again, backing off or turning away is free).
* **HOSTBAUD** is a request to the I/O layer (:meth:`Firmware.take_baud_request`), taken
  after the reply bytes already due were written (§4.2 step 6: ARIA switches 10 ms later).
  CLOSE requests the default 9600 again (a new client starts at 9600, §4.5).

Exceptions: :class:`FirmwareError` (a ``ValueError``) for an unusable configuration only;
wire input never raises.
"""

from __future__ import annotations

import dataclasses
import functools
import math
from collections.abc import Callable
from dataclasses import dataclass, field
from enum import Enum
from typing import Any

import structlog

from powerbot.arcos.angles import wrap_angle as _wrap
from powerbot.arcos.codec import Decoder, Packet, encode_packet
from powerbot.arcos.commands import ClientCommand, decode_command, split_2bytes
from powerbot.arcos.constants import Command
from powerbot.arcos.params import RobotParams, load_robot_params
from powerbot.sim.errors import SimError

from . import _wire
from .contact import push_out
from .handshake import HandshakeRules, SyncHandshake, SyncReplyKind
from .laser import SimLaser
from .world import Bumpers, World, sonar_units

__all__ = ["HOSTBAUD_RATES", "QUIRKS", "Firmware", "FirmwareConfig", "FirmwareError",
           "SessionState", "parse_quirks"]

log = structlog.get_logger(__name__)

#: HOSTBAUD code -> bits per second (spec §4.5)
HOSTBAUD_RATES = {0: 9600, 1: 19200, 2: 38400, 3: 57600, 4: 115200}

_MOTION = frozenset({Command.VEL, Command.RVEL, Command.VEL2, Command.HEAD, Command.DHEAD,
                     Command.MOVE, Command.ROTATE})
_ESTOP_NUMBERS = frozenset({55, 57})

#: all four sonar arrays (bits 0-3 here, FLAGS bits 1-4 on the wire)
SONAR_ALL = 0x0F
#: analog channels in the IO packet
IO_ANALOG_CHANNELS = 8


class FirmwareError(SimError, ValueError):
    """An unusable firmware configuration (names the field, expected and found)."""


#: deliberate deviations (``--firmware-quirks``), each breaking what ``powerbot conform``
#: checks; the first two are what MobileSim/AMRISim do (spec §9.3). docs/sim.md lists them.
QUIRKS: dict[str, str] = {
    "moves-without-enable": "motion commands drive the wheels with the motors disabled "
                            "(MobileSim); FLAGS bit 0 still follows ENABLE",
    "watchdog-warns-only": "the watchdog logs a warning but does not stop the robot "
                           "(MobileSim)",
    "accepts-bad-checksum": "packets with a wrong checksum are obeyed",
    "ignores-bare-open": "OPEN without an argument is ignored (only ARIA's OPEN(1) works)",
    "ignores-setv": "SETV is accepted but has no effect",
    "ignores-estop": "E_STOP (55, 57) is treated as an unknown command",
    "wrong-dist-conv": "XPOS/YPOS are encoded in 1 mm counts whatever DistConvFactor the "
                       "subclass's parameter file says (a firmware claiming the wrong subclass)",
}


def parse_quirks(text: str | None) -> frozenset[str]:
    """``"a,b"`` -> ``{"a", "b"}``; raises :class:`FirmwareError` naming an unknown quirk."""
    names = frozenset(n.strip() for n in (text or "").split(",") if n.strip())
    bad = sorted(names - QUIRKS.keys())
    if bad:
        raise FirmwareError(f"--firmware-quirks: unknown quirk {bad[0]!r}, expected one of "
                            f"{', '.join(QUIRKS)}")
    return names


class SessionState(Enum):
    WAIT_SYNC = "wait_sync"   # handshake not complete (sync counter < 3)
    SYNCED = "synced"         # identity sent, waiting for OPEN
    OPEN = "open"             # servers running, SIPs streaming


@dataclass(frozen=True, slots=True)
class FirmwareConfig:
    """Robot-side settings. SI units; converted to wire units only when encoding.

    Limits: ``*_top`` are the absolute maxima CONFIG reports (ARIA's absolute caps, §6.1, must
    be non-zero); the others are the session defaults restored at every OPEN.
    """

    name: str = "PowerBotSim"
    robot_class: str = "Pioneer"
    subclass: str = "powerbot"
    serial: str = "PBSIM"
    firmware_version: str = "PBSIM-1.0"
    sip_cycle_s: float = 0.1
    watchdog_s: float = 2.0
    tick_s: float = 0.01
    sip_tail: bool = True
    sip_moving_type: bool = False
    sonar_per_sip: int = 32
    nominal_battery_v: float = 24.0
    trans_vel_top_m_s: float = 2.0
    rot_vel_top_rad_s: float = math.radians(360)
    trans_accel_top_m_s2: float = 2.0
    rot_accel_top_rad_s2: float = math.radians(300)
    trans_vel_max_m_s: float = 1.0
    rot_vel_max_rad_s: float = math.radians(100)
    trans_accel_m_s2: float = 0.3
    trans_decel_m_s2: float = 0.3
    rot_accel_rad_s2: float = math.radians(100)
    rot_decel_rad_s2: float = math.radians(100)
    autobaud: int = 2
    front_bumps: int = 7
    rear_bumps: int = 5
    heading_tolerance_rad: float = math.radians(0.5)
    move_tolerance_m: float = 0.002
    quirks: frozenset[str] = frozenset()   # names from QUIRKS (deliberate deviations)
    handshake: HandshakeRules = field(default_factory=HandshakeRules)
    bump_stall: int = 0

    def __post_init__(self) -> None:
        parse_quirks(",".join(self.quirks))
        for f in ("sip_cycle_s", "tick_s", "watchdog_s", "trans_vel_top_m_s", "rot_vel_top_rad_s",
                  "trans_accel_top_m_s2", "rot_accel_top_rad_s2", "trans_vel_max_m_s",
                  "rot_vel_max_rad_s", "trans_accel_m_s2", "trans_decel_m_s2",
                  "rot_accel_rad_s2", "rot_decel_rad_s2", "nominal_battery_v"):
            v = getattr(self, f)
            if not (isinstance(v, (int, float)) and v > 0 and math.isfinite(v)):
                raise FirmwareError(f"FirmwareConfig.{f}: expected a positive finite number, "
                                    f"found {v!r}")
        if not 0.005 <= self.sip_cycle_s <= 0.255:
            raise FirmwareError(f"FirmwareConfig.sip_cycle_s: expected 0.005..0.255 s (one "
                                f"byte of ms in CONFIG), found {self.sip_cycle_s!r}")
        if self.tick_s > self.sip_cycle_s:
            raise FirmwareError(f"FirmwareConfig.tick_s: expected <= sip_cycle_s "
                                f"({self.sip_cycle_s}), found {self.tick_s!r}")
        if self.bump_stall not in (0, 1, 2, 3):
            raise FirmwareError(f"FirmwareConfig.bump_stall: expected 0 none, 1 front, 2 rear or "
                                f"3 both, found {self.bump_stall!r}")
        if not 0 <= self.sonar_per_sip <= 32:
            raise FirmwareError(f"FirmwareConfig.sonar_per_sip: expected 0..32, found "
                                f"{self.sonar_per_sip!r}")


@dataclass(slots=True)
class _Session:
    """Per-session variable state (reset at every OPEN)."""

    trans_vel_max: float
    rot_vel_max: float
    trans_accel: float
    trans_decel: float
    rot_accel: float
    rot_decel: float
    motors: bool = False
    sonar_arrays: int = SONAR_ALL    # bit k-1 = sonar array k enabled (FLAGS bits 1-4 >> 1)
    encoder_mode: int = 0
    io_mode: int = 0                 # IOREQUEST: 0 stop, 1 one, >= 2 stream
    bump_stall: int = 0              # BUMPSTALL: 0 none, 1 front, 2 rear, 3 both
    v_set: float = 0.0           # m/s (VEL)
    w_set: float = 0.0           # rad/s (RVEL/ROTATE)
    wheels_set: tuple[float, float] | None = None  # (left, right) m/s (VEL2)
    head_target: float | None = None   # rad, reported frame (HEAD/DHEAD)
    move_start: tuple[float, float, float] | None = None  # x, y, th at MOVE
    move_dist: float = 0.0
    estop_cmd: bool = False
    battest_v: float | None = None


@dataclass(slots=True)
class FirmwareStats:
    rx_packets: int = 0
    tx_packets: int = 0
    sips: int = 0
    ignored: dict[str, int] = field(default_factory=dict)
    commands: dict[str, int] = field(default_factory=dict)
    sessions: int = 0
    watchdog_trips: int = 0


def load_firmware_params(subclass: str) -> RobotParams:
    """The ``arcos.params.RobotParams`` ARIA would load for ``subclass`` (spec §4.2 step 4)."""
    return load_robot_params(subclass)


class Firmware:
    """The ARCOS server. See the module docstring for behaviour and deliberate choices.

    Args:
        plant: the physics (``sim.plant.Plant``); the firmware steps it.
        config: :class:`FirmwareConfig`.
        params: the ``arcos.params.RobotParams`` whose conversion factors ARIA will load for
            ``config.subclass``; loaded with ``arcos.params.load_robot_params`` when omitted.
        world: walls for the sonar and bumpers (empty by default); solid walls
            (``World.solid``) also stop the plant's body (``Plant.set_obstacles``).
        on_tick: called as ``on_tick(t_s, firmware)`` after every firmware tick (truth log).
        start: the time the firmware is created at (seconds, caller's clock).
        laser: the simulated laser (``sim.laser.SimLaser``): commands 35-38 and 230-233
            drive it and its 0x60/0x61 packets follow each SIP while a client has it
            enabled (spec §9.5); None = no laser (those commands are ignored as unknown).
    """

    def __init__(self, plant: _wire.PlantLike, config: FirmwareConfig | None = None, *,
                 params: RobotParams | None = None, world: World | None = None,
                 on_tick: Callable[[float, Firmware], None] | None = None,
                 start: float = 0.0, laser: SimLaser | None = None) -> None:
        self.config = cfg = config or FirmwareConfig()
        if params is None:
            params = load_firmware_params(cfg.subclass)
        self.params = params
        self.conv = _wire.Conversions.from_params(params)
        if "wrong-dist-conv" in cfg.quirks:
            self.conv = dataclasses.replace(self.conv, dist_conv_mm=1.0)
        self.plant = _wire.PlantPort(plant)
        # the absolute limits hold per wheel and combined, whatever the commands (issue 10)
        self.plant.set_absolute_limits(cfg.trans_vel_top_m_s, cfg.rot_vel_top_rad_s)
        self.world = world if world is not None else World(sonar=sonar_units(params, cfg.subclass),
                                                           bumpers=Bumpers.from_params(params))
        self.on_tick = on_tick
        self.laser = laser
        self.stats = FirmwareStats()
        self.decoder: Decoder | _LenientDecoder = (
            _LenientDecoder() if "accepts-bad-checksum" in cfg.quirks else Decoder())
        self._t = float(start)
        self._state = SessionState.WAIT_SYNC
        self._sync = SyncHandshake(cfg.handshake)
        self._session = self._fresh_session()
        self._out: list[bytes] = []
        self._next_sip = math.inf
        self._last_rx = float(start)
        self._watchdog = False
        self._estop_button = False
        self._stall = {"left": False, "right": False}
        self._battery_override: float | None = None
        self._blackout = False
        self._baud_request: int | None = None
        self._host_baud = HOSTBAUD_RATES[0]
        self._sonar_cursor = 0
        self._digin = 0xFF
        self._digout = 0xFF
        self._analog = [0] * IO_ANALOG_CHANNELS
        self._bump_stalled = False
        self._origin = (0.0, 0.0, 0.0)
        self._applied: tuple[Any, ...] | None = None
        self._limits_applied: tuple[float, ...] | None = None
        self._apply_limits(force=True)

    # ------------------------------------------------------------------ public state
    @property
    def world(self) -> World:
        """Walls, sonar and bumpers; setting it also gives the plant its solid walls."""
        return self._world

    @world.setter
    def world(self, world: World) -> None:
        self._world = world
        solid = bool(world.walls) and world.solid
        self.plant.set_obstacles(world.body_overlaps_wall if solid else None,
                                 functools.partial(push_out, world) if solid else None)

    @property
    def now(self) -> float:
        """Time up to which the plant has been advanced (s)."""
        return self._t

    @property
    def state(self) -> SessionState:
        return self._state

    @property
    def is_open(self) -> bool:
        return self._state is SessionState.OPEN

    @property
    def motors_enabled(self) -> bool:
        return self._session.motors and not self._estop_button

    @property
    def watchdog_tripped(self) -> bool:
        return self._watchdog

    @property
    def estop_pressed(self) -> bool:
        return self._estop_button

    @property
    def nominal_battery_v(self) -> float:
        return self.config.nominal_battery_v

    @property
    def battery_v(self) -> float:
        if self._battery_override is not None:
            return self._battery_override
        if self._session.battest_v is not None:
            return self._session.battest_v
        return self.config.nominal_battery_v

    @property
    def session_limits(self) -> dict[str, float]:
        s = self._session
        return {"trans_vel_max_m_s": s.trans_vel_max, "rot_vel_max_rad_s": s.rot_vel_max,
                "trans_accel_m_s2": s.trans_accel, "trans_decel_m_s2": s.trans_decel,
                "rot_accel_rad_s2": s.rot_accel, "rot_decel_rad_s2": s.rot_decel}

    # ------------------------------------------------------------------ fault hooks
    def set_wheel_stall(self, side: str, stalled: bool) -> None:
        """Fault: hold a wheel (``"left"``/``"right"``) as if blocked."""
        if side not in self._stall:
            raise ValueError(f"wheel side: expected 'left' or 'right', found {side!r}")
        self._stall[side] = stalled
        self.plant.set_wheel_blocked(side, stalled)

    def set_estop_button(self, pressed: bool) -> None:
        """Fault: press (True) or release the e-stop button (FLAGS bit 5)."""
        if pressed and not self._estop_button:
            log.warning("estop_button", pressed=True, t_s=round(self._t, 4))
        self._estop_button = pressed
        if pressed:
            self._session.motors = False

    def set_battery_override(self, volts: float | None) -> None:
        """Fault: report this battery voltage (None = back to nominal/BATTEST)."""
        self._battery_override = volts

    def set_digital_inputs(self, bits: int) -> None:
        """The 8 digital input lines (bit i = input i; idle lines read 1, pulled up)."""
        if not 0 <= bits <= 0xFF:
            raise ValueError(f"digital inputs: expected 0..255, found {bits!r}")
        self._digin = bits

    def set_analog_input(self, channel: int, volts: float) -> None:
        """Voltage on an analog input (0-5 V, reported as a 10-bit count)."""
        if not 0 <= channel < IO_ANALOG_CHANNELS:
            raise ValueError(f"analog channel: expected 0..{IO_ANALOG_CHANNELS - 1}, found "
                             f"{channel!r}")
        self._analog[channel] = max(0, min(1023, round(volts / 5.0 * 1023)))

    @property
    def digital_outputs(self) -> int:
        """The 8 digital output lines as last set by DIGOUT."""
        return self._digout

    @property
    def bump_stalled(self) -> bool:
        """True while BUMPSTALL holds the motors (stall bits shown in the SIP)."""
        return self._bump_stalled

    def set_sip_blackout(self, on: bool) -> None:
        """Fault: stop (True) or resume emitting SIPs; the session stays open."""
        self._blackout = on

    # ------------------------------------------------------------------ sans-IO API
    def receive(self, data: bytes, now: float) -> None:
        """Bytes from the client that arrived at ``now``; replies are queued for :meth:`poll`."""
        self.advance(now)
        for pkt in self.decoder.feed(data, now):
            self._handle(pkt)

    def poll(self, now: float) -> bytes:
        """Advance to ``now`` and return every byte due (replies, SIPs, ENCODER packets)."""
        return b"".join(self.poll_packets(now))

    def poll_packets(self, now: float) -> list[bytes]:
        """As :meth:`poll`, one ``bytes`` per packet (the I/O layer writes each in one go)."""
        self.advance(now)
        out, self._out = self._out, []
        self.stats.tx_packets += len(out)
        return out

    def next_due(self) -> float:
        """The earliest time at which :meth:`poll` will have something (inf if nothing)."""
        if self._out:
            return self._t
        return self._next_sip

    def take_baud_request(self) -> int | None:
        """The host baud (bit/s) asked for by HOSTBAUD since the last call, once."""
        b, self._baud_request = self._baud_request, None
        return b

    def connection_lost(self) -> None:
        """The I/O layer lost its client (pty hangup, TCP close).

        A real robot cannot notice: the session stays open and keeps streaming (§4.4); only
        a partial packet is dropped.
        """
        self.decoder.reset()
        self._sync.reset()             # a half-done handshake belongs to the lost client
        if self._state is SessionState.SYNCED:
            self._state = SessionState.WAIT_SYNC
        log.info("client_gone", state=self._state.value, t_s=round(self._t, 4))

    def advance(self, now: float) -> None:
        """Step the plant and the firmware's control tasks up to ``now`` (fixed ticks)."""
        tick = self.config.tick_s
        eps = 1e-9
        while self._t + tick <= now + eps:
            self._control_tick()
            self.plant.advance(tick)
            self._t += tick
            # float drift: snap to the tick grid
            self._t = round(self._t / tick) * tick
            if self.on_tick is not None:
                self.on_tick(self._t, self)
            if self._t + eps >= self._next_sip:
                self._emit_sip()
                self._next_sip += self.config.sip_cycle_s
                if self._next_sip <= self._t + eps:  # never bunch up after a pause
                    self._next_sip = self._t + self.config.sip_cycle_s

    def quiescent(self) -> bool:
        """Nothing changes until a client speaks: no session open, nothing queued, the motors
        off, the plant at rest, and nobody watching ticks (``on_tick``)."""
        return (self._state is not SessionState.OPEN and not self._out and self.on_tick is None
                and self._applied == ("off",) and self.plant.at_rest())

    def skip_idle(self, now: float) -> None:
        """While :meth:`quiescent`, move the clock to the tick at or before ``now`` without
        stepping the plant (it would not move), so a real-time server can sleep until input
        and not pay for the idle ticks afterwards. A no-op otherwise."""
        tick = self.config.tick_s
        t = math.floor(now / tick + 1e-9) * tick
        if t > self._t and self.quiescent():
            self._t = t

    # ------------------------------------------------------------------ packet handling
    def _ignore(self, reason: str, pkt: Packet | None = None) -> None:
        self.stats.ignored[reason] = self.stats.ignored.get(reason, 0) + 1
        if pkt is not None:
            log.debug("ignored_packet", reason=reason, type=pkt.type, t_s=round(self._t, 4))

    def _handle(self, pkt: Packet) -> None:
        self.stats.rx_packets += 1
        if self._state is SessionState.WAIT_SYNC:
            self._handle_unsynced(pkt)
            return
        cmd = decode_command(pkt)
        n = cmd.cmd
        if self._state is SessionState.SYNCED:
            self._handle_synced(pkt, n)
            return
        # OPEN
        self._last_rx = self._t
        if self._watchdog and n != Command.PULSE:
            self._watchdog = False
            self._applied = None
            log.info("watchdog_resume", t_s=round(self._t, 4))
        self._command(cmd, pkt)

    def _handle_unsynced(self, pkt: Packet) -> None:
        kind = self._sync.receive(pkt.type, not pkt.payload, self._t)
        if kind is SyncReplyKind.ECHO0:
            self._reply_sync(0)
        elif kind is SyncReplyKind.ECHO1:
            self._reply_sync(1)
        elif kind is SyncReplyKind.IDENTITY:
            self._out.append(_wire.identity(self.config))
            self._state = SessionState.SYNCED
            log.info("synced", name=self.config.name, subclass=self.config.subclass,
                     t_s=round(self._t, 4))
        elif kind is SyncReplyKind.CLOSE:
            self._ignore("close_while_unsynced", pkt)
        else:
            self._ignore("unsynced", pkt)

    def _handle_synced(self, pkt: Packet, n: int) -> None:
        """Identity sent, not open yet (see the module docstring, "Handshake")."""
        if n == Command.SYNC0:       # the client restarts its handshake: always answered
            self._state = SessionState.WAIT_SYNC
            self._handle_unsynced(pkt)
        elif n == Command.OPEN and (pkt.payload or "ignores-bare-open" not in self.config.quirks):
            self._open()
        elif n == Command.OPEN:
            self._ignore("before_open", pkt)   # quirk ignores-bare-open
        elif n == Command.CLOSE and (pkt.payload or not self._sync.rules.strict):
            self._state = SessionState.WAIT_SYNC
            self._sync.reset()
        elif n == Command.CLOSE:
            self._ignore("synced_bare_2", pkt)   # SYNC2 retry or bare CLOSE: both harmless
        else:
            self._ignore("before_open", pkt)

    def _reply_sync(self, n: int) -> None:
        self._out.append(encode_packet(bytes((n,))))

    def _open(self) -> None:
        self._state = SessionState.OPEN
        self._session = self._fresh_session()
        self._watchdog = False
        self._applied = None
        self._apply_limits(force=True)
        self._last_rx = self._t
        if self.laser is not None:
            self.laser.reset()
        cyc = self.config.sip_cycle_s
        self._next_sip = (math.floor(self._t / cyc + 1e-9) + 1) * cyc
        self.stats.sessions += 1
        log.info("session_open", session=self.stats.sessions, t_s=round(self._t, 4))

    def _close(self) -> None:
        if self._host_baud != HOSTBAUD_RATES[0]:   # back to the FLASH default host baud
            self._host_baud = HOSTBAUD_RATES[0]
            self._baud_request = self._host_baud
        self._state = SessionState.WAIT_SYNC
        self._sync.reset()
        self._session = self._fresh_session()
        self._apply_limits(force=True)
        self._next_sip = math.inf
        self._watchdog = False
        self._applied = None
        if self.laser is not None:
            self.laser.reset()
        self._drive()
        log.info("session_closed", t_s=round(self._t, 4))

    def _fresh_session(self) -> _Session:
        c = self.config
        return _Session(c.trans_vel_max_m_s, c.rot_vel_max_rad_s, c.trans_accel_m_s2,
                        c.trans_decel_m_s2, c.rot_accel_rad_s2, c.rot_decel_rad_s2,
                        bump_stall=c.bump_stall)

    def _count(self, cmd: ClientCommand) -> None:
        self.stats.commands[cmd.name] = self.stats.commands.get(cmd.name, 0) + 1

    def _command(self, cmd: ClientCommand, pkt: Packet) -> None:  # noqa: C901 - one branch per command
        n, val = cmd.cmd, cmd.value
        s = self._session
        c = self.config
        iv = val if isinstance(val, int) else None
        self._count(cmd)
        if n in _ESTOP_NUMBERS and "ignores-estop" not in c.quirks:
            s.estop_cmd = True
            s.v_set = s.w_set = 0.0
            s.wheels_set = s.head_target = s.move_start = None
            log.warning("estop_command", number=n, t_s=round(self._t, 4))
            return
        if n in _MOTION and s.estop_cmd:
            self._ignore("estop_active", pkt)
            return
        if n in _MOTION:
            self._bump_stalled = False     # re-checked next tick (pushing on stalls again)
        if n == Command.PULSE:
            return
        if n == Command.OPEN:
            return  # already open (ARIA's "dislodge" OPEN): ignore
        if n == Command.CLOSE:
            self._close()
            return
        if n == Command.ENABLE:
            on = bool(iv)
            if on and self._estop_button:
                self._ignore("enable_while_estop", pkt)
                return
            if on and not s.motors:
                s.v_set = s.w_set = 0.0
                s.wheels_set = s.head_target = s.move_start = None
            s.motors = on
            return
        if n == Command.CONFIG:
            self._out.append(_wire.config_packet(self.config, self._session, self.conv))
            return
        if n == Command.VEL:
            s.v_set = max(-s.trans_vel_max, min(s.trans_vel_max, (iv or 0) / 1000.0))
            s.wheels_set = None
            s.move_start = None
            return
        if n in (Command.RVEL, Command.ROTATE):
            w = math.radians(iv or 0)
            s.w_set = max(-s.rot_vel_max, min(s.rot_vel_max, w))
            s.wheels_set = None
            s.head_target = None
            return
        if n == Command.VEL2:
            hi, lo = split_2bytes(iv or 0)
            div = self.conv.vel2_divisor
            left = max(-s.trans_vel_max, min(s.trans_vel_max, hi * div / 1000.0))
            right = max(-s.trans_vel_max, min(s.trans_vel_max, lo * div / 1000.0))
            s.wheels_set = (left, right)
            s.head_target = s.move_start = None
            return
        if n == Command.HEAD:
            s.head_target = _wrap(math.radians(iv or 0))
            s.wheels_set = None
            return
        if n == Command.DHEAD:
            base = s.head_target if s.head_target is not None else self.odometry()[2]
            s.head_target = _wrap(base + math.radians(iv or 0))
            s.wheels_set = None
            return
        if n == Command.MOVE:
            s.move_start = self.odometry()
            s.move_dist = (iv or 0) / 1000.0
            s.wheels_set = None
            return
        if n == Command.STOP:
            s.v_set = s.w_set = 0.0
            s.wheels_set = s.head_target = s.move_start = None
            return
        if n == Command.SETV:
            if "ignores-setv" in c.quirks:
                return
            s.trans_vel_max = min(abs(iv or 0) / 1000.0, c.trans_vel_top_m_s) or s.trans_vel_max
            self._apply_limits()
            return
        if n == Command.SETRV:
            s.rot_vel_max = min(math.radians(abs(iv or 0)), c.rot_vel_top_rad_s) or s.rot_vel_max
            self._apply_limits()
            return
        if n == Command.SETA:
            a = min(abs(iv or 0) / 1000.0, c.trans_accel_top_m_s2)
            if a > 0:
                if (iv or 0) >= 0:
                    s.trans_accel = a
                else:
                    s.trans_decel = a
                self._apply_limits()
            return
        if n == Command.SETRA:
            a = min(math.radians(abs(iv or 0)), c.rot_accel_top_rad_s2)
            if a > 0:
                if (iv or 0) >= 0:
                    s.rot_accel = a
                else:
                    s.rot_decel = a
                self._apply_limits()
            return
        if n == Command.SONAR:
            v = iv or 0
            arrays = (v >> 1) & SONAR_ALL or SONAR_ALL
            s.sonar_arrays = (s.sonar_arrays | arrays) if v & 1 else (s.sonar_arrays & ~arrays)
            return
        if n == Command.DIGOUT:
            mask, values = (b & 0xFF for b in split_2bytes(iv or 0))
            self._digout = (self._digout & ~mask | values & mask) & 0xFF
            return
        if n == Command.IOREQUEST:
            s.io_mode = max(0, iv or 0)
            return
        if n == Command.BUMPSTALL:
            if iv in (0, 1, 2, 3):
                s.bump_stall = iv
            else:
                self._ignore("bad_bumpstall", pkt)
            return
        if n == Command.SETO:
            x, y, th = self.plant.odometry()
            self._origin = (x, y, th)
            return
        if n == Command.ENCODER:
            s.encoder_mode = max(0, iv or 0)
            return
        if n == Command.BATTEST:
            s.battest_v = (iv / 10.0) if iv else None
            return
        if n == Command.BATTERYINFO:
            return  # MTX battery packets: not emulated; accepted silently (ARIA sends it)
        if n == Command.HOSTBAUD:
            rate = HOSTBAUD_RATES.get(iv if iv is not None else -1)
            if rate is None:
                self._ignore("bad_hostbaud", pkt)
            else:
                self._baud_request = self._host_baud = rate
                log.info("hostbaud", baud=rate, t_s=round(self._t, 4))
            return
        if self.laser is not None and self.laser.command(n, iv):
            return
        self._ignore("unknown_command", pkt)
        log.info("unknown_command", number=n, name=cmd.name, t_s=round(self._t, 4))

    # ------------------------------------------------------------------ control tasks
    def odometry(self) -> tuple[float, float, float]:
        """Reported odometry pose (m, m, rad) in the frame set by the last SETO."""
        x, y, th = self.plant.odometry()
        x0, y0, th0 = self._origin
        c, s = math.cos(th0), math.sin(th0)
        dx, dy = x - x0, y - y0
        return (c * dx + s * dy, -s * dx + c * dy, _wrap(th - th0))

    def _apply_limits(self, *, force: bool = False) -> None:
        s = self._session
        lim = (s.trans_vel_max, s.rot_vel_max, s.trans_accel, s.trans_decel, s.rot_accel,
               s.rot_decel)
        if force or lim != self._limits_applied:
            self.plant.set_limits(*lim)
            self._limits_applied = lim

    def _control_tick(self) -> None:
        s = self._session
        if self.is_open and not self._watchdog and self._t - self._last_rx > \
                self.config.watchdog_s:
            self._watchdog = True
            self.stats.watchdog_trips += 1
            log.warning("watchdog", silent_s=round(self._t - self._last_rx, 3),
                        t_s=round(self._t, 4))
        if s.bump_stall and self.is_open and self.world.walls:
            self._check_bump_stall(s)
        if s.estop_cmd and self.plant.at_rest():
            s.estop_cmd = False
        self._drive()

    def _check_bump_stall(self, s: _Session) -> None:
        bits = self.world.bumper_bits(*self.plant.true_pose())
        front = bool(bits & 0xFE00) and bool(s.bump_stall & 1)
        rear = bool(bits & 0x00FE) and bool(s.bump_stall & 2)
        if not (front or rear):
            self._bump_stalled = False
            return
        sense = self.plant.sense()
        v_meas = 0.5 * (sense.left_m_s + sense.right_m_s)
        if s.wheels_set is not None:
            v_cmd = 0.5 * (s.wheels_set[0] + s.wheels_set[1])
        elif s.move_start is not None:
            v_cmd = s.move_dist
        else:
            v_cmd = s.v_set
        rest = _wire.PlantPort.REST_M_S
        if (front and (v_cmd > 0 or v_meas > rest)) or (rear and (v_cmd < 0 or v_meas < -rest)):
            if not self._bump_stalled:
                log.info("bump_stall", front=front, rear=rear, t_s=round(self._t, 4))
            self._bump_stalled = True
            s.estop_cmd = not self.plant.at_rest()
            s.v_set = s.w_set = 0.0
            s.wheels_set = s.head_target = s.move_start = None

    def _drive(self) -> None:
        s = self._session
        self._apply_limits()
        if self._estop_button:
            cmd: tuple[Any, ...] = ("off",) if self.plant.at_rest() else ("estop",)
        elif s.estop_cmd:
            cmd = ("estop",)
        elif not self.is_open or not (s.motors or "moves-without-enable" in self.config.quirks):
            cmd = ("off",)
        elif self._watchdog and "watchdog-warns-only" not in self.config.quirks:
            cmd = ("vel", 0.0, 0.0)
        elif s.wheels_set is not None:
            cmd = ("wheels", *s.wheels_set)
        else:
            cmd = ("vel", *self._position_tasks(s.v_set, s.w_set))
        if cmd == self._applied:
            return
        prev = self._applied
        self._applied = cmd
        if cmd[0] == "off":
            self.plant.set_motors_enabled(False)
            return
        if prev is None or prev[0] == "off":
            self.plant.set_motors_enabled(True)
        if cmd[0] == "estop":
            self.plant.emergency_stop()
        elif cmd[0] == "wheels":
            self.plant.set_wheel_velocities(cmd[1], cmd[2])
        else:
            self.plant.set_velocity(cmd[1], cmd[2])

    def _position_tasks(self, v: float, w: float) -> tuple[float, float]:
        """MOVE and HEAD as velocity profiles on the reported odometry (decel-limited)."""
        s = self._session
        if s.move_start is None and s.head_target is None:
            return v, w
        x, y, th = self.odometry()
        if s.move_start is not None:
            x0, y0, th0 = s.move_start
            rem = s.move_dist - ((x - x0) * math.cos(th0) + (y - y0) * math.sin(th0))
            if abs(rem) <= self.config.move_tolerance_m:
                v = 0.0
            else:
                v = math.copysign(min(s.trans_vel_max, math.sqrt(2 * s.trans_decel * abs(rem))),
                                  rem)
        if s.head_target is not None:
            err = _wrap(s.head_target - th)
            if abs(err) <= self.config.heading_tolerance_rad:
                w = 0.0
            else:
                w = math.copysign(min(s.rot_vel_max, math.sqrt(2 * s.rot_decel * abs(err))), err)
        return v, w

    # ------------------------------------------------------------------ SIP
    def _emit_sip(self) -> None:
        if self._blackout or not self.is_open:
            return
        s = self._session
        sense = self.plant.sense()
        x, y, th = self.odometry()
        sonar: list[tuple[int, float]] = []
        if s.sonar_arrays and self.config.sonar_per_sip:
            tx, ty, tth = self.plant.true_pose()
            arrays, bank = s.sonar_arrays, _SONAR_BANK
            readings = [r for r in self.world.ranges_m(tx, ty, tth)
                        if arrays >> (bank[r[0]] if 0 <= r[0] < 256 else min(3, r[0] // 8))
                        & 1]
            n = len(readings)
            k = min(self.config.sonar_per_sip, n)
            start = self._sonar_cursor % max(1, n)
            # readings[(start + i) % n] for i < k, as slices (k <= n)
            sonar = (readings[start:start + k] if start + k <= n
                     else readings[start:] + readings[:start + k - n])
            self._sonar_cursor = start + k
        flags = 0
        if self.motors_enabled:
            flags |= 0x01
        flags |= (s.sonar_arrays & SONAR_ALL) << 1
        if self._estop_button:
            flags |= 0x20
        stall_l = sense.stall_left or self._stall["left"] or self._bump_stalled
        stall_r = sense.stall_right or self._stall["right"] or self._bump_stalled
        bumpers = self.world.bumper_bits(*self.plant.true_pose()) if self.world.walls else 0
        pkt = _wire.sip(self.config, self.conv, x=x, y=y, th=th, left=sense.left_m_s,
                        right=sense.right_m_s, w=sense.w_rad_s, battery_v=self.battery_v,
                        stall_left=stall_l, stall_right=stall_r, bumpers=bumpers, flags=flags,
                        sonar=sonar, digin=self._digin, digout=self._digout)
        self._out.append(pkt)
        self.stats.sips += 1
        if s.io_mode:
            self._out.append(_wire.io_packet(bytes((self._digin,)), bytes((self._digout,)),
                                             tuple(self._analog)))
            if s.io_mode == 1:
                s.io_mode = 0
        if s.encoder_mode:
            self._out.append(_wire.encoder(sense.enc_left, sense.enc_right))
            if s.encoder_mode == 1:
                s.encoder_mode = 0
        if self.laser is not None and self.laser.active:
            self._out += self.laser.packets(self.world, self.plant.true_pose(), (x, y, th),
                                            self._t)


#: sonar number -> its bank (n // 8, capped at 3) for the SONAR enable bits
_SONAR_BANK = tuple(min(3, n // 8) for n in range(256))


class _LenientDecoder:
    """Framing without the checksum test (quirk ``accepts-bad-checksum``): ``FA FB``, count,
    body; a partial packet older than 100 ms is dropped, as ``arcos.codec.Decoder`` does."""

    def __init__(self) -> None:
        self._buf = bytearray()
        self._last: float | None = None
        self.rejected: dict[str, int] = {"bad_header": 0, "bad_checksum": 0, "bad_length": 0,
                                         "truncated": 0}

    def reset(self) -> None:
        self._buf.clear()

    def feed(self, data: bytes, now: float | None = None) -> list[Packet]:
        if now is not None and self._last is not None and self._buf and now - self._last > 0.1:
            self._buf.clear()
            self.rejected["truncated"] += 1
        self._last = now
        self._buf += data
        out: list[Packet] = []
        while True:
            j = self._buf.find(b"\xfa\xfb")
            if j < 0 or j + 3 > len(self._buf):
                break
            n = self._buf[j + 2]
            if n < 3:
                del self._buf[:j + 2]
                continue
            if j + 3 + n > len(self._buf):
                break
            raw = bytes(self._buf[j:j + 3 + n])
            del self._buf[:j + 3 + n]
            out.append(Packet(raw[3], raw[4:-2], raw))
        return out
