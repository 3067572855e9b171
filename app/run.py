"""``powerbot run [URL]``: the composition root that builds a :class:`control.daemon.Daemon`.

Owns: the ``run`` subcommand's flags, turning config + flags into objects (reference,
controller, velocity source, field log, clock, connector) *before* anything is opened, the
three ways to reach a robot, signal handling, the progress line, and exit codes:

- ``URL`` given: a device path, a pty path or ``tcp://host:port`` (``arcos.transport``), real
  monotonic time;
- no URL: the embedded simulated PowerBot, a child ``powerbot sim`` on a pty reached through
  the same URL path as a real robot (its ``--truth-log`` beside the field log);
- no URL and ``--lockstep``: the simulator in this process on a virtual clock
  (``sim.lockstep``), as fast as the CPU allows; every byte still crosses both codecs.

Order of work: validate config, reference and controller choices (exit 2 on any error,
robot untouched: nothing is opened, no child is started), then create the field log (exit 2
if it exists, unless ``--force``), then connect. The first SIGINT/SIGTERM asks the loop to
stop (robot stopped, motors disabled, link closed, summary written, exit 0); a second one
interrupts at once, and the client is still closed (stop + ENABLE 0) before exiting 130.

Exit codes: 0 done, 2 bad config/arguments/log path, 3 first connection failed, 4 link lost
and reconnects exhausted, 5 internal error, 6 safety stop (``control.supervisor``: bumper,
stall, e-stop, motors off, battery, divergence), 7 the field log could not be written (disk
full), 130 second interrupt. SIGUSR1 resumes a run held by ``safety.policy: hold``.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import pathlib
import select
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from dataclasses import dataclass
from types import FrameType
from typing import TYPE_CHECKING, TextIO, TypedDict

import structlog

from powerbot.app.config import (
    CONTROLLERS,
    VELOCITY_SOURCES,
    Config,
    ConfigError,
    RunConfig,
    load_config,
)
from powerbot.app.daemon import Daemon, PacketHooks
from powerbot.app.errors import AppError
from powerbot.app.exits import EXIT_CONFIG, EXIT_CONNECT, EXIT_INTERRUPTED, Outcome
from powerbot.app.fieldlog import FieldLog, FieldLogError
from powerbot.app.version import package_version
from powerbot.arcos.client import ArcosClient
from powerbot.arcos.clock import Clock
from powerbot.arcos.codec import Packet

if TYPE_CHECKING:
    from powerbot.arcos.limits import Limits
    from powerbot.control.loop import Controller
    from powerbot.control.references import Reference
    from powerbot.control.velocity import VelocitySource
    from powerbot.model.robot import PhysicalParams
    from powerbot.sim.lockstep import LockstepRobot, VirtualClock
    from powerbot.sim.truthlog import TruthLog
    from powerbot.sim.world import World

HELP = "run the control daemon: track a reference on a robot (or the embedded simulator)"

log = structlog.get_logger(__name__)

#: what ``signal.signal`` returns and takes back
_Handler = Callable[[int, FrameType | None], object] | int | signal.Handlers | None

#: ground-truth sampling period of the embedded simulator's truth log (s)
TRUTH_PERIOD_S = 0.02


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("url", nargs="?", metavar="URL", default=None,
                        help="robot: device or pty path, or tcp://host:port "
                             "(default: the embedded simulated PowerBot)")
    defaults = RunConfig()
    parser.add_argument("--trajectory", metavar="NAME|FILE.yaml",
                        help="reference: a preset name or a YAML file (default: the config's "
                             f"run.trajectory, {defaults.trajectory} as shipped); presets: "
                             + ", ".join(_preset_names()))
    parser.add_argument("--controller", choices=CONTROLLERS,
                        help=f"tracking law: {', '.join(CONTROLLERS)} (default: the config's "
                             f"run.controller, {defaults.controller} as shipped)")
    parser.add_argument("--velocity-source", choices=VELOCITY_SOURCES,
                        help="wheel-rate estimate fed to the controller: "
                             f"{', '.join(VELOCITY_SOURCES)} (default: the config's "
                             f"run.velocity_source, {defaults.velocity_source} as shipped)")
    parser.add_argument("--gains", metavar="auto|seed|FILE.yaml",
                        help="controller gains (controller.gains): auto = check the closed-loop "
                             "bandwidth against the robot's acceleration limits and SIP rate and "
                             "scale every pole down by one factor if needed (default); seed = "
                             "the configured seed values, warn only; FILE = gains from YAML "
                             "(docs/robustness.md)")
    parser.add_argument("--duration", type=float, metavar="S", help="stop after S seconds")
    parser.add_argument("--period", type=float, metavar="S", help="control period (s)")
    parser.add_argument("--log", metavar="PATH.jsonl", help="field log (docs/log-format.md)")
    parser.add_argument("--force", action="store_true", default=None,
                        help="replace an existing field log")
    parser.add_argument("--config", metavar="FILE.yaml",
                        help="config file (default: the packaged etc/powerbot.yaml)")
    parser.add_argument("--lockstep", action="store_true", default=None,
                        help="embedded simulator in-process on a virtual clock")
    parser.add_argument("--v-max", type=float, metavar="M/S",
                        help="speed limit (default: the robot's current CONFIG limit; never "
                             "above its absolute limit)")
    parser.add_argument("--w-max", type=float, metavar="RAD/S",
                        help="turn-rate limit (default: the robot's current CONFIG limit)")
    parser.add_argument("--max-failures", type=int, metavar="N",
                        help="reconnect attempts before giving up (reconnect.max_failures)")
    parser.add_argument("--link-timeout", type=float, metavar="S",
                        help="no SIP for S seconds = link lost (link.link_timeout_s)")
    parser.add_argument("--sim-fault", action="append", default=[], metavar="SPEC",
                        help="embedded simulator only: inject a fault, e.g. hangup@12 or "
                             "sip-blackout:3@10 (sim/faults.py syntax; repeatable)")
    parser.add_argument("--sim-map", metavar="FILE.map",
                        help="embedded simulator only: an ARIA map as its world (walls, "
                             "obstacles, RobotHome start pose)")
    parser.add_argument("--laser", action="store_true",
                        help="ask the simulator for its laser after connecting (-90..90 deg "
                             "at 1 deg, 0x61 packets); the field log records them as rx")
    parser.add_argument("--robot-variant", action="append", default=[], metavar="KIND[:VALUE]",
                        help="embedded simulator only: make the simulated robot differ from "
                             "the model, e.g. mobilesim, latency:2, payload:30, "
                             "wheel-radius:-5 (sim/variants.py; docs/sim.md; repeatable)")
    parser.add_argument("--sim-wall", action="append", default=[], metavar="X0,Y0,X1,Y1",
                        help="embedded simulator only: a solid wall segment in metres, as "
                             "`powerbot sim --wall` (write --sim-wall=-1,... for a negative "
                             "first number; repeatable)")
    parser.add_argument("--safety-policy", choices=("stop", "hold"),
                        help="bumper contact / wheel stall: stop the run, or hold and wait "
                             "for SIGUSR1 (safety.policy)")


def _preset_names() -> list[str]:
    """The names ``--trajectory`` accepts (every etc/trajectories/ file and the coded seeds)."""
    from powerbot.arcos.errors import DataFileError
    from powerbot.control import references

    try:
        return references.preset_names()
    except DataFileError:  # no data directory: the coded seeds still work
        return list(references.PRESET_NAMES)


def _overrides(args: argparse.Namespace) -> dict[str, object]:
    return {
        "link.url": args.url,
        "run.trajectory": args.trajectory,
        "run.controller": args.controller,
        "run.velocity_source": args.velocity_source,
        "controller.gains": args.gains,
        "run.duration_s": args.duration,
        "run.period_s": args.period,
        "log.path": args.log,
        "log.force": args.force,
        "sim.lockstep": args.lockstep,
        "reconnect.max_failures": args.max_failures,
        "limits.v_max_m_s": args.v_max,
        "limits.w_max_rad_s": args.w_max,
        "link.link_timeout_s": args.link_timeout,
        "safety.policy": args.safety_policy,
    }


# ------------------------------------------------------------------ building blocks

def build_reference(name: str) -> Reference:
    """A preset by name, or a YAML file; raises ConfigError naming ``run.trajectory``."""
    from powerbot.control import references

    if name.endswith((".yaml", ".yml")) or os.sep in name:
        try:
            return references.load_reference(name)
        except (OSError, ValueError) as exc:
            raise ConfigError(name, "run.trajectory", "a readable reference YAML file",
                              str(exc)) from exc
    try:
        return references.reference_by_name(name)
    except KeyError as exc:
        raise ConfigError("<command line/config>", "run.trajectory",
                          "a preset (" + ", ".join(references.preset_names()) + ") or FILE.yaml",
                          name) from exc
    except ValueError as exc:  # a preset file that does not parse
        raise ConfigError(name, "run.trajectory", "a valid reference preset", str(exc)) from exc


def physical_params(cfg: Config) -> PhysicalParams:
    """The controller's internal model: the PowerBot defaults, perturbed if configured."""
    from powerbot.model.robot import PhysicalParams

    p = PhysicalParams()
    err = cfg.controller.linearizing.param_error
    return p.perturbed(1.0 + err) if err else p


