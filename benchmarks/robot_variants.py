"""RMS tracking per robot variant x controller x reference, over the wire in lockstep.

    .venv/bin/python -m benchmarks.robot_variants                   # the daemon's defaults
    .venv/bin/python -m benchmarks.robot_variants --set latency.compensation=off
    .venv/bin/python -m benchmarks.robot_variants --duration 40 --variants nominal,mobilesim

Each cell is one ``powerbot run --lockstep`` as the daemon does it (``control.run``'s
building blocks: config, reference, controller and velocity-source factories, the lockstep
connector with ``--robot-variant``), with the daemon's default velocity source (``enn``),
``--duration`` seconds (default 40) and the RMS of the tracking error after the settle window
(``run.settle_s``, 10 s). Variants: ``sim.variants.MATRIX``. ``--set KEY=VALUE`` overrides a
config key (dotted, as in ``etc/powerbot.yaml``). Prints a markdown table (mm RMS / mm max).
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

#: references of the matrix: (name in the table, preset name)
REFERENCES: dict[str, str] = {"circle-compact": "seed000-circle-compact",
                              "line": "seed000-line"}
CONTROLLERS = ("linearizing", "kanayama")


@dataclass(frozen=True, slots=True)
class Cell:
    variant: str
    controller: str
    reference: str
    rmse_m: float
    max_m: float
    ticks: int
    exit: str
    summary: Mapping[str, Any]


def run_cell(controller: str, reference: str, variants: Sequence[str], *,
             duration_s: float = 40.0, overrides: Mapping[str, Any] | None = None,
             variant_name: str = "", log_path: str | None = None) -> Cell:
    """One lockstep daemon run; ``reference`` is a preset name; ``log_path``: a field log."""
    from powerbot.app.config import load_config
    from powerbot.app.daemon import Daemon
    from powerbot.app.run import (
        build_reference,
        controller_factory,
        lockstep_connector,
        velocity_source_factory,
    )

    over: dict[str, Any] = {"run.trajectory": reference, "run.controller": controller,
                            "run.duration_s": duration_s, "sim.lockstep": True}
    over.update(overrides or {})
    from powerbot.app.fieldlog import FieldLog

    cfg = load_config(None, over)
    clock, connect = lockstep_connector(cfg, [], None, variants=list(variants))
    flog = FieldLog(log_path, force=True) if log_path is not None else None
    daemon = Daemon(cfg, clock=clock, connect=connect, reference=build_reference(reference),
                    make_controller=controller_factory(cfg),
                    make_velocity_source=velocity_source_factory(cfg), fieldlog=flog,
                    session_extra={"url": "lockstep", "robot_variants": list(variants)})
    try:
        outcome = daemon.run()
    finally:
        if flog is not None:
            flog.close()
    s = outcome.summary
    rmse = s.get("rmse_track")
    mx = s.get("max_track")
    return Cell(variant_name or ",".join(variants) or "nominal", controller, reference,
                float(rmse) if isinstance(rmse, (int, float)) else math.nan,
                float(mx) if isinstance(mx, (int, float)) else math.nan,
                int(s.get("ticks") or 0), outcome.exit, s)


def _parse_set(items: Sequence[str]) -> dict[str, Any]:
    import yaml

    out: dict[str, Any] = {}
    for item in items:
        key, sep, value = item.partition("=")
        if not sep:
            raise SystemExit(f"--set: expected KEY=VALUE, found {item!r}")
        out[key.strip()] = yaml.safe_load(value)
    return out


def table(cells: Sequence[Cell], variants: Sequence[str]) -> str:
    cols = [(c, r) for c in CONTROLLERS for r in REFERENCES]
    head = "| variant | " + " | ".join(f"{c[:3]} {r}" for c, r in cols) + " |"
    lines = [head, "|" + "---|" * (len(cols) + 1)]
    by = {(c.variant, c.controller, c.reference): c for c in cells}
    for v in variants:
        row = [v]
        for c, r in cols:
            cell = by.get((v, c, REFERENCES[r]))
            row.append("" if cell is None else f"{cell.rmse_m * 1e3:.1f} / {cell.max_m * 1e3:.0f}")
        lines.append("| " + " | ".join(row) + " |")
    return "\n".join(lines)


def main(argv: Sequence[str] | None = None) -> int:
    from powerbot.sim.variants import MATRIX

    ap = argparse.ArgumentParser(prog="benchmarks.robot_variants", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--duration", type=float, default=40.0)
    ap.add_argument("--variants", default=",".join(MATRIX),
                    help="comma-separated names from sim.variants.MATRIX")
    ap.add_argument("--controllers", default=",".join(CONTROLLERS))
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    args = ap.parse_args(argv)
    names = [v for v in args.variants.split(",") if v]
    unknown = [v for v in names if v not in MATRIX]
    if unknown:
        print(f"benchmarks.robot_variants: unknown variant(s) {unknown}; "
              f"expected names from {list(MATRIX)}", file=sys.stderr)
        return 2
    overrides = _parse_set(args.set)
    cells = []
    t0 = time.perf_counter()
    for v in names:
        for c in args.controllers.split(","):
            for r in REFERENCES.values():
                cell = run_cell(c, r, MATRIX[v], duration_s=args.duration, overrides=overrides,
                                variant_name=v)
                cells.append(cell)
                print(f"{v:26s} {c:12s} {r:24s} rmse {cell.rmse_m * 1e3:8.2f} mm  max "
                      f"{cell.max_m * 1e3:8.1f} mm  {cell.exit}", flush=True)
    print(f"(matrix took {time.perf_counter() - t0:.1f} s; RMS / max in mm after settle_s; "
          f"overrides {overrides or 'none'})\n")
    print(table(cells, names))
    return 0


if __name__ == "__main__":
    sys.exit(main())
