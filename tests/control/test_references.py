"""References: kinds, presets with initial poses (model.md §6), end-of-reference hold, YAML."""

from __future__ import annotations

import itertools
import math
from pathlib import Path

import numpy as np
import pytest
from hypothesis import example, given, settings
from hypothesis import strategies as st

from powerbot.control.references import (
    PRESET_NAMES,
    CircleReference,
    FigureEightReference,
    InitialPose,
    LineReference,
    ReferenceConfigError,
    WaypointReference,
    load_reference,
    preset_reference,
    reference_from_mapping,
    seed000_circle,
    seed000_circle_compact,
    seed001_line,
)
from powerbot.model.robot import PhysicalParams

ROOT = Path(__file__).resolve().parents[2]
TRAJ = ROOT / "etc" / "trajectories"


def _fd_check(ref, times, h=1e-5, tol_v=1e-6, tol_a=1e-5):
    """Velocity and acceleration are the derivatives of position and velocity."""
    for t in times:
        a, b, s = ref.sample(t - h), ref.sample(t + h), ref.sample(t)
        assert (b.x_m - a.x_m) / (2 * h) == pytest.approx(s.vx_m_s, abs=tol_v)
        assert (b.y_m - a.y_m) / (2 * h) == pytest.approx(s.vy_m_s, abs=tol_v)
        assert (b.vx_m_s - a.vx_m_s) / (2 * h) == pytest.approx(s.ax_m_s2, abs=tol_a)
        assert (b.vy_m_s - a.vy_m_s) / (2 * h) == pytest.approx(s.ay_m_s2, abs=tol_a)
        # heading is the velocity direction, w its rate
        assert s.th_rad == pytest.approx(math.atan2(s.vy_m_s, s.vx_m_s), abs=1e-12)
        dth = math.remainder(b.th_rad - a.th_rad, 2 * math.pi) / (2 * h)
        assert dth == pytest.approx(s.w_rad_s, abs=1e-4)
        assert s.v_m_s == pytest.approx(math.hypot(s.vx_m_s, s.vy_m_s), abs=1e-12)


