"""``powerbot sim``: serve a simulated PowerBot on a pty or a TCP port until SIGINT/SIGTERM.

Owns the subcommand (``HELP``, ``configure(parser)``, ``run(args)``, the protocol of
``control.cli``): builds plant, firmware, world, faults and truth log from the options,
serves with ``sim.serve``, and prints exactly one JSON line on stdout when ready, e.g.
``{"event": "ready", "pty": "/dev/pts/5", "link": "/tmp/robot", ...}`` or
``{"event": "ready", "tcp": "127.0.0.1:40123", ...}`` (port 0 = ephemeral; the real port is
reported). Everything else goes to the structlog event stream on stderr. Exit status 0 after
SIGINT/SIGTERM; 2 for bad options.
"""

from __future__ import annotations

import argparse
import json
import math
import signal
import sys
from types import FrameType

import structlog

__all__ = ["HELP", "configure", "run"]

HELP = "serve a simulated PowerBot (ARCOS firmware over real dynamics) on a pty or TCP"

log = structlog.get_logger(__name__)


def _pose(text: str) -> tuple[float, float, float]:
    try:
        x, y, th = (float(v) for v in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"expected X_M,Y_M,TH_DEG (three numbers), found {text!r}") from None
    return x, y, math.radians(th)


def configure(parser: argparse.ArgumentParser) -> None:
    g = parser.add_argument_group("link")
    g.add_argument("--tcp", metavar="HOST:PORT", nargs="?", const="127.0.0.1:8101",
                   help="listen on TCP instead of a pty (default 127.0.0.1:8101 like "
                        "MobileSim; port 0 = ephemeral)")
    g.add_argument("--link", metavar="PATH",
                   help="keep a symlink PATH -> the pty (like socat's link=)")
    g.add_argument("--speed", type=float, default=1.0,
                   help="simulated seconds per wall second (default 1.0 = real time)")
    r = parser.add_argument_group("robot")
    r.add_argument("--name", default="PowerBotSim",
                   help="SYNC2/CONFIG robot name (\"MobileSim\" makes ARIA take its simulator "
                        "paths; default PowerBotSim)")
    r.add_argument("--robot-class", default="Pioneer", help="robot class (default Pioneer)")
    r.add_argument("--subclass", default="powerbot",
                   help="robot subclass; selects the conversion factors (default powerbot)")
    r.add_argument("--serial", default="PBSIM", help="CONFIG serial number (\"SIM\" = simulator)")
    r.add_argument("--sip-cycle", type=float, default=0.1, metavar="S",
                   help="SIP period in seconds (default 0.1)")
    r.add_argument("--watchdog", type=float, default=2.0, metavar="S",
                   help="stop the robot after S seconds without a client packet (default 2)")
    r.add_argument("--no-sip-tail", action="store_true",
                   help="end SIPs after DIGOUT (AROS-era layout)")
    r.add_argument("--sonar-per-sip", type=int, default=32, metavar="N",
                   help="sonar readings per SIP, 0..32 (default 32)")
    r.add_argument("--battery", type=float, default=24.0, metavar="V",
                   help="nominal battery voltage (default 24.0)")
    r.add_argument("--firmware-quirks", metavar="NAME,...", default="",
                   help="deliberate deviations, for proving `powerbot conform` can fail: "
                        "moves-without-enable, watchdog-warns-only (both as MobileSim), "
                        "accepts-bad-checksum, ignores-bare-open, ignores-setv, ignores-estop "
                        "(docs/sim.md)")
    p = parser.add_argument_group("physics and world")
    p.add_argument("--physics", default="default",
                   help="physics: a preset name (any etc/sim/ file, e.g. default, powerbot-hw, "
                        "seed-literal) or a YAML PATH (default: default)")
    p.add_argument("--pose", type=_pose, default=None, metavar="X_M,Y_M,TH_DEG",
                   help="initial true axle pose, odometry the same (metres, metres, degrees; "
                        "--pose=-1,... for a negative x); default the map's RobotHome with "
                        "odometry at 0,0,0 as in MobileSim, else 0,0,0")
    p.add_argument("--map", metavar="FILE.map|NAME",
                   help="load an ARIA map (2D-Map; a path, or the name of one in etc/maps/, "
                        "e.g. corridor-rooms): LINES become walls, DATA points small "
                        "obstacles, Cairn RobotHome the start pose")
    p.add_argument("--wall", action="append", default=[], metavar="X0,Y0,X1,Y1",
                   help="add a solid wall segment: sonar, bumpers, collision (metres; repeatable; "
                        "write --wall=-1,... when the first number is negative)")
    p.add_argument("--seed", type=int, default=0, help="seed for plant noise and faults")
    las = parser.add_argument_group("laser (streamed when a client enables it, spec 9.5)")
    las.add_argument("--no-laser", action="store_true",
                     help="no simulated laser: commands 35-38 and 230-233 are ignored")
    las.add_argument("--laser-noise", type=float, default=0.0, metavar="M",
                     help="Gaussian range noise, standard deviation in metres (default 0)")
    las.add_argument("--laser-range", type=float, default=32.0, metavar="M",
                     help="maximum laser range in metres (default 32)")
    from .variants import help_text

    p.add_argument("--robot-variant", action="append", default=[], metavar="KIND[:VALUE]",
                   help="make the robot differ from the model (repeatable or comma-separated; "
                        "docs/sim.md 'Robot variants'): " + help_text().replace("%", "%%"))
    f = parser.add_argument_group("faults and logs")
    f.add_argument("--fault", action="append", default=[], metavar="SPEC",
                   help="inject a fault, e.g. drop:0.05, corrupt:0.01, delay:0.2, "
                        "sip-blackout:5@10, hangup@12, stall-left@3, estop@4, battery-low@2 "
                        "(repeatable)")
    f.add_argument("--truth-log", metavar="PATH",
                   help="write ground truth (true pose, wheel rates, torques) as JSON lines")
    f.add_argument("--truth-period", type=float, default=0.01, metavar="S",
                   help="truth-log sample period in simulated seconds (default 0.01)")


