"""The ``sim`` package's exception hierarchy: :class:`SimError` roots every error the
simulator raises (faults, world, plant, firmware, serving)."""

from __future__ import annotations

__all__ = ["SimError"]


class SimError(Exception):
    """Base of every error raised by the ``sim`` package."""