def controller_factory(cfg: Config) -> Callable[[ArcosClient | None], Controller]:
    """``make(client) -> controller``; built once now so bad gains fail before connecting."""
    from powerbot.control.safety import limits_for

    params = physical_params(cfg)

    def robot_limits(client: ArcosClient | None) -> Limits | None:
        """Same limits as the loop's (control.safety.limits_for), so an integrating
        controller never winds up against a clamp it doesn't know about."""
        robot = client.limits if client is not None else None
        return limits_for(cfg.limits, robot) or robot
    gains_file = cfg.controller.gains if cfg.controller.gains not in ("auto", "seed") else None
    if gains_file is not None:
        from powerbot.control.gains import GainsError, load_gains_file

        try:
            file_gains = load_gains_file(gains_file, cfg.run.controller)
        except GainsError as exc:
            raise ConfigError("<command line/config>", "controller.gains",
                              "auto, seed or a readable gains YAML", str(exc)) from exc
    if cfg.run.controller == "linearizing":
        from powerbot.control.linearizing import LinearizingController, LinearizingGains

        g = cfg.controller.linearizing
        gains = LinearizingGains(g.kp, g.kv)
        if gains_file is not None:
            assert isinstance(file_gains, LinearizingGains)
            gains = file_gains

        def make(client: ArcosClient | None) -> Controller:
            return LinearizingController(params, gains, limits=robot_limits(client))
    else:
        from powerbot.control.kanayama import KanayamaController, KanayamaGains

        kgains = KanayamaGains.from_config(cfg.controller.kanayama)
        if gains_file is not None:
            assert isinstance(file_gains, KanayamaGains)
            kgains = file_gains

        def make(client: ArcosClient | None) -> Controller:
            return KanayamaController(kgains, limits=robot_limits(client),
                                      wheel_radius_m=params.wheel_radius_m,
                                      half_track_m=params.half_track_m)
    make(None)  # validate now
    return make