def run(args: argparse.Namespace) -> int:
    from ._wire import Conversions
    from .errors import SimError
    from .faults import FaultError, FaultInjector
    from .firmware import (
        Firmware,
        FirmwareConfig,
        FirmwareError,
        load_firmware_params,
        parse_quirks,
    )
    from .laser import LaserConfig, SimLaser
    from .lockstep import make_plant
    from .mapfile import load_map
    from .serve import PtyEndpoint, ScaledClock, ServeError, Server, TcpEndpoint, parse_hostport
    from .truthlog import TruthLog
    from .world import Bumpers, World, WorldError, parse_wall, sonar_units

    try:
        cfg = FirmwareConfig(name=args.name, robot_class=args.robot_class,
                             subclass=args.subclass, serial=args.serial,
                             sip_cycle_s=args.sip_cycle, watchdog_s=args.watchdog,
                             sip_tail=not args.no_sip_tail, sonar_per_sip=args.sonar_per_sip,
                             nominal_battery_v=args.battery,
                             quirks=parse_quirks(args.firmware_quirks))
        walls = [parse_wall(w) for w in args.wall]
        world_map = load_map(args.map) if args.map else None
        from .lockstep import variant_faults
        from .variants import parse_variants

        parse_variants(args.robot_variant)
        faults = FaultInjector([*args.fault, *variant_faults(args.robot_variant)],
                               seed=args.seed)
        clock = ScaledClock(args.speed)
        hostport = parse_hostport(args.tcp) if args.tcp is not None else None
    except (FirmwareError, WorldError, FaultError, ServeError, ValueError) as exc:
        print(f"powerbot sim: {exc}", file=sys.stderr)
        return 2
    pose = args.pose
    odometry_at_zero = False
    if world_map is not None:
        walls = world_map.walls() + walls
        if pose is None:
            # MobileSim: the robot stands at the map's home, its odometry starts at 0, 0, 0
            pose = world_map.start_pose()
            odometry_at_zero = True
    if pose is None:
        pose = (0.0, 0.0, 0.0)
    params = load_firmware_params(cfg.subclass)
    try:
        plant = make_plant(args.physics, initial_pose=pose, seed=args.seed,
                           dist_conv_mm=Conversions.from_params(params).dist_conv_mm,
                           variants=args.robot_variant, sip_cycle_s=cfg.sip_cycle_s)
    except SimError as exc:  # an unknown preset, a missing or malformed physics file
        print(f"powerbot sim: --physics: {exc}", file=sys.stderr)
        return 2
    if odometry_at_zero:
        plant.reset_odometry()
    world = World(sonar=sonar_units(params, cfg.subclass),
                  bumpers=Bumpers.from_params(params)).with_walls(walls)
    try:
        truth: TruthLog | None = TruthLog.open(args.truth_log, args.truth_period) \
            if args.truth_log else None
    except OSError as exc:
        print(f"powerbot sim: --truth-log {args.truth_log}: {exc}", file=sys.stderr)
        return 2
    try:
        laser = None if args.no_laser else SimLaser(LaserConfig.from_params(
            params, noise_m=args.laser_noise, max_range_m=args.laser_range), seed=args.seed)
    except ValueError as exc:
        print(f"powerbot sim: --laser-noise/--laser-range: {exc}", file=sys.stderr)
        return 2
    firmware = Firmware(plant, cfg, params=params, world=world,
                        on_tick=truth.on_tick if truth else None, start=clock.now(),
                        laser=laser)
    try:
        if hostport is not None:
            endpoint: TcpEndpoint | PtyEndpoint = TcpEndpoint(*hostport)
        else:
            endpoint = PtyEndpoint(args.link)
    except ServeError as exc:
        print(f"powerbot sim: {exc}", file=sys.stderr)
        return 2
    server = Server(firmware, endpoint, clock=clock, faults=faults)

    def _stop(signum: int, frame: FrameType | None) -> None:
        server.stop()

    old = {s: signal.signal(s, _stop) for s in (signal.SIGINT, signal.SIGTERM)}
    ready = {"event": "ready", **endpoint.describe(), "name": cfg.name,
             "subclass": cfg.subclass, "sip_cycle_s": cfg.sip_cycle_s, "speed": args.speed,
             "quirks": sorted(cfg.quirks), "robot_variants": list(args.robot_variant),
             "pose": [round(pose[0], 4), round(pose[1], 4), round(math.degrees(pose[2]), 3)],
             "odometry_at_zero": odometry_at_zero}
    if world_map is not None:
        ready.update(world_map.describe())
    print(json.dumps(ready), flush=True)
    log.info("sim_ready", **{k: v for k, v in ready.items() if k != "event"})
    try:
        server.serve_forever()
    finally:
        for s, h in old.items():
            signal.signal(s, h)
        server.close()
        if truth:
            truth.close()
        log.info("sim_stopped", t_s=round(firmware.now, 3), sessions=firmware.stats.sessions,
                 sips=firmware.stats.sips, rx_packets=firmware.stats.rx_packets,
                 rejected=dict(firmware.decoder.rejected), faults=faults.counts)
    return 0
