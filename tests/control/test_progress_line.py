"""The progress line is cleared before every console log message and redrawn after it, so a
warning never lands on the end of the progress text (issue 9, section 6)."""

from __future__ import annotations

import io
import re
import sys

import pytest
import structlog

from powerbot.app.logsetup import configure_logging
from powerbot.app.run import Progress


def test_log_messages_clear_and_redraw_the_progress_line(monkeypatch: pytest.MonkeyPatch) -> None:
    err = io.StringIO()
    monkeypatch.setattr(sys, "stderr", err)
    configure_logging("warning")
    progress = Progress()
    progress("t 1.0 s")
    structlog.get_logger("x").warning("command clamped")
    progress("t 1.5 s")
    progress.done()
    structlog.get_logger("x").warning("after the run")
    out = err.getvalue()
    c = re.escape("\r\x1b[K")
    pattern = (f"{c}t 1\\.0 s{c}[^\r\n]*command clamped[^\r\n]*\n"  # cleared, then the message
               f"t 1\\.0 s{c}t 1\\.5 s\n"                          # redrawn, then updated
               f"[^\r\n]*after the run[^\r\n]*\n")                 # done: not redrawn
    assert re.fullmatch(pattern, out), repr(out)
