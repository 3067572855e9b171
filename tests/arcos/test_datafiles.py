"""The one data locator (arcos.datafiles): shipped data through importlib.resources, the
user directory wins with a log line, $POWERBOT_ETC / --etc replace the lookup for every reader,
and a missing data file is one line and exit 2 on the CLI."""

from __future__ import annotations

import os
import pathlib
import shutil
import subprocess
import sys

import pytest
from structlog.testing import capture_logs

from powerbot.app.config import default_config_path, load_config
from powerbot.arcos import datafiles
from powerbot.arcos.errors import DataFileError
from powerbot.arcos.params import available_subclasses, load_robot_params
from powerbot.control.references import preset_names, reference_by_name
from powerbot.sim.plant import load_sim_config, sim_config_names

REPO_ETC = pathlib.Path(__file__).resolve().parents[2] / "etc"


def _user(monkeypatch: pytest.MonkeyPatch, tmp_path: pathlib.Path) -> pathlib.Path:
    monkeypatch.setenv("XDG_CONFIG_HOME", str(tmp_path / "xdg"))
    d = tmp_path / "xdg" / "powerbot"
    d.mkdir(parents=True)
    return d


def _edit(src: pathlib.Path, dst: pathlib.Path, old: str, new: str) -> None:
    text = src.read_text()
    assert old in text
    dst.parent.mkdir(parents=True, exist_ok=True)
    dst.write_text(text.replace(old, new, 1))


def test_shipped_dir_is_the_package_data_of_powerbot_etc() -> None:
    import importlib.resources

    assert datafiles.shipped_dir() == importlib.resources.files("powerbot.etc")
    # the editable install maps powerbot.etc to the checkout's etc/: one source of truth
    assert datafiles.shipped_dir().resolve() == REPO_ETC.resolve()
    shipped = {p.relative_to(REPO_ETC).as_posix() for p in REPO_ETC.rglob("*.yaml")}
    for rel in shipped:
        f = datafiles.find_data_file(rel)
        assert f.origin == "shipped" and f.read_text()


def test_user_dir_follows_xdg(monkeypatch: pytest.MonkeyPatch, tmp_path: pathlib.Path) -> None:
    monkeypatch.setenv("XDG_CONFIG_HOME", str(tmp_path))
    assert datafiles.user_dir() == tmp_path / "powerbot"
    monkeypatch.setenv("XDG_CONFIG_HOME", "relative/ignored")  # the XDG spec: ignore relative
    assert datafiles.user_dir() == pathlib.Path.home() / ".config" / "powerbot"
    monkeypatch.delenv("XDG_CONFIG_HOME")
    assert datafiles.user_dir() == pathlib.Path.home() / ".config" / "powerbot"


def test_user_files_win_for_every_reader_with_a_log_line(
        monkeypatch: pytest.MonkeyPatch, tmp_path: pathlib.Path) -> None:
    user = _user(monkeypatch, tmp_path)
    _edit(REPO_ETC / "robots" / "p3dx.yaml", user / "robots" / "p3dx.yaml",
          "diff_conv: 0.0056", "diff_conv: 0.006")
    _edit(REPO_ETC / "sim" / "default.yaml", user / "sim" / "mine.yaml", "", "")
    _edit(REPO_ETC / "powerbot.yaml", user / "powerbot.yaml",
          "trajectory: seed000-circle-compact", "trajectory: my-loop")
    _edit(REPO_ETC / "trajectories" / "figure-eight.yaml", user / "trajectories" / "my-loop.yaml",
          "period_s: 40.0", "period_s: 30.0")
    with capture_logs() as logs:
        p = load_robot_params("p3dx")
        cfg = load_config()
        ref = reference_by_name(cfg.run.trajectory)
        sc = load_sim_config("mine")
    assert p.diff_conv == 0.006 and p.source == str(user / "robots" / "p3dx.yaml")
    assert default_config_path() == user / "powerbot.yaml"
    assert cfg.run.trajectory == "my-loop" and ref.duration_s == 40.0
    assert "my-loop" in preset_names() and "mine" in sim_config_names()
    assert sc.physical is not None
    lines = {e["relpath"]: e for e in logs if e["event"] == "etc_user_file"}
    assert set(lines) == {"robots/p3dx.yaml", "powerbot.yaml", "trajectories/my-loop.yaml",
                          "sim/mine.yaml"}
    # shadowing a shipped file is a warning naming both; a new file only an info line
    assert lines["robots/p3dx.yaml"]["log_level"] == "warning"
    assert lines["robots/p3dx.yaml"]["shadows"] == str(REPO_ETC / "robots" / "p3dx.yaml")
    assert lines["powerbot.yaml"]["log_level"] == "warning"
    assert lines["sim/mine.yaml"]["log_level"] == "info"
    with capture_logs() as again:  # once per process
        load_robot_params("p3dx")
    assert [e for e in again if e["event"] == "etc_user_file"] == []
    # files the user does not override still come from the shipped data, without a log line
    with capture_logs() as logs:
        assert load_robot_params("powerbot").source == str(REPO_ETC / "robots" / "powerbot.yaml")
    assert logs == []


