"""Enforce the package import rules of docs/interfaces.md with ``ast`` (no dependency).

- ``arcos`` imports no other project package; only ``arcos.params`` may import yaml;
  its pure modules import no I/O (serial, socket, select, os-level pty, subprocess).
- ``observer`` imports numpy, the standard library and ``arcos.angles`` (the project's one
  angle wrap) only.
- ``sim`` imports only ``arcos``'s pure modules (never client/transport/probe) and never
  ``control`` or ``observer``; ``sim.model`` imports no project package at all.
- ``control`` imports ``sim.model`` (the controller's internal model); only ``control.run``
  (the embedded robot) may import the rest of ``sim`` (lockstep, faults, truth log).
- nothing imports ``control`` except ``control`` itself.
- data files are found only by ``arcos.datafiles`` (``importlib.resources``): no other module
  imports ``importlib.resources`` or builds paths from ``__file__``.
- ``arcos.conform``: the checks and their core reach the wire only through the bench
  (``arcos.conform.bench``): they import no I/O module, no transport and no ``time``; the bench
  is an I/O module (``sim`` may not import it).
"""

from __future__ import annotations

import ast
import pathlib
import sys

import pytest

ROOT = pathlib.Path(__file__).resolve().parent.parent
PROJECT = ("arcos", "control", "observer", "sim")
ARCOS_PURE = {
    "arcos", "arcos.constants", "arcos.checksum", "arcos.codec", "arcos.commands",
    "arcos.packets", "arcos.params", "arcos.units", "arcos.connection", "arcos.errors",
    "arcos.clock", "arcos.angles",
    "arcos.datafiles",
}
#: the one angle convention is shared by every package, observer included
OBSERVER_MAY = {"arcos.angles", "arcos.angles.wrap_angle"}
#: the one locator of shipped data (robot files, presets, default config)
DATA_LOCATOR = "arcos.datafiles"
#: the embedded-robot path (``powerbot run`` with no URL) may import the lockstep simulator
CONTROL_EMBEDS_SIM = {"control.run"}
ARCOS_IO = {"arcos.client", "arcos.transport", "arcos.probe", "arcos.conform.bench"}
#: conformance checks: sans-IO logic that drives bytes through the bench only
CONFORM_PURE = {"arcos.conform", "arcos.conform.core", "arcos.conform.checks"}
IO_MODULES = {"serial", "socket", "select", "selectors", "pty", "tty", "termios",
              "subprocess", "threading", "asyncio"}
STDLIB = set(sys.stdlib_module_names)


def _modules() -> list[tuple[str, pathlib.Path]]:
    out = []
    for pkg in PROJECT:
        for path in sorted((ROOT / pkg).rglob("*.py")):
            rel = path.relative_to(ROOT).with_suffix("")
            parts = list(rel.parts)
            if parts[-1] == "__init__":
                parts = parts[:-1]
            out.append((".".join(parts), path))
    return out


def _imports(modname: str, path: pathlib.Path) -> set[str]:
    tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
    pkg_parts = modname.split(".") if path.name == "__init__.py" else modname.split(".")[:-1]
    found: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            found.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = pkg_parts[: len(pkg_parts) - node.level + 1]
                mod = ".".join(base + ([node.module] if node.module else []))
            else:
                mod = node.module or ""
            found.add(mod)
            # `from arcos import client` imports the submodule arcos.client
            for alias in node.names:
                found.add(f"{mod}.{alias.name}")
    # installed names live under ``powerbot.`` (pyproject's package-dir); the rules speak
    # of the repository's packages, so ``powerbot.arcos.codec`` is checked as ``arcos.codec``
    return {_unprefix(name) for name in found}


def _unprefix(name: str) -> str:
    if name.startswith("powerbot.") and name.split(".")[1] in PROJECT:
        return name[len("powerbot."):]
    return name


MODULES = _modules()


def _project(name: str) -> str | None:
    top = name.split(".")[0]
    return top if top in PROJECT else None


def _is_submodule(name: str) -> bool:
    return (ROOT / pathlib.Path(*name.split("."))).with_suffix(".py").exists() or (
        ROOT / pathlib.Path(*name.split(".")) / "__init__.py"
    ).exists()


