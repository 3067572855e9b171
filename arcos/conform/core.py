"""Pure parts of the conformance suite: levels, results, the check registry, statistics.

A :class:`Check` has a stable ``id`` (``handshake.sync-echo``), a ``title``, the protocol
reference ``section`` it tests (``§4.1``), a :class:`Level` and, for checks that move the
robot, a one-phrase ``motion`` description (used in the skip reason and the warning line).
Running it yields an :class:`Outcome`: ``pass``/``fail``/``skip``/``error``, a one-line
``detail`` holding the measured figure, and ``figures`` (numbers for ``--json``).
"""

from __future__ import annotations

import enum
import math
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

from ..errors import ArcosError

if TYPE_CHECKING:  # pragma: no cover - typing only (the bench imports this module)
    from .bench import Bench

__all__ = ["CHECKS", "PHASES", "PHASE_CLOSE", "PHASE_MALFORMED", "PHASE_RESYNC", "PHASE_SESSION",
           "Check", "CheckResult", "ConformError", "Figure", "Level", "Outcome",
           "Result", "Summary", "check", "median", "percentile", "select", "summarize"]

#: run phases (:meth:`arcos.conform.bench.Bench.run` runs them in this order): checks that can
#: share the run's one session; checks that feed it malformed or unusual bytes (each followed
#: by a health probe: a server they wedged is reconnected, or the rest cannot run); the check
#: that ends the session with CLOSE; checks that need the sync wait again (new handshakes on
#: the held link; skipped when the server hung up on CLOSE and accepts no new link, as AMRISim
#: does)
PHASE_SESSION, PHASE_MALFORMED, PHASE_CLOSE, PHASE_RESYNC = 0, 1, 2, 3
PHASES = (PHASE_SESSION, PHASE_MALFORMED, PHASE_CLOSE, PHASE_RESYNC)

#: a figure in ``--json``: a number, a short string, a flag or nothing
Figure = float | int | str | bool | None


class ConformError(ArcosError):
    """A conformance run cannot go on (bad ``--only`` id, a check that cannot run)."""


class Level(enum.StrEnum):
    MUST = "must"      # what ARIA depends on or the manual requires
    SHOULD = "should"  # the manual's behaviour that clients rely on less
    MAY = "may"        # optional packets and features


class Result(enum.StrEnum):
    PASS = "pass"
    FAIL = "fail"
    SKIP = "skip"
    ERROR = "error"    # the check itself could not run (link lost, no robot ...)


@dataclass(frozen=True, slots=True)
class Outcome:
    result: Result
    detail: str
    figures: dict[str, Figure] = field(default_factory=dict)

    @classmethod
    def passed(cls, detail: str, **figures: Figure) -> Outcome:
        return cls(Result.PASS, detail, figures)

    @classmethod
    def failed(cls, detail: str, **figures: Figure) -> Outcome:
        return cls(Result.FAIL, detail, figures)

    @classmethod
    def skipped(cls, reason: str, **figures: Figure) -> Outcome:
        return cls(Result.SKIP, reason, figures)

    @classmethod
    def errored(cls, detail: str, **figures: Figure) -> Outcome:
        return cls(Result.ERROR, detail, figures)

    @classmethod
    def judge(cls, ok: bool, detail: str, **figures: Figure) -> Outcome:
        return cls(Result.PASS if ok else Result.FAIL, detail, figures)


@dataclass(frozen=True, slots=True)
class Check:
    id: str
    title: str
    section: str
    level: Level
    run: Callable[[Bench], Outcome]
    motion: str | None = None   # what it does to the robot, e.g. "drives 0.10 m/s for 1 s"
    long_drive: bool = False    # needs --allow-long-drive as well (tens of metres)
    serial_only: bool = False
    phase: int = PHASE_SESSION  # one of PHASES


