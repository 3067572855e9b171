"""Enforce the package import rules of docs/interfaces.md with ``ast`` (no dependency).

- ``arcos`` imports no other project package; only ``arcos.params`` may import yaml;
  its pure modules import no I/O (serial, socket, select, os-level pty, subprocess).
- ``model`` (the robot model the simulator and the controllers share) imports numpy and the
  standard library only.
- ``observer`` imports numpy, the standard library, ``arcos.angles`` (the project's one
  angle wrap) and ``arcos.jsontypes`` (the JSON value types) only.
- ``sim`` imports ``arcos``'s pure modules and ``model``, never anything else of the project.
- ``control`` (the algorithms and the loop) imports ``arcos``, ``observer`` and ``model``,
  never ``sim``, ``app`` or ``experiments``.
- ``experiments`` (paper mode, the gain sweep) may import every package except ``app``.
- ``app`` (the daemon and the subcommands) may import anything, but ``sim`` only from
  ``app.run`` (the embedded robot), ``app.replay`` (the recorded robot, served by
  ``sim.serve``'s endpoints) and ``app.cli`` (the subcommand registry).
- nothing outside ``app`` imports ``app``.
- the subcommand registry's ``importlib`` table (``app.cli.SUBCOMMANDS``) counts as imports.
- data files are found only by ``arcos.datafiles`` (``importlib.resources``): no other module
  imports ``importlib.resources`` or builds paths from ``__file__``.
- ``arcos.conform``: the checks and their core reach the wire only through the bench
  (``arcos.conform.bench``): they import no I/O module, no transport and no ``time``; the bench
  is an I/O module (``sim`` may not import it).
- there are no import cycles between project modules (function-level imports included: a
  cycle is a design knot whether or not it bites at run time). Imports under
  ``if TYPE_CHECKING:`` never run and are left out; annotations may name a type of a module
  that imports this one.
- no module imports another module's private name (``from .firmware import _Session``).
"""

from __future__ import annotations

import ast
import pathlib
import sys

import pytest

ROOT = pathlib.Path(__file__).resolve().parent.parent
PROJECT = ("arcos", "model", "observer", "sim", "control", "experiments", "app")
ARCOS_PURE = {
    "arcos", "arcos.constants", "arcos.checksum", "arcos.codec", "arcos.commands",
    "arcos.packets", "arcos.params", "arcos.units", "arcos.connection", "arcos.errors",
    "arcos.clock", "arcos.angles", "arcos.limits", "arcos.datafiles", "arcos.rest",
    "arcos.frozen", "arcos.jsontypes",
}
#: the one locator of shipped data (robot files, presets, default config)
DATA_LOCATOR = "arcos.datafiles"
#: the one angle convention is shared by every package, observer included
OBSERVER_MAY = {"arcos.angles", "arcos.angles.wrap_angle", "arcos.jsontypes",
                "arcos.jsontypes.JsonObject", "arcos.jsontypes.JsonValue"}
#: ``app`` modules that may reach the simulator: the embedded robot and the registry
APP_EMBEDS_SIM = {"app.run", "app.replay", "app.cli"}
ARCOS_IO = {"arcos.client", "arcos.transport", "arcos.probe", "arcos.conform.bench"}
#: conformance checks: sans-IO logic that drives bytes through the bench only
CONFORM_PURE = {"arcos.conform", "arcos.conform.core", "arcos.conform.checks"}
IO_MODULES = {"serial", "socket", "select", "selectors", "pty", "tty", "termios",
              "subprocess", "threading", "asyncio"}
STDLIB = set(sys.stdlib_module_names)
#: what each package may import of the project (besides itself)
MAY_IMPORT = {
    "arcos": set(),
    "model": set(),
    "observer": {"arcos"},   # arcos.angles only (checked below)
    "sim": {"arcos", "model"},
    "control": {"arcos", "observer", "model"},
    "experiments": {"arcos", "observer", "model", "sim", "control"},
    "app": {"arcos", "observer", "model", "sim", "control", "experiments"},
}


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