def _violations(modname: str, path: pathlib.Path) -> list[str]:
    top = modname.split(".")[0]
    bad = []
    if modname != DATA_LOCATOR:
        text = path.read_text(encoding="utf-8")
        names = {n.id for n in ast.walk(ast.parse(text)) if isinstance(n, ast.Name)}
        if "__file__" in names:
            bad.append(f"{modname} uses __file__ (find data with {DATA_LOCATOR})")
    for imp in sorted(_imports(modname, path)):
        if not imp:
            continue
        target = _project(imp)
        root = imp.split(".")[0]
        if target is None:
            if imp.startswith("importlib.resources") and modname != DATA_LOCATOR:
                bad.append(f"{modname} imports {imp} (only {DATA_LOCATOR} locates data)")
            if top == "observer" and root not in STDLIB and root != "numpy":
                bad.append(f"{modname} imports {imp} (observer: numpy and stdlib only)")
            if top == "arcos" and root == "yaml" and modname != "arcos.params":
                bad.append(f"{modname} imports yaml (only arcos.params may)")
            if modname in ARCOS_PURE and root in IO_MODULES:
                bad.append(f"{modname} is a pure arcos module but imports {imp}")
            if modname in CONFORM_PURE and (root in IO_MODULES or root == "time"):
                bad.append(f"{modname} is conformance logic but imports {imp} (I/O and "
                           "time go through arcos.conform.bench)")
            if modname == "sim.model" and root not in STDLIB and root != "numpy":
                bad.append(f"{modname} imports {imp} (sim.model is pure)")
            continue
        if top == "control" and target == "sim" and not imp.startswith("sim.model") and (
                imp != "sim") and modname not in CONTROL_EMBEDS_SIM:
            bad.append(f"{modname} imports {imp} (control uses sim.model only; the embedded "
                       f"robot is reached from {sorted(CONTROL_EMBEDS_SIM)})")
        if target == "control" and top != "control":
            bad.append(f"{modname} imports {imp} (nothing imports control)")
        if modname in CONFORM_PURE and imp in ("arcos.transport", "arcos.client"):
            bad.append(f"{modname} imports {imp} (checks reach links through the bench)")
        if top == "arcos" and target != "arcos":
            bad.append(f"{modname} imports {imp} (arcos imports no other project package)")
        if top == "observer" and target != "observer" and imp not in OBSERVER_MAY:
            bad.append(f"{modname} imports {imp} (observer imports no project package but "
                       f"{sorted(OBSERVER_MAY)})")
        if top == "sim":
            if target in ("observer", "control"):
                bad.append(f"{modname} imports {imp} (sim may import only arcos' pure modules)")
            if target == "arcos" and imp not in ARCOS_PURE and (
                    imp in ARCOS_IO or _is_submodule(imp)):
                bad.append(f"{modname} imports {imp} (not a pure arcos module)")
            if modname == "sim.model" and target != "sim":
                bad.append(f"{modname} imports {imp} (sim.model is pure)")
    return bad


def test_modules_found():
    names = {m for m, _ in MODULES}
    assert "control.cli" in names and "arcos" in names


@pytest.mark.parametrize("modname,path", MODULES, ids=[m for m, _ in MODULES])
def test_layering(modname, path):
    assert _violations(modname, path) == []


def test_checker_catches_violations(tmp_path):
    """The checker itself must be able to fail."""
    f = tmp_path / "x.py"
    f.write_text("import powerbot.control.loop\nfrom powerbot.arcos import client\nimport serial\n")
    assert any("nothing imports control" in v for v in _violations("sim.firmware", f))
    assert any("not a pure arcos module" in v for v in _violations("sim.firmware", f))
    assert any("pure arcos module" in v for v in _violations("arcos.codec", f))
    h = tmp_path / "z.py"
    h.write_text("from powerbot.sim.lockstep import VirtualClock\n"
                 "from powerbot.sim.model import preset\n")
    assert [v for v in _violations("control.loop", h) if "sim.lockstep" in v]
    assert _violations("control.run", h) == []
    d = tmp_path / "d.py"
    d.write_text("import importlib.resources\nROOT = __file__\n")
    assert len(_violations("sim.plant", d)) == 2
    assert _violations("arcos.datafiles", d) == []
    c = tmp_path / "c.py"
    c.write_text("import time\nfrom powerbot.arcos.transport import open_transport\n")
    assert len(_violations("arcos.conform.checks", c)) == 2
    assert _violations("arcos.conform.bench", c) == []
    g = tmp_path / "y.py"
    g.write_text("import structlog\n")
    assert _violations("observer.enn", g)
    a = tmp_path / "a.py"
    a.write_text("from powerbot.arcos.angles import wrap_angle\nfrom powerbot.arcos import units\n")
    bad = _violations("observer.enn", a)
    assert [v for v in bad if v.startswith("observer.enn imports arcos.units ")]
    assert not [v for v in bad if v.startswith("observer.enn imports arcos.angles")]
