"""``powerbot replay LOG.jsonl``: a recorded robot, and offline re-estimation over field logs.

Owns two uses of a field log's ``rx`` records (docs/log-format.md):

- ``--as-robot [--link PATH | --tcp HOST:PORT]``: serve the logged robot-side packets on a
  pty or a TCP socket. :class:`RecordedRobot` is the sans-IO core (bytes and time in, bytes
  out): it answers the client's SYNC0/SYNC1/SYNC2 with the logged handshake replies, a CONFIG
  request with the logged CONFIG packet, and after OPEN streams the logged SIPs (and any
  other logged packets) with their original relative timing; CLOSE ends the stream and
  returns to the sync wait, so clients can connect again. Enough for ``powerbot probe`` and
  for testing clients against field data. Commands from the client are decoded, counted
  and otherwise ignored (the recording cannot react to them).
- ``--estimate KIND``: rebuild the SI states from the logged SIPs, run a velocity source over
  them offline, and compare with the logged measurements and estimates, and with the
  simulator's ground truth when a truth log sits beside the field log.

Imports: ``arcos`` (codec, constants, packets, params, units), ``control`` siblings, stdlib.
"""

from __future__ import annotations

import argparse
import bisect
import json
import math
import pathlib
import signal
import sys
from dataclasses import dataclass, field
from types import FrameType
from typing import TYPE_CHECKING

from powerbot.app.config import VELOCITY_SOURCES
from powerbot.app.errors import AppError
from powerbot.app.fieldlog import FieldLogError, LogContents, read_log
from powerbot.arcos.constants import Command, PacketType

if TYPE_CHECKING:
    from powerbot.arcos.units import RobotState
    from powerbot.sim.serve import PtyEndpoint, TcpEndpoint

HELP = "replay a field log: serve it as a recorded robot, or re-run a velocity estimator on it"

_SYNC_TYPES = (PacketType.SYNC0, PacketType.SYNC1, PacketType.SYNC2)


class ReplayError(AppError):
    """The log cannot be replayed (no packets recorded, no handshake, ...)."""


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("log", metavar="LOG.jsonl")
    mode = parser.add_mutually_exclusive_group(required=True)
    mode.add_argument("--as-robot", action="store_true",
                      help="serve the recorded robot-side packets to a client")
    mode.add_argument("--estimate", metavar="KIND", choices=VELOCITY_SOURCES,
                      help="re-run a velocity source offline over the logged SIPs; KIND is one "
                           f"of {', '.join(VELOCITY_SOURCES)}")
    where = parser.add_mutually_exclusive_group()
    where.add_argument("--link", metavar="PATH",
                       help="--as-robot on a new pty, with a symlink at PATH")
    where.add_argument("--tcp", metavar="HOST:PORT",
                       help="--as-robot listening on TCP (port 0: any free port)")
    parser.add_argument("--speed", type=float, default=1.0,
                        help="--as-robot time scale (2 = twice as fast; default 1)")
    parser.add_argument("--sessions", type=int, default=0, metavar="N",
                        help="--as-robot: exit after N client sessions (0: until SIGINT)")
    parser.add_argument("--truth", metavar="PATH", help="--estimate: ground-truth log "
                        "(default: LOG's .truth.jsonl beside it, if present)")
    parser.add_argument("--json", action="store_true", help="--estimate: print JSON")


# ------------------------------------------------------------------ the recording

@dataclass(frozen=True, slots=True)
class Recording:
    """The robot side of a logged session.

    Attributes:
        sync_replies: type byte (0, 1, 2) -> the logged packet bytes.
        config: the logged CONFIG packet, if any.
        stream: ``(t, bytes)`` for every other robot packet, in order, t in log seconds.
    """

    sync_replies: dict[int, bytes]
    config: bytes | None
    stream: list[tuple[float, bytes]] = field(default_factory=list)


def recording_from_log(contents: LogContents) -> Recording:
    """Split the ``rx`` records into handshake replies, CONFIG and the timed stream.

    Raises:
        ReplayError: no ``rx`` records, or no SYNC0/SYNC1/SYNC2 replies among them.
    """
    rx = contents.of("rx")
    if not rx:
        raise ReplayError("expected rx packet records (log.packets: true), found none")
    sync: dict[int, bytes] = {}
    config: bytes | None = None
    stream: list[tuple[float, bytes]] = []
    for r in rx:
        raw = bytes.fromhex(r["hex"])
        ptype = raw[3] if len(raw) > 3 else -1
        if ptype in _SYNC_TYPES and not stream:
            sync.setdefault(ptype, raw)
        elif ptype == PacketType.CONFIG:
            if config is None:
                config = raw
        elif ptype in _SYNC_TYPES:
            continue  # a later handshake (reconnect): the stream carries on
        else:
            stream.append((float(r["t"]), raw))
    missing = [n for n in _SYNC_TYPES if n not in sync]
    if missing:
        raise ReplayError(f"expected the logged replies to SYNC0, SYNC1 and SYNC2, found no "
                          f"reply to SYNC{', SYNC'.join(map(str, missing))}")
    return Recording(sync, config, stream)


