"""Run the benchmarks: ``python -m benchmarks [--json PATH] [NAME ...]`` (or ``make bench``).

Each ``benchmarks/bench_*.py`` module defines ``main() -> None`` that prints its figures as
``name: value unit (note)`` lines. The README quotes these figures. NAME selects the modules
whose name contains it (``codec``, ``daemon``, ``sim``, ...).

``--json PATH`` also writes every figure machine-readably: the machine (cores, CPU model from
``/proc/cpuinfo``, Python), the UTC date, and per module the figures as
``{"value": float, "unit": str, "note": str}``; lines that are not figures are kept under
``"text"``. ``-`` writes the JSON to standard output (the figures still go to stderr).
"""

from __future__ import annotations

import contextlib
import datetime
import importlib
import io
import json
import os
import pathlib
import platform
import re
import sys
import time
from typing import TextIO

#: ``name: value unit (note)``; value may be signed, decimal or exponent; unit optional
_FIGURE = re.compile(r"^(?P<name>[A-Za-z_][\w.]*): (?P<value>[-+]?(\d+\.?\d*|\.\d+)([eE][-+]?\d+)?)"
                     r"(?P<rest>.*)$")


def parse_figure(line: str) -> tuple[str, dict[str, float | str]] | None:
    """One printed line as (name, {value, unit, note}); None for a line that is no figure."""
    m = _FIGURE.match(line.strip())
    if m is None:
        return None
    rest = m["rest"].strip()
    unit, note = rest, ""
    if "(" in rest:
        unit, note = rest[: rest.index("(")].strip(), rest[rest.index("(") :].strip()
    return m["name"], {"value": float(m["value"]), "unit": unit, "note": note}


def machine() -> dict[str, str | int | None]:
    """Cores and CPU model (``/proc/cpuinfo``), platform and Python, for the results."""
    model = None
    try:
        for line in pathlib.Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                model = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    return {"cores": os.cpu_count(), "cpu_model": model, "platform": platform.platform(),
            "python": platform.python_version()}


class _Tee(io.TextIOBase):
    """Copies what a benchmark prints to ``out`` and keeps it for parsing."""

    def __init__(self, out: TextIO) -> None:
        self._out = out
        self.text = io.StringIO()

    def write(self, s: str) -> int:
        self._out.write(s)
        self._out.flush()
        return self.text.write(s)


def main(argv: list[str]) -> int:
    json_path: str | None = None
    names_wanted: list[str] = []
    args = list(argv)
    while args:
        a = args.pop(0)
        if a == "--json":
            if not args:
                print("benchmarks: --json needs a PATH (or - for standard output)",
                      file=sys.stderr)
                return 2
            json_path = args.pop(0)
        elif a.startswith("--json="):
            json_path = a.split("=", 1)[1]
        else:
            names_wanted.append(a)
    here = pathlib.Path(__file__).parent
    names = sorted(p.stem for p in here.glob("bench_*.py"))
    if names_wanted:
        names = [n for n in names if any(a in n for a in names_wanted)]
        if not names:
            print(f"benchmarks: no benchmark matches {' '.join(names_wanted)}", file=sys.stderr)
            return 2
    sys.path.insert(0, str(here.parent))
    echo = sys.stderr if json_path == "-" else sys.stdout
    per_module: dict[str, dict[str, object]] = {}
    results: dict[str, object] = {
        "date_utc": datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds"),
        "machine": machine(), "benchmarks": per_module}
    for name in names:
        tee = _Tee(echo)
        print(f"## {name}", file=echo, flush=True)
        t0 = time.perf_counter()
        with contextlib.redirect_stdout(tee):
            importlib.import_module(f"benchmarks.{name}").main()
        took = time.perf_counter() - t0
        print(f"({name} took {took:.1f} s)\n", file=echo, flush=True)
        figures: dict[str, dict[str, float | str]] = {}
        text: list[str] = []
        for line in tee.text.getvalue().splitlines():
            fig = parse_figure(line)
            if fig is not None:
                figures[fig[0]] = fig[1]
            elif line.strip():
                text.append(line)
        per_module[name] = {"seconds": round(took, 1), "figures": figures, "text": text}
    if json_path is not None:
        data = json.dumps(results, indent=2)
        if json_path == "-":
            print(data)
        else:
            pathlib.Path(json_path).write_text(data + "\n", encoding="utf-8")
            print(f"results written to {json_path}", file=echo)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
