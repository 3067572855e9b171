"""ARIA map files as worlds: the 2D-Map format as ARIA's ArMap documents it (AriaCoda
src/ArMap.cpp "Map File Format"; ArFileParser's ';' and '#' comments), errors with line
numbers, the shipped example map, and ``powerbot sim --map``."""

from __future__ import annotations

import json
import math
import os
import pathlib
import subprocess
import sys

import pytest

from powerbot.sim.mapfile import MapError, load_map, parse_map
from powerbot.sim.world import Wall, World

ROOT = pathlib.Path(__file__).resolve().parents[2]
EXAMPLE = ROOT / "etc" / "maps" / "corridor-rooms.map"

SAMPLE = """2D-Map
; written by hand, as Mapper3 would
MinPos: -1000 -500
MaxPos: 4000 3000
NumPoints: 3
LineMinPos: 0 0
LineMaxPos: 4000 3000
NumLines: 2
Resolution: 50
Display: "Laser"   # trailing comment
PointsAreSorted: true
Cairn: Goal 1500 1500 0.000000 "" ICON "Kitchen"
Cairn: RobotHome 1000 2000 90.5 "" ICON "Home"
Cairn: ForbiddenLine 0 0 0.000000 "" ICON "" 100 100 900 100
MapInfo: GoalType Name=SpecialGoal "Label=Special"
CustomInfo: anything goes here

LINES
0 0 4000 0
4000 0 4000 3000 ; east wall
DATA
-1000 -500
0 3000
4000.5 1200.25
"""


def test_header_keys_bounds_lines_points_and_cairns():
    m = parse_map(SAMPLE, "sample.map")
    assert m.intro == "2D-Map"
    assert m.min_pos == pytest.approx((-1.0, -0.5)) and m.max_pos == pytest.approx((4.0, 3.0))
    assert m.line_min_pos == pytest.approx((0.0, 0.0))
    assert m.line_max_pos == pytest.approx((4.0, 3.0))
    assert m.resolution_m == pytest.approx(0.05)
    assert m.lines == (Wall(0.0, 0.0, 4.0, 0.0), Wall(4.0, 0.0, 4.0, 3.0))
    assert [c for p in m.points for c in p] == pytest.approx(
        [-1.0, -0.5, 0.0, 3.0, 4.0005, 1.20025])
    assert [c.type for c in m.cairns] == ["Goal", "RobotHome", "ForbiddenLine"]
    home = m.cairns[1]
    assert (home.x_m, home.y_m) == pytest.approx((1.0, 2.0))
    assert home.th_rad == pytest.approx(math.radians(90.5))
    assert (home.internal_name, home.icon, home.label) == ("", "ICON", "Home")
    assert m.cairns[2].extra == ("100", "100", "900", "100")
    assert m.header["MapInfo"] == ('GoalType Name=SpecialGoal "Label=Special"',)
    assert m.header["Display"] == ('"Laser"',)        # the '#' comment is gone
    assert m.bounds() == pytest.approx((-1.0, -0.5, 4.0005, 3.0))


def test_home_pose_start_pose_and_fallbacks():
    m = parse_map(SAMPLE)
    assert m.home() is m.cairns[1]
    assert m.start_pose() == pytest.approx((1.0, 2.0, math.radians(90.5)))
    no_home = parse_map("2D-Map\nCairn: DockHome 500 0 180 \"\" ICON \"d\"\nLINES\n0 0 10 10\n")
    assert no_home.home() is not None and no_home.home().type == "DockHome"
    centre = parse_map("2D-Map\nLINES\n0 0 4000 0\n0 0 0 2000\n")
    assert centre.home() is None
    assert centre.start_pose() == pytest.approx((2.0, 1.0, 0.0))   # MobileSim: map centre
    empty = parse_map("2D-Map\n")
    assert empty.bounds() is None and empty.start_pose() == (0.0, 0.0, 0.0)


def test_data_points_become_resolution_squares_and_walls_see_them():
    m = parse_map("2D-Map\nResolution: 100\nDATA\n1000 0\n")
    walls = m.walls()
    assert len(walls) == 4
    xs = sorted({w.x0 for w in walls})
    assert xs == pytest.approx([0.95, 1.05])
    world = World(walls=tuple(walls))
    # a sonar pointing at the point from the origin sees its near face
    from powerbot.sim.world import SonarUnit
    w1 = World(walls=tuple(walls), sonar=(SonarUnit(0, 0.0, 0.0, 0.0),), half_cone_rad=0.0)
    assert w1.ranges_m(0.0, 0.0, 0.0)[0][1] == pytest.approx(0.95)
    assert world.body_overlaps_wall(0.8, 0.0, 0.0)          # the front bumper is at +0.369


