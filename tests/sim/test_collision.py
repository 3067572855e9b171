"""Solid walls: the footprint geometry, the plant's contact rule, and a robot driven into a
wall in lockstep with this project's client (stopped, stalled in the SIP, able to back out).

Penetration is checked against the footprint corners computed here from the ARIA parameters
(RobotLengthFront 369 mm, RobotLengthRear 542 mm, RobotWidth 680 mm), not with the
simulator's own overlap test.
"""

from __future__ import annotations

import math

import pytest

from powerbot.arcos.client import ArcosClient
from powerbot.sim.lockstep import LockstepRobot, VirtualClock, make_plant
from powerbot.sim.world import Wall, World

WALL_X = 2.0
_FRONT, _REAR, _HALF_W = 0.369, -0.542, 0.34


def _corner_x_max(x: float, y: float, th: float) -> float:
    """Largest world x of the footprint's corners (how far the body reaches towards +x)."""
    c, s = math.cos(th), math.sin(th)
    return max(x + c * lx - s * ly for lx in (_FRONT, _REAR) for ly in (_HALF_W, -_HALF_W))


# ---------------------------------------------------------------------------- geometry
def test_body_overlap_uses_the_footprint_rectangle():
    w = World(walls=(Wall(WALL_X, -5.0, WALL_X, 5.0),))
    assert not w.body_overlaps_wall(WALL_X - _FRONT - 1e-3, 0.0, 0.0)
    assert w.body_overlaps_wall(WALL_X - _FRONT + 1e-3, 0.0, 0.0)
    assert not w.body_overlaps_wall(WALL_X + _REAR - 1e-3, 0.0, math.pi)   # backing up
    assert w.body_overlaps_wall(WALL_X + _REAR + 1e-3, 0.0, math.pi)
    side = World(walls=(Wall(-3.0, _HALF_W + 1e-3, 3.0, _HALF_W + 1e-3),))
    assert not side.body_overlaps_wall(0.0, 0.0, 0.0)
    assert side.body_overlaps_wall(0.0, 2e-3, 0.0)
    # a short wall entirely under the body, and one crossing it diagonally
    assert World(walls=(Wall(0.1, 0.0, 0.2, 0.1),)).body_overlaps_wall(0.0, 0.0, 0.0)
    assert World(walls=(Wall(-1.0, -1.0, 1.0, 1.0),)).body_overlaps_wall(0.0, 0.0, 0.3)
    assert not World().body_overlaps_wall(0.0, 0.0, 0.0)


def test_a_corner_touching_a_wall_sets_its_bumper_segment():
    # heading 30 deg, the front-right corner 5 mm from the wall: the centre of segment 6 is
    # 24 mm away, its end (the corner) 5 mm, so the segment is in contact
    th = math.radians(30)
    x = WALL_X - 0.005 - (_corner_x_max(0.0, 0.0, th))
    w = World(walls=(Wall(WALL_X, -5.0, WALL_X, 5.0),))
    assert not w.body_overlaps_wall(x, 0.0, th)
    bits = w.bumper_bits(x, 0.0, th)
    assert bits == 1 << (9 + 6)


# ---------------------------------------------------------------------------- plant rule
def test_plant_refuses_to_enter_an_obstacle_but_leaves_one_it_starts_in():
    plant = make_plant()
    plant.set_obstacles(lambda x, y, th: x < 0.5)   # starts inside: free until clear
    plant.set_velocity(0.4, 0.0)
    plant.advance(3.0)
    assert plant.true_pose()[0] > 0.6
    plant.set_velocity(-0.4, 0.0)
    plant.advance(8.0)
    x, _, _ = plant.true_pose()
    assert 0.5 < x < 0.51 and plant.wall_blocked
    assert plant.truth().wall_blocked
    assert plant.state[5] == plant.state[6] == 0.0
    assert plant.stall_flags == (True, True)


# ---------------------------------------------------------------------------- lockstep
def _drive_at_wall(th0: float = 0.0, v: float = 0.5, seconds: float = 6.0, world=None):
    """Robot at the origin heading ``th0``, a wall across x = 2 m, VEL ``v`` for ``seconds``.
    Returns (clock, robot, client, truths, states)."""
    truths: list[dict] = []
    clock = VirtualClock()
    world = world or World(walls=(Wall(WALL_X, -5.0, WALL_X, 5.0),))
    robot = LockstepRobot(clock, world=world, initial_pose=(0.0, 0.0, th0),
                          on_truth=truths.append)
    client = ArcosClient(robot.transport(), clock=clock)
    client.connect(timeout_s=5.0)
    client.enable_motors(True)
    client.set_velocity(v, 0.0)
    states = _poll(client, seconds)
    return clock, robot, client, truths, states


