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
* **Unsynced packets.** Before the handshake completes every packet numbered 0 or 1 is a
  SYNC0/SYNC1 (echoed; the robot adopts the client's number, as MobileSim does), a *bare*
  packet 2 is SYNC2 (identity reply); ``CLOSE(1)`` (packet 2 *with* an argument, which ARIA
  sends to a robot it thinks still open, §4.2 step 2) is ignored, and other numbers are
  ignored and counted.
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
* **HOSTBAUD** is a request to the I/O layer (:meth:`Firmware.take_baud_request`), taken
  after the reply bytes already due were written (§4.2 step 6: ARIA switches 10 ms later).
  CLOSE requests the default 9600 again (a new client starts at 9600, §4.5).

Exceptions: :class:`FirmwareError` (a ``ValueError``) for an unusable configuration only;
wire input never raises.
"""

from __future__ import annotations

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
from powerbot.arcos.params import load_robot_params
from powerbot.sim.errors import SimError

from . import _wire
from .laser import SimLaser
from .world import Bumpers, World, sonar_units

__all__ = ["HOSTBAUD_RATES", "Firmware", "FirmwareConfig", "FirmwareError", "SessionState"]

log = structlog.get_logger(__name__)

#: HOSTBAUD code -> bits per second (spec §4.5)
HOSTBAUD_RATES = {0: 9600, 1: 19200, 2: 38400, 3: 57600, 4: 115200}

_MOTION = frozenset({Command.VEL, Command.RVEL, Command.VEL2, Command.HEAD, Command.DHEAD,
                     Command.MOVE, Command.ROTATE})
_ESTOP_NUMBERS = frozenset({55, 57})


class FirmwareError(SimError, ValueError):
    """An unusable firmware configuration (names the field, expected and found)."""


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

    def __post_init__(self) -> None:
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
    sonar: bool = True
    encoder_mode: int = 0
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


def _load_params(subclass: str) -> Any:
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

    def __init__(self, plant: Any, config: FirmwareConfig | None = None, *,
                 params: Any | None = None, world: World | None = None,
                 on_tick: Callable[[float, Firmware], None] | None = None,
                 start: float = 0.0, laser: SimLaser | None = None) -> None:
        self.config = cfg = config or FirmwareConfig()
        if params is None:
            params = _load_params(cfg.subclass)
        self.params = params
        self.conv = _wire.Conversions.from_params(params)
        self.plant = _wire.PlantPort(plant)
        self.world = world if world is not None else World(sonar=sonar_units(params, cfg.subclass),
                                                           bumpers=Bumpers.from_params(params))
        self.on_tick = on_tick
        self.laser = laser
        self.stats = FirmwareStats()
        self.decoder = Decoder()
        self._t = float(start)
        self._state = SessionState.WAIT_SYNC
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
        self.plant.set_obstacles(world.body_overlaps_wall if world.walls and world.solid
                                 else None)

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
            if n == Command.SYNC0:
                self._reply_sync(0)
                self._state = SessionState.WAIT_SYNC
            elif n == Command.OPEN:
                self._open()
            elif n == Command.CLOSE:
                self._state = SessionState.WAIT_SYNC
            else:
                self._ignore("before_open", pkt)
            return
        # OPEN
        self._last_rx = self._t
        if self._watchdog and n != Command.PULSE:
            self._watchdog = False
            self._applied = None
            log.info("watchdog_resume", t_s=round(self._t, 4))
        self._command(cmd, pkt)

    def _handle_unsynced(self, pkt: Packet) -> None:
        n = pkt.type
        if n in (0, 1):
            self._reply_sync(n)
        elif n == 2 and not pkt.payload:
            self._out.append(_wire.identity(self.config))
            self._state = SessionState.SYNCED
            log.info("synced", name=self.config.name, subclass=self.config.subclass,
                     t_s=round(self._t, 4))
        else:
            self._ignore("unsynced", pkt)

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
                        c.trans_decel_m_s2, c.rot_accel_rad_s2, c.rot_decel_rad_s2)

    def _count(self, cmd: ClientCommand) -> None:
        self.stats.commands[cmd.name] = self.stats.commands.get(cmd.name, 0) + 1

    def _command(self, cmd: ClientCommand, pkt: Packet) -> None:
        n, val = cmd.cmd, cmd.value
        s = self._session
        c = self.config
        iv = val if isinstance(val, int) else None
        self._count(cmd)
        if n in _ESTOP_NUMBERS:
            s.estop_cmd = True
            s.v_set = s.w_set = 0.0
            s.wheels_set = s.head_target = s.move_start = None
            log.warning("estop_command", number=n, t_s=round(self._t, 4))
            return
        if n in _MOTION and s.estop_cmd:
            self._ignore("estop_active", pkt)
            return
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
            s.sonar = bool(iv)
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
        if s.estop_cmd and self.plant.at_rest():
            s.estop_cmd = False
        self._drive()

    def _drive(self) -> None:
        s = self._session
        self._apply_limits()
        if self._estop_button:
            cmd: tuple[Any, ...] = ("off",) if self.plant.at_rest() else ("estop",)
        elif s.estop_cmd:
            cmd = ("estop",)
        elif not self.is_open or not s.motors:
            cmd = ("off",)
        elif self._watchdog:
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
        if s.sonar and self.config.sonar_per_sip:
            tx, ty, tth = self.plant.true_pose()
            readings = self.world.ranges_m(tx, ty, tth)
            k = min(self.config.sonar_per_sip, len(readings))
            start = self._sonar_cursor % max(1, len(readings))
            sonar = [readings[(start + i) % len(readings)] for i in range(k)]
            self._sonar_cursor = start + k
        flags = 0
        if self.motors_enabled:
            flags |= 0x01
        if s.sonar:
            flags |= 0x1E
        if self._estop_button:
            flags |= 0x20
        stall_l = sense.stall_left or self._stall["left"]
        stall_r = sense.stall_right or self._stall["right"]
        bumpers = self.world.bumper_bits(*self.plant.true_pose()) if self.world.walls else 0
        pkt = _wire.sip(self.config, self.conv, x=x, y=y, th=th, left=sense.left_m_s,
                        right=sense.right_m_s, w=sense.w_rad_s, battery_v=self.battery_v,
                        stall_left=stall_l, stall_right=stall_r, bumpers=bumpers, flags=flags,
                        sonar=sonar)
        self._out.append(pkt)
        self.stats.sips += 1
        if s.encoder_mode:
            self._out.append(_wire.encoder(sense.enc_left, sense.enc_right))
            if s.encoder_mode == 1:
                s.encoder_mode = 0
        if self.laser is not None and self.laser.active:
            self._out += self.laser.packets(self.world, self.plant.true_pose(), (x, y, th),
                                            self._t)
