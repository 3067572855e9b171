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
from types import ModuleType

from powerbot.app.version import package_version

#: subcommand name -> module implementing it (see module docstring for the protocol)
SUBCOMMANDS: dict[str, str] = {
    "probe": "powerbot.arcos.probe",
    "conform": "powerbot.app.conform",
    "sim": "powerbot.sim.cli",
    "run": "powerbot.app.run",
    "report": "powerbot.app.report",
    "replay": "powerbot.app.replay",
    "view": "powerbot.sim.view",
}


def _load(name: str) -> ModuleType:
    return importlib.import_module(SUBCOMMANDS[name])


LOG_LEVELS = ("debug", "info", "warning", "error")


def _add_common(parser: argparse._ActionsContainer, *, top: bool) -> None:
    """``--log-level`` and ``--etc``, accepted before and after the subcommand (after it they
    default to SUPPRESS, so the value given before it is kept)."""
    parser.add_argument(
        "--log-level", choices=LOG_LEVELS,
        default="warning" if top else argparse.SUPPRESS,
        help="console event log level (default: warning)",
    )
    parser.add_argument(
        "--etc", metavar="DIR", default=None if top else argparse.SUPPRESS,
        help="data directory (robots/, sim/, trajectories/, powerbot.yaml) used instead of the "
             "user directory ~/.config/powerbot and the shipped data; sets $POWERBOT_ETC",
    )


def build_parser(only: str | None = None) -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="powerbot",
        description="Driver, simulator and control daemon for ARCOS robots (PowerBot, Pioneer).",
        epilog="Data files are looked up in $POWERBOT_ETC (or --etc) if set, else in "
               "$XDG_CONFIG_HOME/powerbot (~/.config/powerbot), then in the shipped data.",
    )
    _add_common(parser, top=True)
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
        _add_common(p.add_argument_group("common options (also before the command)"), top=False)
        p.set_defaults(_run=mod.run)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    command = next((a for a in argv if a in SUBCOMMANDS), None)
    parser = build_parser(only=command)
    args = parser.parse_args(argv)
    from powerbot.app.logsetup import configure_logging

    configure_logging(args.log_level)
    if args.etc is not None:
        import os

        from powerbot.arcos.datafiles import ENV_ETC

        if not os.path.isdir(args.etc):
            print(f"powerbot: --etc {args.etc}: expected a directory, found "
                  f"{'a file' if os.path.exists(args.etc) else 'nothing'}", file=sys.stderr)
            return 2
        os.environ[ENV_ETC] = os.path.abspath(args.etc)  # children (the embedded sim) see it
    # argparse.Namespace: the chosen subcommand's parser set these defaults, or none did
    if getattr(args, "_unavailable", None):
        print(f"powerbot {args.command}: unavailable: {args._unavailable}", file=sys.stderr)
        return 2
    if not hasattr(args, "_run"):
        parser.print_help()
        return 2
    from powerbot.arcos.errors import DataFileError, ParamsError

    try:
        return int(args._run(args) or 0)
    except KeyboardInterrupt:
        return 130
    except (DataFileError, ParamsError) as exc:  # a missing/bad data file: one line, exit 2
        print(f"powerbot {args.command}: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
