"""The control daemon: one supervised run of the control loop over a (re)connecting link.

Owns the run's life cycle (issue 6): connect and enable the motors, anchor the reference to
the robot's odometry, run :class:`control.loop.ControlLoop` until the reference ends, the
duration passes or a stop is requested, then stop the robot, disable the motors and close the
link, and write the summary. On a lost link (``LinkLost``: no SIP for ``link.link_timeout_s``,
a pty hangup, a TCP reset) it stops commanding, logs the loss, reconnects with bounded
exponential backoff, and resumes only on a *new* client after a fresh handshake and motor
enable, with the controller reset from fresh state, so no stale command is ever in flight.
After ``reconnect.max_failures`` consecutive failed attempts it gives up (exit code 4).

Everything that touches the outside world is injected: the clock, a ``connect`` callable
returning a connected client, the controller and velocity-source factories, the field log.
``control.run`` builds them from the config (a URL, a child ``powerbot sim`` on a pty, or
the in-process lockstep simulator).

Time: ``t`` in records is loop-clock seconds since the daemon started; the reference's own
time pauses while the link is down (the robot was stopped, the reference waits for it), and
ticks carry it as ``t_ref``.

Imports: ``arcos`` (constants, errors), ``control`` siblings, stdlib, structlog.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, Literal, overload

import structlog

from powerbot.app.config import Config
from powerbot.app.errors import AppError
from powerbot.app.fieldlog import FieldLog, TrackStats
from powerbot.arcos.angles import wrap_angle
from powerbot.arcos.client import LINE_LOAD_WARN
from powerbot.arcos.constants import Command, PacketType, command_names
from powerbot.arcos.errors import ConnectError, LinkLost, TransportError
from powerbot.arcos.units import RobotState
from powerbot.control.latency import DelayIdentifier, LatencyCompensator
from powerbot.control.loop import ControlLoop, LoopError
from powerbot.control.records import TickRecord
from powerbot.control.safety import Limits, limits_for
from powerbot.control.supervisor import SafetySupervisor, Trip, state_bits
from powerbot.control.velocity import SipTimestamps

log = structlog.get_logger(__name__)

EXIT_OK = 0
EXIT_CONFIG = 2
EXIT_CONNECT = 3
EXIT_LINK_FAILED = 4
EXIT_ERROR = 5
#: the safety supervisor stopped the run (bumper, stall, e-stop, motors off, battery,
#: divergence; control.supervisor)
EXIT_SAFETY = 6
#: the field log could not be written (e.g. disk full): the robot was stopped and closed
EXIT_LOG = 7
EXIT_INTERRUPTED = 130

#: errors that mean "the link is not usable", handled by reconnecting
LINK_ERRORS: tuple[type[BaseException], ...] = (LinkLost, ConnectError, TransportError, OSError,
                                                LoopError)


#: the robot counts as standing still below these measured speeds (SIP resolution ~1 mm/s)
_REST_V_M_S = 0.005
_REST_W_RAD_S = 0.01


#: SYNC2 subclasses the shared dynamic model (sim.model: seed 000's PowerBot) describes
MODELLED_SUBCLASSES = ("powerbot", "powerbot-sh")


class DaemonError(AppError, RuntimeError):
    """The daemon could not run (e.g. the first connection failed)."""


def _at_rest(st: RobotState) -> bool:
    return abs(st.v_m_s) < _REST_V_M_S and abs(st.w_rad_s) < _REST_W_RAD_S


class _SafetyStop(AppError):
    """A held run met a condition that always stops (e-stop, motors off)."""

    def __init__(self, trip: Trip) -> None:
        super().__init__(trip.message)
        self.trip = trip


def _low_battery_v(client: Any) -> float | None:
    """The CONFIG packet's LowBattery level in volts, if the robot reports one."""
    dv = getattr(getattr(client, "config", None), "low_battery_dv", None)
    return dv / 10.0 if isinstance(dv, (int, float)) and dv > 0 else None


# -------------------------------------------------------------------- names for packets

_PACKET_NAMES = {int(p): p.name for p in PacketType}
_COMMAND_NAMES = {int(c): "/".join(command_names(int(c))) for c in Command}


def packet_type_name(ptype: int) -> str:
    """``PacketType`` name of a server packet type byte, else ``0x..``."""
    return _PACKET_NAMES.get(ptype, f"0x{ptype:02x}")


def command_name(raw: bytes) -> str:
    """``Command`` name(s) of one write of client packets (``FA FB count cmd ...``).

    A number with several names gives all of them (``SYNC1/OPEN``); a write holding several
    packets names each, joined by ``+`` (``VEL+RVEL``); ``0x..`` for an unknown number.
    """
    names = []
    i = 0
    while i + 3 < len(raw) and raw[i] == 0xFA and raw[i + 1] == 0xFB:
        names.append(_COMMAND_NAMES.get(raw[i + 3], f"0x{raw[i + 3]:02x}"))
        i += 3 + raw[i + 2]
    return "+".join(names) if names else "short"


# -------------------------------------------------------------------- reference framing

