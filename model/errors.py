"""The ``model`` package's exception hierarchy: :class:`ModelError` roots it."""

from __future__ import annotations

__all__ = ["ModelError"]


class ModelError(Exception):
    """Base of every error raised by the shared robot model (``powerbot.model``)."""
