"""The `powerbot` entry point: version, help, and a clear refusal of a missing subcommand."""

from __future__ import annotations

from importlib.metadata import version

import pytest

from powerbot.app.cli import SUBCOMMANDS, main

from .support import powerbot


def _powerbot(*args):
    return powerbot(*args, log_level=None, timeout=30)


@pytest.mark.slow
def test_version_is_the_installed_package_version():
    p = _powerbot("--version")
    assert p.returncode == 0
    assert p.stdout.strip() == f"powerbot {version('powerbot')}"


def test_help_lists_every_subcommand_and_no_command_exits_2(capsys):
    assert main([]) == 2
    out = capsys.readouterr().out
    for name in SUBCOMMANDS:
        assert name in out


def test_unknown_subcommand_is_a_usage_error():
    with pytest.raises(SystemExit) as e:
        main(["fly"])
    assert e.value.code == 2


@pytest.mark.slow
def test_the_session_record_carries_the_same_version(tmp_path):
    p = powerbot("run", "--lockstep", "--duration", "0.5", "--log", tmp_path / "r.jsonl")
    assert p.returncode == 0, p.stderr
    from powerbot.app.fieldlog import read_log

    assert read_log(tmp_path / "r.jsonl").session["version"] == version("powerbot")