def _poll(client, seconds):
    out = []
    for _ in range(round(seconds / 0.1)):
        out += client.poll(0.1)
    return out


def _reach(truths) -> float:
    return max(_corner_x_max(t["x_a_m"], t["y_a_m"], t["phi_rad"]) for t in truths)


def test_driving_into_a_wall_stops_the_robot_and_stalls_both_wheels():
    _, robot, client, truths, states = _drive_at_wall(v=0.5, seconds=7.0)
    assert _reach(truths) <= WALL_X + 0.01            # never (visibly) inside the wall
    last = truths[-1]
    assert _corner_x_max(last["x_a_m"], last["y_a_m"], last["phi_rad"]) > WALL_X - 0.005
    assert abs(last["w_r_rad_s"]) < 1e-9 and abs(last["w_l_rad_s"]) < 1e-9
    assert last["saturated_r"] and last["saturated_l"] and last["wall_blocked"]
    # the SIP: both stall bits, all front bumper segments, no speed
    s = states[-1]
    assert s.stall_left and s.stall_right
    assert s.sip.stall_bumpers & 0x0101 == 0x0101
    assert s.bumpers_front == 0x7F and s.bumpers_rear == 0
    assert abs(s.v_m_s) < 0.005 and abs(s.left_m_s) < 0.005 and abs(s.right_m_s) < 0.005
    # the stall is flagged only after the torque has saturated for stall_time_s
    t_contact = next(t["t_s"] for t in truths if t["wall_blocked"])
    t_sat = next(t["t_s"] for t in truths if t["saturated_r"] and t["saturated_l"])
    t_stall = next(x.t_s for x in states if x.stall_left and x.stall_right)
    stall_time = robot.plant.config.stall_time_s
    assert not any(x.stall_left or x.stall_right for x in states if x.t_s < t_contact)
    assert t_contact < t_sat and t_stall >= t_sat + stall_time - 1e-9
    assert t_stall - t_contact < 1.0
    client.close()


def test_reversing_away_from_the_wall_releases_the_stall():
    _, _, client, truths, states = _drive_at_wall(v=0.5, seconds=6.0)
    assert states[-1].stall_left and states[-1].stall_right
    x_stop = truths[-1]["x_a_m"]
    client.set_velocity(-0.3, 0.0)
    later = _poll(client, 5.0)
    s = later[-1]
    assert not (s.stall_left or s.stall_right) and s.bumpers_front == 0
    assert s.v_m_s == pytest.approx(-0.3, abs=0.02)
    assert truths[-1]["x_a_m"] < x_stop - 0.4
    assert not truths[-1]["wall_blocked"]
    client.close()


def test_at_a_corner_contact_the_robot_turns_either_way_without_entering_the_wall():
    th0 = math.radians(30)              # the front-right corner meets the wall first
    _, _, client, truths, states = _drive_at_wall(th0=th0, v=0.5, seconds=5.0)
    assert any(t["wall_blocked"] for t in truths)
    assert states[-1].bumpers_front & (1 << 6)
    client.set_velocity(0.0, 0.0)
    _poll(client, 2.0)
    # counter-clockwise swings that corner into the wall: the wall shoves the body back
    client.set_velocity(0.0, math.radians(20))
    _poll(client, 3.0)
    assert truths[-1]["phi_rad"] > th0 + math.radians(40)
    # clockwise moves it away
    client.set_velocity(0.0, math.radians(-20))
    _poll(client, 6.0)
    assert truths[-1]["phi_rad"] < th0 - math.radians(30)
    assert _reach(truths) <= WALL_X + 1e-3
    client.close()


