"""Clocks: the ``Clock`` protocol, real monotonic time and a manual clock.

Owns time for everything that is scheduled (the client, the control loop, the simulator's
lockstep runner all take a ``Clock``; it lives in ``arcos`` so that every package may import
it): logic never calls ``time.time()``
or ``time.monotonic()`` directly, it is handed a clock. Three implementations share one shape
(``now()``, ``sleep_until(t)``, ``sleep(dt)``, all in seconds on a monotonic axis):

- :class:`MonotonicClock`: ``time.monotonic``; real time for the daemon and benchmarks.
- :class:`ManualClock`: time moves only when told to; for scheduling unit tests.
- ``sim.lockstep.VirtualClock``: virtual time that steps the simulated robot (lives in ``sim``).

Imports: stdlib only.
"""

from __future__ import annotations

import time
from typing import Protocol, runtime_checkable

__all__ = ["Clock", "ManualClock", "MonotonicClock"]


@runtime_checkable
class Clock(Protocol):
    """Monotonic seconds, and the ability to wait for them."""

    def now(self) -> float:
        """Current time in seconds (monotonic, arbitrary origin)."""
        ...

    def sleep_until(self, t: float) -> None:
        """Return once ``now() >= t`` (immediately if ``t`` is already past)."""
        ...

    def sleep(self, dt: float) -> None:
        """Wait ``dt`` seconds (no-op for ``dt <= 0``)."""
        ...


class MonotonicClock:
    """Real monotonic time (``time.monotonic``).

    ``sleep_until`` takes an absolute deadline and re-sleeps after an early wake-up (signals,
    coarse timers), so the caller never sees ``now() < t`` on return. It may return late by
    the OS scheduling latency; the loop measures that as ``late``.
    """

    __slots__ = ()

    def now(self) -> float:
        return time.monotonic()

    def sleep_until(self, t: float) -> None:
        while True:
            remaining = t - time.monotonic()
            if remaining <= 0.0:
                return
            time.sleep(remaining)

    def sleep(self, dt: float) -> None:
        if dt > 0.0:
            self.sleep_until(time.monotonic() + dt)


class ManualClock:
    """A clock that moves only when told to (tests).

    ``sleep_until``/``sleep`` jump straight to the target time, so code under test that
    "waits" advances the clock exactly as far as it asked. ``advance(dt)`` lets a test (or a
    fake controller) model work that takes time.

    Args:
        start: initial time, s.
    """

    __slots__ = ("_t",)

    def __init__(self, start: float = 0.0) -> None:
        self._t = float(start)

    def now(self) -> float:
        return self._t

    def sleep_until(self, t: float) -> None:
        if t > self._t:
            self._t = float(t)

    def sleep(self, dt: float) -> None:
        if dt > 0.0:
            self._t += float(dt)

    def advance(self, dt: float) -> None:
        """Move time forward by ``dt`` seconds.

        Raises:
            ValueError: if ``dt`` is negative (monotonic time never goes back).
        """
        if dt < 0.0:
            raise ValueError(f"ManualClock.advance expected dt >= 0, found {dt!r}")
        self._t += float(dt)