def _registry(tree: ast.Module) -> set[str]:
    """String values of a module-level ``SUBCOMMANDS = {...}`` table (importlib targets)."""
    found: set[str] = set()
    for node in tree.body:
        target = node.target if isinstance(node, ast.AnnAssign) else (
            node.targets[0] if isinstance(node, ast.Assign) and len(node.targets) == 1
            else None)
        if isinstance(target, ast.Name) and target.id == "SUBCOMMANDS" and isinstance(
                node.value, ast.Dict):
            for v in node.value.values:
                if isinstance(v, ast.Constant) and isinstance(v.value, str):
                    found.add(v.value)
    return found


def _type_checking_nodes(tree: ast.Module) -> set[int]:
    """ids of the nodes inside ``if TYPE_CHECKING:`` blocks."""
    out: set[int] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.If) and (
                (isinstance(node.test, ast.Name) and node.test.id == "TYPE_CHECKING") or
                (isinstance(node.test, ast.Attribute) and node.test.attr == "TYPE_CHECKING")):
            for stmt in node.body:
                out.update(id(n) for n in ast.walk(stmt))
    return out


def _imports(modname: str, path: pathlib.Path, *, runtime_only: bool = False) -> set[str]:
    tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
    pkg_parts = modname.split(".") if path.name == "__init__.py" else modname.split(".")[:-1]
    found: set[str] = set(_registry(tree))
    skip = _type_checking_nodes(tree) if runtime_only else set()
    for node in ast.walk(tree):
        if id(node) in skip:
            continue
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
MODULE_NAMES = {m for m, _ in MODULES}


def _project(name: str) -> str | None:
    top = name.split(".", maxsplit=1)[0]
    return top if top in PROJECT else None


def _is_submodule(name: str) -> bool:
    return (ROOT / pathlib.Path(*name.split("."))).with_suffix(".py").exists() or (
        ROOT / pathlib.Path(*name.split(".")) / "__init__.py"
    ).exists()


def _violations(modname: str, path: pathlib.Path) -> list[str]:  # noqa: C901 - one branch per rule
    top = modname.split(".", maxsplit=1)[0]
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
            if top in ("observer", "model") and root not in STDLIB and root != "numpy":
                bad.append(f"{modname} imports {imp} ({top}: numpy and stdlib only)")
            if top == "arcos" and root == "yaml" and modname != "arcos.params":
                bad.append(f"{modname} imports yaml (only arcos.params may)")
            if modname in ARCOS_PURE and root in IO_MODULES:
                bad.append(f"{modname} is a pure arcos module but imports {imp}")
            if modname in CONFORM_PURE and (root in IO_MODULES or root == "time"):
                bad.append(f"{modname} is conformance logic but imports {imp} (I/O and "
                           "time go through arcos.conform.bench)")
            continue
        if modname in CONFORM_PURE and imp in ("arcos.transport", "arcos.client"):
            bad.append(f"{modname} imports {imp} (checks reach links through the bench)")
        if target == top:
            continue
        if target not in MAY_IMPORT[top]:
            bad.append(f"{modname} imports {imp} ({top} may import "
                       f"{sorted(MAY_IMPORT[top]) or 'no other project package'})")
            continue
        if top == "observer" and imp not in OBSERVER_MAY:
            bad.append(f"{modname} imports {imp} (observer imports no project package but "
                       f"{sorted(OBSERVER_MAY)})")
        if top == "sim" and target == "arcos" and imp not in ARCOS_PURE and (
                imp in ARCOS_IO or _is_submodule(imp)):
            bad.append(f"{modname} imports {imp} (not a pure arcos module)")
        if top == "app" and target == "sim" and modname not in APP_EMBEDS_SIM:
            bad.append(f"{modname} imports {imp} (only {sorted(APP_EMBEDS_SIM)} reach the "
                       f"simulator)")
    return bad


