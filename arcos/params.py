"""Robot parameters: the ``RobotParams`` dataclass and the loader of ``etc/robots/*.yaml``
(our own files, every value from spec §7), chosen by the SYNC2 subclass as ARIA does (§4.2
step 4).

File location: ``robots/<subclass>.yaml`` found by :mod:`arcos.datafiles` (``$POWERBOT_ETC``
if set, else the user directory ``~/.config/powerbot`` and then the shipped data). The subclass is
matched case-insensitively (ARIA lowercases it). A missing or unknown subclass falls back to
:data:`DEFAULT_SUBCLASS` with a structlog warning; a malformed file raises
:class:`~arcos.errors.ParamsError` naming the file and key, what was expected and what was found.

Files carry raw units in their key names (``dist_conv_mm``, ``max_vel_mm_s``, ``robot_radius_mm``,
``max_rot_vel_deg_s``); :class:`RobotParams` exposes conversion factors as in the file and every
physical quantity in SI (m, m/s, rad, rad/s, ...). A limit of 0 means "not set here: use the
firmware / CONFIG value" (§7). This is the only ``arcos`` module that imports yaml.
"""

from __future__ import annotations

import math
import os
import pathlib
from dataclasses import dataclass
from typing import Any

import structlog
import yaml

from .datafiles import find_data_file, list_data_files, search_dirs
from .errors import DataFileError, ParamsError

__all__ = [
    "DEFAULT_SUBCLASS",
    "LaserParams",
    "RobotParams",
    "SonarUnit",
    "available_subclasses",
    "etc_dir",
    "load_params_file",
    "load_robot_params",
]

log = structlog.get_logger(__name__)

DEFAULT_SUBCLASS = "powerbot"


@dataclass(frozen=True, slots=True)
class SonarUnit:
    """One sonar transducer (ARIA ``SonarUnit``): number, position on the robot, heading."""

    number: int
    x_m: float
    y_m: float
    th_rad: float


@dataclass(frozen=True, slots=True)
class LaserParams:
    """The first laser of the param file (descriptive; this project does not drive lasers)."""

    type: str
    port: str
    x_m: float
    flipped: bool
    power_controlled: bool
    auto_connect: bool


@dataclass(frozen=True, slots=True)
class RobotParams:
    """Parameters of one robot subclass (spec §7). Factors raw, physical values SI."""

    subclass: str
    robot_class: str
    dist_conv_mm: float  # mm per XPOS/YPOS count
    angle_conv_rad: float  # rad per THPOS count
    vel_conv: float  # mm/s per L/R VEL unit
    range_conv: float  # mm per sonar range unit
    diff_conv: float  # w [rad/s] = (R - L) [mm/s] / 2 * diff_conv
    vel2_divisor: float  # mm/s per VEL2 byte unit
    gyro_scaler: float
    robot_radius_m: float
    robot_diagonal_m: float
    robot_width_m: float
    robot_length_m: float
    robot_length_front_m: float
    robot_length_rear_m: float
    holonomic: bool
    max_vel_m_s: float  # absolute maximum (MaxVelocity)
    max_rot_vel_rad_s: float  # absolute maximum (MaxRVelocity)
    trans_vel_max_m_s: float  # 0 = use firmware/CONFIG
    rot_vel_max_rad_s: float
    trans_accel_m_s2: float
    trans_decel_m_s2: float
    rot_accel_rad_s2: float
    rot_decel_rad_s2: float
    has_move_command: bool
    request_io_packets: bool
    request_encoder_packets: bool
    baud: int  # initial serial baud
    switch_to_baud: int  # SwitchToBaudRate (0 = never switch)
    front_bumpers: bool
    num_front_bumpers: int
    rear_bumpers: bool
    num_rear_bumpers: int
    sonar_num: int
    sonar_units: tuple[SonarUnit, ...]
    laser: LaserParams | None
    source: str = ""  # file the values came from

    @property
    def track_m(self) -> float:
        """Effective track width 2 / DiffConvFactor (§7 "Derived"), in m."""
        return 2.0 / self.diff_conv / 1000.0

    @property
    def sonar_numbers(self) -> frozenset[int]:
        """Sonar numbers with a ``SonarUnit`` entry (ARIA ignores the others, §5.4)."""
        return frozenset(u.number for u in self.sonar_units)


