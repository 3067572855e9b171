"""The root of every exception the ``experiments`` package raises."""

from __future__ import annotations

__all__ = ["ExperimentError"]


class ExperimentError(Exception):
    """Base of every ``experiments`` error (paper mode, the seed-001 gain sweep)."""
