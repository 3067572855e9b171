"""The one place that configures structlog for the ``powerbot`` process.

Console (stderr) output is human readable; libraries only call ``structlog.get_logger``.
The JSON-lines field log is a separate sink owned by ``control.fieldlog``.
"""

from __future__ import annotations

import logging
import sys
from typing import TextIO

import structlog

_LEVELS = {"debug": logging.DEBUG, "info": logging.INFO, "warning": logging.WARNING,
           "error": logging.ERROR}


_CLEAR = "\r\x1b[K"  # carriage return, erase to end of line


class StatusLine:
    """The one rewritten status line (``powerbot run``'s progress) at the bottom of stderr.

    Every console log message clears it first and redraws it after, so a warning never lands
    on the end of the progress text. ``stream=None`` means whatever ``sys.stderr`` is now.
    """

    def __init__(self, stream: TextIO | None = None) -> None:
        self._stream = stream
        self.text: str | None = None

    @property
    def stream(self) -> TextIO:
        return self._stream if self._stream is not None else sys.stderr

    def show(self, text: str) -> None:
        global _status  # noqa: PLW0603 - the one status line the log renderer redraws around
        _status = self
        self.text = text
        self.stream.write(_CLEAR + text)
        self.stream.flush()

    def done(self) -> None:
        """End the line (a newline after the last text) and stop redrawing it."""
        global _status  # noqa: PLW0603 - see show()
        if self.text is not None:
            self.stream.write("\n")
            self.stream.flush()
        self.text = None
        if _status is self:
            _status = None


_status: StatusLine | None = None


class _StderrLogger:
    """Writes each rendered event to whatever ``sys.stderr`` is *now*, around the status line.

    ``structlog.PrintLoggerFactory(file=sys.stderr)`` would bind the stream object at
    configuration time; under pytest's capture (or after a redirect) that object is later
    closed, and every subsequent log call fails with "I/O operation on closed file".
    """

    def msg(self, message: str) -> None:
        stream = sys.stderr
        status = _status if _status is not None and _status.stream is stream else None
        if status is not None and status.text is not None:
            stream.write(_CLEAR)
        print(message, file=stream, flush=True)
        if status is not None and status.text is not None:
            stream.write(status.text)
            stream.flush()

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
