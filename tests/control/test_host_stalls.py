"""A loaded host: the daemon stalls, reads SIPs late (up to a whole cycle, several in a bunch)
while the robot's SIP grid goes on. ``control.velocity.SipTimestamps`` must date each SIP on
its grid slot *at or before* its receipt; rounding to the nearest slot dated a SIP read more
than T/2 late at its receipt and, as the new minimum offset, every later SIP ~T too early,
so the pose-differentiating estimators (enn-sg, kalman) saw a near-zero interval, spiked, and
the tracking error grew 5-10x under load (lockstep, virtual clock: deterministic)."""

from __future__ import annotations

import random

import pytest

from powerbot.app.config import load_config
from powerbot.app.daemon import Daemon
from powerbot.app.fieldlog import FieldLog, read_log
from powerbot.app.run import (
    build_reference,
    controller_factory,
    lockstep_connector,
    velocity_source_factory,
)
from powerbot.control.velocity import SipTimestamps

T = 0.1


@pytest.mark.parametrize("late_s", [0.03, 0.06, 0.08, 0.095])
def test_a_sip_read_late_is_dated_on_its_own_slot(late_s):
    ts = SipTimestamps(T)
    base = 5.0 + 0.002                        # grid: 2 ms receive latency
    for k in range(20):
        assert ts.correct(base + k * T) == pytest.approx(base + k * T, abs=1e-9)
    # the host stalls: SIP 20 is read late_s late, then the grid resumes
    assert ts.correct(base + 20 * T + late_s) == pytest.approx(base + 20 * T, abs=1e-9)
    for k in range(21, 80):
        assert ts.correct(base + k * T + 0.001 * (k % 3)) == pytest.approx(base + k * T,
                                                                           abs=1e-9)


def test_a_stall_longer_than_two_cycles_keeps_the_grid():
    ts = SipTimestamps(T)
    base = 2.0 + 0.003
    for k in range(10):
        ts.correct(base + k * T)
    # 0.38 s without a read: SIPs 10..13 arrive in one bunch, only the newest is seen
    assert ts.correct(base + 13 * T + 0.08) == pytest.approx(base + 13 * T, abs=1e-9)
    assert ts.correct(base + 14 * T) == pytest.approx(base + 14 * T, abs=1e-9)


def test_a_late_first_sip_does_not_set_the_phase():
    ts = SipTimestamps(T)
    ts.correct(1.0 + 0.02)                    # the grid's first SIP was 20 ms late
    for k in range(1, 10):
        out = ts.correct(1.0 + k * T)
    assert out == pytest.approx(1.0 + 9 * T, abs=1e-9)


class _StallingTransport:
    """The lockstep link, but before a read the host may stall (virtual time passes: the
    robot runs on and its SIPs queue up)."""

    def __init__(self, inner, clock, rng, p, stall_s):
        self._inner, self._clock, self._rng, self._p, self._s = inner, clock, rng, p, stall_s

    def __getattr__(self, name):
        return getattr(self._inner, name)

    def read(self, timeout_s):
        if self._rng.random() < self._p:
            self._clock.sleep(self._rng.uniform(0.0, self._s))
        return self._inner.read(timeout_s)


class _StallingController:
    """The real controller, but the host may stall between its update and the send: that
    command reaches the robot late (a real, intermittent delay)."""

    def __init__(self, inner, clock, rng, p, stall_s):
        self._inner, self._clock, self._rng, self._p, self._s = inner, clock, rng, p, stall_s

    def __getattr__(self, name):
        return getattr(self._inner, name)

    def update(self, *args):
        out = self._inner.update(*args)
        if self._rng.random() < self._p:
            self._clock.sleep(self._rng.uniform(0.0, self._s))
        return out


