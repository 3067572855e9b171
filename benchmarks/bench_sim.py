"""Simulator CPU per SIP cycle, serving a client and idle, beside AMRISim's in the same run.

All processes start together and their CPU is read from ``/proc`` over one window
(``WINDOW_S``), repeated ``REPEATS`` times:

- ``sim_cpu_per_cycle_serving``: ``powerbot sim --link PTY`` serving a client in another
  process (ARIA's ``simpleMotionCommands`` when ``POWERBOT_ARIA`` is set, else this project's
  ``ArcosClient`` driving VEL/RVEL every 100 ms): the simulator's CPU per 100 ms cycle.
- ``sim_cpu_per_cycle_idle``: a second ``powerbot sim`` nobody has opened; also its wake-ups
  per second (voluntary context switches).
- ``sim_wakeups_per_s_after_client``: a ``powerbot sim`` whose one client came, drove and
  closed: its wake-ups per second over 5 s with nobody (0 when it sleeps until input; a
  polling loop shows as tens per second).
- With ``POWERBOT_AMRISIM``: the same two figures for AMRISim (headless, TCP) in the same
  window, the same client driving it, and the ratios ours / AMRISim's. Without it: our
  figures only, and a line saying that no ratio was possible.

Run: ``.venv/bin/python -m benchmarks sim``.
"""

from __future__ import annotations

import os
import pathlib
import subprocess
import sys
import tempfile
import time

from benchmarks import _peers

WINDOW_S = float(os.environ.get("POWERBOT_BENCH_WINDOW_S", "20"))
REPEATS = 3
CYCLE_S = 0.1

_CLIENT = r"""
import math, sys, time
from powerbot.arcos.client import ArcosClient
c = ArcosClient.open(sys.argv[1]); c.connect(timeout_s=10.0); c.enable_motors(True)
end = time.monotonic() + float(sys.argv[2]); k = 0
while time.monotonic() < end:
    c.set_velocity(0.3 + 0.1 * math.sin(k / 20), 0.2 * math.cos(k / 30)); c.poll(0.1); k += 1
c.close()
"""


def _client(url: str, seconds: float, aria: pathlib.Path | None) -> subprocess.Popen[str]:
    if aria is not None:
        flag = "-rh" if url.startswith("tcp://") else "-rp"
        where = url.removeprefix("tcp://").split(":")
        args = [flag, where[0]] + (["-rrtp", where[1]] if flag == "-rh" else [])
        return _peers.aria_program(aria, "simpleMotionCommands", *args)
    return subprocess.Popen([sys.executable, "-c", _CLIENT, url, str(seconds)], cwd=_peers.ROOT,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, text=True)


def _window(pids: dict[str, int]) -> dict[str, tuple[float, float]]:
    """CPU ms per cycle and wake-ups per second of each pid over one window."""
    c0 = {k: _peers.cpu_s(p) for k, p in pids.items()}
    w0 = {k: _peers.wakeups(p) for k, p in pids.items()}
    t0 = time.monotonic()
    time.sleep(WINDOW_S)
    dt = time.monotonic() - t0
    return {k: (1e3 * (_peers.cpu_s(p) - c0[k]) / (dt / CYCLE_S),
                (_peers.wakeups(p) - w0[k]) / dt) for k, p in pids.items()}


def _one_run(tmp: pathlib.Path, aria: pathlib.Path | None,
             amrisim: pathlib.Path | None) -> dict[str, tuple[float, float]]:
    link = str(tmp / "robot")
    serving, _ = _peers.start_sim("--link", link)
    idle, _ = _peers.start_sim("--link", str(tmp / "idle"))
    procs: list[tuple[subprocess.Popen[str], bool]] = [(serving, False), (idle, False)]
    pids = {"ours_serving": serving.pid, "ours_idle": idle.pid}
    peer_url = ""
    try:
        if amrisim is not None:
            for key in ("peer_serving", "peer_idle"):
                port = _peers.free_port()
                p = _peers.start_amrisim(amrisim, port, tmp / f"{key}.log")
                procs.append((p, True))
                found = _peers.session_pids(p.pid, "AMRISim")
                if not found:
                    raise RuntimeError("AMRISim started but its process was not found")
                pids[key] = found[0]
                if key == "peer_serving":
                    peer_url = f"tcp://127.0.0.1:{port}"
        clients = [_client(link, WINDOW_S + 8.0, aria)]
        if amrisim is not None:
            clients.append(_client(peer_url, WINDOW_S + 8.0, aria))
        procs += [(c, False) for c in clients]
        time.sleep(4.0)  # handshakes done, everyone streaming
        return _window(pids)
    finally:
        for p, group in reversed(procs):
            _peers.stop(p, group=group)


