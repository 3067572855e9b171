"""``powerbot run --lockstep --sim-map ... --laser``: the field log records the simulated
laser packets as rx, and ``powerbot report`` draws the last scan over the path, where the
map's walls are."""

from __future__ import annotations

import math
import pathlib

import pytest
import structlog

from powerbot.app.cli import main
from powerbot.app.fieldlog import read_log
from powerbot.app.report import last_laser_scan
from powerbot.sim.mapfile import load_map
from powerbot.sim.world import _point_segment_distance

ROOT = pathlib.Path(__file__).resolve().parents[2]
MAP = ROOT / "etc" / "maps" / "corridor-rooms.map"


@pytest.fixture(autouse=True)
def _reset_structlog():
    yield
    structlog.reset_defaults()


def test_laser_rx_in_the_field_log_and_the_scan_lies_on_the_walls(tmp_path):
    log = tmp_path / "run.jsonl"
    rc = main(["--log-level", "error", "run", "--lockstep", "--trajectory", "seed000-line",
               "--duration", "2", "--log", str(log), "--sim-map", str(MAP), "--laser"])
    assert rc == 0
    contents = read_log(log)
    rx = [r for r in contents.of("rx") if r["type"] == "SIM_LASER_EXT"]
    assert len(rx) >= 6 * 15                       # 6 packets a scan, one scan a SIP
    assert contents.session["laser"]["increment_deg"] == 1.0
    scan = last_laser_scan(contents)
    assert scan is not None
    _, (x, y, th), pts = scan
    assert len(pts) > 150                          # a closed room: almost every ray echoes
    # the run starts at RobotHome with odometry 0, 0, 0 (as MobileSim); the session says
    # where that origin lies in the map, and after a few seconds the odometry is still
    # within centimetres of the truth
    ox, oy, oth = contents.session["odometry_origin"]
    assert (ox, oy, oth) == pytest.approx((2.0, 6.25, 0.0))
    first = contents.of("tick")[0]
    assert math.hypot(first["x"], first["y"]) < 0.05
    walls = load_map(MAP).walls()
    c, s = math.cos(oth), math.sin(oth)
    near = [min(_point_segment_distance(ox + c * px - s * py, oy + s * px + c * py, w.x0, w.y0,
                                        w.x1, w.y1) for w in walls) for px, py in pts]
    assert sorted(near)[int(0.9 * len(near))] < 0.05
    assert math.hypot(x, y) < 3.0
    out = tmp_path / "rep"
    assert main(["report", str(log), "--out", str(out)]) == 0
    # the scan is in the path figure: its readings are drawn in C2 (tab:green), a colour
    # nothing else in that figure uses
    import matplotlib.image
    import numpy as np

    img = (matplotlib.image.imread(out / "path.png")[:, :, :3] * 255).astype(int)
    green = (abs(img - np.array([44, 160, 44])) < 25).all(axis=2)
    assert green.sum() > 300


def test_bad_sim_map_is_a_config_error(tmp_path, capsys):
    bad = tmp_path / "bad.map"
    bad.write_text("2D-Map\nDATA\n1 2 3\n")
    rc = main(["run", "--lockstep", "--duration", "1", "--log", str(tmp_path / "x.jsonl"),
               "--sim-map", str(bad)])
    assert rc == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "line 3" in err[0] and "DATA entry" in err[0]


def test_the_corridor_tour_goes_through_the_door_without_touching_a_wall(tmp_path):
    import json

    from powerbot.sim.world import World

    log = tmp_path / "tour.jsonl"
    rc = main(["--log-level", "error", "run", "--lockstep", "--trajectory",
               str(ROOT / "etc" / "trajectories" / "corridor-tour.yaml"), "--log", str(log),
               "--sim-map", str(MAP)])
    assert rc == 0
    rows = [json.loads(x) for x in log.with_name("tour.truth.jsonl").read_text().splitlines()]
    world = World(walls=tuple(load_map(MAP).walls()))
    assert not any(r.get("wall_blocked") for r in rows)
    assert not any(world.body_overlaps_wall(r["x_a_m"], r["y_a_m"], r["phi_rad"]) for r in rows)
    end = rows[-1]
    assert end["y_a_m"] < 4.0 and 11.5 < end["x_a_m"] < 13.5     # in the lower middle room


@pytest.mark.slow
def test_real_time_child_sim_gets_the_map_and_streams_the_laser_over_its_pty(tmp_path):
    log = tmp_path / "rt.jsonl"
    rc = main(["--log-level", "error", "run", "--trajectory", "seed000-line", "--duration",
               "1.5", "--log", str(log), "--sim-map", str(MAP), "--laser"])
    assert rc == 0
    contents = read_log(log)
    assert contents.session["odometry_origin"] == pytest.approx([2.0, 6.25, 0.0])
    assert len([r for r in contents.of("rx") if r["type"] == "SIM_LASER_EXT"]) >= 6 * 5
    scan = last_laser_scan(contents)
    assert scan is not None and len(scan[2]) > 150
