"""Daemon CPU per control tick and field-logging overhead per tick, at 10 Hz and 50 Hz.

- ``daemon_cpu_per_tick``: real time, ``powerbot run`` against the child ``powerbot sim`` on a
  pty (the simulator is another process, so its physics is not counted): the daemon's own
  process CPU during the run (``summary.cpu_s``: decoding every SIP, estimator, controller,
  safety gate, command encoding, the field log) divided by the ticks. Also as a fraction of
  one core.
- ``logging_overhead_per_tick``: in process, lockstep, the same deterministic run twice, with
  the field log (every rx/tx packet and tick) and without any log; the CPU difference divided
  by the ticks. The simulator's cost is identical in both runs and cancels.

- ``daemon_cpu_per_cycle_window``: as the issue measures it: ``powerbot run`` (linearizing,
  ENN, full field log with packet hex) against a separate ``powerbot sim --link`` over a pty,
  its CPU read from ``/proc`` over a window of ``WINDOW_S`` in the middle of the run, per
  100 ms cycle. With ``POWERBOT_ARIA`` set, ARIA's ``simpleMotionCommands`` runs against a
  second ``powerbot sim`` in the same window, and the ratio ours / ARIA's is printed;
  without it, a line says that no ratio was possible.

Run: ``.venv/bin/python -m benchmarks daemon``.
"""

from __future__ import annotations

import json
import os
import pathlib
import subprocess
import sys
import tempfile
import time

from benchmarks import _peers

RT_SECONDS = 8.0
LOCKSTEP_SECONDS = 60.0
REPEATS = 3
WINDOW_S = float(os.environ.get("POWERBOT_BENCH_WINDOW_S", "20"))


def _realtime(period_s: float, tmp: pathlib.Path) -> tuple[float, float, int]:
    log = tmp / f"rt_{period_s}.jsonl"
    p = subprocess.run([sys.executable, "-m", "powerbot.app.cli", "--log-level", "error", "run",
                        "--trajectory", "seed000-circle-compact", "--duration", str(RT_SECONDS),
                        "--period", str(period_s), "--log", str(log), "--force"],
                       capture_output=True, text=True, timeout=120, check=False)
    if p.returncode != 0:
        raise RuntimeError(p.stderr)
    last = json.loads(log.read_text().splitlines()[-1])
    return float(last["cpu_s"]), float(last["duration_s"]), int(last["ticks"])


def _lockstep_cpu(period_s: float, log_path: pathlib.Path | None) -> tuple[float, int, int]:
    from powerbot.app.config import apply_overrides, load_config
    from powerbot.app.daemon import Daemon
    from powerbot.app.fieldlog import FieldLog
    from powerbot.app.run import (
        build_reference,
        controller_factory,
        lockstep_connector,
        velocity_source_factory,
    )

    cfg = apply_overrides(load_config(), {"run.period_s": period_s,
                                          "run.trajectory": "seed000-circle-compact",
                                          "run.duration_s": LOCKSTEP_SECONDS})
    flog = FieldLog(log_path, force=True) if log_path is not None else None
    clock, connect = lockstep_connector(cfg, [], None)
    d = Daemon(cfg, clock=clock, connect=connect, reference=build_reference(cfg.run.trajectory),
               make_controller=controller_factory(cfg),
               make_velocity_source=velocity_source_factory(cfg), fieldlog=flog)
    t0 = time.process_time()
    out = d.run()
    cpu = time.process_time() - t0
    lines = 0
    if flog is not None:
        lines = flog.lines
        flog.close()
    return cpu, out.summary["ticks"], lines