class RecordedRobot:
    """Sans-IO recorded robot: ``receive(data, now) -> bytes`` and ``due(now) -> bytes``.

    Args:
        recording: what to play.
        speed: time scale for the stream (2.0 plays twice as fast).
    """

    def __init__(self, recording: Recording, speed: float = 1.0) -> None:
        from powerbot.arcos.codec import Decoder

        if not speed > 0:
            raise ValueError(f"speed: expected > 0, found {speed!r}")
        self.rec = recording
        self.speed = speed
        self.decoder = Decoder()
        self.open = False
        self.sessions = 0          # completed sessions (OPEN ... CLOSE or stream end)
        self.commands: dict[int, int] = {}
        self._start = 0.0
        self._i = 0
        self.finished = False      # the stream of the current session ran out
        self._sync = 0             # handshake progress: 0 none, 1/2/3 after SYNC0/1/2

    def receive(self, data: bytes, now: float) -> bytes:
        """Client bytes in; the replies to send at once out."""
        out = bytearray()
        for pkt in self.decoder.feed(data, now):
            cmd = pkt.type
            self.commands[cmd] = self.commands.get(cmd, 0) + 1
            if not self.open:
                if cmd == Command.SYNC0:
                    self._sync = 1
                    out += self.rec.sync_replies[0]
                elif cmd == Command.SYNC1 and (self._sync < 3 and not pkt.payload):
                    self._sync = max(self._sync, 2)
                    out += self.rec.sync_replies[1]
                elif cmd == Command.SYNC2 and not pkt.payload:
                    self._sync = 3
                    out += self.rec.sync_replies[2]
                elif cmd == Command.OPEN:
                    self._open(now)
                elif cmd == Command.CONFIG and self.rec.config is not None:
                    out += self.rec.config
                continue
            if cmd == Command.CLOSE:
                self.close_session()
            elif cmd == Command.CONFIG and self.rec.config is not None:
                out += self.rec.config
        return bytes(out)

    def _open(self, now: float) -> None:
        self.open = True
        self.finished = False
        self._start = now
        self._i = 0

    def close_session(self) -> None:
        """CLOSE, or the client gone: back to the sync wait (a new client starts afresh)."""
        self._sync = 0
        if self.open:
            self.open = False
            self.sessions += 1

    def next_due(self) -> float:
        """When the next stream packet is due (inf when none)."""
        if not self.open or self._i >= len(self.rec.stream):
            return math.inf
        t0 = self.rec.stream[0][0]
        return self._start + (self.rec.stream[self._i][0] - t0) / self.speed

    def due(self, now: float) -> bytes:
        """Stream packets due by ``now``."""
        out = bytearray()
        while self.next_due() <= now:
            out += self.rec.stream[self._i][1]
            self._i += 1
        if self.open and self._i >= len(self.rec.stream) and not self.finished:
            self.finished = True
        return bytes(out)


# ------------------------------------------------------------------ serving

class _Served:
    """:class:`RecordedRobot` as the simulator's :class:`sim.serve.Server` serves a robot
    (``sim.serve.ServedRobot``): the same pty and TCP endpoints as ``powerbot sim``."""

    def __init__(self, robot: RecordedRobot) -> None:
        self.robot = robot
        self._out: list[bytes] = []

    def receive(self, data: bytes, now: float) -> None:
        reply = self.robot.receive(data, now)
        if reply:
            self._out.append(reply)

    def poll_packets(self, now: float) -> list[bytes]:
        out, self._out = self._out, []
        due = self.robot.due(now)
        return [*out, due] if due else out

    def next_due(self) -> float:
        return -math.inf if self._out else self.robot.next_due()

    def quiescent(self) -> bool:
        return not self._out and not self.robot.open

    def skip_idle(self, now: float) -> None:
        pass

    def connection_lost(self) -> None:
        """The TCP client went: its session ends, the next one starts from the sync wait."""
        self.robot.close_session()
        self.robot.decoder.reset()

    def take_baud_request(self) -> None:
        return None


def _done(robot: RecordedRobot, sessions: int) -> bool:
    return bool(sessions) and (robot.sessions >= sessions
                               or (robot.finished and robot.sessions + 1 >= sessions))


