"""`powerbot report`: figures, summary.md and summary.json from a synthetic field log."""

from __future__ import annotations

import json
import math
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
        log.tick(dict(t=t, x=R * math.cos(a), y=R * math.sin(a), th=a + math.pi / 2,
                      px=(R + e) * math.cos(a), py=(R + e) * math.sin(a),
                      px_ref=R * math.cos(a), py_ref=R * math.sin(a), th_ref=a + math.pi / 2,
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


def test_missing_matplotlib_gives_a_clear_message(tmp_path):
    log = tmp_path / "run.jsonl"
    _circle_log(log, n=20)
    code = ("import sys; sys.modules['matplotlib'] = None\n"
            "from powerbot.app.cli import main; sys.exit(main(['report', sys.argv[1]]))")
    p = subprocess.run([sys.executable, "-c", code, str(log)], capture_output=True, text=True,
                       timeout=60)
    assert p.returncode == 2
    assert "powerbot[report]" in p.stderr and "Traceback" not in p.stderr
