"""Latency identification and prediction (control.latency), gains against the actuators
(control.gains): unit checks, then the daemon over the wire in lockstep (issue 15)."""

from __future__ import annotations

import math

import pytest

from benchmarks.robot_variants import run_cell
from powerbot.app.fieldlog import read_log, validate_log
from powerbot.control.gains import (
    GainsError,
    check_gains,
    load_gains_file,
    scale_gains,
)
from powerbot.control.kanayama import KanayamaGains
from powerbot.control.latency import DelayIdentifier, LatencyError, ProfileModel
from powerbot.control.linearizing import LinearizingGains
from powerbot.control.safety import Limits

ABSOLUTE = {"limits.v_max_m_s": 2.0, "limits.w_max_rad_s": 6.28, "limits.accel_m_s2": 2.0,
            "limits.decel_m_s2": 2.0, "limits.rot_accel_rad_s2": 5.23,
            "limits.rot_decel_rad_s2": 5.23}


# ----------------------------------------------------------------------------- identification

def _drive(delay_s: float, T: float = 0.1, n: int = 120) -> DelayIdentifier:
    """Commands that change every tick; the 'robot' moves at R(t - delay) exactly."""
    lim = Limits(v_max_m_s=1.0, w_max_rad_s=1.0, accel_m_s2=0.5, decel_m_s2=0.5,
                 rot_accel_rad_s2=1.0, rot_decel_rad_s2=1.0)
    model, truth = ProfileModel(lim), ProfileModel(lim)
    ident = DelayIdentifier(max_delay_s=0.5)
    x = y = th = 0.0
    for k in range(n):
        t = k * T
        # the robot's pose at t: integrate the delayed model over the last period
        truth.extend(t)
        if k:
            a0, b0 = truth.integral(t - T - delay_s)
            a1, b1 = truth.integral(t - delay_s)
            ds, dth = a1 - a0, b1 - b0
            x += ds * math.cos(th + dth / 2)
            y += ds * math.sin(th + dth / 2)
            th += dth
        model.extend(t)
        ident.observe(model, t, x, y, th)
        v, w = 0.3 + 0.2 * math.sin(0.7 * t), 0.4 * math.sin(1.3 * t)
        model.command(t, v, w)
        truth.command(t, v, w)
    return ident


@pytest.mark.parametrize("delay", [0.0, 0.1, 0.2, 0.3])
def test_delay_identified_from_poses(delay):
    ident = _drive(delay)
    assert ident.identified
    assert ident.delay_s == pytest.approx(delay, abs=0.012)


def test_identifier_at_rest_keeps_the_prior():
    lim = Limits()
    model = ProfileModel(lim)
    ident = DelayIdentifier(prior_s=0.07)
    for k in range(50):
        model.extend(0.1 * k)
        ident.observe(model, 0.1 * k, 1.0, 2.0, 0.5)
        model.command(0.1 * k, 0.0, 0.0)
    assert not ident.identified and ident.delay_s == 0.07


def test_identifier_rejects_bad_settings():
    with pytest.raises(LatencyError, match="max_delay_s"):
        DelayIdentifier(max_delay_s=0.0)


# ----------------------------------------------------------------------------- gains

def test_seed_kanayama_on_the_r31_circle_is_too_fast_for_the_rotational_acceleration():
    lim = Limits(v_max_m_s=2.0, w_max_rad_s=6.28, accel_m_s2=2.0, decel_m_s2=2.0,
                 rot_accel_top_rad_s2=5.23, rot_accel_rad_s2=5.23, rot_decel_rad_s2=5.23,
                 accel_top_m_s2=2.0)
    c = check_gains(KanayamaGains(), lim, period_s=0.1, v_ref_m_s=1.0)
    assert not c.ok
    assert c.bandwidth_rad_s == pytest.approx(math.sqrt(30.0), rel=1e-9)   # v_r sqrt(K_y)
    assert c.zeta == pytest.approx(6.0 / (2 * math.sqrt(30.0)))
    assert c.allowed_rad_s["rot_accel"] == pytest.approx(3.09, abs=0.01)
    assert c.scale == pytest.approx(3.09 / 5.477, abs=0.01)
    msg = c.message()
    assert "5.48 rad/s" in msg and "rot_accel allows 3.09 rad/s" in msg
    # ... but fine on the compact circle at 0.3 m/s with the firmware's default limits
    assert check_gains(KanayamaGains(), Limits(), period_s=0.1, v_ref_m_s=0.3).ok
    assert check_gains(LinearizingGains(), Limits(), period_s=0.1, v_ref_m_s=0.3).ok


