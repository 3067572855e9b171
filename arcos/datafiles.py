"""The one locator of the project's data files (robot parameters, physics and trajectory
presets, the default daemon config).

Where a file is looked for, first match wins:

1. ``$POWERBOT_ETC`` when set (``powerbot --etc DIR`` sets it for the process and its
   children): that directory *replaces* the lookup below, so a run is fully determined by it;
2. the user's directory ``$XDG_CONFIG_HOME/powerbot`` (default ``~/.config/powerbot``), laid
   out like ``etc/`` (``robots/``, ``sim/``, ``trajectories/``, ``powerbot.yaml``); a file
   found there wins over the shipped one and an ``etc_user_file`` line says so, once per
   process (a warning when it shadows a shipped file of the same name, else info);
3. the shipped data: the package ``powerbot.etc`` (the checkout's top-level ``etc/``, mapped in
   ``pyproject.toml`` and carried in the wheel as package data), found with
   :func:`importlib.resources.files`, so editable and wheel installs read the same tree.

Every reader (``arcos.params``, ``sim.plant``, ``control.config``, the trajectory presets of
``control.references``) goes through :func:`find_data_file` / :func:`list_data_files`. A file
that cannot be found raises :class:`~arcos.errors.DataFileError` naming it and the places
searched; the CLI turns that into one line and exit 2.

Pure apart from reading directory listings; imports the standard library only.
"""

from __future__ import annotations

import importlib.resources
import os
import pathlib
from dataclasses import dataclass
from typing import Literal, overload

import structlog

from .errors import DataFileError

__all__ = [
    "ENV_ETC",
    "SHIPPED_PACKAGE",
    "DataFile",
    "find_data_file",
    "list_data_files",
    "search_dirs",
    "shipped_dir",
    "user_dir",
]

log = structlog.get_logger(__name__)

ENV_ETC = "POWERBOT_ETC"
#: the import name of the shipped data (``etc/`` in the checkout)
SHIPPED_PACKAGE = "powerbot.etc"


@dataclass(frozen=True, slots=True)
class DataFile:
    """One located data file: ``relpath`` (``robots/p3dx.yaml``), where it was found
    (``origin``: ``"etc"`` for ``$POWERBOT_ETC``, ``"user"`` or ``"shipped"``) and its path."""

    relpath: str
    origin: str
    path: pathlib.Path

    def read_text(self) -> str:
        """The file's text; :class:`DataFileError` (naming the file) if it cannot be read."""
        try:
            return self.path.read_text(encoding="utf-8")
        except OSError as exc:
            raise DataFileError(str(self.path), "a readable file",
                                exc.strerror or str(exc)) from exc
        except UnicodeDecodeError as exc:
            raise DataFileError(str(self.path), "UTF-8 text", str(exc)) from exc


def shipped_dir() -> pathlib.Path:
    """The shipped data directory (``powerbot.etc`` through :mod:`importlib.resources`)."""
    try:
        root = importlib.resources.files(SHIPPED_PACKAGE)
    except ModuleNotFoundError as exc:
        raise DataFileError(SHIPPED_PACKAGE, "the installed data package",
                            "not importable") from exc
    if not isinstance(root, pathlib.Path):
        raise DataFileError(str(root), "package data on the file system (an unpacked install)",
                            type(root).__name__)
    return root


def user_dir() -> pathlib.Path | None:
    """``$XDG_CONFIG_HOME/powerbot``, or ``~/.config/powerbot`` when that is unset or relative;
    ``None`` when there is no home directory either (a bare service account)."""
    xdg = os.environ.get("XDG_CONFIG_HOME", "")
    if xdg and os.path.isabs(xdg):
        return pathlib.Path(xdg) / "powerbot"
    try:
        return pathlib.Path.home() / ".config" / "powerbot"
    except RuntimeError:  # no $HOME and no passwd entry
        return None


def search_dirs() -> list[tuple[str, pathlib.Path]]:
    """``(origin, dir)`` in search order (see module docstring)."""
    env = os.environ.get(ENV_ETC)
    if env:
        return [("etc", pathlib.Path(env))]
    user = user_dir()
    return ([("user", user)] if user is not None else []) + [("shipped", shipped_dir())]


def _is_file(p: pathlib.Path) -> bool:
    """``p.is_file()``, but an unreadable place (a service under ProtectHome=, a directory
    without permission) counts as "not there" instead of raising."""
    try:
        return p.is_file()
    except OSError:
        return False


def _entries(folder: pathlib.Path) -> list[pathlib.Path]:
    try:
        return sorted(folder.iterdir()) if folder.is_dir() else []
    except OSError:
        return []


def _where() -> str:
    return ", ".join(str(d) for _, d in search_dirs())


def _check_rel(relpath: str) -> pathlib.PurePosixPath:
    rel = pathlib.PurePosixPath(relpath)
    if rel.is_absolute() or ".." in rel.parts or not rel.parts:
        raise DataFileError(relpath, "a path relative to the data directory", relpath)
    return rel


_announced: set[pathlib.Path] = set()


def _announce(relpath: str, path: pathlib.Path, dirs: list[tuple[str, pathlib.Path]]) -> None:
    """Say once per process that a user file is used: a warning when it shadows a shipped
    file of the same name (the run differs from the documented one), else info."""
    if path in _announced:
        return
    _announced.add(path)
    shadowed = [d.joinpath(relpath) for origin, d in dirs
                if origin == "shipped" and _is_file(d.joinpath(relpath))]
    if shadowed:
        log.warning("etc_user_file", file=str(path), relpath=relpath,
                    shadows=str(shadowed[0]), note="your file wins over the shipped one")
    else:
        log.info("etc_user_file", file=str(path), relpath=relpath)


@overload
def find_data_file(relpath: str) -> DataFile: ...
@overload
def find_data_file(relpath: str, *, required: Literal[True]) -> DataFile: ...
@overload
def find_data_file(relpath: str, *, required: bool) -> DataFile | None: ...


def find_data_file(relpath: str, *, required: bool = True) -> DataFile | None:
    """Locate ``relpath`` (``"robots/p3dx.yaml"``, ``"powerbot.yaml"``); the first match in
    :func:`search_dirs` wins. Missing: :class:`DataFileError` if ``required``, else ``None``."""
    rel = _check_rel(relpath)
    dirs = search_dirs()
    for origin, d in dirs:
        p = d.joinpath(*rel.parts)
        if _is_file(p):
            if origin == "user":
                _announce(relpath, p, dirs)
            return DataFile(relpath, origin, p)
    if not required:
        return None
    raise DataFileError(relpath, f"a data file in {_where()}", "missing")


def list_data_files(subdir: str, suffix: str = ".yaml") -> dict[str, DataFile]:
    """Every ``<subdir>/*<suffix>`` by stem, across :func:`search_dirs` (earlier dirs win)."""
    rel = _check_rel(subdir)
    out: dict[str, DataFile] = {}
    for origin, d in search_dirs():
        for p in _entries(d.joinpath(*rel.parts)):
            if p.suffix == suffix and _is_file(p) and p.stem not in out:
                out[p.stem] = DataFile(f"{subdir}/{p.name}", origin, p)
    return dict(sorted(out.items()))