def velocity_source_factory(cfg: Config) -> Callable[[ArcosClient | None], VelocitySource]:
    from powerbot.control.velocity import make_velocity_source
    from powerbot.model.robot import PhysicalParams

    p = PhysicalParams()  # the robot's geometry (the velocity source measures, no error)
    kind = cfg.run.velocity_source

    def make(client: ArcosClient | None) -> VelocitySource:
        from powerbot.arcos.constants import DEFAULT_SIP_CYCLE_S
        from powerbot.control.loop import sip_cycle_from_config

        # estimators take the SIPs on the robot's SIP grid (control.velocity.SipTimestamps)
        cycle = sip_cycle_from_config(client.config if client is not None else None) \
            or DEFAULT_SIP_CYCLE_S
        return make_velocity_source(kind, wheel_radius_m=p.wheel_radius_m,
                                    half_track_m=p.half_track_m,
                                    sip_cycle_s=cycle if kind != "sip" else None)
    make(None)
    return make


def truth_log_path(log_path: str) -> pathlib.Path:
    from powerbot.app.report import truth_path_for

    return truth_path_for(log_path)


# ------------------------------------------------------------------ signals, progress

class StopFlag:
    """SIGINT/SIGTERM handling: the first asks to stop, the second interrupts at once.
    SIGUSR1 is the operator's resume after a safety hold (:meth:`take_resume`)."""

    def __init__(self) -> None:
        self.requested = False
        self.reason = ""
        self.count = 0
        self.resumes = 0
        self._old: dict[int, _Handler] = {}

    def __call__(self) -> bool:
        return self.requested

    def take_resume(self) -> bool:
        """True once per SIGUSR1 received since the last call."""
        if self.resumes:
            self.resumes = 0
            return True
        return False

    def _resume(self, _signum: int, _frame: FrameType | None) -> None:
        self.resumes += 1

    def _handle(self, signum: int, _frame: FrameType | None) -> None:
        self.count += 1
        name = signal.Signals(signum).name
        if self.count == 1:
            self.requested = True
            self.reason = f"{name} received"
            return
        raise KeyboardInterrupt(f"second signal ({name})")

    def install(self) -> None:
        for sig in (signal.SIGINT, signal.SIGTERM):
            self._old[sig] = signal.signal(sig, self._handle)
        self._old[signal.SIGUSR1] = signal.signal(signal.SIGUSR1, self._resume)

    def restore(self) -> None:
        for sig, old in self._old.items():
            signal.signal(sig, old)
        self._old.clear()