def test_ex_maps_sensor_sections_and_blank_comment_lines():
    text = ("2D-Map-Ex2\nSources: sick sonar\nsonarMinPos: 0 0\n\n   ; only a comment\n"
            "LINES\n0 0 1000 0\nsonar_LINES\n0 500 1000 500\nsonar_DATA\n10 10\n")
    m = parse_map(text)
    assert m.intro == "2D-Map-Ex2"
    assert len(m.lines) == 2 and len(m.points) == 1
    assert "sonarMinPos" in m.header


def test_count_mismatch_is_advisory_not_an_error():
    m = parse_map("2D-Map\nNumLines: 5\nLINES\n0 0 1 1\n")
    assert len(m.lines) == 1


@pytest.mark.parametrize("text, line, what", [
    ("2D-Mop\nLINES\n", 1, "map intro"),
    ("; comment first\n\nLINES\n", 3, "map intro"),
    ("2D-Map\nLINES\n0 0 1000\n", 3, "LINES entry"),
    ("2D-Map\nLINES\n0 0 1000 x\n", 3, "LINES entry"),
    ("2D-Map\nDATA\n1 2\n3\n", 4, "DATA entry"),
    ("2D-Map\nMinPos: 1\n", 2, "MinPos: X Y"),
    ("2D-Map\nNumLines: two\n", 2, "NumLines: N"),
    ("2D-Map\nCairn: RobotHome 10 twenty 0 \"\" ICON \"h\"\n", 2, "Cairn:"),
    ("2D-Map\nCairn: RobotHome 10 20 0 \"\" ICON \"unterminated\n", 2, "Cairn:"),
    ("2D-Map\nthis is not metadata\n", 2, "metadata line"),
    ("", 1, "map intro"),
])
def test_malformed_map_names_line_expected_and_found(text, line, what):
    with pytest.raises(MapError) as ei:
        parse_map(text, "bad.map")
    msg = str(ei.value)
    assert ei.value.line == line
    assert msg.startswith(f"map bad.map line {line}: expected ")
    assert what in msg and ", found " in msg and "\n" not in msg


def test_unreadable_file_is_a_map_error(tmp_path):
    with pytest.raises(MapError, match="readable map file"):
        load_map(tmp_path / "missing.map")


def test_a_shipped_map_by_name(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)                  # no file of that name here
    for spec in ("corridor-rooms", "corridor-rooms.map"):
        m = load_map(spec)
        assert len(m.lines) == 18 and m.source.endswith("corridor-rooms.map")
    with pytest.raises(MapError, match="the name of one in etc/maps/"):
        load_map("no-such-map")


def test_example_map_rooms_corridor_and_home():
    m = load_map(EXAMPLE)
    assert len(m.lines) == int(m.header["NumLines"][0])
    assert len(m.points) == int(m.header["NumPoints"][0])
    assert m.bounds() == pytest.approx((0.0, 0.0, 20.0, 12.0))
    x, y, th = m.start_pose()
    assert (x, y, th) == pytest.approx((2.0, 6.25, 0.0))
    world = World(walls=tuple(m.walls()))
    assert not world.body_overlaps_wall(x, y, th)
    # the corridor is clear for the whole length along the home's y
    assert all(not world.body_overlaps_wall(xx / 10, y, 0.0) for xx in range(10, 191))
    # and the robot cannot leave through the outer wall
    assert world.body_overlaps_wall(19.8, y, 0.0)


def _sim(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "powerbot.app.cli", "sim", *args],
                          cwd=ROOT, capture_output=True, text=True, timeout=60,
                          env={**os.environ, "PYTHONWARNINGS": "ignore"})


def test_cli_malformed_map_is_one_error_line_and_exit_2(tmp_path):
    bad = tmp_path / "bad.map"
    bad.write_text("2D-Map\nLINES\n0 0 1000 0\n0 0 oops 0\n")
    r = _sim("--tcp", "127.0.0.1:0", "--map", str(bad))
    assert r.returncode == 2
    assert r.stdout == ""
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1, r.stderr
    assert "line 4" in lines[0] and "LINES entry" in lines[0] and "Traceback" not in r.stderr


def _ready(*args: str) -> dict:
    proc = subprocess.Popen([sys.executable, "-m", "powerbot.app.cli", "sim", *args],
                            cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        line = proc.stdout.readline()
        assert line, proc.stderr.read()
        return json.loads(line)
    finally:
        proc.terminate()
        proc.wait(10)


def test_cli_map_ready_line_bounds_and_home_pose_and_pose_override():
    ready = _ready("--tcp", "127.0.0.1:0", "--map", str(EXAMPLE))
    assert ready["bounds_m"] == [0.0, 0.0, 20.0, 12.0]
    assert ready["lines"] == 18 and ready["points"] == 48
    assert ready["pose"] == [2.0, 6.25, 0.0] and ready["odometry_at_zero"] is True
    ready = _ready("--tcp", "127.0.0.1:0", "--map", str(EXAMPLE), "--pose", "3,6,45")
    assert ready["pose"] == [3.0, 6.0, 45.0] and ready["odometry_at_zero"] is False
