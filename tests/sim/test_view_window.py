"""``powerbot view`` with a real window (TkAgg on a virtual X display, ``Xvfb``): it opens,
follows a growing truth log live (the robot's footprint appears, then moves where the log
moves it, read back from the screen itself), stops on Ctrl-C, and opens no internet port;
headless (Agg) it opens none either.

The window test needs ``Xvfb``, tkinter and Pillow's X screen grab; it is skipped without
them. Its X server picks a free display itself (``-displayfd``), so it cannot collide with
another one started at the same time (``xvfb-run -a`` can), and runs with ``-noreset``: by
default an X server resets when its last client leaves, and a connection made meanwhile
fails (matplotlib's display probe and each screen grab are such clients)."""

from __future__ import annotations

import json
import os
import pathlib
import shutil
import subprocess
import sys
import time

import pytest

from ._sockets import inet_sockets

ROOT = pathlib.Path(__file__).resolve().parents[2]
MAP = ROOT / "etc" / "maps" / "corridor-rooms.map"


def _have_window_tools() -> str | None:
    if shutil.which("Xvfb") is None:
        return "no Xvfb"
    try:
        import tkinter  # noqa: F401  # probe only

        from PIL import features
    except ImportError as exc:
        return f"no {exc.name}"
    if not features.check("xcb"):
        return "Pillow without X screen grab (xcb)"
    return None


# Runs with DISPLAY on the test's Xvfb: starts the view in a window, reads the screen back.
DRIVER = r'''
import json, os, signal, subprocess, sys, time
import numpy as np
from PIL import ImageGrab
sys.path.insert(0, sys.argv[4])
from _sockets import inet_sockets

truth, root, mapfile = sys.argv[1], sys.argv[2], sys.argv[3]
env = dict(os.environ, MPLBACKEND="TkAgg")
proc = subprocess.Popen([sys.executable, "-m", "powerbot.app.cli", "view", "--truth", truth,
                         "--map", mapfile, "--fps", "10"], cwd=root, env=env,
                        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
BLUE = np.array([31, 119, 180])       # tab:blue, the true footprint

def screen():
    return np.asarray(ImageGrab.grab(xdisplay=os.environ["DISPLAY"]).convert("RGB")).astype(int)

def blue(img):
    return (abs(img - BLUE) < 30).all(axis=2)

def poll(cond, timeout=40.0):
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if proc.poll() is not None:
            return None
        img = screen()
        if cond(img):
            return img
        time.sleep(0.2)
    return None

out = {}
# 1. the window shows the map (a light figure on the black root window), no robot yet
empty = poll(lambda im: (im.sum(axis=2) > 600).mean() > 0.2)
out["window"] = empty is not None
if empty is not None:
    time.sleep(1.0)
    empty = screen()
    base = blue(empty)
    def write(x):
        with open(truth, "a") as fh:
            for k in range(3):
                fh.write(json.dumps({"t_s": write.t, "x_a_m": x, "y_a_m": 6.25,
                                     "phi_rad": 0.0}) + "\n")
                write.t += 0.1
    write.t = 0.0
    def robot_x(im):
        m = blue(im) & ~base
        return float(np.nonzero(m)[1].mean()) if m.sum() > 40 else None
    # 2. the truth puts the robot at x = 4 m: its footprint appears
    write(4.0)
    a = poll(lambda im: robot_x(im) is not None)
    out["appeared"] = a is not None
    if a is not None:
        xa = robot_x(a)
        # 3. and at x = 16 m: it moves right on the screen
        write(16.0)
        b = poll(lambda im: (robot_x(im) or 0) > xa + 100)
        out["moved_px"] = None if b is None else robot_x(b) - xa
    out["sockets"] = [s.__dict__ for s in inet_sockets(proc.pid)]
proc.send_signal(signal.SIGINT)
try:
    so, se = proc.communicate(timeout=20)
except subprocess.TimeoutExpired:
    proc.kill()
    so, se = proc.communicate()
out["rc"] = proc.returncode
out["stdout"], out["stderr"] = so, se
print(json.dumps(out))
'''


