"""Robot parameter files (spec §7): every file loads with the §7 values, subclass choice is
case-insensitive, unknown/missing subclasses fall back with a warning, malformed files raise
ParamsError naming file and key."""

from __future__ import annotations

import math
import pathlib
import shutil

import pytest
import structlog
from structlog.testing import capture_logs

from powerbot.arcos.errors import ParamsError
from powerbot.arcos.params import (
    DEFAULT_SUBCLASS,
    RobotParams,
    available_subclasses,
    etc_dir,
    load_params_file,
    load_robot_params,
)

REPO_ETC = pathlib.Path(__file__).resolve().parents[2] / "etc"

# (subclass, DistConv, DiffConv, MaxVelocity mm/s, MaxRVelocity deg/s, SonarNum, units,
#  radius mm, width mm, length mm, front/rear bumpers)
TABLE = [
    ("powerbot", 0.5813, 0.00373, 2000, 360, 32, 31, 550, 680, 911, (True, 7, True, 5)),
    ("powerbot-sh", 1.0, 0.00373, 2000, 360, 32, 32, 550, 680, 911, (True, 7, True, 5)),
    ("p3dx", 0.485, 0.0056, 2200, 500, 16, 16, 250, 425, 511, (False, 5, False, 5)),
    ("p3dx-sh", 1.0, 0.0056, 2200, 500, 16, 16, 250, 425, 511, (False, 5, False, 5)),
]


