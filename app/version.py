"""The installed package's version, for ``powerbot --version`` and the field log's session
record (one lookup, used by both)."""

from __future__ import annotations

__all__ = ["package_version"]


def package_version() -> str:
    """The installed ``powerbot`` version (``0+unknown`` from a checkout that is not installed)."""
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("powerbot")
    except PackageNotFoundError:
        return "0+unknown"
