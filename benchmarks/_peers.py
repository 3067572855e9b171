"""Peers for the comparing benchmarks: ARIA and AMRISim, found only where the user points.

``POWERBOT_ARIA`` names an ARIA build directory (``examples/simpleMotionCommands``,
``params/powerbot.p``, ``lib/``) and ``POWERBOT_AMRISIM`` an AMRISim build directory (the
``AMRISim`` binary; run headless under ``xvfb-run``), exactly as for ``tests/peers``. Nothing
of either is part of this repository; without them the benchmarks print our figures and say
that no ratio was possible.

Also: CPU time and voluntary context switches (wake-ups) of a process from ``/proc``, so that
every process of one run is measured over the same window.
"""

from __future__ import annotations

import contextlib
import json
import os
import pathlib
import shutil
import signal
import socket
import subprocess
import sys
import time

ROOT = pathlib.Path(__file__).resolve().parent.parent
_HZ = os.sysconf("SC_CLK_TCK")


def find_aria() -> pathlib.Path | None:
    c = os.environ.get("POWERBOT_ARIA")
    if c and (pathlib.Path(c) / "examples" / "simpleMotionCommands").is_file() and (
            pathlib.Path(c) / "params" / "powerbot.p").is_file():
        return pathlib.Path(c)
    return None


def find_amrisim() -> pathlib.Path | None:
    c = os.environ.get("POWERBOT_AMRISIM")
    if c and (pathlib.Path(c) / "AMRISim").exists() and shutil.which("xvfb-run"):
        return pathlib.Path(c)
    return None


def no_ratio(what: str, env: str) -> str:
    return f"no ratio was possible: no {what} here (set {env} to its build directory)"


def cpu_s(pid: int) -> float:
    """User + system CPU seconds of process ``pid`` so far (0.0 once it is gone)."""
    try:
        fields = pathlib.Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    except OSError:
        return 0.0
    return (int(fields[11]) + int(fields[12])) / _HZ


def wakeups(pid: int) -> int:
    """Voluntary context switches of ``pid`` so far: each is one sleep and one wake-up."""
    try:
        for line in pathlib.Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("voluntary_ctxt_switches:"):
                return int(line.split()[1])
    except OSError:
        pass
    return 0


def session_pids(sid: int, comm: str) -> list[int]:
    """Processes of session ``sid`` whose command name is ``comm`` (AMRISim under xvfb-run)."""
    out = []
    for d in pathlib.Path("/proc").iterdir():
        if not d.name.isdigit():
            continue
        try:
            text = (d / "stat").read_text()
        except OSError:
            continue
        name = text[text.index("(") + 1 : text.rindex(")")]
        fields = text.rsplit(")", 1)[1].split()
        if int(fields[3]) == sid and name == comm:
            out.append(int(d.name))
    return out


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def start_sim(*args: str) -> tuple[subprocess.Popen[str], dict[str, object]]:
    """``powerbot sim ARGS`` as a child; returns it and its ``ready`` line."""
    proc = subprocess.Popen([sys.executable, "-m", "powerbot.app.cli", "--log-level", "error",
                             "sim", *args], cwd=ROOT, stdout=subprocess.PIPE,
                            stderr=subprocess.DEVNULL, text=True)
    assert proc.stdout is not None
    return proc, json.loads(proc.stdout.readline())


def session_members(sid: int) -> list[int]:
    """Every live process of session ``sid`` (zombies excluded)."""
    out = []
    for d in pathlib.Path("/proc").iterdir():
        if not d.name.isdigit():
            continue
        try:
            fields = (d / "stat").read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        if int(fields[3]) == sid and fields[0] != "Z":
            out.append(int(d.name))
    return out


def stop(proc: subprocess.Popen[str], *, group: bool = False) -> None:
    """SIGTERM, then SIGKILL after 10 s (the whole session for ``group``: AMRISim under
    ``xvfb-run`` ignores SIGTERM and outlives xvfb-run, so what is left of the session once
    the leader is gone gets SIGKILL after 3 s)."""
    try:
        if group:
            os.killpg(proc.pid, signal.SIGTERM)
        else:
            proc.terminate()
        proc.wait(10)
    except subprocess.TimeoutExpired:
        if group:
            os.killpg(proc.pid, signal.SIGKILL)
        else:
            proc.kill()
        proc.wait(10)
    except ProcessLookupError:
        pass
    if group:
        deadline = time.monotonic() + 3.0
        while session_members(proc.pid) and time.monotonic() < deadline:
            time.sleep(0.1)
        for pid in session_members(proc.pid):
            with contextlib.suppress(ProcessLookupError):
                os.kill(pid, signal.SIGKILL)


def start_amrisim(path: pathlib.Path, port: int, log: pathlib.Path) -> subprocess.Popen[str]:
    """AMRISim headless on ``port`` (a PowerBot, no map); waits for its ready line."""
    proc = subprocess.Popen(
        ["xvfb-run", "-a", str(path / "AMRISim"), "--no-gui", "--nomap", "-r", "powerbot:pb1",
         "-p", str(port), "--log-file", str(log)],
        env=dict(os.environ, AMRISIM=str(path)), stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL, start_new_session=True, text=True)
    deadline = time.monotonic() + 30
    while time.monotonic() < deadline:
        if log.exists() and "ready for a client to connect" in log.read_text(errors="replace"):
            return proc
        time.sleep(0.2)
    stop(proc, group=True)
    raise RuntimeError(f"AMRISim never got ready (log {log})")


def aria_program(aria: pathlib.Path, program: str, *args: str) -> subprocess.Popen[str]:
    env = dict(os.environ, ARIA=str(aria),
               LD_LIBRARY_PATH=f"{aria / 'lib'}:{os.environ.get('LD_LIBRARY_PATH', '')}")
    return subprocess.Popen([str(aria / "examples" / program), *args], cwd=aria / "examples",
                            env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                            text=True)
