"""``powerbot conform URL``: judge any ARCOS robot or simulator against the protocol reference.

Owns the subcommand (``HELP``, ``configure``, ``run``; the protocol of ``control.cli``): the
options, the human table and one-line verdict, the ``--json`` document, and ``--report DIR``
(``report.md`` plus the run's raw packets as a field log, ``packets.jsonl``, in the format of
docs/log-format.md). The checks and the bench are ``arcos.conform``; docs/conform.md lists
every check id, its level and section, and the JSON format.

Exit codes: 0 every *must* check passes; 1 a *must* check fails or errs; 2 usage (bad URL,
unknown ``--only`` id, bad baud); 3 nothing answers at URL.
"""

from __future__ import annotations

import argparse
import contextlib
import datetime
import json
import pathlib
import signal
import sys
import threading
import time
from collections.abc import Iterator, Sequence
from dataclasses import asdict
from typing import TextIO

from powerbot.app.fieldlog import FieldLog, FieldLogError
from powerbot.arcos.clock import MonotonicClock
from powerbot.arcos.conform import CHECKS, CheckResult, Result, Summary, summarize
from powerbot.arcos.conform import checks as _checks  # noqa: F401 (registers the checks)
from powerbot.arcos.conform.bench import Bench, WireRecord
from powerbot.arcos.conform.core import Check, ConformError, select
from powerbot.arcos.constants import frame_command_names as command_name
from powerbot.arcos.constants import packet_type_name
from powerbot.arcos.errors import ConnectError, LinkLost, TransportError
from powerbot.arcos.transport import Transport, open_transport, validate_url

HELP = "run the ARCOS conformance suite against a robot or simulator (docs/conform.md)"

EXIT_OK, EXIT_FAIL, EXIT_USAGE, EXIT_NO_ROBOT = 0, 1, 2, 3
JSON_SCHEMA = "powerbot.conform/1"


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("url", metavar="URL", nargs="?",
                        help="robot link: a device or pty path (/dev/ttyUSB0) or tcp://host:port")
    parser.add_argument("--json", action="store_true",
                        help="write one JSON document on stdout instead of the table")
    parser.add_argument("--only", metavar="ID,...",
                        help="run only these check ids (a prefix ending in '.', e.g. cmd., "
                             "runs a group)")
    parser.add_argument("--allow-motion", action="store_true",
                        help="run the checks that move the robot (small bounded motions; "
                             "wheels off the ground or a clear area)")
    parser.add_argument("--allow-long-drive", action="store_true",
                        help="also run the checks that drive tens of metres (position "
                             "counter wrap); wheels off the ground only")
    parser.add_argument("--baud", type=int, default=9600, metavar="N",
                        help="serial line speed to start at (default 9600, as ARIA)")
    parser.add_argument("--report", metavar="DIR",
                        help="also write DIR/report.md and the raw packets DIR/packets.jsonl")
    parser.add_argument("--timeout", type=float, default=10.0, metavar="S",
                        help="handshake limit of each session (default 10 s)")
    parser.add_argument("--list", action="store_true", help="list the checks and exit")


def run(args: argparse.Namespace) -> int:
    out: TextIO = sys.stdout
    err: TextIO = sys.stderr
    if args.list:
        for c in CHECKS:
            flag = " (motion)" if c.motion else ""
            print(f"{c.id:32s} {c.level.value:6s} {c.section:14s} {c.title}{flag}", file=out)
        return EXIT_OK
    if not args.url:
        print("powerbot conform: no URL given (a device or pty path, or tcp://host:port)",
              file=err)
        return EXIT_USAGE
    try:
        validate_url(args.url)  # the URL's form before anything else
    except TransportError as exc:
        print(f"powerbot conform: {exc}", file=err)
        return EXIT_USAGE
    try:
        chosen = select(CHECKS, args.only.split(",") if args.only else None)
    except ConformError as exc:
        print(f"powerbot conform: {exc}", file=err)
        return EXIT_USAGE
    if not chosen:
        print("powerbot conform: --only selects no check", file=err)
        return EXIT_USAGE
    if args.timeout <= 0:
        print(f"powerbot conform: --timeout: expected a positive number of seconds, found "
              f"{args.timeout}", file=err)
        return EXIT_USAGE
    url: str = args.url
    baud: int = args.baud

    def open_link() -> Transport:
        return open_transport(url, baud=baud)

    device = "://" not in url
    # one link for the whole run (arcos.conform.bench): opened by discover(), lent to every
    # check, closed by bench.close() on every exit path (SIGTERM included)
    bench = Bench(open_link, clock=MonotonicClock(), url=url, allow_motion=args.allow_motion,
                  allow_long_drive=args.allow_long_drive,
                  warn_motion=(lambda line: print(f"powerbot conform: WARNING: moving the "
                                                  f"robot on {url}: {line}", file=err,
                                                  flush=True)) if device else None,
                  connect_timeout_s=args.timeout)
    with _sigterm_exits(bench), bench:
        return _run_bench(bench, args, chosen, out, err)


