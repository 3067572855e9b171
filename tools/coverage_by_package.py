"""Line coverage per package from the combined data of ``make coverage`` (subprocesses
included), then the files below 80 %. Reads ``out/coverage/.coverage``."""

from __future__ import annotations

import pathlib
import sys
from collections import defaultdict

import coverage

ROOT = pathlib.Path(__file__).resolve().parent.parent
PACKAGES = ("arcos", "model", "observer", "sim", "control", "app", "experiments")


def main() -> int:
    cov = coverage.Coverage(config_file=str(ROOT / "pyproject.toml"))
    cov.load()
    data = cov.get_data()
    per_pkg: dict[str, list[int]] = defaultdict(lambda: [0, 0])
    per_file: list[tuple[float, str, int, int]] = []
    for path in sorted(ROOT.glob("*/*.py")):
        pkg = path.parent.name
        if pkg not in PACKAGES:
            continue
        _, statements, _, missing, _ = cov.analysis2(str(path))
        n, hit = len(statements), len(statements) - len(missing)
        if not n:
            continue
        per_pkg[pkg][0] += n
        per_pkg[pkg][1] += hit
        per_file.append((100 * hit / n, str(path.relative_to(ROOT)), hit, n))
    if not data.measured_files():
        print("coverage: no data (run `make coverage`)", file=sys.stderr)
        return 2
    print(f"{'package':10} {'lines':>6} {'covered':>8} {'cover':>7}")
    tot_n = tot_hit = 0
    for pkg in PACKAGES:
        n, hit = per_pkg[pkg]
        tot_n, tot_hit = tot_n + n, tot_hit + hit
        print(f"{pkg:10} {n:6} {hit:8} {100 * hit / max(n, 1):6.1f} %")
    print(f"{'all':10} {tot_n:6} {tot_hit:8} {100 * tot_hit / max(tot_n, 1):6.1f} %")
    low = [f for f in per_file if f[0] < 80]
    if low:
        print("\nfiles below 80 %:")
        for pct, name, hit, n in sorted(low):
            print(f"  {name:32} {hit:5}/{n:<5} {pct:5.1f} %")
    return 0


if __name__ == "__main__":
    sys.exit(main())
