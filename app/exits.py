"""Exit codes of ``powerbot run`` (README, "Exit codes") and the daemon's :class:`Outcome`.

Imports: stdlib only.
"""

from __future__ import annotations

from dataclasses import dataclass, field

__all__ = ["EXIT_CONFIG", "EXIT_CONNECT", "EXIT_ERROR", "EXIT_INTERRUPTED", "EXIT_LINK_FAILED",
           "EXIT_LOG", "EXIT_OK", "EXIT_SAFETY", "Outcome"]

EXIT_OK = 0
EXIT_CONFIG = 2
EXIT_CONNECT = 3
EXIT_LINK_FAILED = 4
EXIT_ERROR = 5
#: the safety supervisor stopped the run (bumper, stall, e-stop, motors off, battery,
#: divergence; control.supervisor)
EXIT_SAFETY = 6
#: the field log could not be written (e.g. disk full): the robot was stopped and closed
EXIT_LOG = 7
EXIT_INTERRUPTED = 130


@dataclass(slots=True)
class Outcome:
    """How a run ended: exit code, exit kind (as in the summary) and a one-line message;
    ``summary`` is the ``summary`` record's fields once the run is over."""

    code: int
    exit: str
    message: str
    summary: dict[str, object] = field(default_factory=dict)
