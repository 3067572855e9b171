"""Shared test helpers, one copy of each: a pty pair, the ``powerbot`` command in a
subprocess, and a lockstep session (virtual clock, simulated PowerBot, connected client).

Test modules import them relatively (``from ..support import powerbot``); the ``pty_pair``
fixture in ``tests/conftest.py`` wraps :func:`open_pty`.
"""

from __future__ import annotations

import contextlib
import os
import subprocess
import sys
from dataclasses import dataclass
from typing import Any

from powerbot.arcos.client import ArcosClient
from powerbot.sim.lockstep import LockstepRobot, VirtualClock

PY = sys.executable
#: the ``powerbot`` command as the installed entry point runs it
POWERBOT = (PY, "-m", "powerbot.app.cli")


def open_pty() -> tuple[int, int, str]:
    """A pty pair: (master fd, slave fd, slave path). The slave path is the serial 'device' a
    client opens; the test owns both fds (close them with :func:`close_fds`)."""
    master, slave = os.openpty()
    return master, slave, os.ttyname(slave)


def close_fds(*fds: int | None) -> None:
    """Close each fd that is not ``None``, ignoring ones already closed."""
    for fd in fds:
        if fd is None:
            continue
        with contextlib.suppress(OSError):
            os.close(fd)


def powerbot(*args: object, cwd: str | os.PathLike[str] | None = None, timeout: float = 60,
             log_level: str | None = "error", **kw: Any) -> subprocess.CompletedProcess[str]:
    """Run ``powerbot [--log-level LEVEL] ARGS...`` to completion, capturing text output."""
    pre = ["--log-level", log_level] if log_level else []
    return subprocess.run([*POWERBOT, *pre, *map(str, args)], cwd=cwd, capture_output=True,
                          text=True, timeout=timeout, check=False, **kw)


@dataclass
class LockstepSession:
    clock: VirtualClock
    robot: LockstepRobot
    client: ArcosClient


def lockstep_session(*, start_s: float = 0.0, connect_timeout_s: float = 5.0,
                     enable: bool = False, settle_s: float = 0.0,
                     client_kw: dict[str, Any] | None = None,
                     **robot_kw: Any) -> LockstepSession:
    """A simulated PowerBot on a virtual clock starting at ``start_s`` and an ``ArcosClient``
    connected to it (``robot_kw`` go to ``LockstepRobot``, ``client_kw`` to the client);
    with ``enable``, motors enabled; then ``settle_s`` of polling (for a first state)."""
    clock = VirtualClock(start=start_s)
    robot = LockstepRobot(clock, **robot_kw)
    client = ArcosClient(robot.transport(), clock=clock, **(client_kw or {}))
    client.connect(timeout_s=connect_timeout_s)
    if enable:
        client.enable_motors(True)
    if settle_s > 0:
        client.poll(settle_s)
    return LockstepSession(clock, robot, client)
