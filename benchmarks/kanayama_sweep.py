"""Seed 001's Kanayama gain sweep, reproduced in simulation (model.md §4.5, §7.5).

    .venv/bin/python -m benchmarks.kanayama_sweep                            # print
    .venv/bin/python -m benchmarks.kanayama_sweep --write docs/kanayama-sweep.md
    .venv/bin/python -m benchmarks.kanayama_sweep --quick                    # main sweep only

Runs the seed's 273 runs (``control.tuning.run_seed001_sweep``, default ``TrialSetup``):
80 (K_theta, K_y) settings x 3 seeded runs at K_x 0.30, then 11 K_x values x 3 runs at the
chosen (K_theta, K_y). Prints ``name: value unit`` lines (where the minima fall, against the
seed's 0.06 / 0.003 / 0.27 and model.md §7.5's ranges), then the markdown tables: the
wheel-rotation and e_w RMSE surfaces, the K_x line, the linearised stability map, the
spread of the argmin over other seed triplets and its sensitivity to the modelling choices.
``--write`` puts the tables between the ``<!-- results:begin/end -->`` markers of the file.

``--wire`` adds a coarse version over the full ARCOS path: ``ArcosClient`` against the
lockstep simulated PowerBot (``sim.lockstep``: firmware wheel loops with acceleration limits,
encoder quantisation, 100 ms SIPs), ``control.loop.ControlLoop`` with
``KanayamaController`` at the SIP cycle and the SIP's wheel speeds. Same line (5 m at
0.31416 m/s, from rest, seeded placement error); the wheel-rotation error is the SIP's
measured wheel rate minus v_r / r. A different robot, so a different optimum.
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from collections.abc import Sequence

from benchmarks._docs import write_between_markers
from powerbot.experiments.tuning import (
    GridPoint,
    Seed001Sweep,
    TrialSetup,
    calibrate_actuator_lag,
    lateral_spectral_radius,
    run_seed001_sweep,
)

SEED_CHOICE = (0.06, 0.003, 0.27)
TARGET_THETA = (0.04, 0.08)
TARGET_KY = (0.002, 0.004)
TARGET_KX = (0.25, 0.30)


def _inside(v: float, lo_hi: tuple[float, float]) -> bool:
    return lo_hi[0] - 1e-9 <= v <= lo_hi[1] + 1e-9


def _verdict(th: float, ky: float, kx: float) -> str:
    parts = [f"K_θ {th:g} {'in' if _inside(th, TARGET_THETA) else 'OUTSIDE'} [0.04, 0.08]",
             f"K_y {ky:g} {'in' if _inside(ky, TARGET_KY) else 'OUTSIDE'} [0.002, 0.004]",
             f"K_x {kx:g} {'in' if _inside(kx, TARGET_KX) else 'OUTSIDE'} [0.25, 0.30]"]
    ok = _inside(th, TARGET_THETA) and _inside(ky, TARGET_KY) and _inside(kx, TARGET_KX)
    return ("met" if ok else "not met") + ": " + ", ".join(parts)


def _summary_rows(label: str, r: Seed001Sweep) -> str:
    m, c, k = r.surface_min.point, r.chosen.point, r.kx_chosen.point
    inside = (_inside(m.k_theta_per_cm, TARGET_THETA) and _inside(m.k_y_per_cm2, TARGET_KY)
              and _inside(k.k_x, TARGET_KX))
    return (f"| {label} | ({m.k_theta_per_cm:g}, {m.k_y_per_cm2:g}) | "
            f"({c.k_theta_per_cm:g}, {c.k_y_per_cm2:g}) | {k.k_x:g} | "
            f"{r.surface_min.wheel:.3f} | "
            f"{'yes' if inside else 'no'} |")


SUMMARY_HEAD = ("| variant | wheel-RMSE argmin (K_θ, K_y) | seed procedure: chosen (K_θ, K_y) "
                "| K_x argmin | min wheel RMSE (pulses/s) | §7.5 ranges |\n"
                "|---|---|---|---|---|---|")


def _stability_map(setup: TrialSetup) -> str:
    thetas = [round(0.01 * i, 2) for i in range(1, 16)]
    kys = [round(0.001 * i, 3) for i in range(1, 15)]
    head = "| K_θ \\ K_y | " + " | ".join(f"{k:g}" for k in kys) + " |"
    rows = [head, "|---" * (len(kys) + 1) + "|"]
    for th in thetas:
        cells = []
        for ky in kys:
            rho = lateral_spectral_radius(GridPoint(th, ky, 0.27).gains, setup)
            cells.append(f"{rho:.3f}" if rho < 1 else f"**{rho:.3f}**")
        rows.append(f"| {th:g} | " + " | ".join(cells) + " |")
    return "\n".join(rows)


def build(quick: bool = False) -> tuple[str, list[str]]:
    """(markdown text, figure lines)."""
    setup = TrialSetup()
    figs: list[str] = []
    t0 = time.perf_counter()
    main = run_seed001_sweep(setup)
    wall = time.perf_counter() - t0
    m, c, k = main.surface_min.point, main.chosen.point, main.kx_chosen.point
    seed_pt = main.surface.lookup(GridPoint(SEED_CHOICE[0], SEED_CHOICE[1], main.k_x_stage1))
    rank = [r.point for r in main.surface.ranked("wheel")].index(seed_pt.point) + 1
    kx_wheel = [r.wheel for r in main.kx_line.results]
    kx_spread = max(kx_wheel) - min(kx_wheel)
    figs += [
        f"kanayama_sweep_runs: {main.total_runs} runs",
        f"kanayama_sweep_wall: {wall:.2f} s",
        f"kanayama_sweep_wheel_argmin_k_theta: {m.k_theta_per_cm:g} cm^-1 (seed 0.06)",
        f"kanayama_sweep_wheel_argmin_k_y: {m.k_y_per_cm2:g} cm^-2 (seed 0.003)",
        f"kanayama_sweep_wheel_min: {main.surface_min.wheel:.3f} pulses/s",
        (f"kanayama_sweep_seed_gains_wheel: {seed_pt.wheel:.3f} pulses/s "
        f"(rank {rank} of {len(main.surface.results)})"),
        f"kanayama_sweep_procedure_chosen: ({c.k_theta_per_cm:g}, {c.k_y_per_cm2:g}) "
        f"(K_theta, K_y) from e_w candidates "
        + ", ".join(f"({r.point.k_theta_per_cm:g}, {r.point.k_y_per_cm2:g})"
                    for r in main.candidates),
        f"kanayama_sweep_kx_argmin: {k.k_x:g} 1/s (seed 0.27)",
        f"kanayama_sweep_kx_spread: {kx_spread:.3f} pulses/s",
        f"kanayama_sweep_target_7_5: {_verdict(m.k_theta_per_cm, m.k_y_per_cm2, k.k_x)}",
        (f"kanayama_sweep_lag_calibrated: {calibrate_actuator_lag(setup=setup):.3f} s "
        f"(used {setup.actuator_lag_s:g} s)"),
    ]
    out = [
        ("### Main sweep (default `TrialSetup`, seeds 0, 1, 2, 273 runs, "
        f"{wall:.1f} s wall)"),
        "",
        "```",
        *figs,
        "```",
        "",
        (f"Wheel-rotation RMSE (pulses/s, both wheels pooled), K_x = {main.k_x_stage1:g}; "
        "bold = minimum, ✗ = a run had not settled (|y_e| ≥ 2 cm or |θ_e| ≥ 5° in its last 3 s):"),
        "",
        main.surface.surface(main.thetas, main.kys, "wheel"),
        "",
        "e_ω RMSE (rad/s; the seed's first criterion, commanded correction effort):",
        "",
        main.surface.surface(main.thetas, main.kys, "omega", "{:.4f}"),
        "",
        f"K_x line at the chosen (K_θ, K_y) = ({c.k_theta_per_cm:g}, {c.k_y_per_cm2:g}):",
        "",
        main.kx_line.table(),
        "",
        ("Linearised sampled lateral loop (`lateral_spectral_radius`, no noise or "
        "quantisation), spectral radius; bold ≥ 1 = unstable:"),
        "",
        _stability_map(setup),
        "",
    ]
    if quick:
        return "\n".join(out), figs
    # the argmin's own spread: other seed triplets, and 10 runs per setting
    rows = [SUMMARY_HEAD, _summary_rows("seeds 0-2 (main)", main)]
    for base in (3, 6, 9, 12):
        rows.append(_summary_rows(f"seeds {base}-{base + 2}",
                                  run_seed001_sweep(setup, seed=base)))
    rows.append(_summary_rows("10 runs per setting (seeds 0-9)",
                              run_seed001_sweep(setup, runs=10)))
    out += ["### How much of the argmin is chance: other seed triplets", "", *rows, ""]
    variants: Sequence[tuple[str, TrialSetup]] = (
        ("actuator lag 0.1 s", setup.with_(actuator_lag_s=0.1)),
        ("actuator lag 0.4 s", setup.with_(actuator_lag_s=0.4)),
        ("no wheel-speed disturbance", setup.with_(wheel_noise_sigma=0.0)),
        ("disturbance 1 %", setup.with_(wheel_noise_sigma=0.01)),
        ("disturbance 4 %", setup.with_(wheel_noise_sigma=0.04)),
        ("no wheel gain error", setup.with_(wheel_gain_sigma=0.0)),
        ("wheel gain error 3 %", setup.with_(wheel_gain_sigma=0.03)),
        ("no placement error", setup.with_(placement_sigma_m=0.0, placement_sigma_rad=0.0)),
        ("placement 3 cm / 6°", setup.with_(placement_sigma_m=0.03,
                                            placement_sigma_rad=math.radians(6.0))),
        ("half-track 10 cm", setup.with_(half_track_m=0.10)),
        ("control period 50 ms", setup.with_(control_period_s=0.05)),
        ("only quantisation (no disturbance, no placement)",
         setup.with_(wheel_noise_sigma=0.0, wheel_gain_sigma=0.0, placement_sigma_m=0.0,
                     placement_sigma_rad=0.0)),
    )
    rows = [SUMMARY_HEAD, _summary_rows("default", main)]
    for label, s in variants:
        rows.append(_summary_rows(label, run_seed001_sweep(s)))
    rows.append(_summary_rows("RMSE over t ≥ 3 s only (start from rest left out)",
                              run_seed001_sweep(setup, from_s=3.0)))
    out += ["### Sensitivity to the modelling choices (one change at a time, seeds 0-2)", "",
            *rows, ""]
    return "\n".join(out), figs


WIRE_THETAS = (0.02, 0.04, 0.06, 0.08, 0.10)
WIRE_KYS = (0.001, 0.003, 0.005, 0.008)


def _wire_run(point: GridPoint, seed: int, setup: TrialSetup) -> tuple[list, float, float]:
    """One lockstep ARCOS run of the seed-001 line on the simulated PowerBot.

    Returns (tick records, wheel radius, v_r)."""
    import numpy as np

    from powerbot.arcos.client import ArcosClient
    from powerbot.control.kanayama import KanayamaController
    from powerbot.control.loop import ControlLoop
    from powerbot.control.references import LineReference
    from powerbot.control.velocity import make_velocity_source
    from powerbot.model.robot import preset
    from powerbot.sim.lockstep import LockstepRobot, VirtualClock

    params = preset("default")
    rng = np.random.default_rng(seed)
    place = rng.standard_normal(3) * np.array(
        [setup.placement_sigma_m, setup.placement_sigma_m, setup.placement_sigma_rad])
    start = (float(place[0]), float(place[1]), float(place[2]))
    v_r = setup.speed_m_s
    clock = VirtualClock()
    robot = LockstepRobot(clock, physics=params, initial_pose=start, seed=seed)
    client = ArcosClient(robot.transport(), clock=clock)
    client.connect(timeout_s=10.0)
    client.enable_motors(True)
    client.poll(0.3)
    st = client.state
    # the world line (origin, +x) in the client's odometry frame
    dth = st.th_rad - start[2]
    c, sn = math.cos(dth), math.sin(dth)
    ox = st.x_m - (c * start[0] - sn * start[1])
    oy = st.y_m - (sn * start[0] + c * start[1])
    ref = LineReference((ox, oy), dth, v_r, setup.duration_s)
    assert client.limits is not None  # connected
    limits = client.limits.at_tops()
    ctl = KanayamaController(point.gains, limits=limits, wheel_radius_m=params.wheel_radius_m,
                             half_track_m=params.half_track_m)
    src = make_velocity_source("sip", wheel_radius_m=params.wheel_radius_m,
                               half_track_m=params.half_track_m)
    records: list = []
    loop = ControlLoop(clock, client, ctl, ref, src, limits=limits, on_record=records.append)
    loop.run()
    client.close()
    return records, params.wheel_radius_m, v_r


def build_wire(setup: TrialSetup, runs: int = 3) -> str:
    """Coarse (K_theta, K_y) sweep over the ARCOS path; markdown."""
    import numpy as np

    from powerbot.control.kanayama import rmse

    rows: dict[tuple[float, float], tuple[float, float, float]] = {}
    t0 = time.perf_counter()
    for th in WIRE_THETAS:
        for ky in WIRE_KYS:
            point = GridPoint(th, ky, 0.30)
            ew, ewheel, ey = [], [], []
            for i in range(runs):
                recs, r, v_r = _wire_run(point, i, setup)
                w_ref = v_r / r
                ew.append([rec.w_req for rec in recs])
                ewheel.append(np.concatenate([[rec.wr_meas - w_ref for rec in recs],
                                              [rec.wl_meas - w_ref for rec in recs]]))
                ey.append([rec.e_track for rec in recs if rec.t >= setup.duration_s - 3.0])
            rows[(th, ky)] = (rmse(ewheel), rmse(ew),
                              max(float(np.max(e)) if len(e) else math.nan for e in ey))
    wall = time.perf_counter() - t0
    best = min(rows, key=lambda k: rows[k][0])
    head = "| K_θ \\ K_y | " + " | ".join(f"{k:g}" for k in WIRE_KYS) + " |"
    lines = [(f"### Coarse sweep over the ARCOS path (simulated PowerBot, lockstep; "
             f"{len(rows) * runs} runs, {wall:.0f} s wall)"), "",
             ("Wheel-rotation RMSE (rad/s of the SIP-measured wheel rates against v_r / r = "
             f"{setup.speed_m_s / 0.135:.3f} rad/s), K_x = 0.30, 3 seeded placements; in "
             "brackets the largest tracking error over the last 3 s of any run (mm); bold = "
             "minimum:"), "", head, "|---" * (len(WIRE_KYS) + 1) + "|"]
    for th in WIRE_THETAS:
        cells = []
        for ky in WIRE_KYS:
            wh, _, emax = rows[(th, ky)]
            txt = f"{wh:.4f} ({1000 * emax:.0f})"
            cells.append(f"**{txt}**" if (th, ky) == best else txt)
        lines.append(f"| {th:g} | " + " | ".join(cells) + " |")
    lines += ["", f"Minimum at (K_θ, K_y) = ({best[0]:g}, {best[1]:g}).", ""]
    return "\n".join(lines)


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="kanayama_sweep", description=__doc__.split("\n")[0])
    parser.add_argument("--write", metavar="PATH", help="write the results into PATH between "
                        "the <!-- results:begin/end --> markers (whole file if absent)")
    parser.add_argument("--quick", action="store_true", help="main sweep only")
    parser.add_argument("--wire", action="store_true", help="add the coarse sweep over the "
                        "ARCOS path (lockstep simulated PowerBot)")
    args = parser.parse_args([] if argv is None else list(argv))
    from powerbot.app.logsetup import configure_logging

    configure_logging("warning")  # an application: keep stdout for the figures
    text, _ = build(quick=args.quick)
    if args.wire:
        text += "\n" + build_wire(TrialSetup())
    print(text)
    if args.write:
        write_between_markers(args.write, text, "<!-- results:begin -->",
                              "<!-- results:end -->")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