def test_etc_dir_is_repo_etc(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.delenv("POWERBOT_ETC", raising=False)
    assert etc_dir() == REPO_ETC
    assert available_subclasses() == ["p3dx", "p3dx-sh", "powerbot", "powerbot-sh"]


@pytest.mark.parametrize("row", TABLE, ids=[r[0] for r in TABLE])
def test_each_file_has_spec_values(row: tuple, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.delenv("POWERBOT_ETC", raising=False)
    sub, dist, diff, vmax, wmax, sonar_num, n_units, radius, width, length, bumps = row
    p = load_robot_params(sub)
    assert isinstance(p, RobotParams)
    assert p.subclass == sub and p.robot_class == "Pioneer"
    assert p.dist_conv_mm == dist and p.diff_conv == diff
    assert p.angle_conv_rad == 0.00153  # the .p file value, §7 subtlety
    assert p.vel_conv == 1.0 and p.range_conv == 1.0 and p.vel2_divisor == 20
    assert p.max_vel_m_s == pytest.approx(vmax / 1000)
    assert p.max_rot_vel_rad_s == pytest.approx(math.radians(wmax))
    assert p.trans_vel_max_m_s == 0 and p.trans_accel_m_s2 == 0  # 0 = use CONFIG
    assert p.sonar_num == sonar_num and len(p.sonar_units) == n_units
    assert p.robot_radius_m == pytest.approx(radius / 1000)
    assert p.robot_width_m == pytest.approx(width / 1000)
    assert p.robot_length_m == pytest.approx(length / 1000)
    assert (p.front_bumpers, p.num_front_bumpers, p.rear_bumpers, p.num_rear_bumpers) == bumps
    assert p.baud == 9600 and p.switch_to_baud == 38400
    assert p.has_move_command and not p.request_io_packets and not p.request_encoder_packets
    assert p.holonomic


def test_powerbot_sonar_layout() -> None:
    p = load_robot_params("powerbot")
    u = {s.number: s for s in p.sonar_units}
    assert sorted(u) == list(range(31))
    assert (u[0].x_m, u[0].y_m) == (pytest.approx(0.152), pytest.approx(0.278))
    assert u[0].th_rad == pytest.approx(math.pi / 2)
    assert u[22].th_rad == pytest.approx(math.radians(-175))
    assert u[30].x_m == pytest.approx(-0.298)
    assert (u[7].x_m, u[7].th_rad) == (0.0, pytest.approx(-math.pi))  # placeholder
    assert p.track_m == pytest.approx(0.536, abs=1e-3)  # §7 derived


def test_every_file_line_cites_the_spec() -> None:
    for f in sorted((REPO_ETC / "robots").glob("*.yaml")):
        for line in f.read_text().splitlines():
            if line.strip() and not line.lstrip().startswith("#"):
                assert "§7" in line, (f.name, line)


@pytest.mark.parametrize("name", ["POWERBOT", "PowerBot-SH", " p3dx ", "P3DX-SH"])
def test_case_insensitive(name: str) -> None:
    assert load_robot_params(name).subclass == name.strip().lower()


@pytest.mark.parametrize("name", [None, "", "amigo", "../powerbot", "powerbot-sh-uarcs"])
def test_fallback_warns(name: str | None) -> None:
    with capture_logs() as logs:
        p = load_robot_params(name)
    assert p.subclass == DEFAULT_SUBCLASS
    assert [e["event"] for e in logs] == ["robot_params_fallback"]
    assert logs[0]["log_level"] == "warning" and logs[0]["subclass"] == name


def test_known_subclass_does_not_warn() -> None:
    with capture_logs() as logs:
        load_robot_params("p3dx")
    assert logs == []


def _copy_etc(tmp_path: pathlib.Path) -> pathlib.Path:
    etc = tmp_path / "etc"
    shutil.copytree(REPO_ETC / "robots", etc / "robots")
    return etc


def _edit(path: pathlib.Path, key: str, new_line: str) -> None:
    lines = path.read_text().splitlines()
    out = [new_line if ln.startswith(f"{key}:") else ln for ln in lines]
    assert out != lines
    path.write_text("\n".join(out) + "\n")


def test_env_override(tmp_path: pathlib.Path, monkeypatch: pytest.MonkeyPatch) -> None:
    etc = _copy_etc(tmp_path)
    _edit(etc / "robots" / "p3dx.yaml", "diff_conv", "diff_conv: 0.006")
    monkeypatch.setenv("POWERBOT_ETC", str(etc))
    assert etc_dir() == etc
    p = load_robot_params("p3dx")
    assert p.diff_conv == 0.006 and p.source == str(etc / "robots" / "p3dx.yaml")


@pytest.mark.parametrize(
    "key,line,found",
    [
        ("dist_conv_mm", "dist_conv_mm: fast", "fast"),
        ("dist_conv_mm", "dist_conv_mm: 0", "0"),
        ("sonar_num", "sonar_num: -1", "-1"),
        ("holonomic", "holonomic: 3", "3"),
        ("switch_to_baud", "switch_to_baud: 12345", "12345"),
        ("baud", "baud: 0", "0"),
    ],
)
def test_malformed_value_names_file_and_key(tmp_path: pathlib.Path, key: str, line: str,
                                            found: str) -> None:
    etc = _copy_etc(tmp_path)
    f = etc / "robots" / "powerbot.yaml"
    _edit(f, key, line)
    with pytest.raises(ParamsError) as ei:
        load_robot_params("powerbot", etc=etc)
    e = ei.value
    assert e.path == f and e.key == key and str(e.found) == found
    msg = str(e)
    assert str(f) in msg and repr(key) in msg and "expected" in msg and found in msg


def test_missing_key(tmp_path: pathlib.Path) -> None:
    etc = _copy_etc(tmp_path)
    f = etc / "robots" / "p3dx.yaml"
    f.write_text("\n".join(ln for ln in f.read_text().splitlines()
                           if not ln.startswith("vel2_divisor:")) + "\n")
    with pytest.raises(ParamsError, match="vel2_divisor") as ei:
        load_robot_params("p3dx", etc=etc)
    assert ei.value.found == "missing"


def test_unknown_key(tmp_path: pathlib.Path) -> None:
    etc = _copy_etc(tmp_path)
    f = etc / "robots" / "p3dx.yaml"
    f.write_text(f.read_text() + "dist_conv: 1.0\n")
    with pytest.raises(ParamsError, match="dist_conv"):
        load_robot_params("p3dx", etc=etc)


def test_bad_sonar_unit(tmp_path: pathlib.Path) -> None:
    etc = _copy_etc(tmp_path)
    f = etc / "robots" / "p3dx.yaml"
    f.write_text(f.read_text().replace("  - [15, -157, 136, 90]", "  - [16, -157, 136, 90]"))
    with pytest.raises(ParamsError, match=r"sonar_units\[15\]"):
        load_robot_params("p3dx", etc=etc)


def test_subclass_must_match_file(tmp_path: pathlib.Path) -> None:
    etc = _copy_etc(tmp_path)
    _edit(etc / "robots" / "p3dx.yaml", "subclass", "subclass: p3at")
    with pytest.raises(ParamsError, match="subclass"):
        load_robot_params("p3dx", etc=etc)


def test_yaml_syntax_error(tmp_path: pathlib.Path) -> None:
    f = tmp_path / "powerbot.yaml"
    f.write_text("subclass: [unclosed\n")
    with pytest.raises(ParamsError, match="valid YAML") as ei:
        load_params_file(f)
    assert ei.value.path == f and ei.value.key == "<yaml>"


def test_not_a_mapping(tmp_path: pathlib.Path) -> None:
    f = tmp_path / "powerbot.yaml"
    f.write_text("- 1\n- 2\n")
    with pytest.raises(ParamsError, match="mapping"):
        load_params_file(f)


def test_missing_default_file(tmp_path: pathlib.Path) -> None:
    (tmp_path / "robots").mkdir()
    with pytest.raises(ParamsError, match=r"powerbot\.yaml"):
        load_robot_params("nothing", etc=tmp_path)


def test_structlog_not_configured_by_library() -> None:
    # importing/using arcos.params must not configure structlog globally
    before = structlog.get_config()
    load_robot_params("powerbot")
    assert structlog.get_config() == before