def _run_on_xvfb(driver: pathlib.Path, truth: pathlib.Path
                 ) -> tuple[subprocess.CompletedProcess[str], bool]:
    """The driver run with DISPLAY on a fresh Xvfb; and whether that server died meanwhile."""
    rfd, wfd = os.pipe()
    xvfb = subprocess.Popen(["Xvfb", "-displayfd", str(wfd), "-screen", "0", "900x900x24",
                             "-nolisten", "tcp", "-noreset"], pass_fds=(wfd,),
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    os.close(wfd)
    try:
        with os.fdopen(rfd) as fh:
            display = fh.readline().strip()      # written once the server is ready
        assert display.isdigit(), "Xvfb did not start"
        env = dict(os.environ, DISPLAY=f":{display}")
        env.pop("XAUTHORITY", None)
        r = subprocess.run([sys.executable, str(driver), str(truth), str(ROOT), str(MAP),
                            str(pathlib.Path(__file__).parent)], env=env,
                           capture_output=True, text=True, timeout=80)
        died = xvfb.poll() is not None
    finally:
        xvfb.terminate()
        xvfb.wait(10)
    return r, died


@pytest.mark.slow
@pytest.mark.timeout(180)
def test_window_follows_a_live_log_and_opens_no_port(tmp_path):
    why = _have_window_tools()
    if why:
        pytest.skip(why)
    driver = tmp_path / "driver.py"
    driver.write_text(DRIVER)
    truth = tmp_path / "live.truth.jsonl"
    for _attempt in range(2):
        truth.unlink(missing_ok=True)
        r, server_died = _run_on_xvfb(driver, truth)
        if not server_died:
            break
    else:
        pytest.skip("the virtual X server died under the test twice (killed from outside?)")
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout.strip().splitlines()[-1])
    assert out["window"], out
    assert out.get("appeared"), out
    assert out.get("moved_px") is not None and out["moved_px"] > 100, out
    assert out["rc"] == 0, out
    done = json.loads(out["stdout"].strip().splitlines()[-1])
    assert done["event"] == "view_done" and done["records"] == 6
    assert not [s for s in out["sockets"] if s["listening"] or s["address"] not in
                ("127.0.0.1", "::1")], out["sockets"]


def test_headless_replay_opens_no_port(tmp_path):
    truth = tmp_path / "t.jsonl"
    truth.write_text("".join(json.dumps({"t_s": k * 0.1, "x_a_m": 2.0 + 0.05 * k,
                                         "y_a_m": 6.25, "phi_rad": 0.0}) + "\n"
                             for k in range(16)))
    proc = subprocess.Popen([sys.executable, "-m", "powerbot.app.cli", "view", "--truth",
                             str(truth), "--map", str(MAP), "--replay", "--speed", "1",
                             "--out-dir", str(tmp_path / "frames")], cwd=ROOT,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    seen = []
    try:
        while proc.poll() is None:
            if list((tmp_path / "frames").glob("frame-*.png")):   # drawing: look now
                seen.append(inet_sockets(proc.pid))
            time.sleep(0.1)
    except FileNotFoundError:
        pass                                                   # it ended between looks
    out, err = proc.communicate(timeout=60)
    assert proc.returncode == 0, err
    assert seen and all(s == [] for s in seen), seen
    assert json.loads(out.strip().splitlines()[-1])["frames"] >= 10


def test_no_display_is_one_error_line_and_exit_2(tmp_path):
    env = {k: v for k, v in os.environ.items() if k not in ("DISPLAY", "WAYLAND_DISPLAY")}
    env["MPLBACKEND"] = "Agg"
    r = subprocess.run([sys.executable, "-m", "powerbot.app.cli", "view", "--truth",
                        str(tmp_path / "t.jsonl")], cwd=ROOT, env=env, capture_output=True,
                       text=True, timeout=60)
    assert r.returncode == 2, r
    assert len(r.stderr.strip().splitlines()) == 1 and "no window can open" in r.stderr