class Progress:
    """One rewritten status line on a TTY stderr; console log messages clear and redraw it
    (``control.logsetup.StatusLine``)."""

    def __init__(self, stream: TextIO | None = None) -> None:
        from powerbot.app.logsetup import StatusLine

        self.line = StatusLine(stream)
        self.used = False

    def __call__(self, text: str) -> None:
        self.line.show(text)
        self.used = True

    def done(self) -> None:
        self.line.done()


# ------------------------------------------------------------------ connectors

class _ClientOptions(TypedDict):
    clock: Clock
    link_timeout_s: float
    keepalive_s: float
    on_rx: Callable[[Packet, float], None]
    on_tx: Callable[[bytes, float, str], None]


def _client_kwargs(cfg: Config, clock: Clock, hooks: PacketHooks) -> _ClientOptions:
    return _ClientOptions(clock=clock, link_timeout_s=cfg.link.link_timeout_s,
                          keepalive_s=cfg.link.keepalive_s, on_rx=hooks.on_rx,
                          on_tx=hooks.on_tx)


def url_connector(cfg: Config, url: str, clock: Clock) -> Callable[[PacketHooks], ArcosClient]:

    def connect(hooks: PacketHooks) -> ArcosClient:
        client = ArcosClient.open(url, baud=cfg.link.baud, **_client_kwargs(cfg, clock, hooks))
        try:
            client.connect(timeout_s=cfg.link.connect_timeout_s)
        except BaseException:
            with contextlib.suppress(Exception):  # closing a half-open link is best effort
                client.close()
            raise
        return client
    return connect


def sim_world(walls: list[str]) -> World | None:
    """The embedded PowerBot's world with ``walls`` (``X0,Y0,X1,Y1`` each), as
    ``powerbot sim --wall`` builds it; None without walls. Raises ValueError."""
    if not walls:
        return None
    from powerbot.sim.firmware import FirmwareConfig, load_firmware_params
    from powerbot.sim.world import Bumpers, World, parse_wall, sonar_units

    sub = FirmwareConfig().subclass
    params = load_firmware_params(sub)
    return World(sonar=sonar_units(params, sub), bumpers=Bumpers.from_params(params)
                 ).with_walls([parse_wall(w) for w in walls])


