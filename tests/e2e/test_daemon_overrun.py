"""An overrunning tick in the daemon: counted in the summary, logged as a `warning` record,
and the run carries on on its grid (in-process, lockstep on the virtual clock)."""

from __future__ import annotations

from powerbot.app.config import load_config
from powerbot.app.daemon import Daemon
from powerbot.app.fieldlog import FieldLog, read_log, validate_log
from powerbot.app.run import (
    build_reference,
    controller_factory,
    lockstep_connector,
    velocity_source_factory,
)


class SlowAt:
    """The real controller, but the update at ``t_s`` takes ``work_s`` of loop-clock time."""

    def __init__(self, inner, clock, at_t_s, work_s):
        self._inner, self._clock, self._at, self._work = inner, clock, at_t_s, work_s
        self.slowed = 0

    def __getattr__(self, name):
        return getattr(self._inner, name)

    def update(self, t_s, dt_s, pose, wheel_rates, ref):
        if not self.slowed and t_s >= self._at:
            self.slowed += 1
            self._clock.sleep(self._work)   # virtual time passes: the simulated robot runs on
        return self._inner.update(t_s, dt_s, pose, wheel_rates, ref)


def _run(tmp_path, work_s):
    cfg = load_config(None, {"run.trajectory": "seed000-circle-compact", "run.duration_s": 15.0,
                             "log.path": str(tmp_path / "run.jsonl"), "sim.lockstep": True})
    clock, connect = lockstep_connector(cfg, [], None)
    make = controller_factory(cfg)
    slow = []

    def make_controller(client):
        slow.append(SlowAt(make(client), clock, 12.0, work_s))
        return slow[-1]

    log = FieldLog(cfg.log.path)
    try:
        outcome = Daemon(cfg, clock=clock, connect=connect,
                         reference=build_reference(cfg.run.trajectory),
                         make_controller=make_controller,
                         make_velocity_source=velocity_source_factory(cfg),
                         fieldlog=log).run()
    finally:
        log.close()
    assert slow[0].slowed == 1
    return outcome, read_log(cfg.log.path)


def test_an_overrun_is_counted_warned_and_the_run_goes_on(tmp_path):
    outcome, c = _run(tmp_path, work_s=0.25)     # 2.5 periods: the next two slots are missed
    assert validate_log(c) == []
    s = c.summary
    assert s["exit"] == "duration" and s["overruns"] == 1
    warned = [r for r in c.of("warning") if r.get("kind") == "overrun"]
    assert len(warned) == 1 and "skipped 2 tick(s)" in warned[0]["message"]
    ticks = [r["tick"] for r in c.of("tick")]
    k = warned[0]["tick"]
    assert k - 3 in ticks and k - 1 not in ticks and k - 2 not in ticks and k in ticks
    assert ticks[-1] >= 149                       # the rest of the 15 s run still ran
    assert s["rmse_track"] < 0.02                 # and tracked


def test_no_overrun_no_warning(tmp_path):
    _, c = _run(tmp_path, work_s=0.0)
    assert c.summary["overruns"] == 0
    assert not [r for r in c.of("warning") if r.get("kind") == "overrun"]
