"""The daemon's configuration: frozen dataclasses loaded from one YAML file (project style rules).

Owns: the schema of ``etc/powerbot.yaml``, loading and validating it, and applying the short
list of CLI overrides. Only the daemon reads this file; libraries receive plain objects.

Validation happens before anything is opened or moved: an unknown key, a wrong type or a value
out of range raises :class:`ConfigError` naming the file and the dotted key path, and
``powerbot run`` exits 2 without touching the robot.

Must not import: ``sim`` (other than through the daemon), anything doing I/O besides reading
the one YAML file.
"""

from __future__ import annotations

import dataclasses
import math
import pathlib
import types
import typing
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

from powerbot.app.errors import AppError
from powerbot.arcos.datafiles import find_data_file
from powerbot.arcos.errors import DataFileError
from powerbot.control.strictyaml import MAX_YAML_BYTES, MAX_YAML_DEPTH, StrictYamlError
from powerbot.control.strictyaml import load_yaml_file as _strict_load

SCHEMA_VERSION = 1
CONTROLLERS = ("linearizing", "kanayama")
VELOCITY_SOURCES = ("enn", "enn-sg", "kalman", "finite-difference", "sip")
SAFETY_POLICIES = ("stop", "hold")
#: the default config (documented, every key commented), found by powerbot.arcos.datafiles
DEFAULT_CONFIG_NAME = "powerbot.yaml"


def default_config_path() -> pathlib.Path:
    """The default config: ``powerbot.yaml`` from ``$POWERBOT_ETC``, the user directory or the
    shipped data (``powerbot.arcos.datafiles``); :class:`ConfigError` if there is none."""
    try:
        return find_data_file(DEFAULT_CONFIG_NAME).path
    except DataFileError as exc:
        raise ConfigError(DEFAULT_CONFIG_NAME, "<file>", str(exc.expected), exc.found) from exc


MAX_CONFIG_BYTES = MAX_YAML_BYTES
MAX_CONFIG_DEPTH = MAX_YAML_DEPTH
#: error messages are cut to about this many characters (file and key always kept)
MAX_MESSAGE_CHARS = 300


def _cut(text: str, room: int) -> str:
    room = max(room, 20)
    return text if len(text) <= room else text[:room - 1] + "…"