class LockstepConnector:
    """``connect(hooks) -> client`` to the in-process simulated robot; the robot itself
    (``robot``) is there for the callers that drive it directly (tests, benchmarks)."""

    def __init__(self, cfg: Config, clock: VirtualClock, robot: LockstepRobot) -> None:
        self.cfg, self.clock, self.robot = cfg, clock, robot

    def __call__(self, hooks: PacketHooks) -> ArcosClient:
        client = ArcosClient(self.robot.transport(),
                             **_client_kwargs(self.cfg, self.clock, hooks))
        try:
            client.connect(timeout_s=self.cfg.link.connect_timeout_s)
        except BaseException:
            with contextlib.suppress(Exception):  # closing a half-open link is best effort
                client.close()
            raise
        return client


def lockstep_connector(cfg: Config, faults: list[str], truth: TruthLog | None,
                       sim_map: str | None = None, variants: list[str] | None = None,
                       walls: list[str] | None = None
                       ) -> tuple[VirtualClock, LockstepConnector]:
    """The in-process simulator on a virtual clock; ``truth`` is a ``sim.truthlog.TruthLog``
    fed by the firmware's tick hook, as in ``powerbot sim --truth-log``. ``sim_map`` is an
    ARIA map for its world (``sim.mapfile``; raises ``MapError``). It carries the param
    file's laser, as ``powerbot sim`` does."""
    from powerbot.sim.firmware import FirmwareConfig, load_firmware_params
    from powerbot.sim.laser import LaserConfig, SimLaser
    from powerbot.sim.lockstep import LockstepRobot, VirtualClock
    from powerbot.sim.mapfile import load_map
    from powerbot.sim.world import Bumpers, World, sonar_units

    clock = VirtualClock(start=0.0)
    params = load_firmware_params(FirmwareConfig().subclass)
    world = None
    pose = (0.0, 0.0, 0.0)
    if sim_map is not None:
        m = load_map(sim_map)
        world = World(walls=tuple(m.walls()), sonar=sonar_units(params, "powerbot"),
                      bumpers=Bumpers.from_params(params))
        pose = m.start_pose()
    if walls:
        from powerbot.sim.world import parse_wall

        base = world if world is not None else sim_world(list(walls))
        world = base if world is None else world.with_walls([parse_wall(w) for w in walls])
    robot = LockstepRobot(clock, faults=faults, seed=cfg.sim.seed, world=world,
                          initial_pose=pose, params=params,
                          laser=SimLaser(LaserConfig.from_params(params), seed=cfg.sim.seed),
                          variants=variants or ())
    if sim_map is not None:
        robot.plant.reset_odometry()    # at the map's home, odometry 0 (as powerbot sim --map)
    if truth is not None:
        robot.firmware.on_tick = truth.on_tick

    return clock, LockstepConnector(cfg, clock, robot)


#: the scan ``--laser`` asks for (recorded in the session record for ``powerbot report``)
LASER_REQUEST = {"start_deg": -90.0, "end_deg": 90.0, "increment_deg": 1.0, "x_m": 0.251}


def with_sim_laser(connect: Callable[[PacketHooks], ArcosClient]
                   ) -> Callable[[PacketHooks], ArcosClient]:
    """``connect`` followed by the simulated-laser request (spec §9.5), on every connection."""
    from powerbot.arcos.commands import sim_laser_request

    def wrapped(hooks: PacketHooks) -> ArcosClient:
        client = connect(hooks)
        for data in sim_laser_request(LASER_REQUEST["start_deg"], LASER_REQUEST["end_deg"],
                                      LASER_REQUEST["increment_deg"]):
            client.send_raw(data, "SIM_LASER")
        return client
    return wrapped


def _die_with_parent() -> None:
    """Child side (Linux): get SIGTERM when the daemon dies, even by SIGKILL."""
    try:
        import ctypes

        ctypes.CDLL("libc.so.6", use_errno=True).prctl(1, signal.SIGTERM)  # PR_SET_PDEATHSIG
    except (OSError, AttributeError):
        pass


