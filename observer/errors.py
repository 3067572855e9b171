"""Exception hierarchy of the ``observer`` package.

Owns every error the estimators raise::

    ObserverError
    ├── ObserverConfigError   a constructor argument or configuration is invalid
    ├── WeightsFileError      a ``.npz`` weights file is unreadable, incomplete or mismatched
    └── ObserverInputError    a measurement breaks an invariant (e.g. time going backwards)

Every message says what was expected and what was found.
"""

from __future__ import annotations

__all__ = ["ObserverConfigError", "ObserverError", "ObserverInputError", "WeightsFileError"]


class ObserverError(Exception):
    """Root of the observer package's errors."""


class ObserverConfigError(ObserverError, ValueError):
    """An estimator or network configuration value is invalid.

    Args:
        name: the offending parameter.
        expected: what a valid value looks like.
        found: what was given.
    """

    def __init__(self, name: str, expected: str, found: object) -> None:
        self.name = name
        self.expected = expected
        self.found = found
        super().__init__(f"{name}: expected {expected}, found {found!r}")


class WeightsFileError(ObserverError):
    """A weights file cannot be used.

    Args:
        path: the file.
        problem: what is wrong, naming the expected and found value.
    """

    def __init__(self, path: object, problem: str) -> None:
        self.path = str(path)
        self.problem = problem
        super().__init__(f"{self.path}: {problem}")


class ObserverInputError(ObserverError, ValueError):
    """A measurement cannot be processed (non-finite value, time running backwards)."""