@dataclass(frozen=True, slots=True)
class Frame:
    """Planar rigid transform from the reference's world frame into odometry:
    ``odom = R(dth) · world + (dx, dy)``."""

    dx: float = 0.0
    dy: float = 0.0
    dth: float = 0.0

    @classmethod
    def anchoring(cls, world_pose: tuple[float, float, float],
                  odom_pose: tuple[float, float, float]) -> Frame:
        """The transform that maps ``world_pose`` onto ``odom_pose``."""
        dth = odom_pose[2] - world_pose[2]
        c, s = math.cos(dth), math.sin(dth)
        wx, wy = world_pose[0], world_pose[1]
        return cls(odom_pose[0] - (c * wx - s * wy), odom_pose[1] - (s * wx + c * wy), dth)

    def point(self, x: float, y: float) -> tuple[float, float]:
        c, s = math.cos(self.dth), math.sin(self.dth)
        return c * x - s * y + self.dx, s * x + c * y + self.dy

    def vector(self, x: float, y: float) -> tuple[float, float]:
        c, s = math.cos(self.dth), math.sin(self.dth)
        return c * x - s * y, s * x + c * y

    def to_dict(self) -> dict[str, float]:
        return {"dx": self.dx, "dy": self.dy, "dth": self.dth}


class FramedReference:
    """A reference moved into the odometry frame and started at ``t_offset`` of its own time.

    ``sample(t)`` returns the wrapped reference at ``t + t_offset`` with positions, velocities,
    accelerations and heading transformed by ``frame``; ``duration_s`` is what remains.
    """

    def __init__(self, reference: Any, frame: Frame, t_offset: float = 0.0) -> None:
        self.reference = reference
        self.frame = frame
        self.t_offset = float(t_offset)
        d = getattr(reference, "duration_s", None)
        self.duration_s = None if d is None else max(0.0, float(d) - self.t_offset)
        self.name = getattr(reference, "name", type(reference).__name__)

    def sample(self, t: float) -> Any:
        s = self.reference.sample(t + self.t_offset)
        f = self.frame
        if f.dx == 0.0 and f.dy == 0.0 and f.dth == 0.0:
            return s
        x, y = f.point(s.x_m, s.y_m)
        vx, vy = f.vector(s.vx_m_s, s.vy_m_s)
        ax, ay = f.vector(s.ax_m_s2, s.ay_m_s2)
        th = wrap_angle(s.th_rad + f.dth)
        return type(s)(t=s.t, x_m=x, y_m=y, vx_m_s=vx, vy_m_s=vy, ax_m_s2=ax, ay_m_s2=ay,
                       th_rad=th, v_m_s=s.v_m_s, w_rad_s=s.w_rad_s,
                       **({"finished": s.finished} if hasattr(s, "finished") else {}))


def initial_axle_pose(reference: Any, com_offset_m: float | None = None
                      ) -> tuple[float, float, float] | None:
    """The reference's initial axle pose (world frame), or None when it carries none."""
    ip = getattr(reference, "initial_pose", None)
    if ip is None:
        return None
    if com_offset_m is None:
        return tuple(ip.axle())
    return tuple(ip.axle(com_offset_m))


# -------------------------------------------------------------------- stale-state guard

class StaleGuard:
    """Wraps a controller: while the newest SIP is older than ``stale_s``, command (0, 0)
    (the safety gate ramps it down at the decel limit) instead of steering on a frozen pose;
    when SIPs return, reset the controller from the fresh state before using it again.

    Everything else (``controlled_point``, ``lookahead_m``, ``params`` ...) is the wrapped
    controller's.
    """

    def __init__(self, inner: Any, client: Any, clock: Any, stale_s: float,
                 on_change: Callable[[bool, float], None] | None = None) -> None:
        self._inner = inner
        self._client = client
        self._clock = clock
        self._stale_s = stale_s
        self._on_change = on_change
        self.holding = False
        self.holds = 0

    def __getattr__(self, name: str) -> Any:
        return getattr(self._inner, name)

    def reset(self, t_s: float, pose: Any, wheel_rates: Any) -> None:
        self.holding = False
        self._inner.reset(t_s, pose, wheel_rates)

    def update(self, t_s: float, dt_s: float, pose: Any, wheel_rates: Any, ref: Any
               ) -> tuple[float, float]:
        st = self._client.state
        age = self._clock.now() - st.t_s if st is not None else math.inf
        if age > self._stale_s:
            if not self.holding:
                self.holding = True
                self.holds += 1
                if self._on_change is not None:
                    self._on_change(True, age)
            return (0.0, 0.0)
        if self.holding:
            self.holding = False
            if self._on_change is not None:
                self._on_change(False, age)
            self._inner.reset(t_s, pose, wheel_rates)
        rates: tuple[float, float] = self._inner.update(t_s, dt_s, pose, wheel_rates, ref)
        return rates


# -------------------------------------------------------------------- the daemon

@dataclass(slots=True)
class Outcome:
    """How a run ended: exit code, exit kind (as in the summary) and a one-line message."""

    code: int
    exit: str
    message: str
    summary: dict[str, Any] = field(default_factory=dict)


#: ``Daemon._run_loop``'s "the link was lost" answer (an Outcome no run ends with)
_LINK_LOST = Outcome(EXIT_LINK_FAILED, "link_lost", "link lost")


@dataclass(slots=True)
class PacketHooks:
    """Callbacks a connector gives the client so every packet lands in the field log."""

    on_rx: Callable[[Any, float], None]
    on_tx: Callable[[bytes, float], None]


def _geometry(controller: Any) -> tuple[float, float]:
    """(wheel radius, half track) the controller maps (v, w) with: its model's
    (``LinearizingController.params``) or its own (``KanayamaController``)."""
    from powerbot.control.kanayama import KanayamaController
    from powerbot.control.linearizing import LinearizingController

    if isinstance(controller, LinearizingController):
        return controller.params.wheel_radius_m, controller.params.half_track_m
    if isinstance(controller, KanayamaController):
        return controller.wheel_radius_m, controller.half_track_m
    return 0.135, 0.313     # the PowerBot's (model.md §1.4)


