"""Every exit and fault path of ``powerbot run``: time to rest and the motors at the end,
measured from the simulator's ground truth (issue 10, closing table).

Not a ``bench_*`` module (``make bench`` does not run it): about 90 s of real time.
Run: ``.venv/bin/python -m benchmarks.stop_paths``.

Rest means true |v| < 5 mm/s and |w| < 0.02 rad/s from then on (until the run resumes, for
the paths that reconnect). Event time: the fault record for supervisor faults; the last tick
for a normal end and signals (the stop starts at the next tick); the fault's scheduled time for
simulator faults (SIP blackout, hangup, TCP reset); the last record that fitted for a full
disk; the SIGKILL for the watchdog row. Lockstep rows run in-process on the virtual clock;
"real time" rows run ``powerbot run`` against a ``powerbot sim`` child or peer process on a pty
or TCP, and map times with the session's ``truth_t0_s`` (or the simulator's ready line).
"""

from __future__ import annotations

import contextlib
import errno
import json
import os
import pathlib
import signal
import subprocess
import sys
import tempfile
import time
from typing import Any

PY = sys.executable
REST_V, REST_W = 0.005, 0.02
ENABLE_1, ENABLE_0 = "fafb06043b0100053b", "fafb06043b0000043b"


def _rest(snaps: list[dict[str, Any]], t0: float, until: float = float("inf")) -> float | None:
    t_rest = None
    for s in snaps:
        if s["t_s"] < t0 or s["t_s"] >= until:
            continue
        if abs(s["v_m_s"]) >= REST_V or abs(s["w_rad_s"]) >= REST_W:
            t_rest = None
        elif t_rest is None:
            t_rest = s["t_s"]
    return None if t_rest is None else t_rest - t0


def _speed(snaps: list[dict[str, Any]], t: float) -> float:
    return abs(min(snaps, key=lambda s: abs(s["t_s"] - t))["v_m_s"])


def _motors(s: dict[str, Any]) -> str:
    return f"{'on' if s['motors_enabled'] else 'off'}, session {s['session']}"


# ------------------------------------------------------------------ lockstep, in-process

class _Truth:
    def __init__(self) -> None:
        self.snaps: list[dict[str, Any]] = []

    def on_tick(self, _t: float, fw: Any) -> None:
        from powerbot.sim.truthlog import truth_snapshot

        self.snaps.append(truth_snapshot(fw))


class _FullDisk:
    def __init__(self, fh: Any, room: int) -> None:
        self.fh, self.room = fh, room

    def write(self, data: str) -> int:
        if len(data) > self.room:
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
        self.room -= len(data)
        return self.fh.write(data)

    def flush(self) -> None:
        self.fh.flush()

    def fileno(self) -> int:
        return self.fh.fileno()

    def close(self) -> None:
        self.fh.close()


def lockstep(tmp: pathlib.Path, *, faults: tuple[str, ...] = (), walls: tuple[str, ...] = (),
             trajectory: str = "seed000-circle-compact", duration: float | None = None,
             disk_room: int | None = None) -> tuple[Any, list[dict[str, Any]], list[Any]]:
    from powerbot.app.config import load_config
    from powerbot.app.daemon import Daemon
    from powerbot.app.fieldlog import FieldLog, read_log
    from powerbot.app.run import (
        build_reference,
        controller_factory,
        lockstep_connector,
        velocity_source_factory,
    )

    path = tmp / f"ls{len(list(tmp.iterdir()))}.jsonl"
    cfg = load_config(None, {"run.trajectory": trajectory, "run.duration_s": duration,
                             "sim.lockstep": True, "log.path": str(path)})
    truth = _Truth()
    clock, connect = lockstep_connector(cfg, list(faults), truth, walls=list(walls))
    flog = FieldLog(str(path), force=True)
    if disk_room is not None:
        flog._sink._fh = _FullDisk(flog._sink._fh, disk_room)  # type: ignore[assignment]
    out = Daemon(cfg, clock=clock, connect=connect, reference=build_reference(trajectory),
                 make_controller=controller_factory(cfg),
                 make_velocity_source=velocity_source_factory(cfg), fieldlog=flog).run()
    flog.close()
    connect.robot.run_for(3.0)  # type: ignore[attr-defined]
    return out, read_log(path).records, truth.snaps