def test_modules_found():
    assert {"app.cli", "arcos", "model.robot", "control.loop"} <= MODULE_NAMES


@pytest.mark.parametrize("modname,path", MODULES, ids=[m for m, _ in MODULES])
def test_layering(modname, path):
    assert _violations(modname, path) == []


def test_checker_catches_violations(tmp_path):
    """The checker itself must be able to fail."""
    f = tmp_path / "x.py"
    f.write_text("import powerbot.app.daemon\nfrom powerbot.arcos import client\nimport serial\n")
    assert any("sim may import" in v for v in _violations("sim.firmware", f))
    assert any("not a pure arcos module" in v for v in _violations("sim.firmware", f))
    assert any("pure arcos module" in v for v in _violations("arcos.codec", f))
    h = tmp_path / "z.py"
    h.write_text("from powerbot.sim.lockstep import VirtualClock\n"
                 "from powerbot.model.robot import preset\n")
    assert [v for v in _violations("control.loop", h) if "sim.lockstep" in v]
    assert [v for v in _violations("app.daemon", h) if "sim.lockstep" in v]
    assert _violations("app.run", h) == []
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
    assert _violations("model.robot", g)
    a = tmp_path / "a.py"
    a.write_text("from powerbot.arcos.angles import wrap_angle\nfrom powerbot.arcos import units\n")
    bad = _violations("observer.enn", a)
    assert [v for v in bad if v.startswith("observer.enn imports arcos.units ")]
    assert not [v for v in bad if v.startswith("observer.enn imports arcos.angles")]


def test_the_subcommand_registry_counts_as_imports(tmp_path):
    f = tmp_path / "cli.py"
    f.write_text('SUBCOMMANDS: dict[str, str] = {"sim": "powerbot.sim.cli"}\n')
    assert "sim.cli" in _imports("control.cli", f)
    assert [v for v in _violations("control.cli", f) if "sim.cli" in v]
    real = ROOT / "app" / "cli.py"
    assert {"arcos.probe", "sim.cli", "app.run"} <= _imports("app.cli", real)


def _graph() -> dict[str, set[str]]:
    graph: dict[str, set[str]] = {}
    for modname, path in MODULES:
        deps = set()
        for imp in _imports(modname, path, runtime_only=True):
            # an imported name resolves to the longest project module that prefixes it
            parts = imp.split(".")
            for n in range(len(parts), 0, -1):
                cand = ".".join(parts[:n])
                if cand in MODULE_NAMES:
                    if cand != modname and not modname.startswith(cand + "."):
                        deps.add(cand)
                    break
        graph[modname] = deps
    return graph


def _cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """Strongly connected components with more than one module (Tarjan)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on: set[str] = set()
    out: list[list[str]] = []
    counter = [0]

    def visit(v: str) -> None:
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on.add(v)
        for w in graph.get(v, ()):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                out.append(sorted(comp))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return out


def test_no_import_cycles():
    assert _cycles(_graph()) == []


def test_cycle_finder_finds_a_cycle():
    assert _cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]


def _private_imports(modname: str, path: pathlib.Path) -> list[str]:
    tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
    bad = []
    for node in ast.walk(tree):
        # ``from . import _wire`` (a package's private module, imported inside it) is fine
        if isinstance(node, ast.ImportFrom) and node.module and (
                node.level or node.module.startswith("powerbot.")):
            for alias in node.names:
                if alias.name.startswith("_") and not alias.name.startswith("__"):
                    bad.append(f"{modname} imports the private {node.module}.{alias.name}")
    return bad


def test_no_module_imports_a_private_name_of_another():
    bad = [v for modname, path in MODULES for v in _private_imports(modname, path)]
    assert bad == []


def test_private_import_finder(tmp_path):
    f = tmp_path / "x.py"
    f.write_text("from .firmware import FirmwareConfig, _Session\n")
    assert _private_imports("sim._wire", f) == ["sim._wire imports the private firmware._Session"]
