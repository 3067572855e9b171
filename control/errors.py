"""The root of every exception the ``control`` package raises.

::

    ControlError
    ├── ConfigError            (also ValueError)   control.config: bad key/type/range, names file+key
    ├── ReferenceConfigError   (also ValueError)   control.references: bad reference YAML
    ├── ControllerError        (also ValueError)   control.kanayama / control.linearizing
    ├── VelocitySourceError    (also ValueError)   control.velocity: unknown kind, bad options
    ├── LoopError              (also RuntimeError) control.loop: the loop cannot run
    ├── DaemonError            (also RuntimeError) control.daemon: the run cannot go on
    ├── FieldLogError                              control.fieldlog: unreadable/invalid log
    └── ReplayError                                control.replay: log cannot be replayed

Each keeps the builtin base it had, so ``except ValueError`` callers keep working; catch
``ControlError`` to handle anything from this package.
"""

from __future__ import annotations


class ControlError(Exception):
    """Base of every ``control`` error."""
