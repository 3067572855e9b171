"""The one place that configures structlog for the ``powerbot`` process.

Console (stderr) output is human readable; libraries only call ``structlog.get_logger``.
The JSON-lines field log is a separate sink owned by ``control.fieldlog``.
"""

from __future__ import annotations

import logging
import sys

import structlog

_LEVELS = {"debug": logging.DEBUG, "info": logging.INFO, "warning": logging.WARNING,
           "error": logging.ERROR}


class _StderrLogger:
    """Writes each rendered event to whatever ``sys.stderr`` is *now*.

    ``structlog.PrintLoggerFactory(file=sys.stderr)`` would bind the stream object at
    configuration time; under pytest's capture (or after a redirect) that object is later
    closed, and every subsequent log call fails with "I/O operation on closed file".
    """

    def msg(self, message: str) -> None:
        print(message, file=sys.stderr, flush=True)

    log = debug = info = warning = warn = error = err = critical = fatal = exception = msg


def _stderr_logger_factory(*_args: object) -> _StderrLogger:
    return _StderrLogger()


def configure_logging(level: str = "warning") -> None:
    structlog.configure(
        processors=[
            structlog.contextvars.merge_contextvars,
            structlog.processors.add_log_level,
            structlog.processors.TimeStamper(fmt="iso", utc=True),
            structlog.dev.ConsoleRenderer(colors=sys.stderr.isatty()),
        ],
        wrapper_class=structlog.make_filtering_bound_logger(_LEVELS[level]),
        logger_factory=_stderr_logger_factory,
        cache_logger_on_first_use=False,
    )
