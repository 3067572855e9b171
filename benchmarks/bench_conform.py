"""Conformance suite speed: the whole ``powerbot conform`` suite against the lockstep
simulator.

Figures (``name: value unit``):

* ``conform_lockstep_wall_s`` — wall time of every check (motion and the long drive included)
  against ``sim.lockstep`` on the virtual clock; what the CI quirk tests pay per run.
* ``conform_lockstep_virtual_s`` — the simulated time the same run covers (what it would take
  against a real-time robot, sessions and handshakes included).
* ``conform_checks`` — how many checks ran.
* ``conform_links_opened`` — how often the bench opened the link (1: the whole run held one
  link, sessions separated by CLOSE and a new SYNC on it).

The real-time figure (``powerbot conform`` over a pty against ``powerbot sim``) is quoted in
the README with its command; it is dominated by the checks' own waits.
"""

from __future__ import annotations

import logging
import time

import structlog


def main() -> None:
    structlog.configure(wrapper_class=structlog.make_filtering_bound_logger(logging.WARNING))
    from powerbot.arcos.conform import CHECKS
    from powerbot.arcos.conform import checks as _checks  # noqa: F401 (registers the checks)
    from powerbot.arcos.conform.bench import Bench
    from powerbot.sim.lockstep import LockstepRobot, VirtualClock

    clock = VirtualClock()
    robot = LockstepRobot(clock)
    bench = Bench(robot.transport, clock=clock, url="lockstep", allow_motion=True,
                  allow_long_drive=True)
    t0 = time.perf_counter()
    bench.discover()
    results = bench.run(CHECKS)
    wall = time.perf_counter() - t0
    bench.close()
    print(f"conform_lockstep_wall_s: {wall:.2f} s")
    print(f"conform_lockstep_virtual_s: {clock.now():.1f} s")
    print(f"conform_checks: {len(results)}")
    print(f"conform_links_opened: {bench.links_opened}")


if __name__ == "__main__":
    main()