def test_env_replaces_the_lookup_for_every_reader(
        monkeypatch: pytest.MonkeyPatch, tmp_path: pathlib.Path) -> None:
    user = _user(monkeypatch, tmp_path)
    shutil.copytree(REPO_ETC / "robots", user / "robots")  # ignored once $POWERBOT_ETC is set
    etc = tmp_path / "etc"
    etc.mkdir()
    monkeypatch.setenv("POWERBOT_ETC", str(etc))
    assert datafiles.search_dirs() == [("etc", etc)]
    assert available_subclasses() == [] and sim_config_names() == []
    assert set(preset_names()) == {"seed000-line", "seed000-circle", "seed000-circle-compact",
                                   "seed001-line"}  # the coded seeds remain
    with pytest.raises(DataFileError, match=r"robots/powerbot\.yaml"):
        load_robot_params("powerbot")
    with pytest.raises(ValueError, match=r"powerbot\.yaml.*missing"):
        load_config()
    with pytest.raises(DataFileError, match=r"sim/default\.yaml"):
        load_sim_config("default")
    shutil.copytree(REPO_ETC / "trajectories", etc / "trajectories")
    assert "waypoints-square" in preset_names()


def test_bad_relative_paths_are_refused() -> None:
    for rel in ("../etc/powerbot.yaml", "/etc/passwd", ""):
        with pytest.raises(DataFileError):
            datafiles.find_data_file(rel)


def _powerbot(*args: str, cwd: pathlib.Path) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "powerbot.app.cli", *args],
                          capture_output=True, text=True, timeout=60, cwd=cwd,
                          env={**os.environ})


@pytest.mark.parametrize("argv", [
    ["run", "--lockstep", "--duration", "1"],
    ["run", "--lockstep", "--duration", "1", "--config", "{etc}/powerbot.yaml"],
    ["sim", "--link", "{tmp}/link"],
])
@pytest.mark.slow  # a `powerbot` subprocess
def test_missing_data_file_is_one_line_and_exit_2(tmp_path: pathlib.Path,
                                                  argv: list[str]) -> None:
    etc = tmp_path / "empty-etc"
    etc.mkdir()
    args = [a.format(etc=etc, tmp=tmp_path) for a in argv]
    if "--config" in args:  # the config is found, the robot file is not
        shutil.copy(REPO_ETC / "powerbot.yaml", etc / "powerbot.yaml")
    p = _powerbot("--log-level", "error", *args, "--etc", str(etc), cwd=tmp_path)
    assert p.returncode == 2, p.stderr
    assert "Traceback" not in p.stderr
    lines = p.stderr.strip().splitlines()
    assert len(lines) == 1, p.stderr
    want = "powerbot.yaml" if "--config" not in args and args[0] == "run" else "robots/"
    assert want in lines[0]


@pytest.mark.slow  # a `powerbot` subprocess
def test_etc_flag_must_name_a_directory(tmp_path: pathlib.Path) -> None:
    p = _powerbot("--etc", str(tmp_path / "nope"), "run", "--lockstep", cwd=tmp_path)
    assert p.returncode == 2 and "expected a directory" in p.stderr
    assert "Traceback" not in p.stderr


@pytest.mark.skipif(os.geteuid() == 0, reason="root reads any directory")
def test_an_unreadable_user_dir_counts_as_absent(monkeypatch: pytest.MonkeyPatch,
                                                 tmp_path: pathlib.Path) -> None:
    user = _user(monkeypatch, tmp_path)
    (user / "robots").mkdir()
    user.chmod(0)
    try:
        assert load_robot_params("p3dx").source == str(REPO_ETC / "robots" / "p3dx.yaml")
        assert "p3dx" in available_subclasses()
    finally:
        user.chmod(0o755)


def test_a_user_dir_that_cannot_be_statted_counts_as_absent(
        monkeypatch: pytest.MonkeyPatch) -> None:
    """stat() failing with an error pathlib does not swallow (here ENAMETOOLONG) must not
    turn into a traceback: the shipped file is used."""
    monkeypatch.setenv("XDG_CONFIG_HOME", "/" + "a" * 300)
    with pytest.raises(OSError):
        (datafiles.user_dir() / "robots" / "p3dx.yaml").is_file()  # type: ignore[operator]
    assert load_robot_params("p3dx").source == str(REPO_ETC / "robots" / "p3dx.yaml")
    assert "p3dx" in available_subclasses()
