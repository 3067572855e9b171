"""`powerbot report`: figures, summary.md and summary.json from a synthetic field log."""

from __future__ import annotations

import itertools
import json
import math
import pathlib
import subprocess
import sys

import pytest
import structlog

from powerbot.app.cli import main
from powerbot.app.fieldlog import FieldLog, read_log
from powerbot.app.report import FIGURES, summarize

PNG = b"\x89PNG\r\n\x1a\n"


@pytest.fixture(autouse=True)
def _reset_structlog():
    # control.cli.main configures structlog to print to the sys.stderr of the moment (pytest's
    # capture here); put the defaults back so later tests do not write to a closed file.
    yield
    structlog.reset_defaults()


def _circle_log(path, *, with_summary=True, n=300):
    log = FieldLog(path)
    log.session(version="0.1.0", config={"run": {"trajectory": "seed000-circle",
                                                  "controller": "linearizing",
                                                  "velocity_source": "enn", "settle_s": 10.0}},
                identity={"name": "sim", "robot_class": "Pioneer", "subclass": "powerbot"},
                robot_config=None, params={"wheel_radius_m": 0.135})
    R, w = 3.1, 0.1
    for k in range(1, n + 1):
        t = 0.1 * k
        e = 0.3 * math.exp(-0.5 * t)
        a = w * t
        th = math.remainder(a + math.pi / 2, 2 * math.pi)  # wrapped, as the robot reports it
        log.tick(dict(t=t, x=R * math.cos(a), y=R * math.sin(a), th=th,
                      px=(R + e) * math.cos(a), py=(R + e) * math.sin(a),
                      px_ref=R * math.cos(a), py_ref=R * math.sin(a), th_ref=th,
                      e_track=e, v_cmd=R * w, w_cmd=w, wr_meas=2.4, wl_meas=2.2,
                      wr_est=2.4 + 0.01, wl_est=2.2 - 0.01, dt=0.1, late=False))
    if with_summary:
        log.summary(ticks=n, overruns=0, clamps=3, reconnects=1, time_without_link_s=0.7,
                    rmse_track=0.001, max_track=0.002, settle_s=10.0,
                    rx_rejected={"bad_checksum": 2}, exit="completed")
    log.close()


def test_report_writes_figures_and_tables(tmp_path):
    log = tmp_path / "run.jsonl"
    _circle_log(log)
    out = tmp_path / "rep"
    assert main(["report", str(log), "--out", str(out)]) == 0
    for name in FIGURES:
        data = (out / name).read_bytes()
        assert data[:8] == PNG and len(data) > 5000, name
    s = json.loads((out / "summary.json").read_text())
    assert s["clamps"] == 3 and s["reconnects"] == 1 and s["exit"] == "completed"
    assert s["rmse_track"] == 0.001  # the logged summary wins
    assert s["wr_est_rmse_vs_meas"] == pytest.approx(0.01, rel=1e-6)
    md = (out / "summary.md").read_text()
    assert "| rmse_track | 0.001 | m |" in md and "t ≥ 10 s" in md


def test_summary_recomputed_when_the_run_died(tmp_path):
    log = tmp_path / "dead.jsonl"
    _circle_log(log, with_summary=False)
    s = summarize(read_log(log))
    assert s["complete"] is False
    es = [0.3 * math.exp(-0.5 * 0.1 * k) for k in range(100, 301)]
    assert s["rmse_track"] == pytest.approx(math.sqrt(sum(e * e for e in es) / len(es)))
    assert s["max_track"] == pytest.approx(max(es))
    assert s["ticks"] == 300


def test_default_out_dir_and_torn_line(tmp_path, capsys):
    log = tmp_path / "run.jsonl"
    _circle_log(log, with_summary=False, n=50)
    with log.open("a") as fh:
        fh.write('{"ts": 1, "ev')
    assert main(["report", str(log)]) == 0
    assert (tmp_path / "run_report" / "path.png").exists()
    assert "torn" in capsys.readouterr().err


def test_log_without_ticks_is_an_error(tmp_path, capsys):
    log = tmp_path / "empty.jsonl"
    FieldLog(log).close()
    assert main(["report", str(log)]) == 2
    assert "expected tick records" in capsys.readouterr().err
    assert main(["report", str(tmp_path / "missing.jsonl")]) == 2


@pytest.mark.slow
def test_missing_matplotlib_gives_a_clear_message(tmp_path):
    log = tmp_path / "run.jsonl"
    _circle_log(log, n=20)
    code = ("import sys; sys.modules['matplotlib'] = None\n"
            "from powerbot.app.cli import main; sys.exit(main(['report', sys.argv[1]]))")
    p = subprocess.run([sys.executable, "-c", code, str(log)], capture_output=True, text=True,
                       timeout=60)
    assert p.returncode == 2
    assert "powerbot[report]" in p.stderr and "Traceback" not in p.stderr


def test_error_has_a_log_panel_heading_is_unwrapped_and_the_path_frame_is_named(
        tmp_path, monkeypatch):
    """Issue 9, section 6: a 1 mm converged error is visible (log-scale panel), the heading
    does not jump at ±180°, and the path figure says which frame it is drawn in."""
    import matplotlib

    matplotlib.use("Agg")
    from matplotlib.figure import Figure

    seen = {}
    original = Figure.savefig

    def spy(fig, fname, *a, **kw):
        seen[pathlib.Path(str(fname)).name] = fig
        return original(fig, fname, *a, **kw)

    monkeypatch.setattr(Figure, "savefig", spy)
    log = tmp_path / "run.jsonl"
    _circle_log(log)
    assert main(["report", str(log), "--out", str(tmp_path / "rep")]) == 0
    scales = [ax.get_yscale() for ax in seen["error.png"].axes]
    assert scales == ["linear", "log"]
    path_fig = seen["path.png"]
    assert "odometry frame" in path_fig.axes[0].get_title()
    heading = seen["heading.png"].axes[0].lines[0].get_ydata()
    steps = [abs(b - a) for a, b in itertools.pairwise(heading)]
    assert max(steps) < 90  # the circle runs past 180° without a 360° jump
    assert max(heading) > 200  # past +180° (wrapped data jumps to -180° there)


def test_unwrap_heading_starts_near_the_reference():
    from powerbot.app.report import unwrap_heading_deg

    th = [math.radians(d) for d in (-179.0, 179.0, 170.0)]
    ref = [math.radians(d) for d in (179.0, -179.0, -170.0)]
    a, b = unwrap_heading_deg(th, ref)
    assert b == pytest.approx([179.0, 181.0, 190.0])
    assert a == pytest.approx([181.0, 179.0, 170.0])
