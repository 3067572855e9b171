"""The daemon's dealings with one connected robot: open it (handshake, ENABLE 1, a first SIP),
brake it to rest before the motors go off, close it (stop, ENABLE 0, CLOSE), and hold it after
a safety trip under ``safety.policy: hold`` (operator resume with SIGUSR1).

Imports: ``arcos``, ``control.supervisor``, stdlib, structlog.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Protocol

import structlog

from powerbot.app.errors import AppError
from powerbot.arcos.client import ArcosClient
from powerbot.arcos.clock import Clock
from powerbot.arcos.errors import LinkLost
from powerbot.arcos.rest import at_rest, brake_to_rest
from powerbot.control.supervisor import SafetySettings, Trip, state_bits

__all__ = ["SafetyStop", "Warn", "bring_to_rest", "close", "hold", "open_robot",
           "sleep_unless"]

log = structlog.get_logger("powerbot.app.daemon")


class Warn(Protocol):
    """Writes a ``warning`` record (``app.runlog.RunLog.warn``)."""

    def __call__(self, kind: str, message: str, **fields: object) -> None: ...


class SafetyStop(AppError):
    """A held run met a condition that always stops (e-stop, motors off)."""

    def __init__(self, trip: Trip) -> None:
        super().__init__(trip.message)
        self.trip = trip


def bring_to_rest(client: ArcosClient, clock: Clock, timeout_s: float, warn: Warn) -> None:
    """``arcos.rest.brake_to_rest`` within ``timeout_s`` (``run.stop_timeout_s``); a further
    interrupt does not cut it short (a second SIGINT must still stop the robot)."""
    def interrupted() -> None:
        warn("signal", "interrupted while braking: still braking (at most "
             f"run.stop_timeout_s = {timeout_s} s)")
    if not brake_to_rest(client, clock, timeout_s, on_interrupt=interrupted):
        st = client.state
        warn("stop_timeout", f"robot still moving {timeout_s} s after the stop command; "
             "disabling the motors anyway",
             v=st.v_m_s if st else None, w=st.w_rad_s if st else None)


def open_robot(connect: Callable[[], ArcosClient], clock: Clock, timeout_s: float,
               should_stop: Callable[[], bool], close: Callable[[ArcosClient], None]
               ) -> ArcosClient:
    """Connect (``connect()`` does the handshake), enable the motors and wait up to
    ``timeout_s`` for the first state (less when ``should_stop()``); on a failure the client
    goes to ``close`` and the error propagates (``LinkLost``: no SIP)."""
    client = connect()
    try:
        client.enable_motors(True)
        deadline = clock.now() + timeout_s
        while client.state is None:
            if should_stop():
                break
            if clock.now() >= deadline:
                raise LinkLost(f"no SIP within {timeout_s} s after motor enable",
                               expected="a SIP", found="nothing")
            client.poll(min(0.05, max(0.0, deadline - clock.now())))
    except BaseException:
        close(client)
        raise
    return client


def close(client: ArcosClient, clock: Clock, stop_timeout_s: float, warn: Warn, *,
          settle: bool) -> None:
    """Close a client (stop, ENABLE 0, CLOSE), never raising. With ``settle``, first brake
    to rest (:func:`bring_to_rest`): motors disabled while moving would let it coast; the
    client's ``close()`` then does not wait again (after a ``stop_timeout`` the motors go
    off at once, as the warning says, not after the client's own ``stop_timeout_s``)."""
    if settle:
        try:
            bring_to_rest(client, clock, stop_timeout_s, warn)
        except Exception as exc:  # noqa: BLE001 - the link may be gone; close anyway
            log.info("stop_wait_failed", error=repr(exc))
        client.stop_timeout_s = 0.0
    try:
        client.close()
    except Exception as exc:  # noqa: BLE001 - link may be gone already; closing is best effort
        log.info("close_failed", error=repr(exc))


def hold(client: ArcosClient, trip: Trip, *, safety: SafetySettings, clock: Clock,
         stop_timeout_s: float, motors_timeout_s: float, warn: Warn,
         should_stop: Callable[[], bool], resume_requested: Callable[[], bool]) -> bool:
    """Brake the robot to rest, then disable its motors (at rest only: a robot held against a
    wall may be pushed clear by hand, and a wheel controller wound up against a stall cannot
    lurch when the stall clears). Wait until the trip's condition is clear *and* the operator
    asks to resume, then ENABLE 1 again (waiting up to ``motors_timeout_s`` for a SIP showing
    the motors on); True to resume, False when a stop was requested.

    Raises:
        SafetyStop: the robot's e-stop was pressed while held (nothing re-enables).
        LinkLost, ...: the link's errors (the daemon reconnects and holds again).
    """
    warn("safety_hold", f"holding after {trip.kind}: robot braked, motors off at rest; "
         "resume with SIGUSR1 once the contact is clear", trip=trip.kind)
    bring_to_rest(client, clock, stop_timeout_s, warn)
    resume_requested()  # a resume sent before the hold began does not count
    motors_off = False
    while not should_stop():
        st = client.state
        if not motors_off:
            client.stop()
            if st is not None and at_rest(st):
                client.enable_motors(False)
                motors_off = True
        client.poll(0.1)
        st = client.state
        if st is None:
            continue
        if st.estop:  # the robot's e-stop while held: the run ends, nothing re-enables
            raise SafetyStop(Trip("estop", "the robot's e-stop was pressed while held: run "
                                  "stopped; the motors are not re-enabled", False,
                                  state_bits(st)))
        if not resume_requested():
            continue
        clear = not ((safety.bumpers and (st.bumpers_front or st.bumpers_rear))
                     or (safety.stalls and (st.stall_left or st.stall_right)))
        if clear and motors_off:
            client.enable_motors(True)
            _wait_motors_on(client, clock, motors_timeout_s)
            warn("safety_resume", f"operator resumed after {trip.kind}: motors enabled, "
                 "controller reset from fresh state", trip=trip.kind)
            return True
        warn("resume_refused", f"resume refused: {trip.kind} still present" if not clear
             else "resume refused: robot not at rest yet", trip=trip.kind, **state_bits(st))
    return False


def _wait_motors_on(client: ArcosClient, clock: Clock, timeout_s: float) -> None:
    """Poll until a SIP shows the motors enabled (at most ``timeout_s``)."""
    deadline = clock.now() + timeout_s
    while clock.now() < deadline:
        client.poll(0.05)
        st = client.state
        if st is not None and st.motors_enabled:
            return


def sleep_unless(clock: Clock, dt: float, should_stop: Callable[[], bool]) -> None:
    """Sleep ``dt`` on ``clock`` in steps of at most 50 ms; return early on ``should_stop()``."""
    end = clock.now() + dt
    while not should_stop():
        remaining = end - clock.now()
        if remaining <= 0:
            return
        clock.sleep(min(remaining, 0.05))