def test_flush_against_a_wall_the_robot_turns_in_place_and_drives_off():
    _, _, client, truths, states = _drive_at_wall(v=0.5, seconds=6.0)
    assert states[-1].stall_left and states[-1].stall_right
    n0 = len(truths)
    client.set_velocity(0.0, math.radians(30))
    _poll(client, 4.0)
    assert truths[-1]["phi_rad"] > math.radians(60)     # turned away from the wall
    assert _reach(truths) <= WALL_X + 1e-3               # never inside it
    assert any(t["wall_blocked"] for t in truths[n0:])   # the wall shoved the corner back
    client.set_velocity(0.3, 0.0)                        # now heading along/away: drives off
    _poll(client, 3.0)
    assert math.hypot(truths[-1]["x_a_m"] - truths[n0]["x_a_m"],
                      truths[-1]["y_a_m"] - truths[n0]["y_a_m"]) > 0.3
    assert not (client.state.stall_left or client.state.stall_right)
    assert _reach(truths) <= WALL_X + 1e-3
    client.close()


def test_driving_along_a_wall_in_contact_slides_and_never_penetrates():
    """A wall along y = 0.4 m, just clear of the body's front-left corner (0.371 m at 5 deg):
    heading 5 deg towards it the body meets it and slides along it, keeping its speed."""
    wall_y = 0.4
    world = World(walls=(Wall(-5.0, wall_y, 20.0, wall_y),))
    _, _, client, truths, states = _drive_at_wall(th0=math.radians(5), v=0.4, seconds=8.0,
                                                  world=world)

    def reach_y(t):
        c, s_ = math.cos(t["phi_rad"]), math.sin(t["phi_rad"])
        return max(t["y_a_m"] + s_ * lx + c * ly for lx in (_FRONT, _REAR)
                   for ly in (_HALF_W, -_HALF_W))

    assert max(reach_y(t) for t in truths) <= wall_y + 1e-3
    assert any(t["wall_blocked"] for t in truths)
    assert truths[-1]["x_a_m"] > 2.0                     # kept going along the wall
    assert not (states[-1].stall_left or states[-1].stall_right)
    client.close()


def test_oblique_hit_slides_along_the_wall_head_on_hit_stalls():
    _, _, client, truths, _ = _drive_at_wall(th0=math.radians(60), v=0.4, seconds=8.0)
    assert _reach(truths) <= WALL_X + 1e-3
    assert truths[-1]["y_a_m"] > 2.5                     # slid along x = 2 towards +y
    client.close()


def test_walls_that_are_not_touched_change_nothing_and_non_solid_walls_are_ghosts():
    far = World(walls=(Wall(50.0, -5.0, 50.0, 5.0),))   # beyond the sonar's range too
    *_, t_none, s_none = _drive_at_wall(v=0.5, seconds=6.0, world=World())
    *_, t_far, s_far = _drive_at_wall(v=0.5, seconds=6.0, world=far)
    assert t_none == t_far and s_none == s_far
    ghost = World(walls=(Wall(WALL_X, -5.0, WALL_X, 5.0),), solid=False)
    *_, t_ghost, s_ghost = _drive_at_wall(v=0.5, seconds=6.0, world=ghost)
    assert _reach(t_ghost) > WALL_X + 0.5             # drove through it
    assert [t["x_g_m"] for t in t_ghost] == [t["x_g_m"] for t in t_none]
    assert not any(x.stall_left or x.stall_right for x in s_ghost)


def test_push_out_is_the_smallest_shove_clear_of_the_walls():
    from powerbot.sim.contact import push_out
    w = World(walls=(Wall(WALL_X, -5.0, WALL_X, 5.0),))
    assert push_out(w, 0.0, 0.0, 0.0) == (0.0, 0.0)                  # clear: no shove
    dx, dy = push_out(w, WALL_X - _FRONT + 0.01, 0.0, 0.0)            # 10 mm in, head-on
    assert dx == pytest.approx(-0.01, abs=1e-5) and dy == pytest.approx(0.0, abs=1e-9)
    th = math.radians(30)                                             # a corner 5 mm in
    x = WALL_X + 0.005 - _corner_x_max(0.0, 0.0, th)
    dx, dy = push_out(w, x, 0.0, th)
    assert dx == pytest.approx(-0.005, abs=1e-5) and abs(dy) < 1e-9   # along the wall normal
    assert not w.body_overlaps_wall(x + dx, dy, th)
    across = World(walls=(Wall(0.0, -5.0, 0.0, 5.0),))                # a wall through the body
    assert push_out(across, 0.0, 0.0, 0.0) is None
