"""Daemon CPU per control tick and field-logging overhead per tick, at 10 Hz and 50 Hz.

- ``daemon_cpu_per_tick``: real time, ``powerbot run`` against the child ``powerbot sim`` on a
  pty (the simulator is another process, so its physics is not counted): the daemon's own
  process CPU during the run (``summary.cpu_s``: decoding every SIP, estimator, controller,
  safety gate, command encoding, the field log) divided by the ticks. Also as a fraction of
  one core.
- ``logging_overhead_per_tick``: in process, lockstep, the same deterministic run twice, with
  the field log (every rx/tx packet and tick) and without any log; the CPU difference divided
  by the ticks. The simulator's cost is identical in both runs and cancels.

Run: ``.venv/bin/python -m benchmarks daemon``.
"""

from __future__ import annotations

import json
import pathlib
import subprocess
import sys
import tempfile
import time

RT_SECONDS = 8.0
LOCKSTEP_SECONDS = 60.0
REPEATS = 3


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
    from powerbot.app.run import build_reference, controller_factory, lockstep_connector
    from powerbot.app.run import velocity_source_factory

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


def main() -> None:
    import structlog

    structlog.configure(wrapper_class=structlog.make_filtering_bound_logger(40))  # errors only
    with tempfile.TemporaryDirectory() as d:
        tmp = pathlib.Path(d)
        for hz, period in ((10, 0.1), (50, 0.02)):
            cpu, dur, ticks = _realtime(period, tmp)
            print(f"daemon_cpu_per_tick_{hz}hz: {1e3 * cpu / ticks:.3f} ms "
                  f"(real time over a pty; {ticks} ticks, a {dur:.1f} s run incl. connect "
                  "and braking)")
            print(f"daemon_cpu_load_{hz}hz: {100 * cpu / dur:.1f} % of one core")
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