class ChildSim:
    """A child ``powerbot sim`` on a pty; stopped (SIGTERM, then SIGKILL) on close."""

    def __init__(self, cfg: Config, faults: list[str], truth: pathlib.Path | None,
                 sim_args: list[str] | None = None, variants: list[str] | None = None) -> None:
        # a symlink that follows the pty: a hangup makes a new pty, reconnects use the link
        self._dir = tempfile.mkdtemp(prefix="powerbot-sim-")
        link = os.path.join(self._dir, "robot")
        cmd = [sys.executable, "-m", "powerbot.app.cli", "sim", "--seed", str(cfg.sim.seed),
               "--link", link]
        if truth is not None:
            cmd += ["--truth-log", str(truth), "--truth-period", str(TRUTH_PERIOD_S)]
        for f in faults:
            cmd += ["--fault", f]
        cmd += list(sim_args or ())
        for v in variants or ():
            cmd += ["--robot-variant", v]
        self.cmd = cmd
        # own process group: a terminal's SIGINT reaches us, and we stop the child last
        self.proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stdin=subprocess.DEVNULL,
                                     start_new_session=True,
                                     preexec_fn=_die_with_parent)  # noqa: PLW1509 - prctl only
        self.url = self._ready(cfg.sim.ready_timeout_s)
        #: monotonic time of the ready line (~ the child's simulated time 0)
        self.t_ready = time.monotonic()

    def _ready(self, timeout_s: float) -> str:
        assert self.proc.stdout is not None
        deadline = time.monotonic() + timeout_s
        buf = b""
        fd = self.proc.stdout.fileno()
        while time.monotonic() < deadline:
            r, _, _ = select.select([fd], [], [], max(0.0, deadline - time.monotonic()))
            if not r:
                break
            chunk = os.read(fd, 4096)
            if not chunk:
                break
            buf += chunk
            while b"\n" in buf:
                line, buf = buf.split(b"\n", 1)
                try:
                    msg = json.loads(line)
                except ValueError:
                    continue
                if isinstance(msg, dict):
                    for key in ("link", "pty"):
                        v = msg.get(key)
                        if isinstance(v, str) and v:
                            return v
        self.close()
        raise ConnectionError(f"embedded simulator: expected a JSON ready line naming its pty "
                              f"on stdout within {timeout_s} s, found {buf[:200]!r} "
                              f"(command: {' '.join(self.cmd)})")

    def close(self) -> None:
        if self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(5.0)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(5.0)
        if self.proc.stdout is not None:
            self.proc.stdout.close()
        shutil.rmtree(self._dir, ignore_errors=True)


# ------------------------------------------------------------------ run

def _check_faults(specs: list[str]) -> None:
    from powerbot.sim.faults import parse_fault

    for spec in specs:
        parse_fault(spec)


def _check_variants(specs: list[str]) -> None:
    from powerbot.sim.variants import parse_variants

    parse_variants(specs)


def _embedded_only(cfg: Config, flag: str, values: list[str], applies: str, expected: str,
                   check: Callable[[list[str]], object]) -> None:
    """A flag of the embedded simulator only (``--sim-fault``, ``--robot-variant``,
    ``--sim-wall``): refused with a URL, and its values checked now (``check`` raises
    ``ValueError``), before anything is opened. Raises ConfigError naming the flag."""
    if not values:
        return
    if cfg.link.url is not None:
        raise ConfigError("<command line>", flag, f"no URL ({applies} the embedded "
                          "simulator)", cfg.link.url)
    try:
        check(values)
    except ValueError as exc:
        raise ConfigError("<command line>", flag, expected, str(exc)) from exc


@dataclass(frozen=True, slots=True)
class _Setup:
    """Everything ``powerbot run`` builds from config and flags before opening anything."""

    cfg: Config
    reference: Reference
    make_controller: Callable[[ArcosClient | None], Controller]
    make_source: Callable[[ArcosClient | None], VelocitySource]
    sim_start: tuple[float, float, float]