def test_scaling_keeps_the_ratios():
    g = scale_gains(KanayamaGains(), 0.5)
    assert (g.k_x, g.k_y, g.k_theta) == pytest.approx((0.135, 7.5, 3.0))
    lim = Limits(rot_accel_top_rad_s2=5.23, rot_accel_rad_s2=5.23, rot_decel_rad_s2=5.23,
                 v_max_m_s=2.0)
    c0 = check_gains(KanayamaGains(), lim, period_s=0.1, v_ref_m_s=1.0)
    c1 = check_gains(scale_gains(KanayamaGains(), c0.scale), lim, period_s=0.1, v_ref_m_s=1.0)
    assert c1.ok and c1.zeta == pytest.approx(c0.zeta)
    lg = scale_gains(LinearizingGains(), 0.5)
    assert (lg.k_p, lg.k_v) == pytest.approx((0.75, 3.5))
    with pytest.raises(GainsError):
        scale_gains(KanayamaGains(), 1.5)


def test_gains_file(tmp_path):
    p = tmp_path / "g.yaml"
    p.write_text("kanayama: {kx: 0.2, ky: 10, kth: 3}\n")
    assert load_gains_file(p, "kanayama") == KanayamaGains(0.2, 10.0, 3.0)
    with pytest.raises(GainsError, match="linearizing"):
        load_gains_file(p, "linearizing")
    p.write_text("kanayama: {kx: 0.2, kz: 1}\n")
    with pytest.raises(GainsError, match="kz"):
        load_gains_file(p, "kanayama")


# ----------------------------------------------------------------------------- over the wire

def test_seed_gains_warn_and_diverge_auto_gains_stay_bounded_on_the_r31_circle(tmp_path):
    """The known failure (seed 001's gains, R 31 m at 1 m/s, absolute limits) and its fix."""
    log = tmp_path / "seed.jsonl"
    # the divergence guard (issue 10) would stop this run after 8 s: switched off here, so the
    # divergence itself is what is measured
    seed = run_cell("kanayama", "seed000-circle", (), duration_s=40.0,
                    overrides={**ABSOLUTE, "controller.gains": "seed",
                               "safety.divergence_s": 1000.0}, log_path=str(log))
    c = read_log(log)
    assert validate_log(c) == []
    warned = [r for r in c.of("warning") if r["kind"] == "gains_too_fast"]
    assert len(warned) == 1
    assert "5.48 rad/s" in warned[0]["message"] and warned[0]["check"]["scale"] < 0.6
    assert seed.rmse_m > 1.0        # diverges: metres off
    auto = run_cell("kanayama", "seed000-circle", (), duration_s=40.0,
                    overrides={**ABSOLUTE, "controller.gains": "auto"})
    assert auto.summary["gains"]["check"]["ok"] is False
    assert auto.summary["gains"]["used"]["k_y"] == pytest.approx(30.0 * 0.564 ** 2, rel=0.01)
    assert auto.rmse_m < 0.05 and auto.max_m < 0.15


def test_latency_identified_and_compensated_on_a_mobilesim_like_robot(tmp_path):
    log = tmp_path / "run.jsonl"
    on = run_cell("linearizing", "seed000-circle-compact", ("mobilesim",), duration_s=30.0,
                  log_path=str(log))
    lat = on.summary["latency"]
    assert lat["identified"] and 0.17 <= lat["identified_delay_s"] <= 0.23
    ticks = read_log(log).of("tick")
    assert ticks[-1]["delay_s"] == pytest.approx(lat["identified_delay_s"], abs=1e-3)
    assert ticks[-1]["horizon_s"] > 0.2
    assert on.rmse_m < 0.005
    off = run_cell("linearizing", "seed000-circle-compact", ("mobilesim",), duration_s=30.0,
                   overrides={"controller.latency.compensation": "off"})
    assert off.rmse_m > 0.010                      # what compensation removes
    assert off.summary["latency"]["identified_delay_s"] == pytest.approx(
        lat["identified_delay_s"], abs=0.02)       # identified even when not used


def test_no_significant_delay_predicts_only_the_lead_from_the_receipt(tmp_path):
    """Under SIP jitter with no delay to compensate (identified 0 s < min_delay_s), ``auto``
    predicts only the half-period lead from the SIP's receipt; the full prediction over the
    SIP's age on its grid fed the 0-20 ms jitter into Kanayama's command (7.6 mm RMS against
    5.2 mm without compensation, docs/robustness.md)."""
    log = tmp_path / "run.jsonl"
    jit = ("sip-jitter:0.02",)
    auto = run_cell("kanayama", "seed000-circle-compact", jit, duration_s=25.0,
                    log_path=str(log))
    off = run_cell("kanayama", "seed000-circle-compact", jit, duration_s=25.0,
                   overrides={"controller.latency.compensation": "off"})
    assert auto.summary["latency"]["identified_delay_s"] < 0.02
    ticks = read_log(log).of("tick")[20:]
    # the lead only: T/2 beyond the receipt (the SIP's grid age is logged, and larger)
    assert all(abs(r["horizon_s"] - 0.05 - r["state_age"]) < 2e-3 for r in ticks)
    assert sum(r["sip_age_s"] for r in ticks) > sum(r["state_age"] for r in ticks) + 0.003 * len(
        ticks)
    assert auto.rmse_m < off.rmse_m + 0.001
