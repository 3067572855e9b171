"""The root of every exception the ``app`` package (the daemon and its subcommands) raises.

::

    AppError
    ├── ConfigError   (also ValueError)    app.config: bad key/type/range, names file and key
    ├── DaemonError   (also RuntimeError)  app.daemon: the run cannot go on
    ├── FieldLogError                      app.fieldlog: unreadable or invalid log
    └── ReplayError                        app.replay: a log that cannot be replayed

Each keeps the builtin base it had, so ``except ValueError`` callers keep working.
"""

from __future__ import annotations

__all__ = ["AppError"]


class AppError(Exception):
    """Base of every ``app`` error."""
