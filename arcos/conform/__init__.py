"""``arcos.conform``: an ARCOS conformance suite that judges any robot or simulator.

Modules:

* :mod:`arcos.conform.core` (pure): levels, results, the :class:`~arcos.conform.core.Check`
  record and the registry, statistics helpers;
* :mod:`arcos.conform.bench` (I/O through a :class:`~arcos.transport.Transport` only): the
  :class:`~arcos.conform.bench.Bench` that owns the links and the clock, opens raw links and
  :class:`~arcos.client.ArcosClient` sessions, records every packet and stops the robot after
  every check;
* :mod:`arcos.conform.checks`: the checks themselves. Each one drives bytes through the bench
  and judges the packets it got back (with their receive times); none reads, writes or sleeps
  by itself, so the whole suite runs on a virtual clock against ``sim.lockstep``.

The command line (``powerbot conform``) is ``app.conform``; the check ids, levels and the
``--json`` format are documented in ``docs/conform.md``.
"""

from __future__ import annotations

from .core import CHECKS, Check, CheckResult, Level, Outcome, Result, Summary, summarize

__all__ = ["CHECKS", "Check", "CheckResult", "Level", "Outcome", "Result", "Summary",
           "summarize"]