def _serve(robot: RecordedRobot, endpoint: PtyEndpoint | TcpEndpoint, sessions: int) -> int:
    from powerbot.sim.serve import ScaledClock, Server

    server = Server(_Served(robot), endpoint, clock=ScaledClock(), max_wait_s=0.2)
    try:
        while not _done(robot, sessions):
            server.step()
        return 0
    finally:
        server.close()


def _serve_pty(robot: RecordedRobot, link: str | None, sessions: int) -> int:
    from powerbot.sim.serve import PtyEndpoint

    ep = PtyEndpoint(link)
    print(json.dumps({"pty": ep.path, "link": ep.link}), flush=True)
    return _serve(robot, ep, sessions)


def _serve_tcp(robot: RecordedRobot, hostport: str, sessions: int) -> int:
    from powerbot.sim.serve import TcpEndpoint

    host, _, port_s = hostport.rpartition(":")
    try:
        port = int(port_s)
    except ValueError:
        print(f"powerbot replay: --tcp: expected HOST:PORT, found {hostport!r}", file=sys.stderr)
        return 2
    ep = TcpEndpoint(host or "127.0.0.1", port)
    print(json.dumps({"tcp": f"{ep.host}:{ep.port}", "host": ep.host, "port": ep.port}),
          flush=True)
    return _serve(robot, ep, sessions)


# ------------------------------------------------------------------ --estimate

def states_from_log(contents: LogContents) -> list[RobotState]:
    """The logged SIPs as SI ``RobotState`` s (``t_s`` = log time), with the robot
    parameters chosen by the logged identity's subclass."""
    from powerbot.arcos.codec import Decoder
    from powerbot.arcos.packets import Sip, decode_packet
    from powerbot.arcos.params import load_robot_params
    from powerbot.arcos.units import OdometryUnwrapper, sip_to_state

    ident = (contents.session or {}).get("identity") or {}
    params = load_robot_params(ident.get("subclass"))
    unwrap = OdometryUnwrapper()
    dec = Decoder()
    states = []
    for r in contents.of("rx"):
        if r.get("type") not in ("SIP_STOPPED", "SIP_MOVING"):
            continue
        for pkt in dec.feed(bytes.fromhex(r["hex"])):
            sip = decode_packet(pkt)
            if isinstance(sip, Sip):
                states.append(sip_to_state(sip, params, unwrap, float(r["t"])))
    return states




#: ``estimate``'s result (JSON: numbers, names, and per-wheel ``{right, left}`` RMS tables)
Estimate = dict[str, object]


def _interp(ts: list[float], vs: list[float], t: float) -> float:
    i = bisect.bisect_left(ts, t)
    if i <= 0:
        return vs[0]
    if i >= len(ts):
        return vs[-1]
    t0, t1 = ts[i - 1], ts[i]
    a = (t - t0) / (t1 - t0) if t1 > t0 else 0.0
    return vs[i - 1] + a * (vs[i] - vs[i - 1])


def _rms(xs: list[float]) -> float | None:
    xs = [x for x in xs if math.isfinite(x)]
    return math.sqrt(sum(x * x for x in xs) / len(xs)) if xs else None