def _stats_dict(obj: Any) -> dict[str, Any]:
    if obj is None:
        return {}
    if isinstance(obj, dict):
        return obj
    to_dict = getattr(obj, "to_dict", None)
    if callable(to_dict):
        return dict(to_dict())
    slots = getattr(obj, "__slots__", None) or getattr(obj, "__dataclass_fields__", None)
    if slots:
        return {k: getattr(obj, k) for k in slots if hasattr(obj, k)}
    return dict(getattr(obj, "__dict__", {}))


def _rejections(client: Any) -> dict[str, int]:
    st = _stats_dict(getattr(client, "stats", None))
    for key in ("rx_rejected", "rejected", "decoder_rejected"):
        v = st.get(key)
        if isinstance(v, dict):
            return {str(k): int(n) for k, n in v.items()}
    dec = getattr(client, "decoder", None) or getattr(client, "_decoder", None)
    rej = getattr(dec, "rejected", None)
    return {str(k): int(n) for k, n in rej.items()} if isinstance(rej, dict) else {}


def _client_clamps(client: Any) -> int:
    st = _stats_dict(getattr(client, "stats", None))
    v = st.get("clamps")
    if isinstance(v, dict):
        return int(sum(v.values()))
    return int(v) if isinstance(v, (int, float)) else 0


def _as_dict(obj: Any) -> dict[str, Any] | None:
    if obj is None:
        return None
    import dataclasses

    if dataclasses.is_dataclass(obj):
        return {f.name: getattr(obj, f.name) for f in dataclasses.fields(obj)}
    return _stats_dict(obj)