# key → (kind, SI field, scale). kind: "num" (int or float), "int", "bool", "str".
_MM = 1e-3
_DEG = math.pi / 180.0
_SCALARS: dict[str, tuple[str, str, float]] = {
    "subclass": ("str", "subclass", 1.0),
    "robot_class": ("str", "robot_class", 1.0),
    "angle_conv_rad": ("pos", "angle_conv_rad", 1.0),
    "dist_conv_mm": ("pos", "dist_conv_mm", 1.0),
    "vel_conv": ("pos", "vel_conv", 1.0),
    "range_conv": ("pos", "range_conv", 1.0),
    "diff_conv": ("pos", "diff_conv", 1.0),
    "vel2_divisor": ("pos", "vel2_divisor", 1.0),
    "gyro_scaler": ("num", "gyro_scaler", 1.0),
    "robot_radius_mm": ("num", "robot_radius_m", _MM),
    "robot_diagonal_mm": ("num", "robot_diagonal_m", _MM),
    "robot_width_mm": ("num", "robot_width_m", _MM),
    "robot_length_mm": ("num", "robot_length_m", _MM),
    "robot_length_front_mm": ("num", "robot_length_front_m", _MM),
    "robot_length_rear_mm": ("num", "robot_length_rear_m", _MM),
    "holonomic": ("bool", "holonomic", 1.0),
    "max_vel_mm_s": ("num", "max_vel_m_s", _MM),
    "max_rot_vel_deg_s": ("num", "max_rot_vel_rad_s", _DEG),
    "trans_vel_max_mm_s": ("num", "trans_vel_max_m_s", _MM),
    "rot_vel_max_deg_s": ("num", "rot_vel_max_rad_s", _DEG),
    "trans_accel_mm_s2": ("num", "trans_accel_m_s2", _MM),
    "trans_decel_mm_s2": ("num", "trans_decel_m_s2", _MM),
    "rot_accel_deg_s2": ("num", "rot_accel_rad_s2", _DEG),
    "rot_decel_deg_s2": ("num", "rot_decel_rad_s2", _DEG),
    "has_move_command": ("bool", "has_move_command", 1.0),
    "request_io_packets": ("bool", "request_io_packets", 1.0),
    "request_encoder_packets": ("bool", "request_encoder_packets", 1.0),
    "baud": ("baud", "baud", 1.0),
    "switch_to_baud": ("baud0", "switch_to_baud", 1.0),
    "front_bumpers": ("bool", "front_bumpers", 1.0),
    "num_front_bumpers": ("count", "num_front_bumpers", 1.0),
    "rear_bumpers": ("bool", "rear_bumpers", 1.0),
    "num_rear_bumpers": ("count", "num_rear_bumpers", 1.0),
    "sonar_num": ("count", "sonar_num", 1.0),
}
_LASER_KEYS = {"type": "str", "port": "str", "x_mm": "num", "flipped": "bool",
               "power_controlled": "bool", "auto_connect": "bool"}
_BAUDS = (9600, 19200, 38400, 57600, 115200)
_EXPECTED = {
    "str": "a string",
    "num": "a finite number",
    "pos": "a finite number > 0",
    "bool": "true or false",
    "count": "an integer >= 0",
    "baud": f"one of {list(_BAUDS)}",
    "baud0": f"0 or one of {list(_BAUDS)}",
}


def _check(path: pathlib.Path, key: str, kind: str, value: object
           ) -> Any:  # Any: the value, checked to be of the table's kind (str, bool, number)
    ok: bool
    if kind == "str":
        ok = isinstance(value, str) and value != ""
    elif kind == "bool":
        ok = isinstance(value, bool)
    elif kind in ("num", "pos"):
        ok = (isinstance(value, (int, float)) and not isinstance(value, bool)
              and math.isfinite(value) and (kind == "num" or value > 0))
    elif kind == "count":
        ok = isinstance(value, int) and not isinstance(value, bool) and value >= 0
    elif kind == "baud":
        ok = value in _BAUDS and not isinstance(value, bool)
    elif kind == "baud0":
        ok = (value == 0 or value in _BAUDS) and not isinstance(value, bool)
    else:  # pragma: no cover - table error
        raise AssertionError(kind)
    if not ok:
        raise ParamsError(path, key, _EXPECTED[kind], value)
    return value


def etc_dir() -> pathlib.Path:
    """The base data directory: ``$POWERBOT_ETC`` or the shipped ``powerbot.etc``
    (``arcos.datafiles``; the user directory is searched before it, see there)."""
    return search_dirs()[-1][1]


def available_subclasses(etc: str | os.PathLike[str] | None = None) -> list[str]:
    """Subclass names that have a parameter file (lowercased file stems); without ``etc``,
    across every directory :mod:`arcos.datafiles` searches."""
    if etc is not None:
        return sorted(p.stem.lower() for p in (pathlib.Path(etc) / "robots").glob("*.yaml"))
    return sorted({stem.lower() for stem in list_data_files("robots")})


def _find_file(subclass: str, etc: pathlib.Path | None) -> pathlib.Path | None:
    want = subclass.strip().lower()
    if not want or "/" in want or "\\" in want or want.startswith("."):
        return None
    if etc is None:
        found = find_data_file(f"robots/{want}.yaml", required=False)
        if found is not None:
            return found.path
        for stem, f in list_data_files("robots").items():
            if stem.lower() == want:
                return f.path
        return None
    robots = etc / "robots"
    exact = robots / f"{want}.yaml"
    if exact.is_file():
        return exact
    if robots.is_dir():
        for p in robots.glob("*.yaml"):
            if p.stem.lower() == want:
                return p
    return None


