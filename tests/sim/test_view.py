"""``powerbot view`` (sim/view.py): following growing logs, the state it draws, frames
rendered headless (Agg, PNG), live and on replay."""

from __future__ import annotations

import json
import math
import pathlib
import subprocess
import sys
import threading
import time

import numpy as np
import pytest

from powerbot.arcos.packets import SimLaserPacket, Sip, encode_sim_laser, encode_sip
from powerbot.sim.view import Follower, Renderer, ViewState
from powerbot.sim.world import Wall

ROOT = pathlib.Path(__file__).resolve().parents[2]
MAP = ROOT / "etc" / "maps" / "corridor-rooms.map"
PNG = b"\x89PNG\r\n\x1a\n"


def test_follower_returns_only_complete_lines_and_waits_for_the_file(tmp_path):
    p = tmp_path / "log.jsonl"
    f = Follower(p)
    assert f.read() == []                       # not there yet
    with p.open("w") as fh:
        fh.write('{"a": 1}\n{"b"')
        fh.flush()
        assert f.read() == [{"a": 1}]
        fh.write(': 2}\nnot json\n[1]\n')
        fh.flush()
        assert f.read() == [{"b": 2}]
        assert f.read() == []
    f.close()


def test_follower_moves_on_to_the_next_part_of_a_rotated_log(tmp_path):
    p = tmp_path / "run.jsonl"
    p.write_text('{"n": 0}\n')
    f = Follower(p)
    assert f.read() == [{"n": 0}]
    with p.open("a") as fh:
        fh.write('{"n": 1}\n')
    (tmp_path / "run.jsonl.1").write_text('{"n": 2}\n')
    assert f.read() == [{"n": 1}, {"n": 2}]
    with (tmp_path / "run.jsonl.1").open("a") as fh:
        fh.write('{"n": 3}\n')
    assert f.read() == [{"n": 3}]
    f.close()


def _sip_hex(sonar: tuple[tuple[int, int], ...]) -> str:
    return encode_sip(Sip(type=0x32, xpos=0, ypos=0, th_counts=0, left_vel=0, right_vel=0,
                          battery_dv=240, stall_bumpers=0, control=0, flags=0, compass=0,
                          sonar=sonar)).hex()


def test_state_from_truth_and_field_records():
    st = ViewState()
    st.add_field({"event": "session", "truth_t0_s": 1.5, "identity": {"subclass": "powerbot"},
                  "laser": {"start_deg": -90.0, "increment_deg": 90.0, "x_m": 0.0}})
    st.add_truth({"t_s": 0.5, "x_a_m": 1.0, "y_a_m": 2.0, "phi_rad": math.pi / 2})
    assert st.t == pytest.approx(2.0)           # truth time moved onto field time
    fp = st.footprint()
    assert fp is not None and len(fp) == 5
    xs = [p[0] for p in fp]
    ys = [p[1] for p in fp]
    assert min(ys) == pytest.approx(2.0 - 0.542) and max(ys) == pytest.approx(2.0 + 0.369)
    assert max(xs) - min(xs) == pytest.approx(0.68)
    st.add_field({"event": "tick", "t": 2.1, "x": 0.0, "y": 0.0, "th": 0.0, "px": 0.3,
                  "py": 0.0, "px_ref": 0.35, "py_ref": 0.05})
    assert st.odom_pose == (0.0, 0.0, 0.0) and st.point == (0.3, 0.0) and st.ref == (0.35, 0.05)
    # sonar 3 (PowerBot: x 274 mm, y 200 mm, heading 35 deg) reads 1 m; 2 reads no echo
    st.add_field({"event": "rx", "t": 2.1, "hex": _sip_hex(((3, 1000), (2, 5000)))})
    rays = st.sonar_rays()
    assert len(rays) == 1
    x0, y0, x1, y1 = rays[0]
    assert (x0, y0) == pytest.approx((0.274, 0.2))
    assert math.hypot(x1 - x0, y1 - y0) == pytest.approx(1.0)
    assert math.degrees(math.atan2(y1 - y0, x1 - x0)) == pytest.approx(35.0)
    # a 3-reading laser scan in two packets: -90, 0, +90 deg
    for first, rng in ((0, (1000, 2000)), (2, (3000,))):
        pkt = SimLaserPacket(True, 3, first, rng, (0,) * len(rng), laser_index=0, flags=0)
        st.add_field({"event": "rx", "t": 2.1, "hex": encode_sim_laser(pkt).hex()})
    ends = [(round(c, 6), round(d, 6)) for _, _, c, d in st.laser_rays]
    assert ends == [(0.0, -1.0), (2.0, 0.0), (0.0, 3.0)] and st.laser_source == "field"
    # the truth's own scan wins over the field's
    st.add_truth({"t_s": 0.6, "x_a_m": 1.0, "y_a_m": 2.0, "phi_rad": 0.0,
                  "laser": {"pose": [1.0, 2.0, 0.0], "start_rad": 0.0, "increment_rad": 0.1,
                            "ranges_m": [1.0, 40.0]}})
    assert st.laser_source == "truth" and len(st.laser_rays) == 1


