"""control.supervisor in isolation: each bit trips, the battery warns once per crossing and
stops only after its debounce, the motors-off check waits for the motors to be seen on, and
divergence needs its bound held for the configured time on fresh states."""

from __future__ import annotations

from dataclasses import dataclass, replace

import pytest

from powerbot.app.config import ConfigError, SafetyConfig, config_from_mapping
from powerbot.control.supervisor import SafetySupervisor, battery_thresholds


@dataclass(frozen=True)
class S:
    t_s: float = 0.0
    v_m_s: float = 0.3
    w_rad_s: float = 0.0
    battery_v: float = 24.0
    stall_left: bool = False
    stall_right: bool = False
    bumpers_front: int = 0
    bumpers_rear: int = 0
    motors_enabled: bool = True
    estop: bool = False
    flags: int = 1


@pytest.mark.parametrize("change, kind, holdable", [
    ({"bumpers_front": 0x04}, "bumper", True), ({"bumpers_rear": 0x01}, "bumper", True),
    ({"stall_left": True}, "stall", True), ({"stall_right": True}, "stall", True),
    ({"estop": True, "motors_enabled": False}, "estop", False),
])
def test_each_bit_trips(change, kind, holdable):
    sup = SafetySupervisor(SafetyConfig())
    assert sup.check(S(), 0.0) is None
    trip = sup.check(replace(S(t_s=0.1), **change), 0.1)
    assert trip is not None and trip.kind == kind and trip.holdable is holdable
    for k, v in change.items():
        assert trip.bits[k] == v
    assert not sup.clear(replace(S(), **change)) and sup.clear(S())


def test_bits_can_be_ignored_by_config():
    sup = SafetySupervisor(SafetyConfig(bumpers=False, stalls=False))
    assert sup.check(S(bumpers_front=1, stall_left=True), 0.0) is None


def test_motors_off_trips_once_seen_on_or_after_the_grace():
    sup = SafetySupervisor(SafetyConfig())
    sup.reset(10.0)
    assert sup.check(S(motors_enabled=False), 10.1) is None      # the SIP before ENABLE 1
    assert sup.check(S(motors_enabled=False), 11.0).kind == "motors_off"
    sup.reset(0.0)
    assert sup.check(S(), 0.1) is None
    assert sup.check(S(motors_enabled=False), 0.2).kind == "motors_off"


def test_battery_warns_once_then_stops_after_the_debounce():
    warnings = []
    sup = SafetySupervisor(SafetyConfig(), low_battery_v=20.4,
                           on_warning=lambda k, m, f: warnings.append((k, f)))
    assert (sup.warn_v, sup.stop_v) == (20.4, pytest.approx(19.38))
    for i in range(20):
        assert sup.check(S(battery_v=20.0), i * 0.1) is None
    assert len(warnings) == 1 and warnings[0][0] == "battery_low"
    assert sup.check(S(battery_v=19.0), 5.0) is None
    assert sup.check(S(battery_v=19.0), 5.9) is None
    assert sup.check(S(battery_v=19.5), 6.0) is None             # back above: debounce restarts
    assert sup.check(S(battery_v=19.0), 6.1) is None
    assert sup.check(S(battery_v=19.0), 7.1).kind == "battery"
    assert sup.check(S(battery_v=0.0), 8.0) is None              # not reported: ignored


def test_battery_thresholds_and_their_cross_check():
    assert battery_thresholds(SafetyConfig(), None) == (None, None)
    assert battery_thresholds(SafetyConfig(battery_stop_v=11.0), None) == (None, 11.0)
    assert battery_thresholds(SafetyConfig(battery_warn_v=12.0), 20.4) == (12.0, 0.95 * 12.0)
    with pytest.raises(ConfigError, match=r"safety\.battery_stop_v"):
        config_from_mapping({"safety": {"battery_warn_v": 12.0, "battery_stop_v": 12.5}})
    with pytest.raises(ConfigError, match=r"safety\.policy"):
        config_from_mapping({"safety": {"policy": "ignore"}})


def test_divergence_needs_the_bound_held_on_fresh_states():
    sup = SafetySupervisor(SafetyConfig(divergence_m=0.5, divergence_s=3.0), stale_s=0.5)
    for i in range(30):
        t = i * 0.1
        assert sup.track(S(t_s=t), t, 0.6) is None
    assert sup.track(S(t_s=3.0), 3.0, 0.4) is None               # dipped below: restart
    for i in range(32):
        t = 3.1 + i * 0.1
        trip = sup.track(S(t_s=t), t, 0.6)
    assert trip is not None and trip.kind == "divergence" and trip.bits["e_track_m"] == 0.6
    sup.reset(0.0)
    for i in range(40):                                         # stale states: not tracking
        assert sup.track(S(t_s=0.0), i * 0.1, 2.0) is None
    assert SafetySupervisor(SafetyConfig(divergence_m=None)).track(S(), 100.0, 9.0) is None
