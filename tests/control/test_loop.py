"""Scheduling and exit paths of ``control.loop.ControlLoop`` on a manual clock.

The robot here is a small fake *client* (not a serial mock): it integrates the last command
as a unicycle and "receives" a SIP every ``sip_period`` s, advancing the manual clock inside
``poll(timeout)`` exactly as the lockstep transport advances virtual time.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass

import pytest
import structlog
from structlog.testing import capture_logs

from powerbot.arcos.clock import ManualClock
from powerbot.arcos.errors import LinkLost
from powerbot.arcos.limits import Limits
from powerbot.control.loop import ControlLoop, LoopError, extrapolate_pose, sip_cycle_from_config
from powerbot.control.records import TickRecord
from powerbot.control.velocity import SipVelocitySource

R = 0.135
B = 0.313


@dataclass(frozen=True)
class FakeState:
    t_s: float
    x_m: float
    y_m: float
    th_rad: float
    v_m_s: float
    w_rad_s: float
    left_m_s: float
    right_m_s: float


@dataclass(frozen=True)
class FakeConfig:
    sip_cycle_ms: int


class FakeClient:
    """SIPs at ``first_sip + k*sip_period``; unicycle kinematics of the last command."""

    def __init__(self, clock, *, sip_period=0.1, first_sip=0.05, config=None,
                 lose_link_at=None, blackout=(), stop_raises=None):
        self.clock = clock
        self.sip_period = sip_period
        self.next_sip = first_sip
        self.config = config
        # a fast robot, so the tests' own limits are what binds
        self.limits = Limits(v_top_m_s=10.0, v_max_m_s=10.0, w_top_rad_s=20.0,
                             w_max_rad_s=20.0, accel_top_m_s2=1000.0,
                             rot_accel_top_rad_s2=1000.0, accel_m_s2=1000.0,
                             decel_m_s2=1000.0, rot_accel_rad_s2=1000.0,
                             rot_decel_rad_s2=1000.0, wheel_max_m_s=10.0)
        self.limits_sent: list[tuple] = []
        self.lose_link_at = lose_link_at
        self.blackout = blackout  # (start, end): no SIPs in this interval
        self.stop_raises = stop_raises
        self.state = None
        self.log: list[tuple] = []  # ("vel", t, v, w) / ("stop", t)
        self.pose = (0.0, 0.0, 0.0)
        self.cmd = (0.0, 0.0)
        self._t_pose = clock.now()

    def _integrate(self, t):
        v, w = self.cmd
        self.pose = extrapolate_pose(*self.pose, v, w, t - self._t_pose)
        self._t_pose = t

    def poll(self, timeout_s=0.0):
        target = self.clock.now() + max(timeout_s, 0.0)
        if self.lose_link_at is not None and target >= self.lose_link_at:
            self.clock.sleep_until(self.lose_link_at)
            raise LinkLost("no SIP", expected="a SIP every 0.1 s", found="silence")
        out = []
        while self.next_sip <= target:
            t = self.next_sip
            self.next_sip += self.sip_period
            if self.blackout and self.blackout[0] <= t < self.blackout[1]:
                continue
            self.clock.sleep_until(t)
            self._integrate(t)
            v, w = self.cmd
            self.state = FakeState(t, *self.pose, v, w, v - B * w, v + B * w)
            out.append(self.state)
            return out  # like a real read: return as soon as something arrived
        self.clock.sleep_until(target)
        return out

    def set_velocity(self, v, w):
        self._integrate(self.clock.now())
        self.cmd = (v, w)
        self.log.append(("vel", self.clock.now(), v, w))

    def set_velocity_limits(self, v_max_m_s=None, w_max_rad_s=None):
        self.limits_sent.append(("v", v_max_m_s, w_max_rad_s))

    def set_accel_limits(self, accel_m_s2=None, decel_m_s2=None, rot_accel_rad_s2=None,
                         rot_decel_rad_s2=None):
        self.limits_sent.append(("a", accel_m_s2, decel_m_s2, rot_accel_rad_s2,
                                 rot_decel_rad_s2))

    def stop(self):
        self.log.append(("stop", self.clock.now()))
        if self.stop_raises is not None:
            raise self.stop_raises
        self._integrate(self.clock.now())
        self.cmd = (0.0, 0.0)


@dataclass(frozen=True)
class Ref:
    t: float
    x_m: float
    y_m: float
    th_rad: float


class LineRef:
    """Point moving along +x at 0.2 m/s."""

    def __init__(self, duration_s=None):
        self.duration_s = duration_s

    def sample(self, t):
        return Ref(t, 0.2 * t, 0.0, 0.0)


class FakeController:
    """Commands a constant (v, w); ``work`` maps tick index -> seconds of 'compute'."""

    def __init__(self, clock, v=0.2, w=0.0, work=None, fail_at=None, nan_at=None):
        self.clock, self.v, self.w = clock, v, w
        self.work = work or {}
        self.fail_at, self.nan_at = fail_at, nan_at
        self.n = 0
        self.resets = []
        self.calls = []

    def reset(self, t_s, pose, wheel_rates):
        self.resets.append((t_s, pose, wheel_rates))

    def update(self, t_s, dt_s, pose, wheel_rates, ref):
        i = self.n
        self.n += 1
        self.calls.append((t_s, dt_s, pose, wheel_rates, ref))
        self.clock.advance(self.work.get(i, 0.0))
        if self.fail_at == i:
            raise RuntimeError("controller blew up")
        if self.nan_at == i:
            return (math.nan, 0.0)
        return (self.v, self.w)

    def controlled_point(self, pose):
        return pose[0], pose[1]  # the axle


def make(clock=None, *, client_kw=None, ctrl_kw=None, ref=None, **loop_kw):
    clock = clock or ManualClock()
    client = FakeClient(clock, **(client_kw or {}))
    ctrl = FakeController(clock, **(ctrl_kw or {}))
    records: list[TickRecord] = []
    loop_kw.setdefault("limits", Limits(v_max_m_s=1.0, w_max_rad_s=1.0, accel_m_s2=10.0,
                                        decel_m_s2=10.0, rot_accel_rad_s2=10.0,
                                        rot_decel_rad_s2=10.0))
    loop = ControlLoop(clock, client, ctrl, ref or LineRef(), SipVelocitySource(
        wheel_radius_m=R, half_track_m=B), on_record=records.append, **loop_kw)
    return clock, client, ctrl, loop, records


def starts(records):
    return [r.t for r in records]


def test_ticks_on_absolute_grid_aligned_to_sip():
    _clock, _client, _ctrl, loop, recs = make(ctrl_kw={"work": {i: 0.003 * (i % 7)
                                                               for i in range(50)}})
    summary = loop.run(duration_s=2.0)
    assert summary.reason == "duration"
    assert summary.ticks == 20 and len(recs) == 20
    # t0 = first SIP (0.05) + phase 0.002; tick k starts exactly at t0 + k*T despite the work
    for k, r in enumerate(recs):
        assert r.tick == k
        assert r.t == pytest.approx(k * 0.1, abs=1e-12)
        assert r.late == pytest.approx(0.0, abs=1e-12)
        assert r.state_age == pytest.approx(0.002, abs=1e-12)
        assert r.fresh
    assert summary.overruns == 0 and summary.skipped == 0 and summary.stale_ticks == 0
    assert summary.jitter.max == pytest.approx(0.0, abs=1e-9)
    assert summary.compute.max == pytest.approx(0.018, abs=1e-12)
    assert summary.latency.max == pytest.approx(0.020, abs=1e-12)


def test_long_tick_is_an_overrun_and_the_next_tick_stays_on_the_grid():
    _clock, _client, _ctrl, loop, recs = make(ctrl_kw={"work": {3: 0.15}})
    summary = loop.run(duration_s=1.0)
    assert summary.overruns == 1
    assert summary.skipped == 1
    ticks = [r.tick for r in recs]
    assert ticks == [0, 1, 2, 3, 5, 6, 7, 8, 9]
    assert recs[4].t == pytest.approx(0.5, abs=1e-12)  # on the grid, not 0.35 + 0.1
    assert recs[4].late == pytest.approx(0.0, abs=1e-12)
    assert recs[4].dt == pytest.approx(0.2, abs=1e-12)


def test_missed_ticks_are_skipped_not_bunched():
    _clock, _client, _ctrl, loop, recs = make(ctrl_kw={"work": {2: 0.32}})
    summary = loop.run(duration_s=1.0)
    assert summary.overruns == 1 and summary.skipped == 3
    ticks = [r.tick for r in recs]
    assert ticks == [0, 1, 2, 6, 7, 8, 9]
    # no two ticks closer than one period
    gaps = [b - a for a, b in itertools.pairwise(starts(recs))]
    assert min(gaps) >= 0.1 - 1e-12


def test_command_sent_each_tick_then_stop_last():
    _clock, client, ctrl, loop, _recs = make()
    loop.run(duration_s=0.5)
    kinds = [e[0] for e in client.log]
    assert kinds == ["vel"] * 5 + ["stop"]
    assert ctrl.resets and len(ctrl.resets) == 1
    assert ctrl.calls[0][1] == pytest.approx(0.1)  # first dt = the period


@pytest.mark.parametrize("path", ["exception", "should_stop", "reference_end", "link_lost",
                                  "fault"])
def test_robot_stopped_first_on_every_exit_path(path):
    stop_after = {"n": 0}

    def should_stop():
        return stop_after["n"] >= 4

    kw: dict = {}
    ctrl_kw: dict = {}
    client_kw: dict = {}
    ref = LineRef()
    if path == "exception":
        ctrl_kw["fail_at"] = 3
    elif path == "reference_end":
        ref = LineRef(duration_s=0.45)
    elif path == "link_lost":
        client_kw["lose_link_at"] = 0.43
    elif path == "fault":
        ctrl_kw["nan_at"] = 2
    _clock, client, _ctrl, loop, recs = make(ctrl_kw=ctrl_kw, client_kw=client_kw, ref=ref, **kw)

    def count(rec):
        stop_after["n"] += 1

    loop.on_record = lambda r: (recs.append(r), count(r))
    with capture_logs() as logs:
        if path == "exception":
            with pytest.raises(RuntimeError, match="blew up"):
                loop.run(duration_s=5.0)
        elif path == "link_lost":
            with pytest.raises(LinkLost):
                loop.run(duration_s=5.0)
        elif path == "should_stop":
            loop.run(duration_s=5.0, should_stop=should_stop)
        else:
            loop.run(duration_s=5.0)
    summary = loop.summary
    assert summary is not None
    assert client.log[-1][0] == "stop"
    assert sum(1 for e in client.log if e[0] == "stop") == 1
    expected_reason = {"exception": "exception", "should_stop": "should_stop",
                       "reference_end": "reference_end", "link_lost": "link_lost",
                       "fault": "fault"}[path]
    assert summary.reason == expected_reason
    if path == "reference_end":
        assert summary.ticks == 5  # t = 0 .. 0.4 inside a 0.45 s reference
    if path == "should_stop":
        assert summary.ticks == 4
    if path == "exception":
        assert summary.ticks == 3 and "blew up" in summary.error
    if path == "fault":
        # the NaN request went out as a stop, logged as a fault, and the loop ended
        assert client.log[-2] == ("vel", pytest.approx(0.252), 0.0, 0.0)
        assert summary.clamps["nonfinite"] == 1
        assert any(e["event"] == "fault" and e["log_level"] == "error" for e in logs)
    assert any(e["event"] == "loop_end" for e in logs)


def test_stop_failure_does_not_mask_link_lost():
    _clock, client, _ctrl, loop, _recs = make(client_kw={"lose_link_at": 0.3,
                                                      "stop_raises": LinkLost("gone")})
    with capture_logs() as logs, pytest.raises(LinkLost, match="no SIP"):
        loop.run(duration_s=5.0)
    assert client.log[-1][0] == "stop"
    assert any(e["event"] == "stop_failed" for e in logs)
    assert loop.summary.reason == "link_lost"


def test_keyboard_interrupt_still_stops_robot():
    clock = ManualClock()
    client = FakeClient(clock)

    class Interrupting(FakeController):
        def update(self, *a):
            raise KeyboardInterrupt

    loop = ControlLoop(clock, client, Interrupting(clock), LineRef(),
                       SipVelocitySource(wheel_radius_m=R, half_track_m=B))
    with pytest.raises(KeyboardInterrupt):
        loop.run(duration_s=1.0)
    assert client.log[-1][0] == "stop"


def test_no_state_is_an_error_and_still_stops():
    clock = ManualClock()
    client = FakeClient(clock, first_sip=100.0)
    loop = ControlLoop(clock, client, FakeController(clock), LineRef(),
                       SipVelocitySource(wheel_radius_m=R, half_track_m=B))
    with pytest.raises(LoopError, match="no SIP"):
        loop.run(duration_s=1.0)
    assert client.log == [("stop", pytest.approx(2.0))]


def test_default_period_is_the_sip_cycle_from_config():
    clock = ManualClock()
    client = FakeClient(clock, sip_period=0.05, config=FakeConfig(sip_cycle_ms=50))
    loop = ControlLoop(clock, client, FakeController(clock), LineRef(),
                       SipVelocitySource(wheel_radius_m=R, half_track_m=B))
    assert loop.period_s == pytest.approx(0.05)
    assert sip_cycle_from_config(None) is None
    client2 = FakeClient(clock)
    assert ControlLoop(clock, client2, FakeController(clock), LineRef(),
                       SipVelocitySource(wheel_radius_m=R, half_track_m=B)).period_s == 0.1
    with pytest.raises(LoopError, match="period_s"):
        ControlLoop(clock, client2, FakeController(clock), LineRef(),
                    SipVelocitySource(wheel_radius_m=R, half_track_m=B), period_s=0.0)


def test_faster_than_sip_rate_reuses_state_and_counts_stale():
    _clock, _client, _ctrl, loop, recs = make(period_s=0.02)
    summary = loop.run(duration_s=1.0)
    assert summary.ticks == 50
    fresh = [r.fresh for r in recs]
    assert fresh[:10] == [True, False, False, False, False] * 2
    assert summary.stale_ticks == 40
    ages = [r.state_age for r in recs[:5]]
    assert ages == pytest.approx([0.002, 0.022, 0.042, 0.062, 0.082], abs=1e-12)


def test_waits_for_a_due_sip_after_the_deadline():
    # grid not aligned to the SIPs: t0 = 0 (a state is already there), SIPs arrive 5 ms after
    # each deadline; each tick finds its SIP due, waits for it and uses it fresh.
    clock = ManualClock()
    client = FakeClient(clock, first_sip=0.105)
    client.state = FakeState(0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
    recs: list[TickRecord] = []
    loop = ControlLoop(clock, client, FakeController(clock), LineRef(),
                       SipVelocitySource(wheel_radius_m=R, half_track_m=B),
                       on_record=recs.append, align_to_sip=False)
    summary = loop.run(duration_s=0.6)
    assert summary.ticks == 6 and summary.stale_ticks == 0
    later = recs[1:]
    assert all(r.fresh for r in later)
    assert [r.late for r in later] == pytest.approx([0.005] * 5, abs=1e-9)
    assert [r.state_age for r in later] == pytest.approx([0.0] * 5, abs=1e-9)
    assert [r.tick for r in recs] == list(range(6))
    # without the wait the same ticks run on time with the previous (stale) SIP
    clock = ManualClock()
    client = FakeClient(clock, first_sip=0.105)
    client.state = FakeState(0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
    recs = []
    loop = ControlLoop(clock, client, FakeController(clock), LineRef(),
                       SipVelocitySource(wheel_radius_m=R, half_track_m=B),
                       on_record=recs.append, align_to_sip=False, sip_wait_s=0.0)
    summary = loop.run(duration_s=0.6)
    assert summary.stale_ticks == 1  # tick 1 (its SIP comes 5 ms late); later ones see it
    assert [r.late for r in recs] == pytest.approx([0.0] * 6, abs=1e-12)
    assert [r.state_age for r in recs[2:]] == pytest.approx([0.095] * 4, abs=1e-9)


def test_sip_blackout_runs_stale_ticks_after_the_wait():
    _clock, _client, _ctrl, loop, recs = make(client_kw={"blackout": (0.3, 0.6)})
    summary = loop.run(duration_s=1.0)
    # SIPs at 0.35, 0.45, 0.55 missing: ticks 3, 4, 5 wait T/4 and then run stale
    stale = [r.tick for r in recs if not r.fresh]
    assert stale == [3, 4, 5]
    assert summary.stale_ticks == 3
    for r in recs:
        if not r.fresh:
            assert r.late == pytest.approx(0.025, abs=1e-12)
    assert summary.overruns == 0
    assert [r.tick for r in recs] == list(range(10))


def test_extrapolation_of_a_stale_state():
    _clock, client, _ctrl, loop, recs = make(ctrl_kw={"v": 0.4, "w": 0.5}, period_s=0.05,
                                             extrapolate_after_s=0.01, rate_limit=False)
    truth = {}
    # the fake robot's true pose at each tick (its last integration was the command write)
    loop.on_record = lambda r: (recs.append(r), truth.__setitem__(r.tick, client.pose))
    loop.run(duration_s=0.5)
    stale = [r for r in recs if not r.fresh]
    assert stale and all(r.extrapolated for r in stale)
    assert not any(r.extrapolated for r in recs if r.fresh)
    # constant command between SIPs: the extrapolated pose is the true pose (same arc model)
    for r in stale[1:]:
        assert (r.x, r.y, r.th) == pytest.approx(truth[r.tick], abs=1e-12)
        assert r.state_age == pytest.approx(0.052, abs=1e-12)
    assert loop.summary.extrapolated_ticks == len(stale)
    # and it is the exact unicycle arc: a quarter turn
    x, y, th = extrapolate_pose(0.0, 0.0, 0.0, 1.0, math.pi / 2, 1.0)
    assert (x, y, th) == pytest.approx((2 / math.pi, 2 / math.pi, math.pi / 2))
    assert extrapolate_pose(1.0, 2.0, 0.0, 1.0, 0.0, 2.0) == pytest.approx((3.0, 2.0, 0.0))


def test_records_carry_the_field_log_fields_and_tracking_summary():
    class PointController(FakeController):
        def controlled_point(self, pose):
            x, y, th = pose
            return x + 0.43 * math.cos(th), y + 0.43 * math.sin(th)

    clock = ManualClock()
    client = FakeClient(clock)
    recs: list[TickRecord] = []
    loop = ControlLoop(clock, client, PointController(clock, v=0.2), LineRef(),
                       SipVelocitySource(wheel_radius_m=R, half_track_m=B),
                       on_record=recs.append, convergence_s=0.5)
    summary = loop.run(duration_s=1.0)
    d = recs[-1].to_dict()
    for key in ("t", "x", "y", "th", "px", "py", "px_ref", "py_ref", "th_ref", "e_track",
                "v_cmd", "w_cmd", "wr_meas", "wl_meas", "wr_est", "wl_est", "dt", "late",
                "state_age", "compute_s", "clamps"):
        assert key in d
    r = recs[-1]
    assert r.px == pytest.approx(r.x + 0.43)
    assert r.e_track == pytest.approx(math.hypot(r.px - r.px_ref, r.py - r.py_ref))
    assert r.wr_meas == pytest.approx(r.wr_est)  # sip velocity source
    tail = [x.e_track for x in recs if x.t >= 0.5 - 1e-9]
    assert summary.rmse_track == pytest.approx(math.sqrt(sum(e * e for e in tail) / len(tail)))
    assert summary.max_track == pytest.approx(max(tail))
    sd = summary.to_dict()
    assert sd["ticks"] == 10 and sd["jitter"]["n"] == 9 and "clamps_total" in sd


def test_loop_clamps_are_counted_and_given_limits_capped_to_robot():
    clock = ManualClock()
    client = FakeClient(clock)
    # a robot whose absolute maxima are 0.5 m/s and 1 rad/s
    client.limits = Limits(v_top_m_s=0.5, v_max_m_s=0.5, w_top_rad_s=1.0, w_max_rad_s=1.0,
                           accel_top_m_s2=100.0, wheel_max_m_s=0.5)
    recs: list[TickRecord] = []
    with capture_logs() as logs:
        loop = ControlLoop(clock, client, FakeController(clock, v=2.0), LineRef(),
                           SipVelocitySource(wheel_radius_m=R, half_track_m=B),
                           limits=Limits(v_max_m_s=3.0, accel_m_s2=100.0, decel_m_s2=100.0),
                           on_record=recs.append)
        summary = loop.run(duration_s=0.5)
    assert loop.limits.v_max_m_s == 0.5
    assert any(e["event"] == "limits_capped" and "v_max_m_s" in e["fields"] for e in logs)
    assert all(r.v_cmd <= 0.5 for r in recs)
    assert summary.clamps["v_max"] == 5 and summary.clamps_total >= 5
    assert all("v_max" in r.clamps for r in recs)
    assert sum(1 for e in logs if e["event"] == "clamp") == 5


def test_structlog_is_not_configured_by_the_loop():
    before = structlog.get_config()
    make()[3].run(duration_s=0.2)
    assert structlog.get_config() == before


def test_explicit_limits_are_sent_to_the_robot_before_the_first_command():
    clock = ManualClock()
    client = FakeClient(clock)
    sent = []
    client.set_velocity_limits = lambda v, w: sent.append(("v", v, w))
    client.set_accel_limits = lambda a, d, ra, rd: sent.append(("a", a, d, ra, rd))
    # the robot's absolute acceleration is 0.3 m/s^2, so the decel of 0.5 is capped
    client.limits = Limits(accel_top_m_s2=0.3, rot_accel_top_rad_s2=10.0)
    lim = Limits(v_max_m_s=0.7, w_max_rad_s=0.9, accel_m_s2=0.25, decel_m_s2=0.5,
                 rot_accel_rad_s2=0.6, rot_decel_rad_s2=0.8)
    loop = ControlLoop(clock, client, FakeController(clock), LineRef(),
                       SipVelocitySource(wheel_radius_m=R, half_track_m=B), limits=lim)
    loop.run(duration_s=0.2)
    assert sent == [("v", 0.7, 0.9), ("a", 0.25, 0.3, 0.6, 0.8)]
    # default limits (None) are the robot's current ones: nothing to send
    client2 = FakeClient(clock)
    client2.set_velocity_limits = lambda v, w: sent.append("again")
    ControlLoop(clock, client2, FakeController(clock), LineRef(),
                SipVelocitySource(wheel_radius_m=R, half_track_m=B)).run(duration_s=0.2)
    assert "again" not in sent


def test_stale_pose_policy_holds_zero_then_resets_the_controller():
    """``stale_stop_s``: while the SIP a tick uses is older, the loop commands (0, 0) without
    asking the controller; the first fresh SIP resets the controller, then it steers again."""
    changes = []
    clock, _client, ctrl, loop, recs = make(
        client_kw={"blackout": (0.3, 0.9)}, stale_stop_s=0.15, sip_wait_s=0.0,
        on_stale=lambda holding, age: changes.append((holding, round(age, 3))))
    loop.run(duration_s=1.4)
    held = [r.tick for r in recs if r.v_cmd == 0.0 and r.v_req == 0.0]
    assert held and all(r.state_age > 0.15 for r in recs if r.tick in held)
    assert all(r.state_age <= 0.15 for r in recs if r.tick not in held)
    assert [h for h, _ in changes] == [True, False] and loop.stale_holds == 1
    assert not loop.stale_holding
    assert len(ctrl.resets) == 2                  # the first tick, and after the hold
    assert ctrl.n == len(recs) - len(held)        # never asked while holding
    assert recs[-1].v_cmd > 0.0
    assert all(r.clock_s == pytest.approx(loop_t0(recs) + r.t) for r in recs)


def loop_t0(recs):
    return recs[0].clock_s - recs[0].t
