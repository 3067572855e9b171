"""Mutation testing of the safety- and wire-critical modules with cosmic-ray (``make mutate``).

Not part of ``make test``: it edits the listed source files *in place*, one mutant at a time,
and runs that module's tests against each (cosmic-ray restores the file after every mutant).
Run it in a checkout you are not editing. Usage::

    python tools/mutate.py                      # every module below
    python tools/mutate.py sim/firmware.py ...  # a subset
    python tools/mutate.py --report-only        # re-print the last sessions' kill rates

Sessions (SQLite) and configs go to ``out/mutate/``; a session that was interrupted resumes
where it stopped. Survivors are listed with ``cr-report out/mutate/<name>.sqlite
--show-pending``; ``cosmic-ray apply`` shows one on disk (restore with git afterwards).

Operators: cosmic-ray's full set replaces every binary operator by ten others and every
comparison by nine, mostly nonsense (``a + b`` -> ``a << b``). We keep the meaningful ones:
arithmetic inverses (+/-, */÷), comparison negations and boundary shifts, identity and
membership swaps, and all the non-operator mutations (numbers, booleans, and/or, not,
break/continue, exception types, decorators, zero-iteration loops).
"""

from __future__ import annotations

import argparse
import json
import pathlib
import shutil
import sqlite3
import subprocess
import sys
import time

ROOT = pathlib.Path(__file__).resolve().parent.parent
OUT = ROOT / "out" / "mutate"
BIN = pathlib.Path(sys.executable).parent

#: module -> the tests that own it (fast ones: no pty/subprocess test unless it is the point)
MODULES: dict[str, list[str]] = {
    "arcos/codec.py": ["tests/arcos/test_codec.py", "tests/arcos/test_packets.py"],
    "arcos/connection.py": ["tests/arcos/test_connection.py", "tests/arcos/test_client.py"],
    "sim/firmware.py": ["tests/sim/test_firmware.py", "tests/sim/test_lockstep.py",
                        "tests/sim/test_faults.py"],
    "control/safety.py": ["tests/control/test_safety.py", "tests/control/test_loop.py"],
    "app/fieldlog.py": ["tests/app/test_fieldlog.py"],
}

_KEEP_BINARY = "Add_Sub|Sub_Add|Mul_Div|Div_Mul|FloorDiv_Div|Div_FloorDiv|BitOr_BitAnd|BitAnd_BitOr"
_KEEP_COMPARE = ("Eq_NotEq|NotEq_Eq|Lt_GtE|GtE_Lt|Gt_LtE|LtE_Gt|Lt_LtE|LtE_Lt|Gt_GtE|GtE_Gt|"
                 "Is_IsNot|IsNot_Is|In_NotIn|NotIn_In")
EXCLUDE = [
    rf"core/ReplaceBinaryOperator_(?!({_KEEP_BINARY})$)",
    rf"core/ReplaceComparisonOperator_(?!({_KEEP_COMPARE})$)",
    r"core/VariableReplacer", r"core/VariableInserter",
]


def _name(module: str) -> str:
    return module.replace("/", "_").removesuffix(".py")


def _config(module: str, tests: list[str]) -> pathlib.Path:
    cmd = " ".join([str(BIN / "pytest"), "-x", "-q", "-p", "no:cacheprovider",
                    "--timeout", "60", *tests])
    text = "\n".join([
        "[cosmic-ray]",
        f"module-path = {json.dumps(module)}",
        "timeout = 180.0",
        "excluded-modules = []",
        f"test-command = {json.dumps(cmd)}",
        "",
        "[cosmic-ray.distributor]",
        'name = "local"',
        "",
        "[cosmic-ray.filters.operators-filter]",
        "exclude-operators = [" + ", ".join(json.dumps(e) for e in EXCLUDE) + "]",
        "",
    ])
    path = OUT / f"{_name(module)}.toml"
    path.write_text(text)
    return path


def _tally(db: pathlib.Path) -> tuple[int, int, int, int]:
    """(total, killed, survived, pending) over the mutants not filtered out."""
    con = sqlite3.connect(db)
    try:
        rows = con.execute(
            "SELECT r.test_outcome, r.worker_outcome FROM work_items w "
            "LEFT JOIN work_results r ON r.job_id = w.job_id").fetchall()
    finally:
        con.close()
    total = killed = survived = pending = 0
    for test_outcome, worker_outcome in rows:
        if str(worker_outcome).lower() == "skipped":
            continue
        total += 1
        if test_outcome is None:
            pending += 1
        elif str(test_outcome).lower() == "survived":
            survived += 1
        else:  # KILLED or INCOMPETENT (the mutant does not even import / times out)
            killed += 1
    return total, killed, survived, pending


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("modules", nargs="*", help=f"subset of {', '.join(MODULES)}")
    ap.add_argument("--report-only", action="store_true")
    args = ap.parse_args(argv)
    unknown = [m for m in args.modules if m not in MODULES]
    if unknown:
        print(f"mutate: unknown module(s) {unknown}; expected some of {list(MODULES)}",
              file=sys.stderr)
        return 2
    if shutil.which("cosmic-ray", path=str(BIN)) is None:
        print("mutate: cosmic-ray is not installed (pip install -e '.[mutate]')",
              file=sys.stderr)
        return 2
    OUT.mkdir(parents=True, exist_ok=True)
    rows = []
    for module in args.modules or list(MODULES):
        db = OUT / f"{_name(module)}.sqlite"
        if not args.report_only:
            cfg = _config(module, MODULES[module])
            t0 = time.monotonic()
            if not db.exists():
                subprocess.run([BIN / "cosmic-ray", "init", cfg, db], cwd=ROOT, check=True)
                subprocess.run([BIN / "cr-filter-operators", db, cfg], cwd=ROOT, check=True)
            print(f"mutate: {module}: {_tally(db)[0]} mutants", flush=True)
            subprocess.run([BIN / "cosmic-ray", "exec", cfg, db], cwd=ROOT, check=True)
            print(f"mutate: {module} done in {time.monotonic() - t0:.0f} s", flush=True)
        if db.exists():
            rows.append((module, *_tally(db)))
    print(f"{'module':24} {'mutants':>8} {'killed':>7} {'survived':>9} {'kill rate':>10}")
    all_t = all_k = 0
    for module, total, killed, survived, pending in rows:
        done = total - pending
        rate = f"{100 * killed / done:.1f} %" if done else "-"
        extra = f"  ({pending} pending)" if pending else ""
        print(f"{module:24} {total:8} {killed:7} {survived:9} {rate:>10}{extra}")
        all_t, all_k = all_t + done, all_k + killed
    if all_t:
        print(f"{'all':24} {all_t:8} {all_k:7} {all_t - all_k:9} {100 * all_k / all_t:9.1f} %")
    return 0


if __name__ == "__main__":
    sys.exit(main())
