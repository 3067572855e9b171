"""Soak: does the daemon's memory stay flat over a long run? (issue 10, §5)

Runs the daemon in lockstep on the embedded simulated PowerBot (the whole wire path: client,
firmware, plant; ENN velocity source, linearizing controller, the safety supervisor) on the
compact seed circle for ``POWERBOT_BENCH_SOAK_S`` simulated seconds (default 3600, about
15-30 s of wall time), without a field log (its size is the disk's business, not memory's).
The resident set size (``/proc/self/statm``, current, not peak) is sampled every simulated
minute; growth is measured from the end of a 300 s warm-up (caches, the ENN's buffers, the
allocator's arenas) to the end, and reported per simulated hour. Target: < 1 MB/h (it was
about 11.5 MB/h with the loop's per-tick lists: 49.9 -> 61.4 MB in 3600 s).
Run: ``.venv/bin/python -m benchmarks soak``.
"""

from __future__ import annotations

import os
import resource
import time

SOAK_S = float(os.environ.get("POWERBOT_BENCH_SOAK_S", "3600"))
WARMUP_S = min(300.0, SOAK_S / 4)
SAMPLE_S = 60.0


def rss_mb() -> float:
    """Current resident set size, MB (Linux ``/proc/self/statm``; else the peak)."""
    try:
        with open("/proc/self/statm") as fh:
            pages = int(fh.read().split()[1])
        return pages * os.sysconf("SC_PAGE_SIZE") / 1e6
    except (OSError, ValueError, IndexError):
        return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1e3


def soak(duration_s: float = SOAK_S) -> dict[str, float]:
    import structlog

    from powerbot.app.config import load_config
    from powerbot.app.daemon import Daemon
    from powerbot.app.run import controller_factory, lockstep_connector, velocity_source_factory
    from powerbot.control.references import seed000_circle_compact

    structlog.configure(wrapper_class=structlog.make_filtering_bound_logger(40))
    cfg = load_config(None, {"sim.lockstep": True, "run.duration_s": duration_s})
    clock, connect = lockstep_connector(cfg, [], None)
    samples: list[tuple[float, float]] = []
    next_sample = [0.0]

    def progress_probe() -> bool:  # polled by the loop: sample RSS on simulated time
        t = clock.now()
        if t >= next_sample[0]:
            samples.append((t, rss_mb()))
            next_sample[0] = t + SAMPLE_S
        return False

    daemon = Daemon(cfg, clock=clock, connect=connect,
                    reference=seed000_circle_compact(duration_s + 10.0),
                    make_controller=controller_factory(cfg),
                    make_velocity_source=velocity_source_factory(cfg), fieldlog=None,
                    should_stop=progress_probe)
    t0 = time.perf_counter()
    outcome = daemon.run()
    wall = time.perf_counter() - t0
    samples.append((clock.now(), rss_mb()))
    warm = next(((t, m) for t, m in samples if t >= WARMUP_S), samples[0])
    end = samples[-1]
    hours = max(end[0] - warm[0], 1e-9) / 3600.0
    return {"sim_s": end[0], "wall_s": wall, "ticks": float(outcome.summary.get("ticks", 0)),
            "rss_start_mb": samples[0][1], "rss_warm_mb": warm[1], "rss_end_mb": end[1],
            "growth_mb_per_h": (end[1] - warm[1]) / hours,
            "peak_mb": max(m for _, m in samples), "exit": float(outcome.code)}


def main() -> None:
    r = soak()
    print(f"soak: {r['sim_s']:.0f} simulated s ({r['ticks']:.0f} ticks) in {r['wall_s']:.1f} s "
          f"wall, exit {r['exit']:.0f}")
    print(f"RSS start / after {WARMUP_S:.0f} s warm-up / end: {r['rss_start_mb']:.1f} / "
          f"{r['rss_warm_mb']:.1f} / {r['rss_end_mb']:.1f} MB (peak {r['peak_mb']:.1f} MB)")
    print(f"RSS growth: {r['growth_mb_per_h']:.2f} MB per simulated hour (target < 1)")


if __name__ == "__main__":
    main()
