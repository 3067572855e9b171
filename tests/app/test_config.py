"""Config loading: the packaged default, CLI overrides, and every kind of rejection."""

from __future__ import annotations

import pathlib

import pytest
import yaml

from powerbot.app.config import (
    Config,
    ConfigError,
    apply_overrides,
    config_from_mapping,
    default_config_path,
    load_config,
)


def test_packaged_default_loads_and_equals_dataclass_defaults():
    cfg = load_config()
    assert cfg == Config()  # the documented file and the code agree


def test_every_default_key_is_commented():
    for line in default_config_path().read_text().splitlines():
        s = line.strip()
        if s and not s.startswith("#") and not s.endswith(":"):
            assert "#" in s, f"uncommented key in etc/powerbot.yaml: {s!r}"


def test_default_file_covers_every_field():
    data = yaml.safe_load(default_config_path().read_text())

    def keys(d, prefix=""):
        for k, v in d.items():
            yield prefix + k
            if isinstance(v, dict):
                yield from keys(v, prefix + k + ".")

    def flat(d, prefix=""):
        out = set()
        for k, v in d.items():
            out.add(prefix + k)
            if isinstance(v, dict):
                out |= flat(v, prefix + k + ".")
        return out

    assert set(keys(data)) == flat(Config().to_dict())


def _write(tmp_path: pathlib.Path, text: str) -> pathlib.Path:
    p = tmp_path / "bad.yaml"
    p.write_text(text)
    return p


@pytest.mark.parametrize("text, key, fragment", [
    ("link:\n  urll: /dev/ttyS0\n", "link.urll", "unknown key"),
    ("bogus: 1\n", "bogus", "unknown key"),
    ("run:\n  period_s: fast\n", "run.period_s", "float"),
    ("run:\n  period_s: 0.0\n", "run.period_s", "[0.005, 1.0]"),
    ("reconnect:\n  max_failures: 2.5\n", "reconnect.max_failures", "int"),
    ("reconnect:\n  max_failures: -1\n", "reconnect.max_failures", "[0, 1000]"),
    ("run:\n  controller: pid\n", "run.controller", "linearizing"),
    ("run:\n  velocity_source: gps\n", "run.velocity_source", "enn"),
    ("log:\n  force: yes please\n", "log.force", "bool"),
    ("run:\n  duration_s: .nan\n", "run.duration_s", "finite"),
    ("link: 3\n", "link", "mapping"),
    ("schema_version: 2\n", "schema_version", "[1, 1]"),
    ("reconnect:\n  backoff_initial_s: 5\n  backoff_max_s: 1\n", "reconnect.backoff_max_s", ">="),
    ("link:\n  url: /dev/ttyS0\nsim:\n  lockstep: true\n", "sim.lockstep", "embedded"),
    ("link:\n  stale_stop_s: 3.0\n", "link.stale_stop_s", "< link.link_timeout_s"),
])
def test_bad_values_name_file_and_key(tmp_path, text, key, fragment):
    p = _write(tmp_path, text)
    with pytest.raises(ConfigError) as ei:
        load_config(p)
    err = ei.value
    assert err.key == key
    assert err.path == str(p)
    assert str(p) in str(err) and key in str(err) and fragment in str(err)


def test_bad_yaml_and_missing_file(tmp_path):
    with pytest.raises(ConfigError, match="valid YAML"):
        load_config(_write(tmp_path, "run: [unclosed\n"))
    with pytest.raises(ConfigError, match="readable"):
        load_config(tmp_path / "nope.yaml")


def test_empty_file_is_all_defaults(tmp_path):
    assert load_config(_write(tmp_path, "")) == Config()


def test_overrides_apply_and_are_validated(tmp_path):
    p = _write(tmp_path, "run:\n  controller: kanayama\n  duration_s: 5\n")
    cfg = load_config(p, {"run.duration_s": 7.5, "log.path": "x.jsonl", "run.trajectory": None})
    assert cfg.run.controller == "kanayama"  # from the file
    assert cfg.run.duration_s == 7.5          # flag beats file
    assert cfg.run.trajectory == "seed000-circle-compact"  # None = flag not given
    assert isinstance(cfg.run.duration_s, float)
    with pytest.raises(ConfigError) as ei:
        apply_overrides(cfg, {"run.duration_s": -1.0})
    assert ei.value.path == "<command line>" and ei.value.key == "run.duration_s"


def test_int_accepted_for_float_but_not_bool():
    assert config_from_mapping({"run": {"period_s": 1}}).run.period_s == 1.0
    with pytest.raises(ConfigError):
        config_from_mapping({"run": {"period_s": True}})


def test_config_is_frozen():
    cfg = Config()
    with pytest.raises(AttributeError):
        cfg.run.period_s = 0.2  # type: ignore[misc]


def test_systemd_unit_runs_the_daemon_with_a_file_log():
    import configparser

    from powerbot.app.exits import EXIT_CONFIG

    unit = default_config_path().parent / "systemd" / "powerbot.service"
    cp = configparser.ConfigParser(strict=False, interpolation=None)
    cp.read_string(unit.read_text())
    svc = cp["Service"]
    assert " run " in svc["ExecStart"] and "--log /var/log/powerbot/" in svc["ExecStart"]
    assert svc["LogsDirectory"] == "powerbot" and svc["KillSignal"] == "SIGTERM"
    assert svc["RestartPreventExitStatus"] == str(EXIT_CONFIG)  # never retry a bad config
