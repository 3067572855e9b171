"""Help texts and common options a new user meets first (issue 9, sections 5 and 6):
run --help shows the choices and defaults of --controller / --velocity-source and every
trajectory preset, replay --help lists the --estimate choices, --log-level and --etc work
after the subcommand too, and --trajectory accepts every file of etc/trajectories/ by name."""

from __future__ import annotations

import pathlib

import pytest

from powerbot.app.cli import build_parser, main
from powerbot.app.config import CONTROLLERS, VELOCITY_SOURCES, ConfigError
from powerbot.app.run import build_reference

ROOT = pathlib.Path(__file__).resolve().parent.parent
PRESET_FILES = sorted(p.stem for p in (ROOT / "etc" / "trajectories").glob("*.yaml"))


@pytest.fixture(autouse=True)
def _wide(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("COLUMNS", "1000")  # argparse: no wrapping inside names


def _help(command: str, capsys: pytest.CaptureFixture[str]) -> str:
    with pytest.raises(SystemExit):
        main([command, "--help"])
    return " ".join(capsys.readouterr().out.split())


def test_run_help_lists_choices_defaults_and_presets(capsys: pytest.CaptureFixture[str]) -> None:
    out = _help("run", capsys)
    for name in (*CONTROLLERS, *VELOCITY_SOURCES):
        assert name in out
    assert "linearizing as shipped" in out and "enn-sg as shipped" in out
    assert "seed000-circle-compact as shipped" in out
    presets = out.split("presets:", 1)[1]
    for name in PRESET_FILES:
        assert name in presets, name


def test_replay_help_lists_the_estimate_choices(capsys: pytest.CaptureFixture[str]) -> None:
    out = _help("replay", capsys)
    assert "KIND is one of " + ", ".join(VELOCITY_SOURCES) in out


@pytest.mark.parametrize("argv", [
    ["--log-level", "debug", "sim", "--link", "x"],
    ["sim", "--link", "x", "--log-level", "debug"],
    ["sim", "--log-level", "debug", "--link", "x"],
])
def test_log_level_before_or_after_the_subcommand(argv: list[str]) -> None:
    args = build_parser(only="sim").parse_args(argv)
    assert args.log_level == "debug"


def test_log_level_default_and_etc_after_the_subcommand() -> None:
    args = build_parser(only="probe").parse_args(["probe", "/dev/null"])
    assert args.log_level == "warning" and args.etc is None
    args = build_parser(only="probe").parse_args(["probe", "/dev/null", "--etc", "/tmp"])
    assert args.etc == "/tmp"


@pytest.mark.parametrize("name", PRESET_FILES)
def test_every_shipped_trajectory_file_is_a_preset_name(name: str) -> None:
    ref = build_reference(name)
    assert ref.duration_s > 0


def test_unknown_trajectory_lists_every_preset() -> None:
    with pytest.raises(ConfigError) as ei:
        build_reference("figure-nine")
    for name in PRESET_FILES:
        assert name in str(ei.value)
