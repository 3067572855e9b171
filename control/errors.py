"""The root of every exception the ``control`` package raises.

::

    ControlError
    ├── ReferenceConfigError   (also ValueError)   control.references: bad reference YAML
    ├── ControllerError        (also ValueError)   control.kanayama / control.linearizing
    ├── VelocitySourceError    (also ValueError)   control.velocity: unknown kind, bad options
    └── LoopError              (also RuntimeError) control.loop: the loop cannot run

(The application's errors, config, daemon, field log and replay, are rooted in
``powerbot.app.errors.AppError``.)

Each keeps the builtin base it had, so ``except ValueError`` callers keep working; catch
``ControlError`` to handle anything from this package.
"""

from __future__ import annotations


class ControlError(Exception):
    """Base of every ``control`` error."""