def _reenable_t(records: list[dict[str, Any]], after: float) -> float:
    ts = [r["t"] for r in records if r.get("event") == "tx" and r.get("hex") == ENABLE_1
          and r["t"] > after]
    return ts[0] if ts else float("inf")


# ------------------------------------------------------------------ real time, subprocesses

def _cli(*args: str) -> list[str]:
    return [PY, "-m", "powerbot.app.cli", "--log-level", "error", *args]


def _truth_file(p: pathlib.Path) -> list[dict[str, Any]]:
    out = []
    for line in p.read_text().splitlines():
        with contextlib.suppress(ValueError):
            out.append(json.loads(line))
    return out


def realtime_child(tmp: pathlib.Path, name: str, *, signals: tuple[tuple[float, int], ...] = (),
                   duration: float = 30.0, faults: tuple[str, ...] = ()) -> tuple[int, Any, Any]:
    """``powerbot run`` with its child simulator; ``signals``: (seconds after start, signum)."""
    from powerbot.app.fieldlog import read_log

    log = tmp / f"{name}.jsonl"
    cmd = _cli("run", "--trajectory", "seed000-circle-compact", "--duration", str(duration),
               "--log", str(log), *[a for f in faults for a in ("--sim-fault", f)])
    proc = subprocess.Popen(cmd, stderr=subprocess.DEVNULL, stdout=subprocess.DEVNULL)
    t0 = time.monotonic()
    for at, sig in signals:
        time.sleep(max(0.0, t0 + at - time.monotonic()))
        proc.send_signal(sig)
    code = proc.wait(60)
    return code, read_log(log), _truth_file(log.with_name(f"{name}.truth.jsonl"))


def _child_event(c: Any) -> tuple[float, float]:
    """(event time in truth time = the tick after the last one, truth_t0_s)."""
    t0 = c.session["truth_t0_s"]
    last = c.of("tick")[-1]["t"]
    return last + 0.1 - t0, t0


