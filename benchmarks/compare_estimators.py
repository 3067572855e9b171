"""Estimator comparison (issue 5): one command prints the markdown table of docs/estimators.md.

    .venv/bin/python -m benchmarks.compare_estimators            # print
    .venv/bin/python -m benchmarks.compare_estimators --write docs/estimators.md

Paper mode (``control.paper.run_paper``; default physical parameters, T_s = 10 ms, RK4, linearizing
controller with K_p 3, K_v 7): each velocity source drives the controller on seed 000's line (U 0.3
m/s) and circle (R 31 m, U 1 m/s), on a figure eight (lemniscate, half-width 2 m, period 40 s) and
on the compact circle (R 3.1 m, U 0.3 m/s), with Gaussian pose noise sigma = 0, 0.1 mm / 0.1 mrad
and 1 mm / 1 mrad on the measured axle pose. Reported, per run: RMS and max of the wheel-rate
estimate error against the simulator's truth (both wheels, t >= 5 s) and the tracking error |e| of
the look-ahead point (RMS and max over t >= 10 s, and the time after which |e| stays below 1 cm).
The "true" row is the controller fed the simulator's true wheel rates.

A second table repeats the line and circle with every parameter of the controller and the
observer off by +10 % (seed 000's robustness case), 0.1 mm noise.

A third table runs the full ARCOS path: ``ArcosClient`` against the lockstep simulated
PowerBot (``sim.lockstep``: firmware wheel control with its acceleration limits, encoder
quantisation, 100 ms SIPs, 15-bit odometry) driven by ``control.loop.ControlLoop`` at the
SIP cycle, the linearizing controller through its dynamic extension, with the SIP-measured
wheel speeds as a fourth source.
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from benchmarks._docs import write_between_markers
from powerbot.control.references import (
    FigureEightReference,
    seed000_circle,
    seed000_circle_compact,
    seed000_line,
)
from powerbot.experiments.paper import run_paper
from powerbot.model.robot import PhysicalParams
from powerbot.observer import LearningSchedule, make_estimator

PLANT = PhysicalParams()
DURATION_S = 40.0

NOISES: tuple[tuple[str, float, float], ...] = (
    ("0", 0.0, 0.0),
    ("0.1 mm", 1e-4, 1e-4),
    ("1 mm", 1e-3, 1e-3),
)


def _references() -> list[tuple[str, Any]]:
    return [
        ("line", seed000_line(0.3, DURATION_S)),
        ("circle", seed000_circle(duration_s=DURATION_S)),
        ("eight", FigureEightReference(half_width_m=2.0, period_s=40.0, duration_s=DURATION_S)),
        ("circle R 3.1 m", seed000_circle_compact(DURATION_S)),
    ]


def _sources(model: PhysicalParams) -> list[tuple[str, Callable[[], Any]]]:
    geo = {"wheel_radius_m": model.wheel_radius_m, "half_track_m": model.half_track_m}
    decay = LearningSchedule.timed(0.1, start_s=5.0, decay_s=2.0, rate_hz=100.0)
    return [
        ("true", lambda: "true"),
        ("enn", lambda: make_estimator("enn", **geo)),
        ("enn a0.8->0.1", lambda: make_estimator("enn", schedule=decay, **geo)),
        ("enn-sg", lambda: make_estimator("enn-sg", **geo)),
        ("enn-sg seed step", lambda: make_estimator("enn-sg", normalized=False, **geo)),
        ("kalman", lambda: make_estimator("kalman", **geo)),
        ("finite-difference", lambda: make_estimator("finite-difference", **geo)),
    ]


def _settle(t: np.ndarray, e_norm: np.ndarray, tol: float = 0.01) -> float:
    above = np.nonzero(e_norm >= tol)[0]
    if above.size == 0:
        return float(t[0])
    if above[-1] == len(t) - 1:
        return math.inf
    return float(t[above[-1] + 1])


def _metrics(run: Any, use_model_point: bool = False) -> dict[str, float]:
    t = run.t
    m_est = t >= 5.0
    d = run.wheel_rates_est[m_est] - run.wheel_rates[m_est]
    err = run.error_model if use_model_point else run.error
    e = np.hypot(err[:, 0], err[:, 1])
    m_trk = t >= 10.0
    return {
        "est_rms": float(np.sqrt(np.mean(d * d))),
        "est_max": float(np.max(np.abs(d))),
        "w_mean": float(np.mean(np.abs(run.wheel_rates[m_est]))),
        "trk_rms": float(np.sqrt(np.mean(e[m_trk] ** 2))),
        "trk_max": float(np.max(e[m_trk])),
        "settle": _settle(t, e),
    }


def _fmt_row(cells: Sequence[str]) -> str:
    return "| " + " | ".join(cells) + " |"


def _fmt_metrics(name: str, ref: str, noise: str, m: dict[str, float] | None) -> str:
    if m is None:
        return _fmt_row([ref, noise, name] + ["—"] * 6)
    settle = "never" if math.isinf(m["settle"]) else f"{m['settle']:.2f}"
    rel = 100.0 * m["est_rms"] / m["w_mean"] if m["w_mean"] > 0 else float("nan")
    return _fmt_row([
        ref, noise, name,
        f"{m['est_rms']:.4f} ({rel:.1f} %)", f"{m['est_max']:.4f}",
        f"{1000 * m['trk_rms']:.2f}", f"{1000 * m['trk_max']:.2f}", settle,
    ])


HEADER = _fmt_row([
    "reference", "pose noise", "velocity source", "estimate RMS rad/s (% of mean ω)",
    "estimate max rad/s", "tracking RMS mm", "tracking max mm", "‖e‖ < 1 cm after (s)",
])
RULE = _fmt_row(["---"] * 8)


def paper_table() -> list[str]:
    lines = [HEADER, RULE]
    for ref_name, ref in _references():
        for noise_name, s_m, s_rad in NOISES:
            for src_name, make in _sources(PLANT):
                run = run_paper(ref, plant_params=PLANT, velocity_source=make(),
                                pose_noise_m=s_m, pose_noise_rad=s_rad, seed=1)
                m = _metrics(run)
                if src_name == "true":
                    m["est_rms"] = m["est_max"] = 0.0
                lines.append(_fmt_metrics(src_name, ref_name, noise_name, m))
    return lines


def robustness_table() -> list[str]:
    model = PLANT.perturbed(1.1, "all")
    lines = [HEADER.replace("tracking", "tracking (P_model)"), RULE]
    for ref_name, ref in _references()[:2]:
        for src_name, make in _sources(model):
            run = run_paper(ref, plant_params=PLANT, model_params=model,
                            velocity_source=make(), pose_noise_m=1e-4, pose_noise_rad=1e-4,
                            seed=1)
            m = _metrics(run, use_model_point=True)
            if src_name == "true":
                m["est_rms"] = m["est_max"] = 0.0
            lines.append(_fmt_metrics(src_name, ref_name, "0.1 mm", m))
    return lines


def section_7_5_table() -> list[str]:
    """model.md §7.5: every parameter +-10 % in controller and observer, 1 mm / 1 mrad noise.

    The estimate error is against the wheel rates the true body motion has in the
    observer's model, (v +- b_model w) / r_model (a pose-only observer cannot know the true
    radius, model.md §7.3 item 14); the tracking error is that of the controller's own P
    (P_model); the last column is the true point's.
    """
    head = HEADER.replace("tracking", "tracking (P_model)").replace(
        "estimate RMS rad/s", "estimate RMS vs model-consistent rad/s")
    head = head[:-1] + "| tracking RMS mm (true P) |"
    lines = [head, RULE + " --- |"]
    for factor in (1.1, 0.9):
        model = PLANT.perturbed(factor, "all")
        for ref_name, ref in _references()[:2]:
            for src_name, make in _sources(model):
                run = run_paper(ref, plant_params=PLANT, model_params=model,
                                velocity_source=make(), pose_noise_m=1e-3, pose_noise_rad=1e-3,
                                seed=1)
                m = _metrics(run, use_model_point=True)
                t = run.t
                me = t >= 5.0
                mc = np.stack([(run.v + model.half_track_m * run.w) / model.wheel_radius_m,
                               (run.v - model.half_track_m * run.w) / model.wheel_radius_m], 1)
                d = run.wheel_rates_est[me] - mc[me]
                m["est_rms"] = float(np.sqrt(np.mean(d * d))) if src_name != "true" else 0.0
                m["est_max"] = float(np.max(np.abs(d))) if src_name != "true" else 0.0
                m["w_mean"] = float(np.mean(np.abs(mc[me])))
                e = np.hypot(run.error[:, 0], run.error[:, 1])[t >= 10.0]
                pct = f"{100 * (factor - 1):+.0f} %"
                row = _fmt_metrics(src_name, ref_name, f"1 mm, {pct}", m)
                lines.append(row + f" {1000 * float(np.sqrt(np.mean(e * e))):.2f} |")
    return lines


def _wire_references() -> list[tuple[str, Any]]:
    """Line and eight as in paper mode; the circle is seed 000's compact reading.

    Seed 000's R 31 m circle does not fit the wire path: ARCOS odometry is 15-bit (the start
    31 m from the centre is read as signed at the first SIP), and U = 1 m/s equals the
    PowerBot's speed limit, so the robot can never catch up with the reference (all sources
    alike: a constant 1.2 m lag). The decimetre reading (R 3.1 m, U 0.3 m/s, start
    (0.5, 3.06, 225 deg) of G; model.md §6) is used instead.
    """
    refs = _references()
    return [refs[0], refs[3], refs[2]]


def _wire_run(reference: Any, kind: str, est_kw: dict[str, Any],
              period_s: float) -> dict[str, float]:
    """One lockstep run: ArcosClient <-> LockstepRobot on a virtual clock, ControlLoop at
    ``period_s`` (the SIP cycle), linearizing controller through its dynamic extension."""
    from powerbot.arcos.client import ArcosClient
    from powerbot.control.linearizing import LinearizingController, LinearizingGains
    from powerbot.control.loop import ControlLoop
    from powerbot.control.velocity import make_velocity_source
    from powerbot.sim.lockstep import LockstepRobot, VirtualClock

    clock = VirtualClock(0.0)
    ip = reference.initial_pose
    if ip is not None:
        axle = ip.axle(PLANT.com_offset_m)
    else:  # at rest with P on the reference start, as in paper mode
        s0 = reference.sample(0.0)
        ell = PLANT.lookahead_m
        axle = (s0.x_m - ell * math.cos(s0.th_rad), s0.y_m - ell * math.sin(s0.th_rad), s0.th_rad)
    robot = LockstepRobot(clock, initial_pose=axle, seed=1)
    client = ArcosClient(robot.transport(), clock=clock)
    rows: list[tuple[float, float, float, float, float, float]] = []
    try:
        client.connect(timeout_s=10.0)
        client.enable_motors(True)
        while client.state is None:
            client.poll(0.05)
        limits = client.limits
        ctrl = LinearizingController(PLANT, LinearizingGains(3.0, 7.0), limits=limits)
        vs = make_velocity_source(kind, wheel_radius_m=PLANT.wheel_radius_m,
                                  half_track_m=PLANT.half_track_m, **est_kw)

        def on_record(rec: Any) -> None:
            tr = robot.truth()
            rows.append((rec.t, rec.wr_est, rec.wl_est, tr["w_r_rad_s"], tr["w_l_rad_s"],
                         rec.e_track))

        ControlLoop(clock, client, ctrl, reference, vs, period_s=period_s,
                    on_record=on_record).run(duration_s=DURATION_S)
    finally:
        client.close()
    a = np.array(rows)
    t = a[:, 0]
    m_est = t >= 5.0
    d = np.concatenate([a[m_est, 1] - a[m_est, 3], a[m_est, 2] - a[m_est, 4]])
    w_mean = float(np.mean(np.abs(a[m_est, 3:5])))
    e = a[:, 5]
    m_trk = t >= 10.0
    return {
        "est_rms": float(np.sqrt(np.mean(d * d))), "est_max": float(np.max(np.abs(d))),
        "w_mean": w_mean, "trk_rms": float(np.sqrt(np.mean(e[m_trk] ** 2))),
        "trk_max": float(np.max(e[m_trk])), "settle": _settle(t, e),
    }


def _wire_rows() -> tuple[list[str], str]:
    """Rows of the full ARCOS path, or an explanation of why there are none."""
    try:
        import powerbot.arcos.client
        import powerbot.control.loop
        import powerbot.sim.lockstep  # noqa: F401 - are they in this build?
    except ImportError as exc:
        return [], f"not available in this build ({exc})"
    period = 0.1
    decay = LearningSchedule.timed(0.1, start_s=5.0, decay_s=2.0, rate_hz=1.0 / period)
    sources: list[tuple[str, str, dict[str, Any]]] = [
        ("sip", "sip", {}),
        ("enn", "enn", {}),
        ("enn a0.8->0.1", "enn", {"schedule": decay}),
        ("enn-sg", "enn-sg", {}),
        ("enn-sg seed step", "enn-sg", {"normalized": False}),
        ("enn-sg seed 10 Hz", "enn-sg", {"low_rate": "seed", "normalized": False}),
        ("kalman", "kalman", {}),
        ("finite-difference", "finite-difference", {}),
    ]
    lines = [HEADER, RULE]
    for ref_name, ref in _wire_references():
        for name, kind, kw in sources:
            m = _wire_run(ref, kind, kw, period)
            lines.append(_fmt_metrics(name, ref_name, "quantised", m))
    note = ("Estimate error is against the simulator's true wheel rates at the tick; tracking "
            "error is the loop's own |P - P_ref| from the odometry pose (TickRecord.e_track).")
    return lines, note


def build(argv: Sequence[str] | None = None) -> str:
    t0 = time.perf_counter()
    out = ["## Paper mode (T_s = 10 ms, exact parameters)", "", *paper_table(), ""]
    out += ["## Paper mode, every parameter +10 % in controller and observer, 0.1 mm noise",
            "", *robustness_table(), ""]
    out += ["## model.md §7.5: every parameter ±10 %, 1 mm / 1 mrad pose noise (paper mode)",
            "", *section_7_5_table(), ""]
    rows, note = _wire_rows()
    out += ["## Full ARCOS path (lockstep PowerBot, 100 ms SIPs)", ""]
    if rows:
        out += rows
        if note:
            out += ["", note]
    else:
        out.append(f"Missing: {note}.")
    print(f"(computed in {time.perf_counter() - t0:.0f} s)", file=sys.stderr)
    return "\n".join(out)


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="compare_estimators", description=__doc__.split("\n")[0])
    parser.add_argument("--write", metavar="PATH", help="also write the tables into PATH "
                        "between the <!-- table --> markers (whole file if absent)")
    args = parser.parse_args(argv)
    from powerbot.app.logsetup import configure_logging

    configure_logging("warning")  # the script is an application: keep stdout for the table
    text = build()
    print(text)
    if args.write:
        write_between_markers(args.write, text, "<!-- table:begin -->", "<!-- table:end -->")
    return 0


if __name__ == "__main__":
    sys.exit(main())