def _run_bench(bench: Bench, args: argparse.Namespace, chosen: list[Check], out: TextIO,
               err: TextIO) -> int:
    url: str = args.url
    t0 = time.monotonic()
    started = datetime.datetime.now(datetime.UTC)
    try:
        bench.discover()
    except ConnectError as exc:
        print(f"powerbot conform: {exc}", file=err)
        return EXIT_NO_ROBOT
    except TransportError as exc:
        print(f"powerbot conform: {exc}", file=err)
        return EXIT_NO_ROBOT if "refused" in str(exc) else EXIT_USAGE
    except LinkLost as exc:
        print(f"powerbot conform: {exc}", file=err)
        return EXIT_NO_ROBOT
    if not args.json:
        print(f"powerbot conform {url}: {_server_line(bench)}", file=out)
        print(f"{'result':6s} {'level':6s} {'check':32s} detail", file=out)
    results = bench.run(chosen, on_result=None if args.json else
                        (lambda r: _print_row(r, out)))
    wall = time.monotonic() - t0
    summary = summarize(results)
    doc = document(bench, results, summary, wall_s=wall, started=started)
    if args.json:
        json.dump(doc, out, indent=1)
        out.write("\n")
    else:
        print(verdict_line(summary, wall), file=out)
    if args.report:
        try:
            write_report(pathlib.Path(args.report), bench, doc, results)
        except (OSError, FieldLogError) as exc:
            print(f"powerbot conform: --report {args.report}: {exc}", file=err)
            return EXIT_USAGE
    return EXIT_OK if summary.musts_pass else EXIT_FAIL


@contextlib.contextmanager
def _sigterm_exits(bench: Bench) -> Iterator[None]:
    """SIGTERM raises SystemExit, so the bench's stop path runs; during that stop path it
    is ignored (as ArcosClient does). A handler someone else installed is left alone."""
    if (threading.current_thread() is not threading.main_thread()
            or signal.getsignal(signal.SIGTERM) is not signal.SIG_DFL):
        yield
        return

    def on_term(signum: int, frame: object) -> None:
        if not bench.stopping:
            raise SystemExit(128 + signum)

    signal.signal(signal.SIGTERM, on_term)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, signal.SIG_DFL)


def _server_line(b: Bench) -> str:
    i, c = b.identity, b.config
    who = f"{i.name} / {i.robot_class} / {i.subclass}" if i else "unknown"
    if c is not None:
        who += f" (serial {c.serial!r}, firmware {c.firmware_version!r})"
    else:
        who += " (no CONFIG)"
    if b.baud:
        who += f" at {b.baud} baud"
    return who


def _print_row(r: CheckResult, out: TextIO) -> None:
    print(f"{r.result.value.upper():6s} {r.level.value:6s} {r.id:32s} {r.detail}", file=out,
          flush=True)


def verdict_line(s: Summary, wall_s: float) -> str:
    c = s.counts
    return (f"verdict: {s.verdict}: {c['pass']} passed, {c['fail']} failed, {c['error']} "
            f"errors, {c['skip']} skipped ({s.failed_by_level['must']} must, "
            f"{s.failed_by_level['should']} should, {s.failed_by_level['may']} may not met) "
            f"in {wall_s:.1f} s")