def test_line_kinematics_and_end_hold():
    ref = LineReference((1.0, 2.0), math.radians(30), 0.5, duration_s=4.0)
    s = ref.sample(2.0)
    assert (s.x_m, s.y_m) == pytest.approx((1 + math.cos(math.radians(30)), 2.5))
    assert s.v_m_s == pytest.approx(0.5) and s.w_rad_s == 0.0 and not s.finished
    _fd_check(ref, [0.5, 1.7, 3.3])
    end = ref.sample(10.0)
    assert end.finished
    assert (end.x_m, end.y_m) == pytest.approx((1 + 2 * math.cos(math.radians(30)), 3.0))
    assert (end.vx_m_s, end.vy_m_s, end.ax_m_s2, end.ay_m_s2, end.v_m_s, end.w_rad_s) == (
        0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
    assert end.th_rad == pytest.approx(math.radians(30))
    assert ref.sample(4.0).finished and not ref.sample(3.999).finished
    # before the start: the first point
    assert ref.sample(-1.0).x_m == pytest.approx(1.0)


def test_reverse_line_points_backwards():
    ref = LineReference((0, 0), math.radians(45), -0.2, 10.0)
    s = ref.sample(1.0)
    assert s.v_m_s == pytest.approx(0.2)
    assert s.th_rad == pytest.approx(math.radians(-135))
    assert ref.sample(20).th_rad == pytest.approx(math.radians(-135))


@pytest.mark.parametrize("ccw", [True, False])
def test_circle(ccw):
    ref = CircleReference((1.0, -2.0), 3.0, 0.6, ccw=ccw, phase_rad=0.3, duration_s=50)
    om = 0.2 if ccw else -0.2
    for t in (0.0, 3.0, 17.5):
        s = ref.sample(t)
        a = 0.3 + om * t
        assert (s.x_m, s.y_m) == pytest.approx((1 + 3 * math.cos(a), -2 + 3 * math.sin(a)))
        assert s.v_m_s == pytest.approx(0.6)
        assert s.w_rad_s == pytest.approx(om)
        assert math.hypot(s.ax_m_s2, s.ay_m_s2) == pytest.approx(0.6 ** 2 / 3)
    _fd_check(ref, [1.0, 11.0, 30.0])


def test_figure_eight_smooth_and_closed():
    ref = FigureEightReference((0.5, 0.5), 2.0, 40.0, rotation_rad=0.4)
    assert ref.duration_s == 40.0
    _fd_check(ref, np.linspace(0.3, 39.7, 23))
    speeds = [ref.sample(t).v_m_s for t in np.linspace(0, 39.99, 4000)]
    assert min(speeds) > 0.1  # never stops: heading is defined everywhere
    assert max(speeds) == pytest.approx(ref.peak_speed_m_s, rel=1e-6)
    s0, s1 = ref.sample(0.0), ref.sample(39.999999)
    assert (s1.x_m, s1.y_m) == pytest.approx((s0.x_m, s0.y_m), abs=1e-5)
    assert s0.th_rad == pytest.approx(math.radians(45) + 0.4)


def _square():
    return WaypointReference([(0, 0), (3, 0), (3, 3), (0, 3)], v_max_m_s=0.5,
                             a_max_m_s2=0.3, blend_radius_m=0.6)


def test_waypoints_limits_and_continuity():
    ref = _square()
    ts = np.linspace(0.0, ref.duration_s, 6001)
    ss = [ref.sample(float(t)) for t in ts]
    v = np.array([s.v_m_s for s in ss])
    acc = np.array([math.hypot(s.ax_m_s2, s.ay_m_s2) for s in ss])
    assert v.max() <= 0.5 + 1e-9 and v.max() > 0.49
    assert acc.max() <= 0.3 + 1e-9
    # starts and ends at rest at the first and last waypoint
    assert v[0] == 0.0 and ss[-1].finished
    assert (ss[0].x_m, ss[0].y_m) == pytest.approx((0, 0))
    assert (ss[-1].x_m, ss[-1].y_m) == pytest.approx((0, 3), abs=1e-9)
    # C1: position and velocity continuous (no jumps between fine samples)
    xy = np.array([(s.x_m, s.y_m) for s in ss])
    vxy = np.array([(s.vx_m_s, s.vy_m_s) for s in ss])
    dt = ts[1] - ts[0]
    assert np.max(np.hypot(*np.diff(xy, axis=0).T)) <= 0.5 * dt + 1e-9
    assert np.max(np.hypot(*np.diff(vxy[:-1], axis=0).T)) <= 0.3 * dt * 1.01
    # corners are cut by the blend but pass within (sqrt 2 - 1) * radius of the waypoint
    for corner in ((3, 0), (3, 3)):
        dmin = np.min(np.hypot(xy[:, 0] - corner[0], xy[:, 1] - corner[1]))
        assert 0.0 < dmin <= (math.sqrt(2) - 1) * 0.6 + 1e-3
    _fd_check(ref, [2.0, 7.3, 13.1], tol_a=2e-4)
    # the length: 9 m of polyline minus what two 0.6 m blends cut
    assert ref.length_m == pytest.approx(9 - 2 * (2 * 0.6 - 0.6 * math.pi / 2))


@pytest.mark.parametrize("pts, msg", [([(0, 0)], "at least two"),
                                      ([(0, 0), (0, 0), (1, 1)], "coincide"),
                                      ([(0, 0), (1, 0), (0, 0)], "reverses")])
def test_waypoints_rejects_bad_input(pts, msg):
    with pytest.raises(ValueError, match=msg):
        WaypointReference(pts)


def _proper_polyline(pts: list[tuple[float, float]]) -> bool:
    """No two consecutive points coincide and the path never exactly reverses (the inputs
    the constructor rejects, tested above), with a margin from both rules' thresholds."""
    for (x0, y0), (x1, y1) in itertools.pairwise(pts):
        if math.hypot(x1 - x0, y1 - y0) <= 1e-6:
            return False
    for a, b, c in zip(pts, pts[1:], pts[2:], strict=False):
        h0 = math.atan2(b[1] - a[1], b[0] - a[0])
        h1 = math.atan2(c[1] - b[1], c[0] - b[0])
        turn = math.atan2(math.sin(h1 - h0), math.cos(h1 - h0))
        if abs(abs(turn) - math.pi) < 1e-3:
            return False
    return True


@settings(max_examples=25, deadline=None)
@given(st.lists(st.tuples(st.floats(-5, 5), st.floats(-5, 5)), min_size=2, max_size=6)
       .filter(_proper_polyline))
# found by hypothesis: a 1 mm blend arc fell between the speed profile's probe points
@example(pts=[(0.0, 0.0), (0.0, 0.001953125), (1.0, 0.0)])
def test_waypoints_property_limits(pts):
    # every one of the 25 cases runs: a proper polyline must be accepted
    ref = WaypointReference(pts, v_max_m_s=0.4, a_max_m_s2=0.2, blend_radius_m=0.3,
                            ds_m=0.01)
    for t in np.linspace(0, ref.duration_s, 400):
        s = ref.sample(float(t))
        assert s.v_m_s <= 0.4 + 1e-9
        assert math.hypot(s.ax_m_s2, s.ay_m_s2) <= 0.2 + 1e-9
    end = ref.sample(ref.duration_s)
    assert (end.x_m, end.y_m) == pytest.approx(pts[-1], abs=1e-6)


# ---------------------------------------------------------------- presets (model.md §6)

def test_preset_names_and_errors():
    assert set(PRESET_NAMES) >= {"seed000-line", "seed000-circle", "seed000-circle-compact",
                                 "seed001-line"}
    with pytest.raises(KeyError, match="seed000-line"):
        preset_reference("nope")


def test_seed000_line_initial_pose_is_of_g():
    ref = preset_reference("seed000-line")
    p = ref.initial_pose
    assert p.point == "com" and (p.x_m, p.y_m) == (0.0, 0.0)
    assert p.th_rad == pytest.approx(math.pi / 2)
    params = PhysicalParams()
    ax = p.axle(params.com_offset_m)
    assert ax == pytest.approx((0.0, -0.0717, math.pi / 2))
    # the output point P starts at (0, L_r) = (0, 0.3583), off the reference start (origin)
    assert ax[1] + params.lookahead_m == pytest.approx(0.3583)
    s = ref.sample(0.0)
    assert (s.x_m, s.y_m) == (0.0, 0.0) and s.th_rad == pytest.approx(math.pi / 4)
    assert s.v_m_s == pytest.approx(0.3)


def test_seed000_circle_presets():
    ref = seed000_circle()
    assert (ref.radius_m, ref.speed_m_s, ref.ccw) == (31.0, 1.0, True)
    assert math.degrees(ref.phase_rad) == pytest.approx(80.72, abs=0.01)
    assert ref.angular_rate_rad_s == pytest.approx(0.03226, abs=1e-5)
    p = ref.initial_pose
    assert (p.x_m, p.y_m, p.point) == (5.0, 30.6, "com")
    assert math.degrees(p.th_rad) == pytest.approx(225.0)
    assert math.hypot(p.x_m, p.y_m) == pytest.approx(31.006, abs=1e-3)
    s = ref.sample(0.0)
    assert math.atan2(s.y_m, s.x_m) == pytest.approx(math.atan2(30.6, 5.0))
    c = seed000_circle_compact()
    assert (c.radius_m, c.speed_m_s) == (3.1, 0.3)
    assert (c.initial_pose.x_m, c.initial_pose.y_m) == (0.5, 3.06)


def test_seed001_line():
    ref = seed001_line()
    assert ref.speed_m_s == 0.31415
    assert ref.duration_s == pytest.approx(15.916, abs=1e-3)
    end = ref.final_sample()
    assert (end.x_m, end.y_m) == pytest.approx((5.0, 0.0))
    assert ref.initial_pose == InitialPose(0.0, 0.0, 0.0, "axle")


def test_initial_pose_round_trip():
    p = InitialPose(1.0, 2.0, 0.7, "com")
    ax = p.axle(0.1)
    back = InitialPose(*ax, "axle").com(0.1)
    assert back == pytest.approx((1.0, 2.0, 0.7))
    with pytest.raises(ValueError, match="point"):
        InitialPose(0, 0, 0, "wheel")  # type: ignore[arg-type]


# ---------------------------------------------------------------- YAML

@pytest.mark.parametrize("name", ["seed000-line", "seed000-circle", "seed000-circle-compact",
                                  "seed001-line"])
def test_packaged_yaml_matches_presets(name):
    from_file = load_reference(TRAJ / f"{name}.yaml")
    code = preset_reference(name)
    assert type(from_file) is type(code)
    assert from_file.name == name
    assert from_file.duration_s == pytest.approx(code.duration_s, rel=1e-12)
    fp, cp = from_file.initial_pose, code.initial_pose
    assert (fp.x_m, fp.y_m, fp.point) == (cp.x_m, cp.y_m, cp.point)
    assert fp.th_rad == pytest.approx(cp.th_rad, abs=1e-12)
    for t in (0.0, 3.3, 12.0):
        a, b = from_file.sample(t), code.sample(t)
        assert (a.x_m, a.y_m, a.vx_m_s, a.vy_m_s, a.ax_m_s2, a.ay_m_s2) == pytest.approx(
            (b.x_m, b.y_m, b.vx_m_s, b.vy_m_s, b.ax_m_s2, b.ay_m_s2), abs=1e-12)


def test_all_packaged_yaml_load():
    files = sorted(TRAJ.glob("*.yaml"))
    assert len(files) >= 6
    kinds = {load_reference(f).kind for f in files}
    assert kinds == {"line", "circle", "figure_eight", "waypoints"}


def _write(tmp_path, text):
    p = tmp_path / "bad.yaml"
    p.write_text(text)
    return p


@pytest.mark.parametrize("text, key", [
    ("kind: line\nspeed_m_s: 0.3\nspeeed: 1\n", "speeed"),
    ("kind: circle\nradius_m: 3\n", "speed_m_s"),
    ("kind: circle\nradius_m: -3\nspeed_m_s: 1\n", "radius_m"),
    ("kind: line\nspeed_m_s: fast\n", "speed_m_s"),
    ("kind: spiral\n", "kind"),
    ("kind: line\nspeed_m_s: 1\ninitial_pose: {x_m: 0, yy: 1}\n", "initial_pose.yy"),
    ("kind: line\nspeed_m_s: 1\nschema_version: 2\n", "schema_version"),
    ("kind: waypoints\nwaypoints_m: [[0, 0]]\n", "waypoints_m"),
    ("kind: waypoints\nwaypoints_m: [[0, 0], [1, 0], [0, 0]]\n", "waypoints"),
    ("kind: preset\npreset: seed000-lin\n", "preset"),
    ("kind: circle\nradius_m: 3\nspeed_m_s: 1\nphase_from_initial_pose: true\n",
     "phase_from_initial_pose"),
])
def test_bad_yaml_names_file_and_key(tmp_path, text, key):
    path = _write(tmp_path, text)
    with pytest.raises(ReferenceConfigError) as info:
        load_reference(path)
    assert info.value.key == key
    assert str(path) in str(info.value) and repr(key) in str(info.value)


def test_yaml_preset_and_mapping():
    ref = reference_from_mapping({"kind": "preset", "preset": "seed000-circle"})
    assert ref.radius_m == 31.0
    ref = reference_from_mapping({"kind": "figure_eight", "half_width_m": 1.0,
                                  "period_s": 20.0, "rotation_deg": 90})
    assert ref.rotation_rad == pytest.approx(math.pi / 2)
    with pytest.raises(ReferenceConfigError, match="<mapping>"):
        reference_from_mapping({"kind": "line"})