def _setup(args: argparse.Namespace) -> _Setup:
    """Step 1: everything that can be wrong in the configuration, before anything is opened.
    Raises ConfigError (or ValueError: a controller or estimator refusing its parameters)."""
    sim_start = (0.0, 0.0, 0.0)
    cfg = load_config(args.config, _overrides(args))
    if cfg.link.url is not None:  # the URL's form first: nothing is created before it
        from powerbot.arcos.errors import TransportError
        from powerbot.arcos.transport import validate_url

        try:
            validate_url(cfg.link.url)
        except TransportError as exc:
            raise ConfigError(args.config or "<command line>", "link.url",
                              f"{exc.expected or 'a device path or tcp://host:port'} "
                              f"({exc.message})", cfg.link.url) from exc
    reference = build_reference(cfg.run.trajectory)
    make_controller = controller_factory(cfg)
    make_source = velocity_source_factory(cfg)
    if args.sim_map is not None:
        if cfg.link.url is not None:
            raise ConfigError("<command line>", "--sim-map",
                              "no URL (the map is the embedded simulator's world)",
                              cfg.link.url)
        from powerbot.sim.mapfile import MapError, load_map

        try:
            sim_start = load_map(args.sim_map).start_pose()
        except MapError as exc:
            raise ConfigError("<command line>", "--sim-map", "an ARIA map file",
                              str(exc)) from exc
    _embedded_only(cfg, "--sim-fault", args.sim_fault, "faults apply to", "a fault spec",
                   _check_faults)
    _embedded_only(cfg, "--robot-variant", args.robot_variant, "variants apply to",
                   "a robot variant", _check_variants)
    _embedded_only(cfg, "--sim-wall", args.sim_wall, "walls apply to",
                   "X0,Y0,X1,Y1 in metres", sim_world)
    return _Setup(cfg, reference, make_controller, make_source, sim_start)


def _summary_line(outcome: Outcome, cfg: Config, stop: StopFlag) -> str:
    s = outcome.summary
    rmse = s.get("rmse_track")
    rmse_txt = f"{rmse:.4f} m" if isinstance(rmse, float) else "n/a (run shorter than " \
        f"settle_s = {s.get('settle_s')} s)"
    if s.get("ticks"):
        line = (f"powerbot run: {outcome.message} ({outcome.exit}); ticks {s.get('ticks')}, "
                f"rmse_track after {s.get('settle_s')} s {rmse_txt}, "
                f"reconnects {s.get('reconnects')}; log {cfg.log.path}")
    else:  # nothing ran (e.g. the first connection failed): just say why
        line = f"powerbot run: {outcome.message} ({outcome.exit}); log {cfg.log.path}"
    if stop.requested and outcome.exit == "signal":
        line += f" [{stop.reason}]"
    return line


class _SimDidNotStart(AppError):
    """The embedded child simulator did not start (its message says why)."""


