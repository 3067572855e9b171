"""Physics presets by name: every etc/sim/ file is a --physics name, an unknown name lists them
all, and a missing physics file is one line and exit 2 from ``powerbot sim``."""

from __future__ import annotations

import pathlib
import subprocess
import sys

import pytest

from powerbot.sim.lockstep import make_plant
from powerbot.sim.plant import PlantError, sim_config_names

ROOT = pathlib.Path(__file__).resolve().parents[2]
SHIPPED = sorted(p.stem for p in (ROOT / "etc" / "sim").glob("*.yaml"))


@pytest.mark.parametrize("name", SHIPPED)
def test_every_shipped_physics_file_is_a_name(name: str) -> None:
    assert name in sim_config_names()
    make_plant(name)


def test_unknown_physics_lists_every_preset() -> None:
    with pytest.raises(PlantError) as ei:
        make_plant("nope")
    for name in SHIPPED:
        assert name in str(ei.value)


@pytest.mark.parametrize("physics", ["nope", "{tmp}/missing.yaml"])
@pytest.mark.slow  # a `powerbot` subprocess
def test_sim_with_bad_physics_is_one_line_exit_2(tmp_path: pathlib.Path, physics: str) -> None:
    p = subprocess.run([sys.executable, "-m", "powerbot.app.cli", "sim", "--physics",
                        physics.format(tmp=tmp_path), "--link", str(tmp_path / "robot")],
                       capture_output=True, text=True, timeout=60)
    assert p.returncode == 2 and "Traceback" not in p.stderr
    assert len(p.stderr.strip().splitlines()) == 1 and "--physics" in p.stderr
