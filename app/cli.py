"""The ``powerbot`` entry point: one argparse parser gathering every package's subcommands.

A subcommand is one small module exposing::

    HELP: str                                   # one line for ``powerbot --help``
    def configure(parser: argparse.ArgumentParser) -> None
    def run(args: argparse.Namespace) -> int    # exit code

Modules are imported lazily, only for the subcommand that runs, so a slow or heavy import
(matplotlib for ``report``) costs nothing elsewhere.
"""

from __future__ import annotations

import argparse
import importlib
import sys
from collections.abc import Sequence

from powerbot.app.version import package_version

#: subcommand name -> module implementing it (see module docstring for the protocol)
SUBCOMMANDS: dict[str, str] = {
    "probe": "powerbot.arcos.probe",
    "sim": "powerbot.sim.cli",
    "run": "powerbot.app.run",
    "report": "powerbot.app.report",
    "replay": "powerbot.app.replay",
}


def _load(name: str):
    return importlib.import_module(SUBCOMMANDS[name])


def build_parser(only: str | None = None) -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="powerbot",
        description="Driver, simulator and control daemon for ARCOS robots (PowerBot, Pioneer).",
    )
    parser.add_argument(
        "--log-level", default="warning",
        choices=["debug", "info", "warning", "error"],
        help="console event log level (default: warning)",
    )
    parser.add_argument("--version", action="version", version=f"%(prog)s {package_version()}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name in SUBCOMMANDS:
        if only is not None and name != only:
            # cheap placeholder so `powerbot --help` lists every command without importing it
            sub.add_parser(name, add_help=False)
            continue
        try:
            mod = _load(name)
        except ImportError as exc:  # a part not built yet must not break the others
            p = sub.add_parser(name, help=f"(unavailable: {exc})")
            p.set_defaults(_unavailable=str(exc))
            continue
        p = sub.add_parser(name, help=mod.HELP, description=mod.HELP)
        mod.configure(p)
        p.set_defaults(_run=mod.run)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    command = next((a for a in argv if a in SUBCOMMANDS), None)
    parser = build_parser(only=command)
    args = parser.parse_args(argv)
    from powerbot.app.logsetup import configure_logging

    configure_logging(args.log_level)
    if getattr(args, "_unavailable", None):
        print(f"powerbot {args.command}: unavailable: {args._unavailable}", file=sys.stderr)
        return 2
    if not hasattr(args, "_run"):
        parser.print_help()
        return 2
    try:
        return int(args._run(args) or 0)
    except KeyboardInterrupt:
        return 130


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
