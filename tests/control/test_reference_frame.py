"""``control.references``' odometry framing: ``Frame``, ``FramedReference``, ``anchor`` and
``reanchor`` (the daemon's first connection, odometry wraps and resets across a reconnect)."""

from __future__ import annotations

import math

import pytest

from powerbot.control.references import (
    CircleReference,
    Frame,
    FramedReference,
    InitialPose,
    LineReference,
    anchor,
    reanchor,
)

DIST_CONV_MM = 0.5
WRAP_M = 32768 * DIST_CONV_MM * 1e-3


def test_framed_reference_rotates_and_shifts_every_vector() -> None:
    ref = CircleReference(duration_s=20.0)
    f = Frame(1.5, -0.5, 0.7)
    framed = FramedReference(ref, f, t_offset=2.0)
    c, s = math.cos(f.dth), math.sin(f.dth)
    for t in (0.0, 1.3, 7.9):
        w, o = ref.sample(t + 2.0), framed.sample(t)
        assert (o.x_m, o.y_m) == pytest.approx((c * w.x_m - s * w.y_m + 1.5,
                                                s * w.x_m + c * w.y_m - 0.5))
        assert (o.vx_m_s, o.vy_m_s) == pytest.approx((c * w.vx_m_s - s * w.vy_m_s,
                                                      s * w.vx_m_s + c * w.vy_m_s))
        assert (o.ax_m_s2, o.ay_m_s2) == pytest.approx((c * w.ax_m_s2 - s * w.ay_m_s2,
                                                        s * w.ax_m_s2 + c * w.ay_m_s2))
        assert math.remainder(o.th_rad - w.th_rad - 0.7, math.tau) == pytest.approx(0.0)
        assert (o.v_m_s, o.w_rad_s, o.t) == (w.v_m_s, w.w_rad_s, w.t)
    assert framed.duration_s == pytest.approx(18.0)
    assert FramedReference(ref, Frame()).sample(3.0) == ref.sample(3.0)


def test_first_anchor_puts_the_initial_pose_on_the_robot() -> None:
    ref = LineReference(duration_s=5.0, initial_pose=InitialPose(1.0, 2.0, 0.5))
    frame, reset = anchor(ref, (0.2, -0.1, 1.0))
    assert not reset
    c, s = math.cos(frame.dth), math.sin(frame.dth)
    assert (c * 1.0 - s * 2.0 + frame.dx, s * 1.0 + c * 2.0 + frame.dy) == \
        pytest.approx((0.2, -0.1))
    assert frame.dth == pytest.approx(0.5)
    assert anchor(LineReference(), (0.2, -0.1, 1.0)) == (Frame(), False)


def test_reanchor_keeps_the_frame_across_a_plain_reconnect() -> None:
    f = Frame(0.3, 0.1, 0.2)
    assert reanchor(f, (2.0, 1.0, 0.4), (2.01, 1.0, 0.4), DIST_CONV_MM) == (f, False)
    assert reanchor(f, None, (0.0, 0.0, 0.0), DIST_CONV_MM) == (f, False)


def test_reanchor_shifts_the_frame_by_whole_odometry_wraps() -> None:
    f = Frame(0.3, 0.1, 0.2)
    last = (WRAP_M - 0.2, 1.0, 0.4)        # just below the wrap before the link went
    new, reset = reanchor(f, last, (-0.19, 1.0, 0.4), DIST_CONV_MM)
    assert not reset
    assert (new.dx, new.dy, new.dth) == pytest.approx((0.3 - WRAP_M, 0.1, 0.2))


def test_reanchor_after_an_odometry_reset_keeps_the_world_pose() -> None:
    f = Frame(0.3, 0.1, 0.2)
    last = (2.0, 1.0, 0.4)
    new, reset = reanchor(f, last, (0.0, 0.0, 0.0), DIST_CONV_MM)
    assert reset
    # the world pose the robot had before the reset maps onto the new odometry origin
    c, s = math.cos(-f.dth), math.sin(-f.dth)
    wx, wy = last[0] - f.dx, last[1] - f.dy
    world = (c * wx - s * wy, s * wx + c * wy)
    c2, s2 = math.cos(new.dth), math.sin(new.dth)
    assert (c2 * world[0] - s2 * world[1] + new.dx,
            s2 * world[0] + c2 * world[1] + new.dy) == pytest.approx((0.0, 0.0), abs=1e-12)
    assert new.dth == pytest.approx(-(last[2] - f.dth))
