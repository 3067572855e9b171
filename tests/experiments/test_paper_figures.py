"""``benchmarks.paper_figures``: seed 000's figure set renders, and its numbers are run_paper's.

One short render (2 s per scenario) into tmp_path through ``main()``; the numbers in its
``summary.json`` are compared with direct ``control.paper.run_paper`` runs built here from
scratch (reference, ENN observer, parameters), so a change in what the command runs or how it
measures shows up as a mismatch.
"""

from __future__ import annotations

import json
import math
import pathlib
import sys

import numpy as np
import pytest

pytest.importorskip("matplotlib")
pytestmark = pytest.mark.slow  # renders the figure set (closed-loop runs + matplotlib)

ROOT = pathlib.Path(__file__).resolve().parents[2]
if str(ROOT) not in sys.path:  # benchmarks/ is a top-level directory, not an installed package
    sys.path.insert(0, str(ROOT))

from benchmarks import paper_figures  # noqa: E402 - after the importorskip and sys.path insert
from powerbot.control.references import seed000_circle, seed000_line  # noqa: E402 - after the importorskip and sys.path insert
from powerbot.experiments.paper import run_paper  # noqa: E402 - after the importorskip and sys.path insert
from powerbot.model.robot import PhysicalParams  # noqa: E402 - after the importorskip and sys.path insert
from powerbot.observer import EnnObserver  # noqa: E402 - after the importorskip and sys.path insert

DURATION_S = 2.0
PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


@pytest.fixture(scope="module")
def rendered(tmp_path_factory: pytest.TempPathFactory) -> pathlib.Path:
    out = tmp_path_factory.mktemp("paper-figures")
    img = out / "img"
    rc = paper_figures.main(["--out", str(out), "--line-duration", str(DURATION_S),
                             "--circle-duration", str(DURATION_S), "--dpi", "40",
                             "--img-dir", str(img)])
    assert rc == 0
    return out


def _direct(scenario: str, factor: float):
    plant = PhysicalParams()
    model = plant.perturbed(factor, "all") if factor != 1.0 else plant
    ref = (seed000_line(0.3, DURATION_S + 1.0) if scenario == "line"
           else seed000_circle(duration_s=DURATION_S + 1.0))
    enn = EnnObserver(model.wheel_radius_m, model.half_track_m, seed=0)
    return run_paper(ref, plant_params=plant, model_params=model, velocity_source=enn,
                     duration_s=DURATION_S), model


def test_every_figure_is_a_png(rendered: pathlib.Path) -> None:
    names = sorted(p.name for p in rendered.glob("*.png"))
    assert names == sorted(paper_figures.FIGURES)
    assert len(names) == 12  # seed 000's figures 6-17
    for name in names:
        data = (rendered / name).read_bytes()
        assert data[:8] == PNG_MAGIC, name
        assert len(data) > 1000, name
    docs = sorted(p.name for p in (rendered / "img").glob("paper-*.png"))
    assert len(docs) == len(paper_figures.DOC_FIGURES) <= 4
    assert (rendered / "summary.md").read_text().startswith("# Seed 000")


@pytest.mark.parametrize(("scenario", "case", "factor"),
                         [("line", "exact", 1.0), ("line", "+10 %", 1.1),
                          ("circle", "exact", 1.0), ("circle", "+10 %", 1.1)])
def test_numbers_match_a_direct_run(rendered: pathlib.Path, scenario: str, case: str,
                                    factor: float) -> None:
    rows = json.loads((rendered / "summary.json").read_text())["runs"]
    (got,) = [r for r in rows if r["scenario"] == scenario and r["case"] == case]
    run, model = _direct(scenario, factor)

    def num(key: str) -> float:
        return float(got[key])  # "inf" is stored as a string

    assert num("duration_s") == pytest.approx(DURATION_S)
    assert num("error_initial_m") == pytest.approx(float(run.error_norm[0]), abs=1e-12)
    assert num("error_final_m") == pytest.approx(float(run.error_norm[-1]), abs=1e-12)
    assert num("settle_1cm_s") == run.settling_time(0.01)   # inf after only 2 s
    e_model = np.hypot(run.error_model[-1, 0], run.error_model[-1, 1])
    assert num("error_model_final_m") == pytest.approx(float(e_model), abs=1e-12)
    assert num("heading_final_deg") == pytest.approx(math.degrees(run.heading[-1]), abs=1e-9)
    assert num("heading_min_deg") == pytest.approx(math.degrees(run.heading.min()), abs=1e-9)
    assert num("v_final_m_s") == pytest.approx(float(run.v[-1]), abs=1e-12)
    assert num("v_min_m_s") == pytest.approx(float(run.v[1:].min()), abs=1e-12)
    ratio = run.wheel_rates_est[-1] / run.wheel_rates[-1]
    assert num("est_ratio_right_final") == pytest.approx(float(ratio[0]), abs=1e-12)
    assert num("est_ratio_left_final") == pytest.approx(float(ratio[1]), abs=1e-12)
    assert num("est_scale_expected") == pytest.approx(
        PhysicalParams().wheel_radius_m / model.wheel_radius_m)
    # the markdown shows the same heading
    md = (rendered / "summary.md").read_text()
    assert f"{math.degrees(run.heading[-1]):.2f}°" in md