def _run(tmp_path, p, stall_s, seed, duration_s=30.0, p_ctl=0.0, ctl_stall_s=0.0):
    cfg = load_config(None, {"run.trajectory": "seed000-circle-compact",
                             "run.duration_s": duration_s,
                             "log.path": str(tmp_path / "run.jsonl"), "sim.lockstep": True})
    clock, connect = lockstep_connector(cfg, [], None)
    rng = random.Random(seed)
    plain = connect.robot.transport
    connect.robot.transport = lambda: _StallingTransport(plain(), clock, rng, p, stall_s)
    make = controller_factory(cfg)
    log = FieldLog(cfg.log.path)
    try:
        outcome = Daemon(cfg, clock=clock, connect=connect,
                         reference=build_reference(cfg.run.trajectory),
                         make_controller=lambda c: _StallingController(
                             make(c), clock, rng, p_ctl, ctl_stall_s),
                         make_velocity_source=velocity_source_factory(cfg),
                         fieldlog=log).run()
    finally:
        log.close()
    return outcome, read_log(cfg.log.path)


def test_host_stalls_do_not_spoil_the_default_tracking(tmp_path):
    """Default daemon (linearizing, enn-sg, latency auto) under a stall schedule: the run's
    overruns are real, yet it tracks as the SIP's own speeds let it, and no delay is
    mis-identified (the robot has none)."""
    _, c = _run(tmp_path, 0.08, 0.3, 5)
    s = c.summary
    assert s["exit"] == "duration" and s["overruns"] >= 10
    ticks = c.of("tick")
    assert max(t["delay_s"] for t in ticks) < 0.02
    assert s["rmse_track"] < 0.012, s["rmse_track"]


def test_long_stalls_feed_the_estimator_every_sip(tmp_path):
    """Stalls up to 0.5 s: up to five SIPs wait in one read. The estimator is given all of
    them, one cycle apart on the grid (``ControlLoop`` passes the SIPs polled since the last
    tick; ``EstimatorVelocitySource.update(state, missed)``), not the newest alone."""
    _, c = _run(tmp_path, 0.1, 0.5, 9)
    s = c.summary
    assert s["exit"] == "duration" and s["overruns"] >= 20
    assert s["rmse_track"] < 0.035, s["rmse_track"]   # 47 mm given only the newest


class _Times:
    """An estimator that records the times it is fed."""

    def __init__(self):
        self.t = []

    def update(self, t_s, x_m, y_m, th_rad):
        self.t.append(t_s)
        return type("R", (), {"w_r": 0.0, "w_l": 0.0})()

    def reset(self):
        self.t.clear()


def test_a_bunch_read_at_once_is_dated_one_cycle_apart():
    from powerbot.arcos.units import RobotState
    from powerbot.control.velocity import EstimatorVelocitySource

    def st(t):
        return RobotState(t_s=t, x_m=0.3 * t, y_m=0.0, th_rad=0.0, v_m_s=0.3, w_rad_s=0.0,
                          left_m_s=0.3, right_m_s=0.3, battery_v=24.0, stall_left=False,
                          stall_right=False, bumpers_front=0, bumpers_rear=0,
                          motors_enabled=True, estop=False, flags=0)

    est = _Times()
    src = EstimatorVelocitySource(est, wheel_radius_m=0.1, half_track_m=0.3,
                                  timestamps=SipTimestamps(T))
    for k in range(10):
        src.update(st(1.002 + k * T))
    # a 0.3 s stall: SIPs 10, 11, 12 come in one read at 2.272
    bunch = [st(2.272), st(2.272), st(2.272)]
    src.update(bunch[-1], bunch[:-1])
    assert est.t[-3:] == pytest.approx([2.002, 2.102, 2.202], abs=1e-9)


def test_steady_motion_under_stalls_does_not_throw_the_delay_to_its_bound(tmp_path):
    """Stalls before reads and between compute and send: in steady motion every delay
    candidate fits nearly alike, and one stall's sample moved the least of them from 0 to
    0.47 s (max_delay_s 0.5) in one SIP, and the compensator predicted over it.
    ``DelayIdentifier`` leaves its delay only for a candidate clearly better
    (``switch_margin``)."""
    _, c = _run(tmp_path, 0.05, 0.2, 12, duration_s=60.0, p_ctl=0.2, ctl_stall_s=0.15)
    assert c.summary["exit"] == "duration"
    assert max(t["delay_s"] for t in c.of("tick")[100:]) < 0.1