def load_robot_params(
    subclass: str | None,
    *,
    etc: str | os.PathLike[str] | None = None,
    default: str = DEFAULT_SUBCLASS,
) -> RobotParams:
    """Parameters for a SYNC2 subclass (case-insensitive); falls back to ``default``.

    Files are found by :mod:`arcos.datafiles` (``$POWERBOT_ETC``, the user directory, the
    shipped data) unless ``etc`` names a directory to use instead. A missing/empty or unknown
    subclass logs a ``robot_params_fallback`` warning and loads ``default``. Raises
    :class:`ParamsError` if the chosen file is malformed, :class:`DataFileError` (or
    :class:`ParamsError` with ``etc``) if even the default file is missing.
    """
    d = pathlib.Path(etc) if etc is not None else None
    path = _find_file(subclass, d) if subclass else None
    if path is None:
        log.warning("robot_params_fallback", subclass=subclass, default=default,
                    etc=str(d) if d is not None else etc_dir().as_posix(),
                    available=available_subclasses(d))
        path = _find_file(default, d)
        if path is None:
            if d is None:
                raise DataFileError(f"robots/{default}.yaml",
                                    "an existing parameter file in "
                                    + ", ".join(str(x) for _, x in search_dirs()), "missing")
            raise ParamsError(d / "robots" / f"{default}.yaml", "<file>",
                              "an existing parameter file", "missing")
    return load_params_file(path)


def load_params_file(path: str | os.PathLike[str]) -> RobotParams:
    """Load and validate one parameter file; every key of the schema is required."""
    p = pathlib.Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except OSError as e:
        raise ParamsError(p, "<file>", "a readable file", f"{type(e).__name__}: {e}") from e
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as e:
        mark = e.problem_mark if isinstance(e, yaml.MarkedYAMLError) else None
        where = f" at line {mark.line + 1}" if mark is not None else ""
        raise ParamsError(p, "<yaml>", "valid YAML", f"syntax error{where}") from e
    if not isinstance(data, dict):
        raise ParamsError(p, "<top>", "a mapping of keys", type(data).__name__)

    known = set(_SCALARS) | {"sonar_units", "laser"}
    for key in data:
        if key not in known:
            raise ParamsError(p, str(key), "a known key", "unknown key")
    values: dict[str, Any] = {}
    for key, (kind, field_name, scale) in _SCALARS.items():
        if key not in data:
            raise ParamsError(p, key, _EXPECTED[kind], "missing")
        v = _check(p, key, kind, data[key])
        values[field_name] = v * scale if kind in ("num", "pos") and scale != 1.0 else v
    if values["subclass"].lower() != p.stem.lower():
        raise ParamsError(p, "subclass", f"the file's name {p.stem!r}", values["subclass"])
    values["sonar_units"] = _sonar_units(p, data.get("sonar_units"), values["sonar_num"])
    values["laser"] = _laser(p, data.get("laser"))
    values["source"] = str(p)
    return RobotParams(**values)


def _sonar_units(p: pathlib.Path, raw: object, sonar_num: int) -> tuple[SonarUnit, ...]:
    if raw is None:
        raise ParamsError(p, "sonar_units", "a list of [n, x_mm, y_mm, th_deg]", "missing")
    if not isinstance(raw, list):
        raise ParamsError(p, "sonar_units", "a list of [n, x_mm, y_mm, th_deg]",
                          type(raw).__name__)
    units = []
    seen: set[int] = set()
    for i, item in enumerate(raw):
        key = f"sonar_units[{i}]"
        if (not isinstance(item, list) or len(item) != 4
                or any(isinstance(v, bool) or not isinstance(v, (int, float)) for v in item)
                or not isinstance(item[0], int)):
            raise ParamsError(p, key, "[n, x_mm, y_mm, th_deg] (4 numbers, n an integer)", item)
        n = item[0]
        if not 0 <= n < sonar_num or n in seen:
            raise ParamsError(p, key, f"a distinct sonar number 0..{sonar_num - 1}", n)
        seen.add(n)
        units.append(SonarUnit(n, item[1] * _MM, item[2] * _MM, math.radians(item[3])))
    return tuple(units)


def _laser(p: pathlib.Path, raw: object) -> LaserParams | None:
    if raw is None:
        return None
    if not isinstance(raw, dict):
        raise ParamsError(p, "laser", "a mapping", type(raw).__name__)
    for key in raw:
        if key not in _LASER_KEYS:
            raise ParamsError(p, f"laser.{key}", "a known key", "unknown key")
    vals = {}
    for key, kind in _LASER_KEYS.items():
        if key not in raw:
            raise ParamsError(p, f"laser.{key}", _EXPECTED[kind], "missing")
        vals[key] = _check(p, f"laser.{key}", kind, raw[key])
    return LaserParams(vals["type"], vals["port"], vals["x_mm"] * _MM, vals["flipped"],
                       vals["power_controlled"], vals["auto_connect"])