def server_identity(b: Bench) -> dict[str, str | int | None]:
    i, c = b.identity, b.config
    return {"name": i.name if i else None, "robot_class": i.robot_class if i else None,
            "subclass": i.subclass if i else None, "serial": c.serial if c else None,
            "firmware": c.firmware_version if c else None,
            "sip_cycle_ms": c.sip_cycle_ms if c else None,
            "watchdog_ms": c.watchdog_ms if c else None,
            "params": b.params.subclass if b.params else None, "baud": b.baud}


def document(b: Bench, results: Sequence[CheckResult], summary: Summary, *, wall_s: float,
             started: datetime.datetime) -> dict[str, object]:
    """The ``--json`` document (docs/conform.md, "JSON output")."""
    from powerbot.app.version import package_version

    return {"schema": JSON_SCHEMA, "tool": f"powerbot {package_version()}",
            "date": started.isoformat(timespec="seconds"), "server": server_identity(b),
            "url": b.url, "options": {"allow_motion": b.allow_motion,
                                      "allow_long_drive": b.allow_long_drive},
            "link": {"opened": b.links_opened, "hangups": b.hangups,
                     "hangups_after_close": b.hangups_after_close,
                     "wedged_by": list(b.wedged_by)},
            "checks": [r.to_json() for r in results],
            "summary": {**summary.to_json(), "wall_s": round(wall_s, 2)}}


def write_report(d: pathlib.Path, b: Bench, doc: dict[str, object],
                 results: Sequence[CheckResult]) -> None:
    """``report.md`` and ``packets.jsonl`` (field-log format) in ``d``."""
    d.mkdir(parents=True, exist_ok=True)
    (d / "conform.json").write_text(json.dumps(doc, indent=1) + "\n", encoding="utf-8")
    write_packet_log(d / "packets.jsonl", b, doc)
    lines = [f"# ARCOS conformance: {b.url}", "",
             f"- server: {_server_line(b)}", f"- date: {doc['date']}", f"- tool: {doc['tool']}",
             f"- motion: {'allowed' if b.allow_motion else 'not allowed (motion checks skipped)'}",
             ("- raw packets: `packets.jsonl` (field-log format, docs/log-format.md); JSON: "
              "`conform.json`"), "",
             "| result | level | check | section | detail |", "|---|---|---|---|---|"]
    for r in results:
        detail = r.detail.replace("|", "\\|")
        mark = r.result.value.upper() if r.result is not Result.PASS else "pass"
        lines.append(f"| {mark} | {r.level.value} | `{r.id}` | {r.section} | {detail} |")
    s = doc["summary"]
    assert isinstance(s, dict)
    lines += ["", f"**Verdict:** {s['verdict']} ({s['counts']}, {s['wall_s']} s).", ""]
    (d / "report.md").write_text("\n".join(lines), encoding="utf-8")


def write_packet_log(path: pathlib.Path, b: Bench, doc: dict[str, object]) -> None:
    recs: list[WireRecord] = b.records
    t0 = recs[0].t if recs else 0.0
    with FieldLog(path, force=True) as log:
        from powerbot.app.version import package_version

        log.session(version=package_version(), config={"conform": doc["options"]},
                    identity=asdict(b.identity) if b.identity else None,
                    robot_config=asdict(b.config) if b.config else None, url=b.url,
                    params=b.params.subclass if b.params else None)
        for r in recs:
            t = round(r.t - t0, 6)
            if r.kind == "rx":
                log.rx(t, r.raw, packet_type_name(r.raw[3]) if len(r.raw) > 3 else "short")
            elif r.kind == "tx":
                log.tx(t, r.raw, command_name(r.raw))
            elif r.kind == "check":
                log.write("check", t=t, id=r.note, result=None)
            elif r.kind == "result":
                cid, res, detail = ([*r.note.split(" ", 2), "", ""])[:3]
                log.write("check", t=t, id=cid, result=res, detail=detail)