class ConfigError(AppError, ValueError):
    """A config value is unknown, of the wrong type, or out of range.

    The message always names the file and the key, and is cut to about
    :data:`MAX_MESSAGE_CHARS`: ``expected`` and ``found`` are shortened first; a file path
    beyond 120 or a key beyond 100 characters keeps its start.

    Attributes:
        path: the file the value came from (``"<command line>"`` for a flag).
        key: dotted key path, e.g. ``reconnect.max_failures``.
        expected: what would have been accepted.
        found: what was there.
    """

    def __init__(self, path: str, key: str, expected: str, found: object) -> None:
        self.path, self.key, self.expected, self.found = path, key, expected, found
        head = f"{_cut(str(path), 120)}: {_cut(str(key), 100)}: "
        room = MAX_MESSAGE_CHARS - len(head)
        exp = _cut(str(expected), room // 2)
        fnd = _cut(repr(found), room - len(exp) - len("expected , found "))
        super().__init__(f"{head}expected {exp}, found {fnd}")


def _rng(lo: float | None = None, hi: float | None = None, *, lo_open: bool = False,
         choices: tuple[str, ...] | None = None) -> dict[str, object]:
    return {"lo": lo, "hi": hi, "lo_open": lo_open, "choices": choices}


@dataclass(frozen=True, slots=True)
class LinkConfig:
    """Where the robot is and how long silence may last before the link counts as lost."""

    url: str | None = None
    baud: int = field(default=9600, metadata=_rng(300, 460800))
    connect_timeout_s: float = field(default=10.0, metadata=_rng(0.0, 600.0, lo_open=True))
    link_timeout_s: float = field(default=2.0, metadata=_rng(0.05, 60.0))
    keepalive_s: float = field(default=0.5, metadata=_rng(0.05, 1.9))
    stale_stop_s: float = field(default=0.5, metadata=_rng(0.05, 60.0))


@dataclass(frozen=True, slots=True)
class ReconnectConfig:
    """Bounded exponential backoff after a lost link (issue 6)."""

    max_failures: int = field(default=5, metadata=_rng(0, 1000))
    backoff_initial_s: float = field(default=0.5, metadata=_rng(0.0, 60.0))
    backoff_max_s: float = field(default=8.0, metadata=_rng(0.0, 600.0))


@dataclass(frozen=True, slots=True)
class RunConfig:
    """What the daemon runs."""

    trajectory: str = "seed000-circle-compact"
    controller: str = field(default="linearizing", metadata=_rng(choices=CONTROLLERS))
    velocity_source: str = field(default="enn-sg", metadata=_rng(choices=VELOCITY_SOURCES))
    duration_s: float | None = field(default=None, metadata=_rng(0.0, 86400.0, lo_open=True))
    period_s: float = field(default=0.1, metadata=_rng(0.005, 1.0))
    settle_s: float = field(default=10.0, metadata=_rng(0.0, 86400.0))
    stop_timeout_s: float = field(default=5.0, metadata=_rng(0.0, 60.0))


@dataclass(frozen=True, slots=True)
class LimitsConfig:
    """Command limits for the run; ``None`` = the robot's current CONFIG/params limit.

    A value above the robot's absolute limit (CONFIG "Top" values, params ``MaxVelocity``)
    is lowered to it, with a warning; the loop sends the effective limits to the firmware
    (SETV/SETRV/SETA/SETRA) when it starts.
    """

    v_max_m_s: float | None = field(default=None, metadata=_rng(0.0, 10.0, lo_open=True))
    w_max_rad_s: float | None = field(default=None, metadata=_rng(0.0, 20.0, lo_open=True))
    accel_m_s2: float | None = field(default=None, metadata=_rng(0.0, 20.0, lo_open=True))
    decel_m_s2: float | None = field(default=None, metadata=_rng(0.0, 20.0, lo_open=True))
    rot_accel_rad_s2: float | None = field(default=None, metadata=_rng(0.0, 50.0, lo_open=True))
    rot_decel_rad_s2: float | None = field(default=None, metadata=_rng(0.0, 50.0, lo_open=True))

    def any_set(self) -> bool:
        return any(getattr(self, f.name) is not None for f in dataclasses.fields(self))

    def values(self) -> dict[str, float | None]:
        """Every limit by name (the names of ``arcos.limits.Limits``' current fields)."""
        return {f.name: getattr(self, f.name) for f in dataclasses.fields(self)}


@dataclass(frozen=True, slots=True)
class SafetyConfig:
    """The safety supervisor (``control.supervisor``): what stops the run, and how.

    Bumper contact and wheel stalls follow ``policy`` (``stop``: end the run, exit 6;
    ``hold``: brake, wait for the contact to clear and an operator resume, SIGUSR1). The
    robot's e-stop, motors disabled by the robot, a battery below ``battery_stop_v`` and a
    tracking error above ``divergence_m`` for longer than ``divergence_s`` always stop.
    """

    policy: str = field(default="stop", metadata=_rng(choices=SAFETY_POLICIES))
    bumpers: bool = True
    stalls: bool = True
    battery_warn_v: float | None = field(default=None, metadata=_rng(0.0, 100.0, lo_open=True))
    battery_stop_v: float | None = field(default=None, metadata=_rng(0.0, 100.0, lo_open=True))
    battery_debounce_s: float = field(default=1.0, metadata=_rng(0.0, 60.0))
    divergence_m: float | None = field(default=0.5, metadata=_rng(0.0, 1000.0, lo_open=True))
    divergence_s: float = field(default=8.0, metadata=_rng(0.0, 3600.0))


@dataclass(frozen=True, slots=True)
class LinearizingGains:
    kp: float = field(default=3.0, metadata=_rng(0.0, 100.0, lo_open=True))
    kv: float = field(default=7.0, metadata=_rng(0.0, 100.0, lo_open=True))
    param_error: float = field(default=0.0, metadata=_rng(-0.5, 0.5))


@dataclass(frozen=True, slots=True)
class KanayamaGains:
    kx: float = field(default=0.27, metadata=_rng(0.0, 100.0, lo_open=True))
    ky: float = field(default=30.0, metadata=_rng(0.0, 10000.0, lo_open=True))
    kth: float = field(default=6.0, metadata=_rng(0.0, 1000.0, lo_open=True))


LATENCY_MODES = ("auto", "off", "fixed")


@dataclass(frozen=True, slots=True)
class LatencyConfig:
    """Latency compensation (``control.latency``): identify the delay online and predict."""

    compensation: str = field(default="auto", metadata=_rng(choices=LATENCY_MODES))
    delay_s: float = field(default=0.0, metadata=_rng(0.0, 2.0))
    lead_periods: float = field(default=0.5, metadata=_rng(0.0, 3.0))
    max_delay_s: float = field(default=0.5, metadata=_rng(0.01, 2.0))
    min_delay_s: float = field(default=0.02, metadata=_rng(0.0, 2.0))


@dataclass(frozen=True, slots=True)
class ControllerConfig:
    linearizing: LinearizingGains = field(default_factory=LinearizingGains)
    kanayama: KanayamaGains = field(default_factory=KanayamaGains)
    latency: LatencyConfig = field(default_factory=LatencyConfig)
    #: auto (scale down to the actuators, keeping the ratios), seed (as configured), or a
    #: YAML file of gains (control.gains)
    gains: str = "auto"


@dataclass(frozen=True, slots=True)
class SimConfig:
    """The embedded simulated PowerBot (used only when ``link.url`` is null)."""

    lockstep: bool = False
    truth_log: bool = True
    seed: int = field(default=0, metadata=_rng(0, 2**32 - 1))
    ready_timeout_s: float = field(default=15.0, metadata=_rng(0.0, 600.0, lo_open=True))


@dataclass(frozen=True, slots=True)
class LogConfig:
    """The JSON-lines field log (docs/log-format.md)."""

    path: str = "powerbot.jsonl"
    force: bool = False
    rotate_bytes: int = field(default=0, metadata=_rng(0, 2**40))
    packets: bool = True
    progress: bool = True


@dataclass(frozen=True, slots=True)
class Config:
    """The whole effective configuration of one ``powerbot run``."""

    schema_version: int = field(default=SCHEMA_VERSION, metadata=_rng(SCHEMA_VERSION,
                                                                      SCHEMA_VERSION))
    link: LinkConfig = field(default_factory=LinkConfig)
    reconnect: ReconnectConfig = field(default_factory=ReconnectConfig)
    run: RunConfig = field(default_factory=RunConfig)
    controller: ControllerConfig = field(default_factory=ControllerConfig)
    limits: LimitsConfig = field(default_factory=LimitsConfig)
    safety: SafetyConfig = field(default_factory=SafetyConfig)
    sim: SimConfig = field(default_factory=SimConfig)
    log: LogConfig = field(default_factory=LogConfig)

    def to_dict(self) -> dict[str, Any]:  # Any: dataclasses.asdict's nested values
        """Plain nested dict (what the ``session`` record stores)."""
        return dataclasses.asdict(self)


# ---------------------------------------------------------------------------- validation

def _type_name(tp: object) -> str:
    if tp is type(None):
        return "null"
    return tp.__name__ if isinstance(tp, type) else str(tp)


def _convert(value: object, tp: object, src: str, key: str) -> object:
    """Check ``value`` against annotation ``tp``; ints are accepted where floats are."""
    origin = typing.get_origin(tp)
    if origin in (typing.Union, types.UnionType):
        args = typing.get_args(tp)
        if value is None and type(None) in args:
            return None
        inner = [a for a in args if a is not type(None)]
        return _convert(value, inner[0], src, key)
    if isinstance(tp, type) and dataclasses.is_dataclass(tp):
        return _from_mapping(tp, value, src, key)
    ok, converted, expected = _scalar(value, tp)
    if ok:
        return converted
    raise ConfigError(src, key, expected, value)


def _scalar(value: object, tp: object) -> tuple[bool, object, str]:
    """``value`` as a ``bool``/``int``/``float``/``str`` field ``tp`` takes it (ints are
    floats too; a float must be finite): ``(ok, value, what was expected)``."""
    expected = _type_name(tp)
    if tp is bool:
        return isinstance(value, bool), value, expected
    if tp is int:
        return isinstance(value, int) and not isinstance(value, bool), value, expected
    if tp is float and isinstance(value, (int, float)) and not isinstance(value, bool):
        if math.isfinite(value):
            return True, float(value), expected
        return False, value, "a finite number"
    return tp is str and isinstance(value, str), value, expected


def _check_range(value: object, meta: Mapping[str, object], src: str, key: str) -> None:
    if value is None or not meta:
        return
    choices = meta.get("choices")
    if isinstance(choices, tuple) and value not in choices:
        raise ConfigError(src, key, "one of " + ", ".join(choices), value)
    lo, hi, lo_open = meta.get("lo"), meta.get("hi"), meta.get("lo_open")
    if lo is None and hi is None:
        return
    assert isinstance(value, (int, float))  # _convert checked it: ranges are on numbers
    assert lo is None or isinstance(lo, (int, float))
    assert hi is None or isinstance(hi, (int, float))
    ok = (lo is None or (value > lo if lo_open else value >= lo)) and (hi is None or value <= hi)
    if not ok:
        lb = "(" if lo_open else "["
        raise ConfigError(src, key, f"a value in {lb}{lo}, {hi}]", value)


def _from_mapping(cls: type, data: object, src: str, prefix: str) -> object:
    if data is None:
        data = {}
    if not isinstance(data, Mapping):
        raise ConfigError(src, prefix or "<top level>", "a mapping", data)
    hints = typing.get_type_hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls)}
    for k in data:
        if k not in fields:
            key = f"{prefix}.{k}" if prefix else str(k)
            raise ConfigError(src, key, "one of the keys " + ", ".join(fields),
                              f"unknown key {k!r}")
    kwargs: dict[str, object] = {}
    for name, f in fields.items():
        if name not in data:
            continue
        key = f"{prefix}.{name}" if prefix else name
        value = _convert(data[name], hints[name], src, key)
        _check_range(value, f.metadata, src, key)
        kwargs[name] = value
    return cls(**kwargs)


