"""The simulated firmware's absolute limits hold per wheel and combined (issue 10, §3): no
wheel above TransVelTop (2 m/s), no yaw rate above RotVelTop (360 deg/s), whatever mix of VEL,
RVEL, VEL2, HEAD, MOVE and limit commands a client sends."""

from __future__ import annotations

import math

from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from powerbot.arcos import commands as C
from powerbot.arcos.commands import encode_command, join_2bytes
from powerbot.arcos.constants import Command

from ._harness import Harness

WHEEL_TOP = 2.0
W_TOP = math.radians(360)
TOL = 1.05          # peaks: PID overshoot at the top acceleration + one encoder count


def _top_speeds(h, seconds):
    """Highest |wheel rim speed| and |yaw rate| (the plant's measurement) over ``seconds``."""
    wheel = w = 0.0
    end = h.t + seconds
    while h.t < end - 1e-9:
        h.run(0.01)
        s = h.fw.plant.sense()
        wheel = max(wheel, abs(s.left_m_s), abs(s.right_m_s))
        w = max(w, abs(s.w_rad_s))
    return wheel, w


def _fast_robot():
    h = Harness()
    h.open()
    h.send(C.setv(2.0) + C.setrv(W_TOP) + C.seta(2.0) + C.setra(math.radians(300)))
    return h


def test_vel_max_plus_rvel_max_keeps_every_wheel_at_2_m_s():
    h = _fast_robot()
    h.send(C.vel(2.0) + C.rvel(W_TOP))
    wheel, w = _top_speeds(h, 4.0)
    assert wheel <= WHEEL_TOP * TOL, wheel          # was 3.99 m/s at the outer wheel
    assert w <= W_TOP * TOL
    assert h.fw.plant.plant.abs_limit_ticks > 0


def test_vel2_extremes_keep_the_yaw_rate_at_360_deg_s():
    h = _fast_robot()
    h.send(encode_command(Command.VEL2, join_2bytes(Command.VEL2, 127, -128)))
    wheel, w = _top_speeds(h, 2.0)
    assert w <= W_TOP * TOL and wheel <= WHEEL_TOP * TOL
    rates = []
    for _ in range(100):                           # steady state, 1 s
        h.run(0.01)
        rates.append(abs(h.fw.plant.sense().w_rad_s))
    assert math.degrees(sum(rates) / len(rates)) <= 360.5   # was 371.6 deg/s


_speed = st.floats(-3.0, 3.0)
_rate = st.floats(-8.0, 8.0)
_byte = st.integers(-128, 127)
_command = st.one_of(
    st.tuples(st.just("vel"), _speed), st.tuples(st.just("rvel"), _rate),
    st.tuples(st.just("vel2"), st.tuples(_byte, _byte)),
    st.tuples(st.just("setv"), st.floats(0.1, 3.0)),
    st.tuples(st.just("setrv"), st.floats(0.1, 8.0)),
    st.tuples(st.just("seta"), st.floats(0.1, 3.0)),
    st.tuples(st.just("setra"), st.floats(0.1, 8.0)),
    st.tuples(st.just("head"), st.floats(-math.pi, math.pi)),
    st.tuples(st.just("move"), st.floats(-3.0, 3.0)),
    st.tuples(st.just("stop"), st.none()),
)


def _encode(kind, value):
    if kind == "vel2":
        return encode_command(Command.VEL2, join_2bytes(Command.VEL2, *value))
    if kind == "stop":
        return C.stop()
    return {"vel": C.vel, "rvel": C.rvel, "setv": C.setv, "setrv": C.setrv, "seta": C.seta,
            "setra": C.setra, "head": C.head, "move": C.move}[kind](value)


@settings(max_examples=40, deadline=None, derandomize=True,
          suppress_health_check=[HealthCheck.too_slow])
@given(st.lists(st.tuples(_command, st.floats(0.05, 1.2)), min_size=1, max_size=8))
def test_no_command_mix_exceeds_the_absolute_limits(script):
    h = _fast_robot()
    for (kind, value), hold_s in script:
        h.send(_encode(kind, value))
        wheel, w = _top_speeds(h, hold_s)
        assert wheel <= WHEEL_TOP * TOL, (kind, value, wheel)
        assert w <= W_TOP * TOL, (kind, value, math.degrees(w))