def estimate(contents: LogContents, kind: str, truth_path: pathlib.Path | None,
             settle_s: float = 2.0) -> Estimate:
    """Re-run velocity source ``kind`` over the logged SIPs and compare.

    Errors are RMS over samples with log time ``>= settle_s`` (the estimator's own
    convergence), in rad/s, per wheel: against the SIP's measured wheel rates, against the
    logged estimates (nearest tick at or after the SIP), and against the truth.
    """
    from powerbot.control.velocity import make_velocity_source
    from powerbot.model.robot import PhysicalParams

    p = PhysicalParams()
    # as the daemon builds it: estimators take the SIPs on the robot's SIP grid
    # (control.velocity.SipTimestamps), the cycle from the logged CONFIG (ms)
    sess = contents.session or {}
    rc = sess.get("robot_config") or {}
    cycle_ms = rc.get("sip_cycle_ms") if isinstance(rc, dict) else None
    cycle = float(cycle_ms) / 1000.0 if isinstance(cycle_ms, (int, float)) and cycle_ms > 0 \
        else 0.1
    src = make_velocity_source(kind, wheel_radius_m=p.wheel_radius_m,
                               half_track_m=p.half_track_m,
                               sip_cycle_s=cycle if kind != "sip" else None)
    states = states_from_log(contents)
    ticks = contents.of("tick")
    if ticks:  # online, the source saw the SIPs from the first tick's on (reset at loop start)
        age = ticks[0].get("state_age")
        t_first = float(ticks[0]["t"]) - (float(age) if isinstance(age, (int, float)) else 0.0)
        states = [st for st in states if st.t_s >= t_first - 1e-6]
    if not states:
        raise ReplayError("expected logged SIPs (rx records of type SIP_*), found none")
    tick_t = [float(r["t"]) for r in ticks]
    session = contents.session or {}
    truth = None
    if truth_path is not None and truth_path.exists():
        from powerbot.app.report import truth_wheel_rates

        t0 = session.get("truth_t0_s")
        truth = truth_wheel_rates(truth_path, float(t0) if isinstance(t0, (int, float))
                                   else 0.0)
    r_wheel = p.wheel_radius_m
    errs: dict[str, list[float]] = {k: [] for k in (
        "meas_r", "meas_l", "logged_r", "logged_l", "truth_r", "truth_l")}
    n = 0
    for st in states:
        w_r, w_l = src.update(st)
        if st.t_s < settle_s:
            continue
        n += 1
        errs["meas_r"].append(w_r - st.right_m_s / r_wheel)
        errs["meas_l"].append(w_l - st.left_m_s / r_wheel)
        if ticks:
            i = bisect.bisect_left(tick_t, st.t_s)
            if i < len(ticks) and tick_t[i] - st.t_s < 0.2:
                rec = ticks[i]
                if isinstance(rec.get("wr_est"), (int, float)):
                    errs["logged_r"].append(w_r - rec["wr_est"])
                    errs["logged_l"].append(w_l - rec["wl_est"])
        if truth is not None:
            errs["truth_r"].append(w_r - _interp(truth[0], truth[1], st.t_s))
            errs["truth_l"].append(w_l - _interp(truth[0], truth[2], st.t_s))
    logged_kind = ((session.get("config") or {}).get("run") or {}).get("velocity_source")
    return {
        "kind": kind, "logged_kind": logged_kind, "sips": len(states), "compared": n,
        "settle_s": settle_s,
        "rms_vs_measured_rad_s": {"right": _rms(errs["meas_r"]), "left": _rms(errs["meas_l"])},
        "rms_vs_logged_estimate_rad_s": {"right": _rms(errs["logged_r"]),
                                         "left": _rms(errs["logged_l"])},
        "rms_vs_truth_rad_s": ({"right": _rms(errs["truth_r"]), "left": _rms(errs["truth_l"])}
                               if truth is not None else None),
        "truth_log": str(truth_path) if truth is not None else None,
    }


def _print_estimate(res: Estimate) -> None:
    def f(d: object) -> str:
        if not isinstance(d, dict):
            return "n/a"
        return "  ".join(f"{k} {v:.4f}" if isinstance(v, float) else f"{k} n/a"
                         for k, v in d.items())
    print(f"velocity source {res['kind']} over {res['sips']} logged SIPs "
          f"({res['compared']} after {res['settle_s']:g} s); logged source: "
          f"{res['logged_kind']}")
    print(f"  RMS vs SIP-measured wheel rates (rad/s): {f(res['rms_vs_measured_rad_s'])}")
    print(f"  RMS vs logged estimate        (rad/s): {f(res['rms_vs_logged_estimate_rad_s'])}")
    print(f"  RMS vs simulator truth        (rad/s): {f(res['rms_vs_truth_rad_s'])}")


def run(args: argparse.Namespace) -> int:
    log_path = pathlib.Path(args.log)
    try:
        contents = read_log(log_path)
    except FieldLogError as exc:
        print(f"powerbot replay: {exc}", file=sys.stderr)
        return 2
    if contents.torn is not None:
        print(f"powerbot replay: {log_path}: skipped a torn last line", file=sys.stderr)
    try:
        if args.estimate:
            from powerbot.app.report import truth_path_for

            tp = pathlib.Path(args.truth) if args.truth else truth_path_for(log_path)
            res = estimate(contents, args.estimate, tp)
            if args.json:
                print(json.dumps(res))
            else:
                _print_estimate(res)
            return 0
        robot = RecordedRobot(recording_from_log(contents), speed=args.speed)
    except (ReplayError, ValueError) as exc:
        print(f"powerbot replay: {log_path}: {exc}", file=sys.stderr)
        return 2
    def _term(_signum: int, _frame: FrameType | None) -> None:
        raise KeyboardInterrupt

    old = signal.signal(signal.SIGTERM, _term)
    try:
        if args.tcp:
            return _serve_tcp(robot, args.tcp, args.sessions)
        return _serve_pty(robot, args.link, args.sessions)
    except KeyboardInterrupt:
        return 0
    finally:
        signal.signal(signal.SIGTERM, old)