def _cross_checks(cfg: Config, src: str) -> None:
    rc = cfg.reconnect
    if rc.backoff_max_s < rc.backoff_initial_s:
        raise ConfigError(src, "reconnect.backoff_max_s",
                          f">= reconnect.backoff_initial_s ({rc.backoff_initial_s})",
                          rc.backoff_max_s)
    if cfg.link.url is not None and cfg.sim.lockstep:
        raise ConfigError(src, "sim.lockstep", "false when link.url is set (lockstep runs the "
                          "embedded simulator only)", cfg.sim.lockstep)
    if cfg.link.stale_stop_s >= cfg.link.link_timeout_s:
        raise ConfigError(src, "link.stale_stop_s",
                          f"< link.link_timeout_s ({cfg.link.link_timeout_s})",
                          cfg.link.stale_stop_s)
    sf = cfg.safety
    if sf.battery_warn_v is not None and sf.battery_stop_v is not None and \
            sf.battery_stop_v >= sf.battery_warn_v:
        raise ConfigError(src, "safety.battery_stop_v",
                          f"< safety.battery_warn_v ({sf.battery_warn_v})", sf.battery_stop_v)
    if cfg.link.keepalive_s >= cfg.link.link_timeout_s:
        raise ConfigError(src, "link.keepalive_s",
                          f"< link.link_timeout_s ({cfg.link.link_timeout_s})",
                          cfg.link.keepalive_s)