def idle_after_client(window_s: float = 5.0) -> tuple[float, float]:
    """Wake-ups per second and CPU ms per cycle of a ``powerbot sim`` whose one client has
    come, driven and closed (the pty slave closed again): the idle case after a session."""
    from powerbot.arcos.client import ArcosClient

    with tempfile.TemporaryDirectory() as d:
        link = str(pathlib.Path(d) / "robot")
        sim, _ = _peers.start_sim("--link", link)
        try:
            with ArcosClient.open(link) as c:
                c.enable_motors(True)
                c.set_velocity(0.2, 0.0)
                c.poll(1.0)
            time.sleep(3.0)                  # braked to rest and the session over
            w0, c0, t0 = _peers.wakeups(sim.pid), _peers.cpu_s(sim.pid), time.monotonic()
            time.sleep(window_s)
            dt = time.monotonic() - t0
            return ((_peers.wakeups(sim.pid) - w0) / dt,
                    1e3 * (_peers.cpu_s(sim.pid) - c0) / (dt / CYCLE_S))
        finally:
            _peers.stop(sim)


def main() -> None:
    import logging

    import structlog

    structlog.configure(wrapper_class=structlog.make_filtering_bound_logger(logging.WARNING))
    wk_after, cpu_after = idle_after_client()
    print(f"sim_wakeups_per_s_after_client: {wk_after:.1f} /s (a client came, drove 1 s and "
          f"closed; then 5 s with nobody; {cpu_after:.3f} ms CPU per 100 ms cycle)")
    aria, amrisim = _peers.find_aria(), _peers.find_amrisim()
    client = "ARIA simpleMotionCommands" if aria else "this project's ArcosClient"
    runs = []
    with tempfile.TemporaryDirectory() as d:
        for i in range(REPEATS):
            tmp = pathlib.Path(d) / str(i)
            tmp.mkdir()
            runs.append(_one_run(tmp, aria, amrisim))

    def col(key: str, k: int) -> list[float]:
        return [r[key][k] for r in runs if key in r]

    def span(v: list[float], fmt: str = ".2f") -> str:
        return f"{min(v):{fmt}}-{max(v):{fmt}}" if len(v) > 1 else f"{v[0]:{fmt}}"

    for what in ("serving", "idle"):
        ours = col(f"ours_{what}", 0)
        print(f"sim_cpu_per_cycle_{what}: {min(ours):.3f} ms (per 100 ms cycle, min of "
              f"{REPEATS} windows of {WINDOW_S:g} s, range {span(ours)}; "
              + (f"client: {client})" if what == "serving" else "nobody connected)"))
        if what == "idle":
            wk = col("ours_idle", 1)
            print(f"sim_wakeups_per_s_idle: {min(wk):.1f} /s (range {span(wk, '.1f')})")
        if amrisim is not None:
            peer = col(f"peer_{what}", 0)
            print(f"amrisim_cpu_per_cycle_{what}: {min(peer):.3f} ms (same windows, range "
                  f"{span(peer)})")
            ratios = [o / p for o, p in zip(ours, peer, strict=False) if p > 0]
            if ratios:
                print(f"sim_ratio_{what}: {min(ratios):.2f} x (ours / AMRISim, per window, "
                      f"range {span(ratios)})")
            if what == "idle":
                print(f"amrisim_wakeups_per_s_idle: {min(col('peer_idle', 1)):.1f} /s")
    if amrisim is None:
        print("sim_ratio: " + _peers.no_ratio("AMRISim", "POWERBOT_AMRISIM"))


if __name__ == "__main__":
    main()