def external_sim(tmp: pathlib.Path, sim_args: list[str], run_args: list[str], *,
                 kill_after: float | None = None, linger_s: float = 4.0
                 ) -> tuple[int, float | None, list[dict[str, Any]], Any]:
    """A peer ``powerbot sim`` (with a truth log) and ``powerbot run`` against it."""
    from powerbot.app.fieldlog import read_log

    truth = tmp / f"ext{len(list(tmp.iterdir()))}.truth.jsonl"
    sim = subprocess.Popen(_cli("sim", "--truth-log", str(truth), *sim_args),
                           stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
    try:
        assert sim.stdout is not None
        ready = json.loads(sim.stdout.readline())
        t_sim0 = time.monotonic()
        url = "tcp://" + ready["tcp"] if "tcp" in ready else ready.get("link") or ready["pty"]
        log = truth.with_name(truth.name.replace(".truth", ""))
        run = subprocess.Popen(_cli("run", url, "--trajectory", "seed000-circle-compact",
                                    "--log", str(log), *run_args),
                               stderr=subprocess.DEVNULL, stdout=subprocess.DEVNULL)
        t_kill = None
        if kill_after is not None:
            time.sleep(kill_after)
            t_kill = time.monotonic() - t_sim0
            run.send_signal(signal.SIGKILL)
        code = run.wait(60)
        time.sleep(linger_s)
    finally:
        sim.send_signal(signal.SIGTERM)
        sim.wait(10)
    return code, t_kill, _truth_file(truth), read_log(log)


# ------------------------------------------------------------------ the table

def main() -> None:
    import structlog

    structlog.configure(wrapper_class=structlog.make_filtering_bound_logger(40))
    rows: list[tuple[str, str, str, str, str]] = []

    def row(event: str, how: str, dt: float | None, v0: float, motors: str, code: int) -> None:
        rest = "never" if dt is None else f"{dt:.2f} s"
        rows.append((event, rest, f"{v0:.2f}", motors, f"{how}, exit {code}"))
        print(f"{event}: rest {rest} from {v0:.2f} m/s; motors {motors} ({how}, exit {code})",
              flush=True)

    tmp = pathlib.Path(tempfile.mkdtemp(prefix="stop-paths-"))
    # supervisor faults, lockstep
    for event, kw in (("wall contact", {"trajectory": "seed000-line", "walls": ("3,-5,3,5",)}),
                      ("wheel stall (left)", {"faults": ("stall-left@5",)}),
                      ("wheel stall (right)", {"faults": ("stall-right@5",)}),
                      ("e-stop (robot's button)", {"faults": ("estop@5",)}),
                      ("battery low (19.2 V)", {"faults": ("battery-low@5",)}),
                      ("divergence (R 31 m circle)", {"trajectory": "seed000-circle",
                                                      "duration": 40.0})):
        out, recs, snaps = lockstep(tmp, **kw)  # type: ignore[arg-type]
        t = next(r for r in recs if r.get("event") == "fault")["t"]
        how = "lockstep, from the fault record"
        if event.startswith("e-stop"):  # the robot brakes itself before the SIP says so
            t, how = 5.0, "lockstep, from the press"
        row(event, how, _rest(snaps, t), _speed(snaps, t), _motors(snaps[-1]), out.code)
    out, recs, snaps = lockstep(tmp, disk_room=200_000)
    t = max(r.get("t") or 0.0 for r in recs)
    row("log disk full (ENOSPC)", "lockstep", _rest(snaps, t), _speed(snaps, t),
        _motors(snaps[-1]), out.code)
    for event, fault in (("SIP blackout (3 s)", "sip-blackout:3@20"),
                         ("pty hangup while driving", "hangup@20")):
        out, recs, snaps = lockstep(tmp, faults=(fault,), duration=30.0)
        until = _reenable_t(recs, 20.0)
        at = min(snaps, key=lambda s: abs(s["t_s"] - min(until, 29.0)) if until < 1e9 else 0)
        row(event, "lockstep; rest before the reconnect's ENABLE 1", _rest(snaps, 20.0, until),
            _speed(snaps, 20.0), "while down: " + _motors(at) + "; at end: "
            + _motors(snaps[-1]), out.code)
    # real time, the child simulator on a pty
    code, c, snaps = realtime_child(tmp, "end", duration=5.0)
    t, _ = _child_event(c)
    row("normal end (--duration 5)", "real time, pty", _rest(snaps, t), _speed(snaps, t),
        _motors(snaps[-1]), code)
    for event, sigs in (("SIGINT", ((5.0, signal.SIGINT),)),
                        ("SIGTERM", ((5.0, signal.SIGTERM),)),
                        ("double SIGINT", ((5.0, signal.SIGINT), (5.15, signal.SIGINT)))):
        code, c, snaps = realtime_child(tmp, event.replace(" ", "-"), signals=sigs)
        t, _ = _child_event(c)
        row(event, "real time, pty", _rest(snaps, t), _speed(snaps, t), _motors(snaps[-1]), code)
    code, c, snaps = realtime_child(tmp, "stall-rt", faults=("stall-right@3",), duration=8.0)
    f = next(r for r in c.of("fault") if r["kind"] == "stall")
    t = f["t"] - c.session["truth_t0_s"]
    row("wheel stall (right)", "real time, pty", _rest(snaps, t), _speed(snaps, t),
        _motors(snaps[-1]), code)
    # real time, a peer simulator: SIGKILL (the watchdog stops it) and a TCP reset
    link = str(tmp / "robot")
    code, t_kill, snaps, _ = external_sim(tmp, ["--link", link], ["--duration", "30"],
                                          kill_after=6.0)
    assert t_kill is not None
    row("SIGKILL (firmware watchdog)", "real time, pty, peer sim", _rest(snaps, t_kill),
        _speed(snaps, t_kill), _motors(snaps[-1]), code)
    code, _, snaps, c = external_sim(tmp, ["--tcp", "127.0.0.1:0", "--fault", "hangup@5"],
                                     ["--duration", "9"], linger_s=0.5)
    resumed = next((s["t_s"] for s in snaps if s["t_s"] > 5.0 and abs(s["v_m_s"]) < REST_V),
                   None)
    row("TCP reset while driving", "real time, TCP, peer sim; first rest",
        None if resumed is None else resumed - 5.0, _speed(snaps, 5.0),
        "at end: " + _motors(snaps[-1]), code)
    print()
    print("| event | time to rest | from (m/s) | motors at end | how |")
    print("|---|---|---|---|---|")
    for r in rows:
        print("| " + " | ".join(r) + " |")


if __name__ == "__main__":
    main()
