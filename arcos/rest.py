"""Brake to rest: the one stop-and-wait every stop path uses before ENABLE 0.

Motors disabled while the robot moves would let it coast instead of braking, so the client's
``close()`` (and with it the conform bench's end of a session), the daemon's stop and hold
paths command a stop and wait until the SIPs show the robot standing still, bounded by a
timeout. "At rest" here is measured ``|v| < REST_V_M_S`` and ``|w| < REST_W_RAD_S`` (SIP
resolution is about 1 mm/s). The bench's between-check settle (``conform.bench``) applies the
same limits to each wheel and wants three SIPs in a row, as wheel speeds jitter near zero.

Imports: ``arcos`` siblings, stdlib.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Protocol

from .clock import Clock
from .units import RobotState

__all__ = ["REST_V_M_S", "REST_W_RAD_S", "Brakeable", "at_rest", "brake_to_rest"]

#: below these measured speeds the robot counts as standing still
REST_V_M_S = 0.005
REST_W_RAD_S = 0.01


def at_rest(st: RobotState) -> bool:
    """The state shows the robot standing still."""
    return abs(st.v_m_s) < REST_V_M_S and abs(st.w_rad_s) < REST_W_RAD_S


class Brakeable(Protocol):
    """What braking needs of a link (``ArcosClient`` satisfies it)."""

    @property
    def state(self) -> RobotState | None: ...
    @property
    def is_connected(self) -> bool: ...
    def stop(self) -> None: ...
    def poll(self, timeout_s: float = 0.0) -> object: ...


def brake_to_rest(link: Brakeable, clock: Clock, timeout_s: float, *, fresh: bool = True,
                  on_interrupt: Callable[[], None] | None = None) -> bool:
    """Command a stop and wait until a SIP shows the robot at rest, at most ``timeout_s``.

    Args:
        link: the connected robot.
        clock: the clock ``link`` stamps its states with.
        timeout_s: the longest wait after the stop command, s.
        fresh: only a SIP received after the stop counts (the daemon's stop paths). False: a
            robot whose newest SIP already shows it at rest (or that never sent one) is not
            sent anything (the client's ``close()``, after the daemon braked).
        on_interrupt: called on a ``KeyboardInterrupt`` while braking, which then goes on (a
            second SIGINT must still stop the robot; the timeout bounds it). None: re-raised.

    Returns:
        True when the robot is at rest (or there is nothing to brake: no link), False when
        the timeout passed first (the caller says so, then disables the motors anyway).
    """
    st = link.state
    if not link.is_connected or (not fresh and (st is None or at_rest(st))):
        return True
    t0 = clock.now()
    deadline = t0 + timeout_s
    stop_sent = False
    while True:
        try:
            if not stop_sent:
                link.stop()
                stop_sent = True
            st = link.state
            if st is not None and (st.t_s > t0 or not fresh) and at_rest(st):
                return True
            if clock.now() >= deadline:
                return False
            link.poll(min(0.1, max(0.0, deadline - clock.now())))
        except KeyboardInterrupt:
            if on_interrupt is None:
                raise
            on_interrupt()
