"""``powerbot probe URL``: connect to a robot, print who it is and what it says, disconnect.

This module owns the ``probe`` subcommand (the protocol of ``app/cli.py``: ``HELP``,
``configure(parser)``, ``run(args) -> int``). It connects with :class:`arcos.client.ArcosClient`,
prints the SYNC2 identity, the parameters chosen, the CONFIG packet and ``--seconds`` of
decoded SIPs in SI units (JSON lines with ``--json``), then closes the session cleanly (VEL 0 +
RVEL 0, ENABLE 0, CLOSE). It never enables the motors and never commands motion.

Exit codes: 0 success; 1 no robot answered (one line naming the URL, what was tried and what
was heard); 2 the URL/device/permission problem (one line); 3 the link was lost mid-probe.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import sys
from collections.abc import Mapping
from typing import TYPE_CHECKING, TextIO

from .client import ArcosClient
from .errors import ArcosError, ConnectError, LinkLost, TransportError
from .transport import validate_url

if TYPE_CHECKING:
    from .units import RobotState

HELP = "connect to a robot, print its identity, CONFIG and decoded SIPs, disconnect"

EXIT_OK, EXIT_NO_ROBOT, EXIT_TRANSPORT, EXIT_LINK_LOST = 0, 1, 2, 3


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("url", metavar="URL",
                        help="robot link: a device or pty path (/dev/ttyUSB0) or tcp://host:port")
    parser.add_argument("--seconds", type=float, default=3.0, metavar="N",
                        help="how long to print SIPs (default 3)")
    parser.add_argument("--json", action="store_true", help="JSON lines on stdout")
    parser.add_argument("--baud", type=int, default=9600, metavar="B",
                        help="serial line speed to start at (default 9600, as ARIA)")
    parser.add_argument("--timeout", type=float, default=10.0, metavar="S",
                        help="give up the handshake after S seconds (default 10)")
    parser.add_argument("--no-baud-switch", action="store_true",
                        help="stay at --baud even if the robot offers HOSTBAUD switching")


def run(args: argparse.Namespace) -> int:
    out: TextIO = sys.stdout
    err: TextIO = sys.stderr
    try:
        validate_url(args.url)  # before anything is opened
        client = ArcosClient.open(args.url, baud=args.baud, connect_timeout_s=args.timeout,
                                  switch_baud=not args.no_baud_switch)
    except TransportError as exc:
        print(f"powerbot probe: {exc}", file=err)
        return EXIT_TRANSPORT
    try:
        with client:  # connects; closes on every exit path, SIGTERM included
            _emit_header(client, args.json, out)
            return _stream(client, args.seconds, args.json, out, err)
    except BrokenPipeError:  # `powerbot probe URL | head`: the reader left; we closed cleanly
        _silence_stdout()
        return EXIT_OK
    except ConnectError as exc:
        print(f"powerbot probe: {exc}", file=err)
        return EXIT_NO_ROBOT
    except LinkLost as exc:
        print(f"powerbot probe: link lost: {exc}", file=err)
        return EXIT_LINK_LOST
    except TransportError as exc:
        print(f"powerbot probe: {exc}", file=err)
        return EXIT_TRANSPORT
    except ArcosError as exc:
        print(f"powerbot probe: {exc}", file=err)
        return EXIT_NO_ROBOT


def _silence_stdout() -> None:
    import os

    try:
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
    except (OSError, ValueError):  # not a real file (e.g. captured in tests)
        pass


def _emit_header(client: ArcosClient, as_json: bool, out: TextIO) -> None:
    ident = _plain(client.identity)
    params = client.params
    cfg = _plain(client.config)
    pinfo = {"subclass": params.subclass if params is not None else None,
             "source": str(params.source or "") if params is not None else ""}
    if as_json:
        _jl(out, {"type": "identity", "url": client.url, "baud": client.baud, **(ident or {})})
        _jl(out, {"type": "params", **pinfo})
        _jl(out, {"type": "config", "present": cfg is not None, **(cfg or {})})
        return
    print(f"connected to {client.url}" + (f" at {client.baud} baud" if client.baud else ""),
          file=out)
    if ident:
        print("identity: " + "  ".join(f"{k}={v}" for k, v in ident.items()), file=out)
    print(f"params: {pinfo['subclass']} ({pinfo['source']})", file=out)
    if cfg is None:
        print("config: (the robot sent no CONFIG packet)", file=out)
    else:
        items = [f"{k}={v}" for k, v in cfg.items() if v is not None]
        print("config:", file=out)
        for i in range(0, len(items), 6):
            print("  " + "  ".join(items[i:i + 6]), file=out)


def _stream(client: ArcosClient, seconds: float, as_json: bool, out: TextIO,
            err: TextIO) -> int:
    n = 0
    t_first: float | None = None
    for st in client.stream(seconds):
        n += 1
        if t_first is None:
            t_first = st.t_s
        rel = st.t_s - t_first
        if as_json:
            _jl(out, {"type": "sip", "dt_s": round(rel, 6), **_state_dict(st)})
        else:
            print(_state_line(st, rel), file=out)
        out.flush()
    s = client.stats
    summary = {"type": "summary", "sips": n, "seconds": seconds,
               "rate_hz": round(n / seconds, 3) if seconds > 0 else None,
               "rx_bytes": s.rx_bytes, "rx_packets": s.rx_packets, "tx_packets": s.tx_packets,
               "rx_rejected": {k: v for k, v in s.rx_rejected.items() if v},
               "keepalives": s.keepalives}
    if as_json:
        _jl(out, summary)
    else:
        print(f"summary: {n} SIPs in {seconds:g} s, rx {s.rx_bytes} bytes / "
              f"{s.rx_packets} packets, rejected {summary['rx_rejected'] or 'none'}, "
              f"tx {s.tx_packets} packets", file=out)
    return EXIT_OK


def _state_dict(st: RobotState) -> dict[str, object]:
    d: dict[str, object] = {}
    for f in dataclasses.fields(st):
        if f.name == "sip":
            continue
        v = getattr(st, f.name)   # every field of the dataclass, by name
        if isinstance(v, dict):
            v = {str(k): _num(x) for k, x in sorted(v.items())}
        d[f.name] = _num(v)
    if st.sip is not None:
        d["sip_type"] = st.sip.type
    return d


def _state_line(st: RobotState, rel: float) -> str:
    def f(v: float | None, fmt: str) -> str:
        return "?" if v is None else format(v, fmt)

    stall = ("L" if st.stall_left else "-") + ("R" if st.stall_right else "-")
    return (f"sip +{rel:7.3f}s  x={f(st.x_m, '.3f')} m  y={f(st.y_m, '.3f')} m  "
            f"th={math.degrees(st.th_rad):7.2f} deg  v={f(st.v_m_s, '.3f')} m/s  "
            f"w={f(st.w_rad_s, '.3f')} rad/s  L={f(st.left_m_s, '.3f')} "
            f"R={f(st.right_m_s, '.3f')} "
            f"m/s  batt={f(st.battery_v, '.1f')} V  motors={'on' if st.motors_enabled else 'off'}"
            f"  estop={'YES' if st.estop else 'no'}  stall={stall}  "
            f"bump={st.bumpers_front}/{st.bumpers_rear}  sonar={len(st.sonar_m)}")


def _plain(obj: object) -> dict[str, object] | None:
    if obj is None:
        return None
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        return {f.name: _num(getattr(obj, f.name))   # the dataclass's fields, by name
                for f in dataclasses.fields(obj)}
    return {"value": repr(obj)}


def _num(v: object) -> object:
    if isinstance(v, float) and not math.isfinite(v):
        return None
    if isinstance(v, (bytes, bytearray)):
        return v.hex()
    if isinstance(v, tuple):
        return [_num(x) for x in v]
    return v


def _jl(out: TextIO, obj: Mapping[str, object]) -> None:
    out.write(json.dumps(obj, separators=(",", ":")) + "\n")