def _blue_near(r: Renderer, x: float, y: float) -> bool:
    buf = np.asarray(r.fig.canvas.buffer_rgba())
    px, py = r.ax.transData.transform((x, y))
    row = int(round(buf.shape[0] - py))
    col = int(round(px))
    patch = buf[row - 2:row + 3, col - 2:col + 3, :3].astype(int)
    # tab:blue is (31, 119, 180)
    return bool(((abs(patch - np.array([31, 119, 180])) < 40).all(axis=2)).any())


def test_frames_show_the_true_heading_where_the_truth_puts_it(tmp_path):
    st = ViewState(walls=[Wall(0, 0, 10, 0), Wall(10, 0, 10, 10)])
    st.add_truth({"t_s": 0.0, "x_a_m": 4.0, "y_a_m": 5.0, "phi_rad": 0.0})
    r = Renderer(st)
    r.draw(st)
    assert _blue_near(r, 4.45, 5.0) and not _blue_near(r, 4.0, 5.45)
    st.add_truth({"t_s": 0.1, "x_a_m": 4.0, "y_a_m": 5.0, "phi_rad": math.pi / 2})
    r.draw(st)
    assert _blue_near(r, 4.0, 5.45) and not _blue_near(r, 4.45, 5.0)
    out = tmp_path / "f.png"
    r.save(out)
    assert out.read_bytes()[:8] == PNG
    r.close()


def _view(*args: str, timeout: float = 120) -> tuple[dict, float]:
    t0 = time.monotonic()
    proc = subprocess.run([sys.executable, "-m", "powerbot.app.cli", "view", *args],
                          cwd=ROOT, capture_output=True, text=True, timeout=timeout)
    assert proc.returncode == 0, proc.stderr
    return json.loads(proc.stdout.strip().splitlines()[-1]), time.monotonic() - t0


def _truth_lines(n: int, dt: float = 0.1) -> list[str]:
    return [json.dumps({"t_s": round(k * dt, 3), "x_a_m": 2.0 + 0.05 * k, "y_a_m": 6.25,
                        "phi_rad": 0.0}) for k in range(n)]


def test_replay_fastest_writes_one_frame_per_log_period(tmp_path):
    truth = tmp_path / "t.jsonl"
    truth.write_text("\n".join(_truth_lines(31)) + "\n")      # 3 s of log
    frames = tmp_path / "frames"
    stats, _ = _view("--truth", str(truth), "--map", str(MAP), "--replay", "--speed", "0",
                     "--out-dir", str(frames))
    pngs = sorted(frames.glob("frame-*.png"))
    assert stats["records"] == 31 and 30 <= len(pngs) <= 33
    assert all(p.read_bytes()[:8] == PNG for p in pngs[:3])


@pytest.mark.slow
def test_replay_paces_at_1x_and_2x(tmp_path):
    truth = tmp_path / "t.jsonl"
    truth.write_text("\n".join(_truth_lines(16)) + "\n")      # 1.5 s of log
    _, wall1 = _view("--truth", str(truth), "--replay", "--speed", "1", "--out-dir",
                     str(tmp_path / "a"))
    _, wall2 = _view("--truth", str(truth), "--replay", "--speed", "2", "--out-dir",
                     str(tmp_path / "b"))
    # lower bounds only (pacing, not speed): 1x cannot finish before the log's 1.5 s
    assert wall1 >= 1.5 and wall2 >= 0.75


@pytest.mark.slow
def test_live_follows_a_growing_log_to_its_end(tmp_path):
    truth = tmp_path / "live.truth.jsonl"
    lines = _truth_lines(15)

    def writer() -> None:
        time.sleep(0.3)
        with truth.open("w") as fh:
            for ln in lines:
                fh.write(ln + "\n")
                fh.flush()
                time.sleep(0.1)

    th = threading.Thread(target=writer)
    th.start()
    frames = tmp_path / "live"
    try:
        stats, _ = _view("--truth", str(truth), "--map", str(MAP), "--out-dir", str(frames),
                         "--idle-exit", "1.5", "--fps", "10")
    finally:
        th.join()
    assert stats["records"] == 15
    assert stats["frames"] >= 10                 # it drew while the log grew


def test_bad_options_are_one_line_and_exit_2(tmp_path):
    r = subprocess.run([sys.executable, "-m", "powerbot.app.cli", "view"], cwd=ROOT,
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 2 and "expected --truth and/or --field" in r.stderr
    bad = tmp_path / "bad.map"
    bad.write_text("2D-Map\nLINES\n1 2 3\n")
    r = subprocess.run([sys.executable, "-m", "powerbot.app.cli", "view", "--truth",
                        str(tmp_path / "t.jsonl"), "--map", str(bad)], cwd=ROOT,
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 2 and len(r.stderr.strip().splitlines()) == 1
    assert "line 3" in r.stderr