def _window_run(tmp: pathlib.Path, aria: pathlib.Path | None) -> tuple[float, float | None]:
    """(our CPU ms per 100 ms cycle, ARIA's or None) over one shared window."""
    procs: list[subprocess.Popen[str]] = []
    try:
        sim, _ = _peers.start_sim("--link", str(tmp / "robot"))
        procs.append(sim)
        ours = subprocess.Popen(
            [sys.executable, "-m", "powerbot.app.cli", "--log-level", "error", "run",
             str(tmp / "robot"), "--trajectory", "seed000-circle-compact", "--duration",
             str(WINDOW_S + 10.0), "--log", str(tmp / "window.jsonl"), "--force"],
            cwd=_peers.ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, text=True)
        procs.append(ours)
        peer = None
        if aria is not None:
            sim2, _ = _peers.start_sim("--link", str(tmp / "robot2"))
            procs.append(sim2)
            peer = _peers.aria_program(aria, "simpleMotionCommands", "-rp", str(tmp / "robot2"))
            procs.append(peer)
        time.sleep(5.0)  # both connected and driving
        c0 = _peers.cpu_s(ours.pid), _peers.cpu_s(peer.pid) if peer else 0.0
        t0 = time.monotonic()
        time.sleep(WINDOW_S)
        cycles = (time.monotonic() - t0) / 0.1
        c1 = _peers.cpu_s(ours.pid), _peers.cpu_s(peer.pid) if peer else 0.0
        ours.wait(WINDOW_S + 30)
        return (1e3 * (c1[0] - c0[0]) / cycles,
                1e3 * (c1[1] - c0[1]) / cycles if peer is not None else None)
    finally:
        for p in reversed(procs):
            if p.poll() is None:
                _peers.stop(p)


def main() -> None:
    import structlog

    structlog.configure(wrapper_class=structlog.make_filtering_bound_logger(40))  # errors only
    with tempfile.TemporaryDirectory() as d:
        tmp = pathlib.Path(d)
        aria = _peers.find_aria()
        ours_w, peer_w = [], []
        for i in range(REPEATS):
            sub = tmp / f"w{i}"
            sub.mkdir()
            o, p = _window_run(sub, aria)
            ours_w.append(o)
            if p is not None:
                peer_w.append(p)
        print(f"daemon_cpu_per_cycle_window: {min(ours_w):.3f} ms (powerbot run, linearizing, "
              f"ENN, full log, /proc CPU over {WINDOW_S:g} s windows, min of {REPEATS}, range "
              f"{min(ours_w):.3f}-{max(ours_w):.3f})")
        if aria is not None and peer_w:
            print(f"aria_cpu_per_cycle_window: {min(peer_w):.3f} ms (simpleMotionCommands, "
                  f"same windows, range {min(peer_w):.3f}-{max(peer_w):.3f})")
            ratios = [o / p for o, p in zip(ours_w, peer_w, strict=False) if p > 0]
            if ratios:
                print(f"daemon_ratio_to_aria: {min(ratios):.1f} x (ours / ARIA per window, "
                      f"range {min(ratios):.1f}-{max(ratios):.1f})")
        else:
            print("daemon_ratio_to_aria: " + _peers.no_ratio("ARIA", "POWERBOT_ARIA"))
        per_tick = {}
        for hz, period in ((10, 0.1), (50, 0.02)):
            cpu, dur, ticks = _realtime(period, tmp)
            per_tick[hz] = cpu / ticks
            print(f"daemon_cpu_per_tick_{hz}hz: {1e3 * cpu / ticks:.3f} ms "
                  f"(real time over a pty; {ticks} ticks, a {dur:.1f} s run incl. connect "
                  "and braking)")
            print(f"daemon_cpu_load_{hz}hz: {100 * cpu / dur:.1f} % of one core")
        print(f"daemon_per_tick_50hz_over_10hz: {per_tick[50] / per_tick[10]:.2f} x "
              "(goal <= 2)")
        for hz, period in ((10, 0.1), (50, 0.02)):
            with_log, without = [], []
            ticks = lines = 0
            for i in range(REPEATS):
                c, ticks, lines = _lockstep_cpu(period, tmp / f"ls_{hz}_{i}.jsonl")
                with_log.append(c)
                c, _, _ = _lockstep_cpu(period, None)
                without.append(c)
            over = (min(with_log) - min(without)) / ticks
            size = (tmp / f"ls_{hz}_0.jsonl").stat().st_size
            print(f"logging_overhead_per_tick_{hz}hz: {1e6 * over:.1f} us "
                  f"({lines / ticks:.1f} lines and {size / ticks:.0f} bytes per tick; "
                  f"min of {REPEATS} lockstep runs of {LOCKSTEP_SECONDS:g} s)")


if __name__ == "__main__":
    main()