def config_from_mapping(data: object, src: str = "<mapping>") -> Config:
    """Validate a nested mapping into a :class:`Config`.

    Raises:
        ConfigError: unknown key, wrong type or out-of-range value (names ``src`` and the key).
    """
    cfg = _from_mapping(Config, data, src, "")
    assert isinstance(cfg, Config)
    _cross_checks(cfg, src)
    return cfg


def load_config(path: str | pathlib.Path | None = None,
                overrides: Mapping[str, object] | None = None) -> Config:
    """Load ``path`` (default: :func:`default_config_path`), then apply CLI overrides.

    Args:
        path: the YAML file; ``None`` loads the packaged default.
        overrides: dotted key -> value from command-line flags (``None`` values are skipped).

    Raises:
        ConfigError: unreadable file, bad YAML, or any invalid key/value.
    """
    p = pathlib.Path(path) if path is not None else default_config_path()
    src = str(p)
    data = load_yaml_file(p, src)
    cfg = config_from_mapping(data, src)
    if overrides:
        cfg = apply_overrides(cfg, overrides)
    return cfg


# ---------------------------------------------------------------------------- strict YAML

def load_yaml_file(p: pathlib.Path, src: str) -> object:
    """The file's YAML, read strictly (``control.strictyaml``: regular file, size cap, no
    aliases, bounded nesting, no duplicate keys); problems as :class:`ConfigError`."""
    try:
        return _strict_load(p, src)
    except StrictYamlError as exc:
        raise ConfigError(exc.path, exc.key, exc.expected, exc.found) from None


def apply_overrides(cfg: Config, overrides: Mapping[str, object],
                    src: str = "<command line>") -> Config:
    """Return ``cfg`` with dotted-key overrides applied and re-validated."""
    data = cfg.to_dict()
    for dotted, value in overrides.items():
        if value is None:
            continue
        node = data
        parts = dotted.split(".")
        for part in parts[:-1]:
            node = node[part]
        if parts[-1] not in node:
            raise ConfigError(src, dotted, "a known key", "unknown key")
        node[parts[-1]] = value
    return config_from_mapping(data, src)