class _Robot:
    """Step 3: the robot the run reaches, and what to close after it (child, truth log)."""

    def __init__(self) -> None:
        self.child: ChildSim | None = None
        self.truth: TruthLog | None = None
        self.extra: dict[str, object] = {}

    def open(self, args: argparse.Namespace, cfg: Config, truth_path: pathlib.Path | None,
             sim_start: tuple[float, float, float]
             ) -> tuple[Clock, Callable[[PacketHooks], ArcosClient]]:
        """The clock and the connector (lockstep, a child ``powerbot sim`` or the URL);
        raises :class:`_SimDidNotStart` when the child simulator does not start."""
        extra = self.extra
        connect: Callable[[PacketHooks], ArcosClient]
        clock: Clock
        if cfg.link.url is None and cfg.sim.lockstep:
            if truth_path is not None:
                from powerbot.sim.truthlog import TruthLog

                self.truth = TruthLog.open(str(truth_path), TRUTH_PERIOD_S)
            clock, connect = lockstep_connector(cfg, list(args.sim_fault), self.truth,
                                                args.sim_map, list(args.robot_variant),
                                                walls=list(args.sim_wall))
            extra["url"] = "lockstep"
            extra["truth_t0_clock"] = 0.0  # truth t_s is the virtual clock itself
        else:
            from powerbot.arcos.clock import MonotonicClock

            clock = MonotonicClock()
            url = cfg.link.url
            if url is None:
                try:
                    self.child = ChildSim(cfg, list(args.sim_fault), truth_path,
                                          (["--map", args.sim_map] if args.sim_map else [])
                                          + [f"--wall={w}" for w in args.sim_wall],
                                          list(args.robot_variant))
                except (OSError, ConnectionError) as exc:
                    raise _SimDidNotStart(str(exc)) from exc
                url = self.child.url
                extra["truth_t0_clock"] = self.child.t_ready  # sim time 0 ~ its ready line
            extra["url"] = url
            connect = url_connector(cfg, url, clock)
        extra["truth_log"] = str(truth_path) if truth_path is not None else None
        if args.sim_map is not None:
            extra["sim_map"] = args.sim_map
            # the odometry frame (origin at the map's home) in the map frame, for the viewers
            extra["odometry_origin"] = [round(v, 6) for v in sim_start]
        if args.laser:
            connect = with_sim_laser(connect)
            extra["laser"] = dict(LASER_REQUEST)
        if args.robot_variant:
            extra["robot_variants"] = list(args.robot_variant)
        return clock, connect

    def close(self) -> None:
        if self.truth is not None:
            self.truth.close()
        if self.child is not None:
            self.child.close()


def run(args: argparse.Namespace) -> int:
    """``powerbot run``: the steps in order (module docstring); the exit code."""
    try:
        setup = _setup(args)
    except (ConfigError, ValueError) as exc:  # ValueError: a controller/estimator refusing
        print(f"powerbot run: config error: {exc}", file=sys.stderr)
        return EXIT_CONFIG
    cfg = setup.cfg
    # 2. the field log and the truth log beside it (neither is ever silently overwritten)
    truth_path = truth_log_path(cfg.log.path) if cfg.link.url is None and cfg.sim.truth_log \
        else None
    if truth_path is not None and truth_path.exists() and not cfg.log.force:
        print(f"powerbot run: {truth_path}: expected a new truth log, found an existing one; "
              "pass --force to replace it or choose another --log", file=sys.stderr)
        return EXIT_CONFIG
    try:
        flog = FieldLog(cfg.log.path, force=cfg.log.force, rotate_bytes=cfg.log.rotate_bytes,
                        packets=cfg.log.packets)
    except FieldLogError as exc:
        print(f"powerbot run: {exc}", file=sys.stderr)
        return EXIT_CONFIG
    stop = StopFlag()
    stop.install()
    progress = Progress() if cfg.log.progress and sys.stderr.isatty() else None
    robot = _Robot()
    try:
        try:
            clock, connect = robot.open(args, cfg, truth_path, setup.sim_start)
        except _SimDidNotStart as exc:
            flog.fault("connect_failed", f"embedded simulator did not start: {exc}")
            print(f"powerbot run: {exc}", file=sys.stderr)
            return EXIT_CONNECT
        # 4. the supervised run
        daemon = Daemon(cfg, clock=clock, connect=connect, reference=setup.reference,
                        make_controller=setup.make_controller,
                        make_velocity_source=setup.make_source, fieldlog=flog,
                        should_stop=stop, progress=progress, session_extra=robot.extra,
                        version=package_version(), resume_requested=stop.take_resume)
        try:
            outcome = daemon.run()
        except KeyboardInterrupt:
            if progress is not None:
                progress.done()
            print("powerbot run: interrupted twice: robot stopped, motors disabled",
                  file=sys.stderr)
            return EXIT_INTERRUPTED
        if progress is not None:
            progress.done()
        print(_summary_line(outcome, cfg, stop), file=sys.stderr)
        return outcome.code
    finally:
        stop.restore()
        flog.close()
        robot.close()


__all__ = ["EXIT_CONNECT", "HELP", "configure", "run"]
