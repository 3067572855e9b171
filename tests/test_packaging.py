"""pyproject.toml lists every package directory of the repository under its installed name, so a
new subpackage can't be left out of the wheel (the slow wheel test would only notice it where it
happens to import that subpackage)."""

from __future__ import annotations

import pathlib
import tomllib

ROOT = pathlib.Path(__file__).resolve().parent.parent


def test_every_package_directory_is_in_the_wheel():
    tool = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]
    listed = set(tool["packages"])
    found = set()
    for name, rel in tool["package-dir"].items():
        for init in (ROOT / rel).rglob("__init__.py"):
            sub = init.parent.relative_to(ROOT / rel).parts
            found.add(".".join((name, *sub)))
    assert found - listed == set(), "package directories missing from [tool.setuptools] packages"
    assert listed - found == set(), "listed packages with no directory"
    tops = {n.split(".")[0] for n in listed}
    assert tops == {"powerbot"}


def test_the_checkout_bare_package_names_are_refused_in_tests():
    import importlib

    import pytest

    for name in ("control", "sim", "arcos", "app"):
        with pytest.raises(ModuleNotFoundError, match=f"powerbot.{name}"):
            importlib.import_module(name)
