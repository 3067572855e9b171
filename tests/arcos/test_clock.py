"""``control.clock``: the monotonic clock never wakes early; the manual clock only jumps."""

from __future__ import annotations

import time

import pytest

from powerbot.arcos.clock import Clock, ManualClock, MonotonicClock


def test_monotonic_sleep_until_is_absolute_and_never_early():
    clock = MonotonicClock()
    t0 = clock.now()
    for k in range(1, 6):
        deadline = t0 + 0.004 * k
        clock.sleep_until(deadline)
        assert time.monotonic() >= deadline
    assert clock.now() >= t0 + 0.02
    before = clock.now()
    clock.sleep_until(before - 1.0)  # past deadline: returns at once
    clock.sleep(0.0)
    clock.sleep(-1.0)
    assert clock.now() - before < 0.05


def test_monotonic_sleep_until_survives_early_wakeups(monkeypatch):
    # time.sleep waking after only half the asked time (as after a signal)
    real_sleep = time.sleep
    calls = []

    def short_sleep(s):
        calls.append(s)
        real_sleep(s / 2)

    monkeypatch.setattr(time, "sleep", short_sleep)
    clock = MonotonicClock()
    deadline = clock.now() + 0.02
    clock.sleep_until(deadline)
    assert time.monotonic() >= deadline
    assert len(calls) >= 2


def test_manual_clock():
    c = ManualClock(5.0)
    assert c.now() == 5.0
    c.sleep_until(4.0)
    assert c.now() == 5.0
    c.sleep_until(6.5)
    assert c.now() == 6.5
    c.sleep(0.5)
    c.sleep(-3.0)
    c.advance(1.0)
    assert c.now() == 8.0
    with pytest.raises(ValueError, match="dt >= 0"):
        c.advance(-0.1)


def test_both_satisfy_the_protocol():
    # the shape (runtime_checkable only checks the method names) and the behaviour: now() is
    # the clock's own time and moves by what sleep()/sleep_until() ask for
    real = MonotonicClock()
    assert isinstance(real, Clock)
    t0 = real.now()
    assert isinstance(t0, float) and abs(t0 - time.monotonic()) < 0.5
    real.sleep(0.01)
    t1 = real.now()
    assert t1 - t0 >= 0.01
    real.sleep_until(t1 + 0.01)
    assert real.now() >= t1 + 0.01
    manual = ManualClock(2.0)
    assert isinstance(manual, Clock)
    assert manual.now() == 2.0
    manual.sleep(0.25)
    assert manual.now() == 2.25
    manual.sleep_until(3.0)
    assert manual.now() == 3.0