@dataclass(frozen=True, slots=True)
class CheckResult:
    id: str
    title: str
    level: Level
    section: str
    result: Result
    detail: str
    figures: dict[str, Figure]
    duration_s: float

    def to_json(self) -> dict[str, object]:
        return {"id": self.id, "title": self.title, "level": self.level.value,
                "section": self.section, "result": self.result.value, "detail": self.detail,
                "figures": {k: _json_num(v) for k, v in self.figures.items()},
                "duration_s": round(self.duration_s, 3)}


def _json_num(v: Figure) -> Figure:
    if isinstance(v, float):
        return round(v, 6) if math.isfinite(v) else None
    return v


#: every check, in run order (filled by :func:`check` in ``arcos.conform.checks``)
CHECKS: list[Check] = []


def check(id: str, title: str, section: str, level: Level, *, motion: str | None = None,
          long_drive: bool = False, serial_only: bool = False, phase: int = PHASE_SESSION,
          ) -> Callable[[Callable[[Bench], Outcome]], Callable[[Bench], Outcome]]:
    """Register the decorated function as a check (ids are unique)."""

    def deco(fn: Callable[[Bench], Outcome]) -> Callable[[Bench], Outcome]:
        if any(c.id == id for c in CHECKS):
            raise ConformError(f"duplicate check id {id!r}")
        if phase not in PHASES:
            raise ConformError(f"check {id!r}: unknown phase", expected=PHASES, found=phase)
        CHECKS.append(Check(id, title, section, level, fn, motion, long_drive, serial_only,
                            phase))
        return fn

    return deco


def select(checks: Sequence[Check], only: Iterable[str] | None) -> list[Check]:
    """The checks named in ``only`` (ids, or a prefix ending in ``.`` such as ``cmd.``), in
    run order; all when ``only`` is None.

    Raises:
        ConformError: an id that names no check.
    """
    if only is None:
        return list(checks)
    wanted = [w.strip() for w in only if w.strip()]
    ids = {c.id for c in checks}
    for w in wanted:
        if w not in ids and not (w.endswith(".") and any(i.startswith(w) for i in ids)):
            raise ConformError(f"--only: unknown check id {w!r}",
                               expected="ids from `powerbot conform --list`", found=w)
    return [c for c in checks
            if c.id in wanted or any(w.endswith(".") and c.id.startswith(w) for w in wanted)]


@dataclass(frozen=True, slots=True)
class Summary:
    counts: dict[str, int]            # result -> number
    failed_by_level: dict[str, int]   # level -> number of fail + error
    verdict: str                      # "conforms", "does not conform"
    musts_pass: bool

    def to_json(self) -> dict[str, object]:
        return {"counts": self.counts, "failed_by_level": self.failed_by_level,
                "verdict": self.verdict, "musts_pass": self.musts_pass}


def summarize(results: Sequence[CheckResult]) -> Summary:
    counts = {r.value: 0 for r in Result}
    failed = {lv.value: 0 for lv in Level}
    for r in results:
        counts[r.result.value] += 1
        if r.result in (Result.FAIL, Result.ERROR):
            failed[r.level.value] += 1
    musts = failed[Level.MUST.value] == 0
    if musts and failed[Level.SHOULD.value] == 0:
        verdict = "conforms"
    elif musts:
        verdict = "conforms to every must (some should/may checks fail)"
    else:
        verdict = "does not conform"
    return Summary(counts, failed, verdict, musts)


# ----------------------------------------------------------------------------- statistics

def percentile(xs: Sequence[float], q: float) -> float:
    """The ``q``-quantile (0..1) of ``xs`` with linear interpolation (nan when empty)."""
    if not xs:
        return math.nan
    s = sorted(xs)
    pos = q * (len(s) - 1)
    lo = math.floor(pos)
    hi = min(lo + 1, len(s) - 1)
    return s[lo] + (s[hi] - s[lo]) * (pos - lo)


def median(xs: Sequence[float]) -> float:
    return percentile(xs, 0.5)
