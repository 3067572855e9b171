"""One exception hierarchy per package: every exception class a package defines derives from
that package's root (discovered by importing every module, so a new stray class fails here)."""

from __future__ import annotations

import importlib
import inspect
import pkgutil

import pytest

ROOTS = {
    "arcos": ("powerbot.arcos.errors", "ArcosError"),
    "control": ("powerbot.control.errors", "ControlError"),
    "observer": ("powerbot.observer.errors", "ObserverError"),
    "sim": ("powerbot.sim.errors", "SimError"),
    "model": ("powerbot.model.errors", "ModelError"),
    "app": ("powerbot.app.errors", "AppError"),
    "experiments": ("powerbot.experiments.errors", "ExperimentError"),
}


def _exception_classes(package: str) -> list[type]:
    package = f"powerbot.{package}"
    pkg = importlib.import_module(package)
    found = []
    for info in pkgutil.walk_packages(pkg.__path__, prefix=f"{package}."):
        mod = importlib.import_module(info.name)
        for _, obj in inspect.getmembers(mod, inspect.isclass):
            if issubclass(obj, BaseException) and obj.__module__ == info.name:
                found.append(obj)
    return found


@pytest.mark.parametrize("package", sorted(ROOTS))
def test_every_exception_derives_from_the_package_root(package):
    mod, name = ROOTS[package]
    root = getattr(importlib.import_module(mod), name)
    classes = _exception_classes(package)
    assert root in classes
    strays = [f"{c.__module__}.{c.__qualname__}" for c in classes if not issubclass(c, root)]
    assert strays == []
