"""The example map closed-loop, without ARIA: a small sonar wander (in the spirit of ARIA's
``wander``: go, slow down and turn away from what the front sonar see) drives our client
against the simulated robot in lockstep for 60 s, and the truth log shows it never touched a
wall. Sonar, map walls, the grid index and the body collision all take part."""

from __future__ import annotations

import math
import pathlib

from powerbot.arcos.client import ArcosClient
from powerbot.sim.firmware import load_firmware_params
from powerbot.sim.lockstep import LockstepRobot, VirtualClock
from powerbot.sim.mapfile import load_map
from powerbot.sim.world import Bumpers, World, sonar_units

ROOT = pathlib.Path(__file__).resolve().parents[2]
MAP = ROOT / "etc" / "maps" / "corridor-rooms.map"


def _wander(sonar: dict[int, float], turn: float) -> tuple[float, float, float]:
    """(v, w, remembered turn direction) from the PowerBot's front ring (0..6 left to
    centre, 8..14 centre to right)."""
    def rng(*nums: int) -> float:
        return min(sonar.get(n, 5.0) for n in nums)

    front = rng(5, 6, 8, 9)
    left, right = rng(1, 2, 3, 4), rng(10, 11, 12, 13)
    if front < 1.0 or min(left, right) < 0.55:
        if turn == 0.0:
            turn = 1.0 if left > right else -1.0
        return 0.0, 0.5 * turn, turn                 # turn in place, keep the direction
    v = 0.45 if front > 1.6 else 0.2
    return v, max(-0.4, min(0.4, 0.6 * (left - right))), 0.0


def test_sonar_wander_60_s_in_the_example_map_without_touching_a_wall():
    params = load_firmware_params("powerbot")
    m = load_map(MAP)
    world = World(walls=tuple(m.walls()), sonar=sonar_units(params, "powerbot"),
                  bumpers=Bumpers.from_params(params))
    truth: list[dict] = []
    clock = VirtualClock()
    robot = LockstepRobot(clock, world=world, initial_pose=m.start_pose(), params=params,
                          on_truth=truth.append)
    c = ArcosClient(robot.transport(), clock=clock)
    c.connect(timeout_s=5.0)
    c.enable_motors(True)
    turn = 0.0
    t_end = clock.now() + 60.0
    while clock.now() < t_end:
        st = c.state
        if st is not None and st.sonar_m:
            v, w, turn = _wander(st.sonar_m, turn)
            c.set_velocity(v, w)
        c.poll(0.1)
    c.close()
    assert truth[-1]["t_s"] - truth[0]["t_s"] >= 59.0
    assert not any(r["wall_blocked"] for r in truth), "a wall refused the robot's motion"
    assert not any(world.body_overlaps_wall(r["x_a_m"], r["y_a_m"], r["phi_rad"])
                   for r in truth[::5])
    travelled = sum(math.hypot(b["x_a_m"] - a["x_a_m"], b["y_a_m"] - a["y_a_m"])
                    for a, b in zip(truth[::10], truth[10::10], strict=False))
    assert travelled > 8.0, f"the wander hardly moved ({travelled:.1f} m)"