class Daemon:
    """One ``powerbot run``.

    Args:
        config: the validated configuration.
        clock: the loop clock (``now``, ``sleep_until``, ``sleep``).
        connect: ``connect(hooks) -> client``: open, handshake and return a client whose
            ``on_rx``/``on_tx`` call ``hooks``; raise a ``LINK_ERRORS`` member on failure.
            The daemon enables the motors itself.
        reference: the reference (world frame; ``initial_pose`` anchors it to odometry).
        make_controller: ``make_controller(client) -> controller`` (called per connection).
        make_velocity_source: ``make_velocity_source(client) -> source`` (per connection).
        fieldlog: where records go (``None``: nowhere).
        should_stop: polled by the loop; true after the first SIGINT/SIGTERM.
        progress: called with a one-line status now and then (``None``: silent).
        session_extra: extra fields for the ``session`` record (URL, truth log ...).
        version: package version for the ``session`` record.
        com_offset_m: d, for the reference's initial pose of the mass centre.
        loop_options: extra keyword arguments for ``ControlLoop``.
        resume_requested: true once per operator resume (SIGUSR1), for ``safety.policy:
            hold``; reading it consumes the request.
    """

    def __init__(self, config: Config, *, clock: Any, connect: Callable[[PacketHooks], Any],
                 reference: Any, make_controller: Callable[[Any], Any],
                 make_velocity_source: Callable[[Any], Any], fieldlog: FieldLog | None = None,
                 should_stop: Callable[[], bool] = lambda: False,
                 progress: Callable[[str], None] | None = None,
                 session_extra: dict[str, Any] | None = None, version: str = "0",
                 com_offset_m: float | None = None,
                 loop_options: dict[str, Any] | None = None,
                 resume_requested: Callable[[], bool] = lambda: False) -> None:
        self.cfg = config
        self.resume_requested = resume_requested
        self._held: Trip | None = None
        self._lost_at = 0.0
        self.clock = clock
        self._connect = connect
        self.reference = reference
        self.make_controller = make_controller
        self.make_velocity_source = make_velocity_source
        self.fieldlog = fieldlog
        self._stop_requested = should_stop
        self.progress = progress
        self.session_extra = dict(session_extra or {})
        self.version = version
        self.com_offset_m = com_offset_m
        self.loop_options = dict(loop_options or {})
        self.client: Any = None
        self.stats = TrackStats(config.run.settle_s)
        self.reconnects = 0
        self.overruns = 0
        self.clamps = 0
        self.time_without_link_s = 0.0
        self.rx_rejected: dict[str, int] = {}
        self._rej_seen: dict[str, int] = {}
        self._t_start = 0.0
        self._t_ref = 0.0          # reference time reached (s)
        self._sess_offset: float | None = None
        self._ref_offset = 0.0
        self._last_tick: int | None = None
        self._last_clamps: tuple[str, ...] = ()
        self._last_pose: tuple[float, float, float] | None = None
        self._last_e: float | None = None
        self._progress_next = 0.0
        self._link_up = False
        self._frame: Frame | None = None
        self._wall0 = time.time()
        self._cpu0 = time.process_time()
        lat = config.controller.latency
        #: the identified delay outlives a reconnection (the robot is the same)
        self._identifier = DelayIdentifier(max_delay_s=lat.max_delay_s)
        self._compensator: LatencyCompensator | None = None
        self.gain_check: Any = None      # control.gains.GainCheck of the last connection
        self.gains_used: Any = None

    def should_stop(self) -> bool:
        """A stop was requested (signal), or the field log can no longer be written."""
        return self._stop_requested() or self._log_failed()

    def _log_failed(self) -> bool:
        return self.fieldlog is not None and self.fieldlog.error is not None

    # ---------------------------------------------------------------- packet hooks
    def _t(self, t: float | None = None) -> float:
        return round((self.clock.now() if t is None else t) - self._t_start, 6)

    def _on_rx(self, pkt: Any, t: float) -> None:
        if self.fieldlog is not None and self.fieldlog.packets:  # names and hex only if wanted
            self.fieldlog.rx(self._t(t), pkt.raw, packet_type_name(pkt.type))

    def _on_tx(self, data: bytes, t: float) -> None:
        if self.fieldlog is not None and self.fieldlog.packets:
            self.fieldlog.tx(self._t(t), bytes(data), command_name(bytes(data)))

    def _warn(self, kind: str, message: str, **kw: Any) -> None:
        if self.fieldlog is not None:
            self.fieldlog.warning(kind, message, t=self._t(), **kw)
        else:
            log.warning(message, kind=kind, **kw)

    def _fault(self, kind: str, message: str, **kw: Any) -> None:
        if self.fieldlog is not None:
            self.fieldlog.fault(kind, message, t=self._t(), **kw)
        else:
            log.error(message, kind=kind, **kw)

    def _check_reference_speed(self, ref: Any, limits: Any) -> None:
        """Warn (once) when the reference is faster than the speed limit allows to catch up:
        the robot would trail it for the whole run, every command clamped."""
        if getattr(self, "_speed_warned", False) or limits is None:
            return
        horizon = min(float(getattr(ref, "duration_s", 60.0) or 60.0), 600.0)
        peak = max((abs(ref.sample(0.1 * k).v_m_s) for k in range(int(horizon * 10) + 1)),
                   default=0.0)
        if peak >= 0.95 * limits.v_max_m_s:
            self._speed_warned = True
            self._warn("reference_too_fast",
                       f"reference speed {peak:.2f} m/s is at or above the speed limit "
                       f"{limits.v_max_m_s:.2f} m/s: the robot cannot catch up and will trail it "
                       f"(raise limits.v_max_m_s / --v-max, within the robot's absolute limit)",
                       peak_m_s=round(peak, 4), v_max_m_s=limits.v_max_m_s)

    def _check_gains(self, controller: object, ref: FramedReference, loop: ControlLoop
                     ) -> None:
        """``controller.gains``: check the controller's closed-loop bandwidth against the
        loop's acceleration limits and the SIP rate (control.gains); warn with the numbers
        when it is too fast and, with ``auto``, scale every pole down by one factor."""
        from powerbot.control.gains import check_gains, scale_gains
        from powerbot.control.kanayama import KanayamaController
        from powerbot.control.linearizing import LinearizingController

        if not isinstance(controller, (KanayamaController, LinearizingController)):
            return
        horizon = min(float(ref.duration_s or 60.0), 600.0)
        v_ref = max((abs(ref.sample(0.1 * k).v_m_s) for k in range(int(horizon * 10) + 1)),
                    default=0.0)
        lat = self.cfg.controller.latency
        delay = lat.delay_s if lat.compensation == "fixed" else 0.0
        ell = controller.ell if isinstance(controller, LinearizingController) else 0.43
        check = check_gains(controller.gains, loop.limits, period_s=loop.period_s,
                            v_ref_m_s=v_ref, delay_s=delay, lookahead_m=ell)
        mode = self.cfg.controller.gains
        self.gain_check = check
        self.gains_used = controller.gains
        if check.ok:
            return
        if mode == "auto":
            controller.gains = scale_gains(controller.gains, check.scale)
            self.gains_used = controller.gains
            self._warn("gains_scaled", check.message() + f"; --gains auto: scaled to "
                       f"{controller.gains}", check=check.to_dict())
        else:
            self._warn("gains_too_fast", check.message() + f"; --gains {mode}: kept (pass "
                       "--gains auto to scale)", check=check.to_dict())

    def _check_robot_model(self, client: Any) -> None:
        """Warn when the robot is not one the controllers' model describes: the dynamic model
        (``sim.model``) and the estimators' wheel geometry are the PowerBot's for every robot."""
        sub = str(getattr(getattr(client, "identity", None), "subclass", "") or "").lower()
        if sub and sub not in MODELLED_SUBCLASSES:
            self._warn("model_mismatch",
                       f"robot subclass {sub!r} is not a PowerBot: the controller's dynamic "
                       "model and the estimators' wheel geometry are the PowerBot's "
                       "(sim.model), so expect larger tracking and estimate errors",
                       subclass=sub, modelled=list(MODELLED_SUBCLASSES))

    def _check_line_load(self) -> None:
        """Warn (per session) when the SIP stream does not fit the serial line (a failed
        HOSTBAUD switch, a slow ``link.baud``): SIPs then queue up and arrive late."""
        load = getattr(self.client, "line_load", None)
        if isinstance(load, float) and load > LINE_LOAD_WARN:
            baud = getattr(self.client, "baud", None)
            self._warn("line_saturated",
                       f"the SIP stream takes {load:.0%} of the {baud}-baud line: SIPs will "
                       "arrive late and the control acts on stale state (use a faster baud, "
                       "fewer sonar or a longer SIP cycle)", load=round(load, 3), baud=baud)

    def _say(self, text: str) -> None:
        if self.progress is not None:
            self.progress(text)

    # ---------------------------------------------------------------- connecting
    def _open(self) -> Any:
        """Connect (handshake), enable the motors, wait for the first state."""
        client = self._connect(PacketHooks(self._on_rx, self._on_tx))
        try:
            client.enable_motors(True)
            deadline = self.clock.now() + self.cfg.link.link_timeout_s
            while client.state is None:
                if self.should_stop():
                    break
                if self.clock.now() >= deadline:
                    raise LinkLost(f"no SIP within {self.cfg.link.link_timeout_s} s after "
                                   "motor enable", expected="a SIP", found="nothing")
                client.poll(min(0.05, max(0.0, deadline - self.clock.now())))
        except BaseException:
            self._close_client(client)
            raise
        return client

    def _close_client(self, client: Any, *, settle: bool = False) -> None:
        """Close a client (stop, ENABLE 0, CLOSE). With ``settle``, first stop the robot and
        wait (up to ``run.stop_timeout_s``) until its SIPs show it standing still: motors
        disabled while moving would let it coast instead of braking."""
        if client is None:
            return
        self._account_rejections(client)
        if settle:
            try:
                self._bring_to_rest(client)
            except Exception as exc:  # noqa: BLE001 - the link may be gone; close anyway
                log.info("stop_wait_failed", error=repr(exc))
        try:
            client.close()
        except Exception as exc:  # noqa: BLE001 - link may be gone already; closing is best effort
            log.info("close_failed", error=repr(exc))

    def _bring_to_rest(self, client: Any) -> None:
        """Command a stop and wait until the SIPs show the robot standing still, at most
        ``run.stop_timeout_s``. Further interrupts do not cut this short (a second SIGINT
        must still stop the robot); the timeout bounds it."""
        if not getattr(client, "is_connected", True):
            return
        t0 = self.clock.now()
        deadline = t0 + self.cfg.run.stop_timeout_s
        stop_sent = False
        while True:
            try:
                if not stop_sent:
                    client.stop()
                    stop_sent = True
                st = client.state
                if st is not None and st.t_s > t0 and abs(st.v_m_s) < _REST_V_M_S and \
                        abs(st.w_rad_s) < _REST_W_RAD_S:
                    return
                if self.clock.now() >= deadline:
                    self._warn("stop_timeout", "robot still moving "
                               f"{self.cfg.run.stop_timeout_s} s after the stop command; "
                               "disabling the motors anyway",
                               v=getattr(st, "v_m_s", None), w=getattr(st, "w_rad_s", None))
                    return
                client.poll(min(0.1, max(0.0, deadline - self.clock.now())))
            except KeyboardInterrupt:
                self._warn("signal", "interrupted while braking: still braking (at most "
                           f"run.stop_timeout_s = {self.cfg.run.stop_timeout_s} s)")

    def _account_rejections(self, client: Any) -> None:
        rej = _rejections(client)
        for k, n in rej.items():
            seen = self._rej_seen.get(k, 0)
            if n > seen:
                self.rx_rejected[k] = self.rx_rejected.get(k, 0) + n - seen
        self._rej_seen = dict(rej)

    def _session_record(self, client: Any) -> None:
        if self.fieldlog is None:
            return
        ident = _as_dict(getattr(client, "identity", None))
        extra = dict(self.session_extra)
        t0 = extra.pop("truth_t0_clock", None)
        if t0 is not None:  # log time at which the truth log's t_s is 0
            extra["truth_t0_s"] = round(t0 - self._t_start, 6)
        lat = self.cfg.controller.latency
        extra["latency"] = {"compensation": lat.compensation,
                            "delay_s_at_start": round(self._identifier.delay_s, 4),
                            "max_delay_s": lat.max_delay_s, "lead_periods": lat.lead_periods}
        self.fieldlog.session(version=self.version, config=self.cfg.to_dict(), identity=ident,
                              robot_config=_as_dict(getattr(client, "config", None)),
                              params=_as_dict(getattr(client, "params", None)),
                              frame=self._frame.to_dict() if self._frame else None,
                              **extra)

    def _anchor(self, client: Any, first: bool) -> Frame:
        """World→odometry transform.

        First connection: the reference's initial pose onto the robot's pose. Reconnects:
        the robot's odometry normally carries on (ARCOS keeps it until SETO or a reset), so
        the frame is kept, shifted by whole 15-bit wraps when the new client's first reading
        landed in another wrap period (``arcos.units.OdometryUnwrapper`` starts afresh). If
        the odometry was reset (the new pose is the origin, the old one was not), the
        reference is re-anchored on the last known pose, as ARIA does (arcos-protocol.md
        §4.4).
        """
        st = client.state
        pose = (st.x_m, st.y_m, st.th_rad)
        if first or self._frame is None:
            world = initial_axle_pose(self.reference, self.com_offset_m)
            if world is None:
                return Frame()
            return Frame.anchoring(world, pose)
        old = self._frame
        last = self._last_pose
        if last is None:
            return old
        dist_conv = getattr(getattr(client, "params", None), "dist_conv_mm", None)
        if isinstance(dist_conv, (int, float)) and dist_conv > 0:
            wrap = 32768 * dist_conv * 1e-3
            kx = round((last[0] - pose[0]) / wrap)
            ky = round((last[1] - pose[1]) / wrap)
            if kx or ky:
                old = Frame(old.dx - kx * wrap, old.dy - ky * wrap, old.dth)
                last = (last[0] - kx * wrap, last[1] - ky * wrap, last[2])
        at_origin = math.hypot(pose[0], pose[1]) < 0.01 and abs(pose[2]) < 0.01
        if not (at_origin and math.hypot(last[0], last[1]) > 0.3):
            return old
        # odometry was reset by the robot: keep the world pose where the robot was
        c, s = math.cos(-old.dth), math.sin(-old.dth)
        wx, wy = last[0] - old.dx, last[1] - old.dy
        world_last = (c * wx - s * wy, s * wx + c * wy, last[2] - old.dth)
        self._warn("odometry_reset", "robot odometry was reset across the reconnect; "
                   "re-anchored the reference on the last known pose",
                   before=list(last), after=list(pose))
        return Frame.anchoring(world_last, pose)

    # ---------------------------------------------------------------- ticks
    def _on_record(self, rec: TickRecord) -> None:
        if self._sess_offset is None:
            self._sess_offset = (self.clock.now() - rec.compute_s - rec.t) - self._t_start
            self._check_line_load()
        t = rec.t + self._sess_offset
        t_ref = rec.t + self._ref_offset
        self._t_ref = t_ref
        self.stats.add(t_ref, rec.e_track)
        self._last_pose = (rec.x, rec.y, rec.th)
        self._last_e = rec.e_track
        if self.fieldlog is not None:
            d = rec.to_dict()
            d["t"] = round(t, 6)
            d["t_ref"] = round(t_ref, 6)
            comp = self._compensator
            if comp is not None:
                d["delay_s"] = round(comp.identified_delay_s, 4)
                d["horizon_s"] = round(comp.horizon_s, 4)
                d["sip_age_s"] = round(comp.sip_age_s, 4)
            self.fieldlog.tick(d)
            if self._last_tick is not None and rec.tick > self._last_tick + 1:
                self.fieldlog.warning("overrun", f"skipped {rec.tick - self._last_tick - 1} "
                                      "tick(s) after an overrun", t=round(t, 6),
                                      tick=rec.tick)
            if rec.clamps != self._last_clamps:
                if rec.clamps:
                    self.fieldlog.warning("clamp", "command clamped: " + ", ".join(rec.clamps),
                                          t=round(t, 6), clamps=list(rec.clamps),
                                          v_req=rec.v_req, w_req=rec.w_req, v_cmd=rec.v_cmd,
                                          w_cmd=rec.w_cmd)
                self._last_clamps = rec.clamps
            if self.client is not None and rec.tick % 10 == 0:
                self._check_rejections()
        self._last_tick = rec.tick
        if self.progress is not None and t >= self._progress_next:
            self._progress_next = t + 0.5
            self._say(self._progress_line(t))

    def _on_delay(self, delay_s: float) -> None:
        # the field log carries it in every tick (delay_s) and in the summary (latency)
        log.debug("latency_identified", delay_s=round(delay_s, 4), t=self._t())

    def _on_stale(self, holding: bool, age: float) -> None:
        if holding:
            self._warn("stale_state", f"newest SIP is {age:.2f} s old (link.stale_stop_s = "
                       f"{self.cfg.link.stale_stop_s}): commanding zero until SIPs return",
                       age_s=round(age, 6))
        else:
            self._warn("fresh_state", "SIPs are back: controller reset from fresh state")

    def _check_rejections(self) -> None:
        rej = _rejections(self.client)
        new = {k: n - self._rej_seen.get(k, 0) for k, n in rej.items()
               if n > self._rej_seen.get(k, 0)}
        if new:
            self._account_rejections(self.client)
            self._warn("bad_packet", "decoder rejected input: " +
                       ", ".join(f"{k} +{n}" for k, n in new.items()), rejected=new)

    def _total_s(self) -> float | None:
        d = getattr(self.reference, "duration_s", None)
        lim = self.cfg.run.duration_s
        if d is None or (isinstance(d, float) and not math.isfinite(d)):
            return lim
        return min(float(d), lim) if lim is not None else float(d)

    def _progress_line(self, t: float) -> str:
        total = self._total_s()
        tot = f"/{total:.1f}" if total is not None else ""
        e = f"{self._last_e:.3f} m" if self._last_e is not None else "—"
        link = "up" if self._link_up else "DOWN"
        return (f"t {self._t_ref:6.1f}{tot} s  e_track {e}  link {link}  "
                f"reconnects {self.reconnects}")

    # ---------------------------------------------------------------- run
    def run(self) -> Outcome:
        """Run to the end; never raises except ``KeyboardInterrupt`` (a second SIGINT),
        after which the robot has been stopped and the summary written."""
        self._t_start = self.clock.now()
        self._wall0, self._cpu0 = time.time(), time.process_time()
        outcome: Outcome | None = None
        try:
            outcome = self._run()
        except KeyboardInterrupt:
            self._fault("signal", "interrupted again: robot stopped, motors disabled, exiting")
            outcome = Outcome(EXIT_INTERRUPTED, "signal", "interrupted")
            raise
        except Exception as exc:  # noqa: BLE001 - a bug or a controller error: stop the robot, say so
            self._fault("error", f"run failed: {exc!r}")
            outcome = Outcome(EXIT_ERROR, "error", f"run failed: {exc}")
        finally:
            self._close_client(self.client, settle=True)
            self.client = None
            if self._log_failed() and outcome is not None and outcome.code == EXIT_OK:
                assert self.fieldlog is not None
                outcome = Outcome(EXIT_LOG, "log_failed",
                                  f"field log {self.fieldlog.path} could not be written "
                                  f"({self.fieldlog.error}): robot stopped, motors disabled, "
                                  "link closed")
            self._finish(outcome or Outcome(EXIT_INTERRUPTED, "signal", "interrupted"))
        return outcome

    def _finish(self, outcome: Outcome) -> None:
        s = {
            "exit": outcome.exit,
            "ticks": self.stats.ticks,
            "overruns": self.overruns,
            "clamps": self.clamps,
            "reconnects": self.reconnects,
            "time_without_link_s": round(self.time_without_link_s, 6),
            "rmse_track": self.stats.rmse_track,
            "max_track": self.stats.max_track,
            "settle_s": self.stats.settle_s,
            "window_ticks": self.stats.window_ticks,
            "rx_rejected": dict(self.rx_rejected),
            "duration_s": round(self.clock.now() - self._t_start, 6),
            "t_ref_end": round(self._t_ref, 6),
            "wall_s": round(time.time() - self._wall0, 6),
            "cpu_s": round(time.process_time() - self._cpu0, 6),
            "message": outcome.message,
            "gains": {"mode": self.cfg.controller.gains,
                      "used": _as_dict(self.gains_used),
                      "check": self.gain_check.to_dict() if self.gain_check else None},
            "latency": {"compensation": self.cfg.controller.latency.compensation,
                        "identified_delay_s": round(self._identifier.delay_s, 4),
                        "identified": self._identifier.identified,
                        "sips": self._identifier.samples},
        }
        outcome.summary = s
        if self.fieldlog is not None:
            self.fieldlog.summary(**s)

    def _sleep_interruptible(self, dt: float) -> None:
        end = self.clock.now() + dt
        while not self.should_stop():
            remaining = end - self.clock.now()
            if remaining <= 0:
                return
            self.clock.sleep(min(remaining, 0.05))

    def _run(self) -> Outcome:  # noqa: C901 - every exit path of a run in one place (safety)
        cfg = self.cfg
        first = True
        failures = 0
        lost_at: float | None = None
        backoff = cfg.reconnect.backoff_initial_s
        while True:
            if self.should_stop():
                return Outcome(EXIT_OK, "signal", "stopped by signal")
            # ---- connect
            try:
                self.client = self._open()
            except LINK_ERRORS as exc:
                self.client = None
                if first:
                    self._fault("connect_failed", f"could not connect: {exc}")
                    return Outcome(EXIT_CONNECT, "connect_failed", f"could not connect: {exc}")
                failures += 1
                self._fault("reconnect_failed",
                            f"reconnect attempt {failures}/{cfg.reconnect.max_failures} "
                            f"failed: {exc}", attempt=failures)
                if failures >= cfg.reconnect.max_failures:
                    if lost_at is not None:
                        self.time_without_link_s += self.clock.now() - lost_at
                    msg = (f"link lost and {failures} reconnect attempt(s) failed "
                           f"(reconnect.max_failures = {cfg.reconnect.max_failures}); "
                           f"last error: {exc}")
                    self._fault("link_failed", msg)
                    return Outcome(EXIT_LINK_FAILED, "link_failed", msg)
                self._say(f"link DOWN: retrying in {backoff:.1f} s "
                          f"({failures}/{cfg.reconnect.max_failures})")
                self._sleep_interruptible(backoff)
                backoff = min(backoff * 2.0, cfg.reconnect.backoff_max_s)
                continue
            client = self.client
            self._link_up = True
            self._rej_seen = {}
            self._account_rejections(client)  # handshake-time rejections count too
            if self.should_stop():
                return Outcome(EXIT_OK, "signal", "stopped by signal")
            self._frame = self._anchor(client, first)
            if first:
                self._session_record(client)
                self._check_robot_model(client)
            else:
                assert lost_at is not None
                down = self.clock.now() - lost_at
                self.time_without_link_s += down
                self.reconnects += 1
                self._warn("reconnected", f"link back after {down:.2f} s: fresh handshake, "
                           "motors enabled, controller reset", down_s=round(down, 6),
                           reconnects=self.reconnects,
                           identity=_as_dict(getattr(client, "identity", None)))
                lost_at = None
            failures = 0
            backoff = cfg.reconnect.backoff_initial_s
            first = False
            # ---- run the loop on this connection (again after a held safety trip)
            while True:
                if self._held is not None:
                    try:
                        resumed = self._hold(client, self._held)
                    except _SafetyStop as stop:
                        return self._safety_outcome(stop.trip, hold=False)
                    except LINK_ERRORS as exc:
                        self._lost_at = self.clock.now()
                        self._link_up = False
                        self._fault("link_lost", f"link lost while held: {exc}; "
                                    "reconnecting (the hold goes on)", error=repr(exc))
                        break
                    if not resumed:
                        return Outcome(EXIT_OK, "signal", "stopped by signal while held")
                    self._held = None
                outcome = self._run_loop(client)
                if outcome is None:      # held: wait on this connection, then run again
                    continue
                if outcome is _LINK_LOST:
                    break
                return outcome
            self._link_up = False
            self._close_client(client)
            self.client = None
            self._sleep_interruptible(backoff)
            backoff = min(backoff * 2.0, cfg.reconnect.backoff_max_s)
            lost_at = self._lost_at

    def _run_loop(self, client: Any) -> Outcome | None:
        """One ``ControlLoop`` run on ``client``. Returns the outcome, ``None`` when a safety
        trip under ``policy: hold`` put the run on hold (``self._held``), or ``_LINK_LOST``."""
        cfg = self.cfg
        ref = FramedReference(self.reference, self._frame or Frame(), self._ref_offset)
        duration = None
        if cfg.run.duration_s is not None:
            duration = cfg.run.duration_s - self._ref_offset
            if duration <= 1e-9:
                return Outcome(EXIT_OK, "duration", "duration reached")
        inner = self.make_controller(client)
        lat = cfg.controller.latency
        self._compensator = LatencyCompensator(
            inner, client, self.clock, ref, Limits(), period_s=cfg.run.period_s,
            mode=lat.compensation, fixed_delay_s=lat.delay_s,
            lead_periods=lat.lead_periods, max_delay_s=lat.max_delay_s,
            min_delay_s=lat.min_delay_s,
            wheel_radius_m=_geometry(inner)[0], half_track_m=_geometry(inner)[1],
            on_delay=self._on_delay, identifier=self._identifier)
        controller = StaleGuard(self._compensator, client, self.clock,
                                cfg.link.stale_stop_s, self._on_stale)
        source = self.make_velocity_source(client)
        supervisor = SafetySupervisor(cfg.safety, low_battery_v=_low_battery_v(client),
                                      stale_s=cfg.link.stale_stop_s,
                                      on_warning=self._on_safety_warning)
        loop = ControlLoop(self.clock, client, controller, ref, source,
                           period_s=cfg.run.period_s, on_record=self._on_record,
                           limits=limits_for(cfg.limits, client.limits),
                           convergence_s=cfg.run.settle_s,
                           first_state_timeout_s=cfg.link.link_timeout_s,
                           supervisor=supervisor, **self.loop_options)
        self._compensator.set_limits(loop.limits)
        self._compensator.timestamps = SipTimestamps(loop.sip_cycle_s)
        self._check_gains(inner, ref, loop)
        self._check_reference_speed(ref, loop.limits)
        self._sess_offset = None
        self._last_tick = None
        try:
            summary = loop.run(duration_s=duration, should_stop=self.should_stop)
        except LINK_ERRORS as exc:
            self._account_loop(loop)
            self._lost_at = self.clock.now()
            self._link_up = False
            self._advance_reference()
            self._fault("link_lost", f"link lost: {exc}; stopped commanding, reconnecting",
                        error=repr(exc))
            self._say(f"link LOST at t_ref {self._t_ref:.1f} s: reconnecting")
            return _LINK_LOST
        except BaseException:
            self._account_loop(loop)
            raise
        self._account_loop(loop)
        reason = summary.reason
        if reason == "reference_end":
            return Outcome(EXIT_OK, "completed", "reference completed")
        if reason == "duration":
            return Outcome(EXIT_OK, "duration", "duration reached")
        if reason == "should_stop":
            return Outcome(EXIT_OK, "signal", "stopped by signal")
        if reason == "safety" and loop.trip is not None:
            trip = loop.trip
            self._advance_reference()
            return self._safety_outcome(trip, hold=trip.holdable and cfg.safety.policy == "hold")
        if reason == "fault":
            self._fault("command_fault", "the controller produced a non-finite command; "
                        "robot stopped")
            return Outcome(EXIT_ERROR, "error", "non-finite command")
        return Outcome(EXIT_ERROR, "error", f"loop ended: {reason}")

    @overload
    def _safety_outcome(self, trip: Trip, *, hold: Literal[False]) -> Outcome: ...
    @overload
    def _safety_outcome(self, trip: Trip, *, hold: bool) -> Outcome | None: ...

    def _safety_outcome(self, trip: Trip, *, hold: bool) -> Outcome | None:
        """Record a trip as a ``fault``; ``None`` (and ``self._held``) to hold, else the
        safety stop's outcome (the robot is braked to rest and closed on the way out)."""
        self._fault(trip.kind, trip.message, action="hold" if hold else "stop",
                    policy=self.cfg.safety.policy, **trip.bits)
        self._say(f"SAFETY {trip.kind}: {trip.message}")
        if hold:
            self._held = trip
            return None
        return Outcome(EXIT_SAFETY, "safety", f"safety stop ({trip.kind}): {trip.message}")

    def _advance_reference(self) -> None:
        """The reference waits while the robot is stopped (link down, safety hold)."""
        if self._last_tick is not None:
            self._ref_offset = self._t_ref + self.cfg.run.period_s

    def _on_safety_warning(self, kind: str, message: str,
                           fields: dict[str, float | int | bool]) -> None:
        self._warn(kind, message, **fields)

    def _hold(self, client: Any, trip: Trip) -> bool:
        """Brake the robot to rest, then disable its motors (at rest only: a robot held
        against a wall may be pushed clear by hand, and a wheel controller wound up against
        a stall cannot lurch when the stall clears). Wait until the trip's condition is
        clear *and* the operator asks to resume, then ENABLE 1 again; True to resume, False
        when a stop was requested. The link's errors propagate (the daemon reconnects and
        holds again on the new connection)."""
        cfg = self.cfg
        self._warn("safety_hold", f"holding after {trip.kind}: robot braked, motors off at "
                   "rest; resume with SIGUSR1 once the contact is clear", trip=trip.kind)
        self._bring_to_rest(client)
        self.resume_requested()  # a resume sent before the hold began does not count
        motors_off = False
        while not self.should_stop():
            st = client.state
            if not motors_off:
                client.stop()
                if st is not None and _at_rest(st):
                    client.enable_motors(False)
                    motors_off = True
            client.poll(0.1)
            st = client.state
            if st is None:
                continue
            if st.estop:  # the robot's e-stop while held: the run ends, nothing re-enables
                raise _SafetyStop(Trip("estop", "the robot's e-stop was pressed while held: "
                                       "run stopped; the motors are not re-enabled",
                                       False, state_bits(st)))
            if not self.resume_requested():
                continue
            bits = state_bits(st)
            clear = not ((cfg.safety.bumpers and (st.bumpers_front or st.bumpers_rear))
                         or (cfg.safety.stalls and (st.stall_left or st.stall_right)))
            if clear and motors_off:
                client.enable_motors(True)
                self._wait_motors_on(client)
                self._warn("safety_resume", f"operator resumed after {trip.kind}: motors "
                           "enabled, controller reset from fresh state", trip=trip.kind)
                return True
            self._warn("resume_refused", f"resume refused: {trip.kind} still present"
                       if not clear else "resume refused: robot not at rest yet",
                       trip=trip.kind, **bits)
        return False

    def _wait_motors_on(self, client: Any) -> None:
        """Poll until a SIP shows the motors enabled (at most ``link.link_timeout_s``)."""
        deadline = self.clock.now() + self.cfg.link.link_timeout_s
        while self.clock.now() < deadline:
            client.poll(0.05)
            st = client.state
            if st is not None and st.motors_enabled:
                return

    def _account_loop(self, loop: ControlLoop) -> None:
        s = loop.summary
        if s is not None:
            self.overruns += s.overruns
            self.clamps += s.clamps_total
        if self.client is not None:
            self.clamps += _client_clamps(self.client)
