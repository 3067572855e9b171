"""Clamp records carry the value before the clamp and the value after it (issue 9, section
6): a "command clamped" warning never shows requested == sent."""

from __future__ import annotations

import json
import pathlib

from powerbot.app.cli import main
from powerbot.control.safety import Limits, SafetyGate


def test_a_second_gate_with_the_same_limits_reports_no_rounding_clamp() -> None:
    lim = Limits(v_max_m_s=1.0, w_max_rad_s=1.0, accel_m_s2=0.3, decel_m_s2=0.6,
                 rot_accel_rad_s2=1.0, rot_decel_rad_s2=1.0)
    first, second = SafetyGate(lim), SafetyGate(lim)
    dt = 0.1
    for k in range(40):  # accelerate hard: the first gate rate-limits every step
        a = first.apply(2.0, 0.7 * (-1) ** (k // 7), dt)
        assert a.clamps
        b = second.apply(a.v, a.w, dt)
        assert b.clamps == () and (b.v, b.w) == (a.v, a.w)


def test_clamped_ticks_record_the_request_before_the_clamp(tmp_path: pathlib.Path) -> None:
    log = tmp_path / "c.jsonl"
    # seed000-circle runs at 1 m/s = the default speed limit: the controller asks for more
    assert main(["--log-level", "error", "run", "--lockstep", "--duration", "6",
                 "--trajectory", "seed000-circle", "--log", str(log)]) == 0
    records = [json.loads(ln) for ln in log.read_text().splitlines()]
    clamped = [r for r in records if r["event"] == "tick" and r["clamps"]]
    warnings = [r for r in records if r["event"] == "warning" and r["kind"] == "clamp"]
    assert clamped and warnings
    for r in clamped + warnings:
        assert (r["v_req"], r["w_req"]) != (r["v_cmd"], r["w_cmd"]), r
    assert any("v_max" in r["clamps"] and r["v_req"] > r["v_cmd"] == 1.0 for r in clamped)
