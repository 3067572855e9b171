"""RMS tracking per robot variant x controller x reference, over the wire in lockstep.

    .venv/bin/python -m benchmarks.robot_variants                   # the daemon's defaults
    .venv/bin/python -m benchmarks.robot_variants --set latency.compensation=off
    .venv/bin/python -m benchmarks.robot_variants --duration 40 --variants nominal,mobilesim

Each cell is one ``powerbot run --lockstep`` as the daemon does it (``control.run``'s
building blocks: config, reference, controller and velocity-source factories, the lockstep
connector with ``--robot-variant``), with the daemon's default velocity source (``enn``),
``--duration`` seconds (default 40) and the RMS of the tracking error after the settle window
(``run.settle_s``, 10 s). Variants: ``sim.variants.MATRIX``. ``--set KEY=VALUE`` overrides a
config key (dotted, as in ``etc/powerbot.yaml``). Prints a markdown table (mm RMS / mm max;
with ``--pose-time`` also, in brackets, the RMS against the reference at the pose's own time,
``pose_time_rmse``).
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
    #: RMS after settle_s of the pose against the reference at the pose's own time
    #: (``t - sip_age_s``, the SIP grid), from the field log; NaN without one
    rmse_pose_time_m: float = math.nan


def pose_time_rmse(log_path: str, settle_s: float) -> float:
    """RMS of |P - P_ref(t - sip_age_s)| over ticks with ``t_ref >= settle_s`` (field log).

    ``e_track`` compares the SIP's pose with the reference at the tick; with SIP jitter the
    pose is 0-20 ms older than the tick, which at 0.3 m/s is up to 6 mm of apparent lag that a
    controller predicting to the present (latency compensation) is charged for.
    """
    import json

    import numpy as np

    rows = []
    with open(log_path, encoding="utf-8") as f:
        for line in f:
            if '"event":"tick"' not in line:
                continue
            r = json.loads(line)
            if r.get("px") is None or r.get("px_ref") is None:
                continue
            rows.append((r["t"], r["t_ref"], r["px"], r["py"], r["px_ref"], r["py_ref"],
                         r.get("sip_age_s") or 0.0))
    if not rows:
        return math.nan
    a = np.array(rows, dtype=float)
    t = a[:, 0]
    ts = t - a[:, 6]
    ex = a[:, 2] - np.interp(ts, t, a[:, 4])
    ey = a[:, 3] - np.interp(ts, t, a[:, 5])
    m = a[:, 1] >= settle_s
    return float(np.sqrt(np.mean(ex[m] ** 2 + ey[m] ** 2))) if m.any() else math.nan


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
    pt = pose_time_rmse(log_path, cfg.run.settle_s) if log_path is not None else math.nan
    return Cell(variant_name or ",".join(variants) or "nominal", controller, reference,
                float(rmse) if isinstance(rmse, (int, float)) else math.nan,
                float(mx) if isinstance(mx, (int, float)) else math.nan,
                int(s.get("ticks") or 0), outcome.exit, s, pt)


def _parse_set(items: Sequence[str]) -> dict[str, Any]:
    import yaml

    out: dict[str, Any] = {}
    for item in items:
        key, sep, value = item.partition("=")
        if not sep:
            raise SystemExit(f"--set: expected KEY=VALUE, found {item!r}")
        out[key.strip()] = yaml.safe_load(value)
    return out


def table(cells: Sequence[Cell], variants: Sequence[str], pose_time: bool = False) -> str:
    cols = [(c, r) for c in CONTROLLERS for r in REFERENCES]
    head = "| variant | " + " | ".join(f"{c[:3]} {r}" for c, r in cols) + " |"
    lines = [head, "|" + "---|" * (len(cols) + 1)]
    by = {(c.variant, c.controller, c.reference): c for c in cells}
    for v in variants:
        row = [v]
        for c, r in cols:
            cell = by.get((v, c, REFERENCES[r]))
            if cell is None:
                row.append("")
                continue
            txt = f"{cell.rmse_m * 1e3:.1f} / {cell.max_m * 1e3:.0f}"
            if pose_time:
                txt += f" ({cell.rmse_pose_time_m * 1e3:.1f})"
            row.append(txt)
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
    ap.add_argument("--pose-time", action="store_true",
                    help="also the RMS against the reference at the pose's own time (in "
                         "brackets; each run writes a temporary field log)")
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
    import os
    import tempfile

    tmp = tempfile.TemporaryDirectory(prefix="robot_variants_")
    for v in names:
        for c in args.controllers.split(","):
            for r in REFERENCES.values():
                log = os.path.join(tmp.name, "cell.jsonl") if args.pose_time else None
                cell = run_cell(c, r, MATRIX[v], duration_s=args.duration, overrides=overrides,
                                variant_name=v, log_path=log)
                cells.append(cell)
                print(f"{v:26s} {c:12s} {r:24s} rmse {cell.rmse_m * 1e3:8.2f} mm  max "
                      f"{cell.max_m * 1e3:8.1f} mm  {cell.exit}", flush=True)
    print(f"(matrix took {time.perf_counter() - t0:.1f} s; RMS / max in mm after settle_s; "
          f"overrides {overrides or 'none'})\n")
    tmp.cleanup()
    print(table(cells, names, pose_time=args.pose_time))
    return 0


if __name__ == "__main__":
    sys.exit(main())
