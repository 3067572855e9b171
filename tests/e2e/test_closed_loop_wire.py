"""Closed loop over the wire, in lockstep (issue 4, "Tests and figures").

Each case runs the real stack on one virtual clock: ``ControlLoop`` → controller →
``SafetyGate`` → ``ArcosClient`` (VEL/RVEL bytes) → ``sim.lockstep`` link → ``Firmware``
(wheel PID, SIP bytes) → ``Plant`` → back through the codec to a ``RobotState``. The
velocity source is the SIP's measured wheel speeds. Nothing is mocked and nothing sleeps.

The reference is moved into the client's odometry frame from the first SIP (ARCOS odometry
wraps at 15 bits, so the client's frame is not the world frame, arcos-protocol.md §7).

Bounds (RMS / max of the tracking error after the convergence window ``CONV_S``) are the
measured figures with margin; the measured values are in the lead's README table and in
``BOUNDS`` comments. The issue's one fixed number: linearizing on the circle < 2 cm RMS
after 10 s.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass

import pytest

from powerbot.arcos.limits import Limits
from powerbot.control.kanayama import KanayamaController
from powerbot.control.linearizing import LinearizingController
from powerbot.control.loop import ControlLoop
from powerbot.control.records import TickRecord
from powerbot.control.references import (
    FigureEightReference,
    InitialPose,
    seed000_circle,
    seed000_circle_compact,
    seed000_line,
)
from powerbot.control.velocity import make_velocity_source
from powerbot.model.robot import preset

from ..support import lockstep_session

CONV_S = 10.0
LIMITS = os.environ.get("POWERBOT_TEST_LIMITS", "absolute")
PARAMS = preset("default")


@dataclass(frozen=True)
class Frame:
    """World → odometry frame: p_odo = R(dth) p_world + (dx, dy)."""

    dx: float
    dy: float
    dth: float

    @classmethod
    def between(cls, world: tuple[float, float, float], odo: tuple[float, float, float]
                ) -> Frame:
        dth = odo[2] - world[2]
        c, s = math.cos(dth), math.sin(dth)
        return cls(odo[0] - (c * world[0] - s * world[1]),
                   odo[1] - (s * world[0] + c * world[1]), dth)

    def vec(self, x: float, y: float) -> tuple[float, float]:
        c, s = math.cos(self.dth), math.sin(self.dth)
        return c * x - s * y, s * x + c * y


class FramedRef:
    def __init__(self, ref, frame: Frame) -> None:
        self.ref, self.frame = ref, frame
        self.duration_s = ref.duration_s

    def sample(self, t: float):
        s = self.ref.sample(t)
        f = self.frame
        x, y = f.vec(s.x_m, s.y_m)
        vx, vy = f.vec(s.vx_m_s, s.vy_m_s)
        ax, ay = f.vec(s.ax_m_s2, s.ay_m_s2)
        th = math.atan2(math.sin(s.th_rad + f.dth), math.cos(s.th_rad + f.dth))
        return type(s)(t=s.t, x_m=x + f.dx, y_m=y + f.dy, vx_m_s=vx, vy_m_s=vy, ax_m_s2=ax,
                       ay_m_s2=ay, th_rad=th, v_m_s=s.v_m_s, w_rad_s=s.w_rad_s,
                       finished=s.finished)


def figure_eight():
    # a = 2 m, one eight in 60 s (peak 0.30 m/s at the crossing), starting at the crossing
    return FigureEightReference((0.0, 0.0), 2.0, 60.0, duration_s=40.0,
                                initial_pose=InitialPose(0.0, 0.0, math.radians(45.0), "axle"))


REFERENCES = {
    "line": lambda: seed000_line(duration_s=30.0),
    "circle": lambda: seed000_circle(duration_s=30.0),
    "circle-compact": lambda: seed000_circle_compact(duration_s=30.0),
    "eight": figure_eight,
}


def _connected(start, **robot_kw):
    """The lockstep PowerBot (these tests' physics, seed 1) at ``start``, client connected,
    motors enabled, first state in."""
    s = lockstep_session(physics=PARAMS, initial_pose=start, seed=1, connect_timeout_s=10.0,
                         enable=True, settle_s=0.3, **robot_kw)
    return s.clock, s.robot, s.client


def run_wire(controller_kind: str, ref_name: str, limits_kind: str = "absolute"):
    """One closed-loop run; returns (summary, records, truth after the robot has stopped)."""
    ref = REFERENCES[ref_name]()
    start = ref.initial_pose.axle(PARAMS.com_offset_m)
    clock, robot, client = _connected(start)
    st = client.state
    frame = Frame.between(start, (st.x_m, st.y_m, st.th_rad))
    if limits_kind == "absolute":  # raised to the CONFIG "Top" values; the loop sends them
        assert client.limits is not None
        limits = client.limits.at_tops()
        loop_limits: Limits | None = limits
    else:  # the firmware's current limits, the loop's default
        assert client.limits is not None
        limits, loop_limits = client.limits, None
    # the controllers get the same limits, so a clamp is back-calculated, not wound up
    if controller_kind == "linearizing":
        controller = LinearizingController(PARAMS, limits=limits)
    else:
        controller = KanayamaController(limits=limits, wheel_radius_m=PARAMS.wheel_radius_m,
                                        half_track_m=PARAMS.half_track_m)
    source = make_velocity_source("sip", wheel_radius_m=PARAMS.wheel_radius_m,
                                  half_track_m=PARAMS.half_track_m)
    records: list[TickRecord] = []
    loop = ControlLoop(clock, client, controller, FramedRef(ref, frame), source,
                       limits=loop_limits, on_record=records.append, convergence_s=CONV_S)
    assert loop.period_s == pytest.approx(0.1)  # the SIP cycle from CONFIG
    summary = loop.run()
    t_end = clock.now()
    while clock.now() < t_end + 4.0:  # keep the link alive while the firmware ramps down
        client.poll(0.1)
    truth = robot.truth()
    client.close()
    return summary, records, truth


# (controller, reference, limits) -> (RMS bound, max bound) in m, after CONV_S.
# Measured at commit time (RMS / max, mm): lin line 1.6/4.8, lin circle 2.0/5.9,
# lin eight 3.3/6.7, kan line 2.7/7.7, kan circle-compact 2.7/8.8, kan eight 1.6/3.0;
# current limits: lin line 1.8/4.7, kan circle-compact 6.3/20.3. Bounds: ~3x the RMS, ~2x
# the max; the issue's own bound (< 2 cm RMS) for the linearizing controller on the circle.
# Kanayama runs the compact circle (R 3.1 m, 0.3 m/s): on the 31 m circle at 1 m/s its seed
# gains (tuned at 0.31 m/s) put the lateral mode at v_r*sqrt(K_y) = 5.5 rad/s, beyond what
# the firmware's rotational acceleration can follow; over the wire it falls into a heading
# limit cycle and diverges (> 7 m), while paper mode (no accel limits) converges.
CASES = {
    ("linearizing", "line", "absolute"): (0.005, 0.010),
    ("linearizing", "circle", "absolute"): (0.02, 0.02),
    ("linearizing", "eight", "absolute"): (0.010, 0.015),
    ("kanayama", "line", "absolute"): (0.008, 0.015),
    ("kanayama", "circle-compact", "absolute"): (0.008, 0.018),
    ("kanayama", "eight", "absolute"): (0.005, 0.008),
    ("linearizing", "line", "current"): (0.005, 0.010),
    ("kanayama", "circle-compact", "current"): (0.018, 0.040),
}


@pytest.mark.parametrize("controller,ref,limits", list(CASES),
                         ids=["-".join(k) for k in CASES])
def test_tracks_over_the_wire(controller, ref, limits):
    summary, records, truth = run_wire(controller, ref, limits)
    rms_bound, max_bound = CASES[(controller, ref, limits)]
    print(f"wire {controller:12s} {ref:15s} {limits:8s} rmse {summary.rmse_track * 1e3:6.2f} mm "
          f"max {summary.max_track * 1e3:6.2f} mm  ticks {summary.ticks} "
          f"clamps {summary.clamps_total}")
    assert summary.reason == "reference_end"
    assert summary.overruns == 0 and summary.skipped == 0 and summary.stale_ticks == 0
    assert summary.ticks == len(records) > 250
    assert summary.rmse_track < rms_bound
    assert summary.max_track < max_bound
    # every tick used a SIP received sip_phase_s (2 ms) before it, on the lockstep clock
    assert summary.state_age.max == pytest.approx(0.002, abs=1e-6)
    # the measured wheel rates came through the SIP (moving at the end of the reference)
    assert abs(records[-2].wr_meas) > 0.5 and records[-2].wr_est == records[-2].wr_meas
    # stopped on exit: the firmware's truth shows the wheels at rest after the decel ramp
    assert abs(truth["v_m_s"]) < 5e-3 and abs(truth["w_rad_s"]) < 5e-3


def _wire_setup(faults=()):
    ref = seed000_line(duration_s=30.0)
    start = ref.initial_pose.axle(PARAMS.com_offset_m)
    clock, robot, client = _connected(start, faults=faults)
    st = client.state
    frame = Frame.between(start, (st.x_m, st.y_m, st.th_rad))
    controller = LinearizingController(PARAMS)
    source = make_velocity_source("sip", wheel_radius_m=PARAMS.wheel_radius_m,
                                  half_track_m=PARAMS.half_track_m)
    sent: list[bytes] = []
    client.on_tx = lambda data, t, what: sent.append(data)
    loop = ControlLoop(clock, client, controller, FramedRef(ref, frame), source)
    return clock, robot, client, loop, sent


def test_should_stop_over_the_wire_stops_the_robot():
    from powerbot.arcos.commands import encode_command
    from powerbot.arcos.constants import Command

    clock, robot, client, loop, sent = _wire_setup()
    t_stop = clock.now() + 6.0
    summary = loop.run(should_stop=lambda: clock.now() >= t_stop)
    assert summary.reason == "should_stop" and 55 <= summary.ticks <= 61
    moving = robot.truth()["v_m_s"]
    assert moving > 0.1  # it was driving when asked to stop
    # the last bytes the loop wrote are the stop: VEL 0 + RVEL 0
    assert sent[-1] == encode_command(Command.VEL, 0) + encode_command(Command.RVEL, 0)
    t_end = clock.now()
    while clock.now() < t_end + 2.0:
        client.poll(0.1)
    truth = robot.truth()
    assert abs(truth["v_m_s"]) < 5e-3 and abs(truth["w_rad_s"]) < 5e-3
    client.close()


def test_link_lost_over_the_wire_ends_the_loop_with_the_summary():
    from powerbot.arcos.errors import LinkLost

    clock, robot, _client, loop, _sent = _wire_setup(faults=["hangup@5"])
    with pytest.raises(LinkLost):
        loop.run()
    s = loop.summary
    assert s is not None and s.reason == "link_lost" and "LinkLost" in s.error
    assert 40 <= s.ticks <= 50
    # the firmware lost its client: its watchdog/connection loss stops the wheels
    clock.sleep(3.0)
    truth = robot.truth()
    assert abs(truth["v_m_s"]) < 5e-3 and abs(truth["w_rad_s"]) < 5e-3
