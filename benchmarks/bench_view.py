"""``powerbot view`` speed: frame cost, and keeping up with a live 10 Hz log.

Figures (``name: value unit``):

* ``view_frame_ms`` -- one frame (blitted draw + PNG write), the example map, a full state
  (5 000-point trails, 181 laser rays, 31 sonar rays); also with the 10 002-line map of
  ``bench_map`` as the world (it is in the static background, drawn once).
* ``view_live_*`` -- a writer appends a field log at 10 Hz (tick + SIP + six laser packets per
  period) and a 100 Hz truth log for 10 s; ``powerbot view --fps 10 --out-dir`` follows both
  in another process. Reported: frames drawn against the 100 a 10 fps view should draw, the
  records it read against those written, and the worst time from reading new records to the
  frame being written (the view's lag; it must stay below the 100 ms period).
* ``view_window_*`` -- the same live run with a window instead of PNG files: TkAgg on a
  virtual X server (``Xvfb``; skipped without it or tkinter), frames blitted to the screen.
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import pathlib
import shutil
import subprocess
import sys
import tempfile
import time
from collections.abc import Iterator

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
MAP = os.path.join(ROOT, "etc", "maps", "corridor-rooms.map")


def _full_state(walls):
    from powerbot.sim.view import ViewState

    st = ViewState(walls=walls)
    for k in range(5000):
        a = k / 800.0
        st.add_truth({"t_s": k * 0.01, "x_a_m": 8 + 3 * math.cos(a), "y_a_m": 6 + 3 * math.sin(a),
                      "phi_rad": a + math.pi / 2})
        st.add_field({"event": "tick", "t": k * 0.01, "x": 8 + 3 * math.cos(a),
                      "y": 6 + 3 * math.sin(a), "th": a + math.pi / 2, "px": 8, "py": 6,
                      "px_ref": 8, "py_ref": 6})
    st.add_truth({"t_s": 50.0, "x_a_m": 8.0, "y_a_m": 6.0, "phi_rad": 0.0,
                  "laser": {"pose": [8.25, 6.0, 0.0], "start_rad": -math.pi / 2,
                            "increment_rad": math.pi / 180, "ranges_m": [2.0] * 181}})
    st.sonar_m = dict.fromkeys(range(31), 1.5)
    return st


def frame_ms(walls, n: int = 30) -> float:
    from powerbot.sim.view import Renderer

    st = _full_state(walls)
    r = Renderer(st)
    r.draw(st)
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        for k in range(n):
            r.draw(st)
            r.save(pathlib.Path(tmp) / f"f{k}.png")
        dt = (time.perf_counter() - t0) / n
    r.close()
    return dt * 1000.0


@contextlib.contextmanager
def xvfb() -> Iterator[str | None]:
    """A virtual X display (``:N``) for the window figures, or None without Xvfb/tkinter."""
    try:
        import tkinter  # noqa: F401  # probe only
    except ImportError:
        yield None
        return
    if shutil.which("Xvfb") is None:
        yield None
        return
    rfd, wfd = os.pipe()
    proc = subprocess.Popen(["Xvfb", "-displayfd", str(wfd), "-screen", "0", "900x900x24",
                             "-nolisten", "tcp", "-noreset"], pass_fds=(wfd,),
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    os.close(wfd)
    try:
        with os.fdopen(rfd) as fh:
            n = fh.readline().strip()
        yield f":{n}" if n.isdigit() else None
    finally:
        proc.terminate()
        proc.wait(10)


def live(duration_s: float = 10.0, display: str | None = None) -> dict:
    """``display``: follow in a TkAgg window on that X display instead of writing PNGs."""
    from powerbot.arcos.packets import SimLaserPacket, Sip, encode_sim_laser, encode_sip

    sip = encode_sip(Sip(type=0x32, xpos=0, ypos=0, th_counts=0, left_vel=0, right_vel=0,
                         battery_dv=240, stall_bumpers=0, control=0, flags=0, compass=0,
                         sonar=tuple((n, 1500) for n in range(31)))).hex()
    lasers = [encode_sim_laser(SimLaserPacket(True, 181, f, (2000,) * min(32, 181 - f),
                                              (0,) * min(32, 181 - f), laser_index=0,
                                              flags=0)).hex() for f in range(0, 181, 32)]
    with tempfile.TemporaryDirectory() as tmp:
        field = pathlib.Path(tmp) / "run.jsonl"
        truth = pathlib.Path(tmp) / "run.truth.jsonl"
        out_dir = ["--out-dir", str(pathlib.Path(tmp) / "frames")] if display is None else []
        env = dict(os.environ) if display is None else dict(os.environ, DISPLAY=display,
                                                              MPLBACKEND="TkAgg")
        proc = subprocess.Popen([sys.executable, "-m", "powerbot.app.cli", "view",
                                 "--truth", str(truth), "--field", str(field), "--map", MAP,
                                 "--fps", "10", *out_dir, "--idle-exit", "1.5"], cwd=ROOT,
                                stdout=subprocess.PIPE, text=True, env=env)
        written = 0
        with field.open("w") as ff, truth.open("w") as tf:
            ff.write(json.dumps({"event": "session", "truth_t0_s": 0.0}) + "\n")
            written += 1
            t0 = time.monotonic()
            k = 0
            while time.monotonic() - t0 < duration_s:
                t = k * 0.01
                a = t / 5
                tf.write(json.dumps({"t_s": t, "x_a_m": 8 + 3 * math.cos(a),
                                     "y_a_m": 6 + 3 * math.sin(a), "phi_rad": a}) + "\n")
                written += 1
                if k % 10 == 0:
                    ff.write(json.dumps({"event": "tick", "t": t, "x": 8 + 3 * math.cos(a),
                                         "y": 6 + 3 * math.sin(a), "th": a, "px": 8.0,
                                         "py": 6.0, "px_ref": 8.0, "py_ref": 6.0}) + "\n")
                    ff.write(json.dumps({"event": "rx", "t": t, "hex": sip, "type": "SIP"})
                             + "\n")
                    written += 2
                    for h in lasers:
                        ff.write(json.dumps({"event": "rx", "t": t, "hex": h,
                                             "type": "SIM_LASER_EXT"}) + "\n")
                        written += 1
                    ff.flush()
                    tf.flush()
                k += 1
                delay = t0 + (k * 0.01) - time.monotonic()
                if delay > 0:
                    time.sleep(delay)
        out, _ = proc.communicate(timeout=60)
    stats = json.loads(out.strip().splitlines()[-1])
    stats["written"] = written
    return stats


def main() -> None:
    from benchmarks.bench_map import office_map
    from powerbot.sim.mapfile import load_map, parse_map

    example = load_map(MAP).walls()
    big = parse_map(office_map()).walls()
    print(f"view_frame_ms: {min(frame_ms(example) for _ in range(2)):.1f} ms (example map, "
          f"full state, draw + PNG)")
    print(f"view_frame_ms_10k_map: {min(frame_ms(big) for _ in range(2)):.1f} ms "
          f"(10 002-line map as the world)")
    s = live(10.0)
    print(f"view_live_frames: {s['frames']} frames in a 10 s live 10 Hz log (+1.5 s idle "
          f"exit, minus the view's start-up; 10 fps = 115 at most)")
    print(f"view_live_records: {s['records']} of {s['written']} records read")
    print(f"view_live_lag_ms: p95 {s['p95_lag_s'] * 1000:.0f} ms, worst "
          f"{s['max_lag_s'] * 1000:.0f} ms (read + draw + PNG of a frame; the period is "
          f"100 ms; first frame with the static background {s['first_frame_s'] * 1000:.0f} ms)")
    with xvfb() as display:
        if display is None:
            print("view_window: skipped (no Xvfb or tkinter)")
            return
        w = live(10.0, display)
    print(f"view_window_frames: {w['frames']} frames in a 10 s live 10 Hz log, TkAgg window "
          f"on Xvfb (115 at most)")
    print(f"view_window_records: {w['records']} of {w['written']} records read")
    print(f"view_window_lag_ms: p95 {w['p95_lag_s'] * 1000:.0f} ms, worst "
          f"{w['max_lag_s'] * 1000:.0f} ms (read + draw + blit to the window; period 100 ms)")

if __name__ == "__main__":
    main()
