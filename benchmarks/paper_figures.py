"""Seed 000's simulation figures (its figures 6-17), reproduced as one command.

    .venv/bin/python -m benchmarks.paper_figures --out DIR      # default out/paper-figures

Owns: running seed 000's two simulation scenarios in paper mode and drawing the seed's figure
set for each, plus ``summary.md`` / ``summary.json`` with the numbers the figures show.

Scenarios (model.md §6): the 45° line from G = (0, 0, 90°) at U = 0.3 m/s, and the R = 31 m
circle from G = (5, 30.6, 225°) at U = 1 m/s. Each runs twice: with the controller's and the
observer's parameters exact, and with every parameter of ``sim.model``'s ``"all"`` group
(r, b, d, m, I_G, I_w) at +10 % (the seed's robustness case). In every run the wheel rates the
controller uses come from the ENN observer (``observer.EnnObserver``, α 0.8, β 0.3, n_h 5,
seed 0), fed the true axle pose each 10 ms period (``control.paper.run_paper``); the plant
always has the true parameters.

Figures (numbered as in the seed's text, one PNG each): 06/07 path against reference (line /
circle), 08/09 distance error, 10/11 heading, 12/13 forward velocity, 14/15 estimated against
measured right wheel speed, 16/17 the left wheel. "Measured" is the simulator's true wheel
rate (the seed's simulation has no other measurement). The distance error is that of the true
look-ahead point P; under the +10 % error the point the controller tracks, P_model = A +
ell_model heading, is drawn as well (model.md §7.3 item 14).

The figure style follows ``control.report`` (Agg backend, grid alpha 0.3, legend size 8,
suptitle size 9). matplotlib is imported lazily, so :func:`compute` and :func:`summarize`
need none.
"""

from __future__ import annotations

import argparse
import json
import math
import pathlib
import shutil
import sys
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from powerbot.control.references import Reference, seed000_circle, seed000_line
from powerbot.experiments.paper import PaperRun, run_paper
from powerbot.model.robot import PhysicalParams
from powerbot.observer import EnnObserver

__all__ = ["CASES", "DOC_FIGURES", "FIGURES", "SCENARIOS", "Scenario", "compute", "figure_name",
           "main", "make_reference", "plot", "render", "run_case", "summarize", "summarize_run",
           "write_summary"]

DEFAULT_OUT = pathlib.Path("out") / "paper-figures"
PLANT = PhysicalParams()
#: the look-ahead window of the tracking statistics (s), as in control.paper.figures
T_FROM_S = 10.0
#: the estimate has "reached" the true wheel rate once it stays within this (rad/s;
#: model.md §7.3 item 13's threshold)
EST_TOL_RAD_S = 0.05
#: parameter cases: label -> factor on every parameter of the "all" group
CASES: dict[str, float] = {"exact": 1.0, "+10 %": 1.1}
_CASE_STYLE = {"exact": ("C0", "exact parameters"), "+10 %": ("C3", "+10 % on r, b, d, m, I")}
#: line width per case: exact drawn wide underneath, so the +10 % curve on top leaves it visible
_CASE_LW = {"exact": 2.6, "+10 %": 1.1}


@dataclass(frozen=True, slots=True)
class Scenario:
    """One of the seed's reference paths and its figure numbers (path figure; the others
    follow in steps of 2)."""

    name: str
    fig_path: int
    default_duration_s: float


SCENARIOS: dict[str, Scenario] = {
    "line": Scenario("line", 6, 30.0),
    "circle": Scenario("circle", 7, 60.0),
}

#: figure kind -> offset from the scenario's path-figure number
_KINDS = (("path", 0), ("error", 2), ("heading", 4), ("velocity", 6), ("right-wheel", 8),
          ("left-wheel", 10))


def figure_name(scenario: str, kind: str) -> str:
    """File name of one figure, e.g. ``fig10-line-heading.png``."""
    off = dict(_KINDS)[kind]
    return f"fig{SCENARIOS[scenario].fig_path + off:02d}-{scenario}-{kind}.png"


FIGURES: tuple[str, ...] = tuple(sorted(figure_name(s, k) for s in SCENARIOS for k, _ in _KINDS))

#: the figures copied to the docs by ``--img-dir`` (name there: ``paper-<scenario>-<kind>``)
DOC_FIGURES: tuple[tuple[str, str], ...] = (("line", "error"), ("line", "heading"),
                                            ("circle", "heading"), ("line", "right-wheel"))


def make_reference(scenario: str, duration_s: float) -> Reference:
    """The seed scenario's reference, lasting 1 s beyond the run (so it never finishes
    inside the plotted window)."""
    if scenario == "line":
        return seed000_line(0.3, duration_s + 1.0)
    if scenario == "circle":
        return seed000_circle(duration_s=duration_s + 1.0)
    raise KeyError(f"scenario: expected one of {sorted(SCENARIOS)}, found {scenario!r}")


def run_case(scenario: str, case: str, duration_s: float) -> PaperRun:
    """One paper-mode run: true plant, controller and ENN with the case's parameters."""
    model = PLANT.perturbed(CASES[case], "all") if CASES[case] != 1.0 else PLANT
    enn = EnnObserver(model.wheel_radius_m, model.half_track_m, seed=0)
    return run_paper(make_reference(scenario, duration_s), plant_params=PLANT,
                     model_params=model, velocity_source=enn, duration_s=duration_s)


def compute(durations: dict[str, float] | None = None) -> dict[str, dict[str, PaperRun]]:
    """Every run: ``{scenario: {case: PaperRun}}`` (durations default to the scenarios')."""
    durations = durations or {}
    return {s: {c: run_case(s, c, durations.get(s, sc.default_duration_s)) for c in CASES}
            for s, sc in SCENARIOS.items()}


# ------------------------------------------------------------------------------ numbers

def _stays_below(t: np.ndarray, x: np.ndarray, tol: float) -> float:
    """First t after which x < tol for good (inf if the last sample is not below)."""
    above = np.nonzero(x >= tol)[0]
    if above.size == 0:
        return float(t[0])
    if above[-1] == len(t) - 1:
        return math.inf
    return float(t[above[-1] + 1])


def _steady_circle_heading(run: PaperRun, ell_m: float) -> np.ndarray:
    """The steady heading on the circle, polar angle of P_ref + 90° − γ (model.md §6)."""
    radius = float(np.hypot(*run.p_ref[0]))
    gamma = math.atan2(ell_m, math.sqrt(radius * radius - ell_m * ell_m))
    polar = np.unwrap(np.arctan2(run.p_ref[:, 1], run.p_ref[:, 0]))
    return polar + math.pi / 2 - gamma


def _rms(x: np.ndarray) -> float:
    return float(np.sqrt(np.mean(x * x))) if x.size else math.nan


def summarize_run(scenario: str, case: str, run: PaperRun) -> dict[str, Any]:
    """The numbers one run's figures show (SI, angles in degrees; inf = never)."""
    t = run.t
    model = PLANT.perturbed(CASES[case], "all")
    e_model = np.hypot(run.error_model[:, 0], run.error_model[:, 1])
    late = run.window(T_FROM_S)
    hdg = np.degrees(run.heading)
    est = run.wheel_rates_est
    true = run.wheel_rates
    scale = PLANT.wheel_radius_m / model.wheel_radius_m   # the ENN's consistent estimate
    est_err = np.max(np.abs(est - true), axis=1)
    est_err_scaled = np.max(np.abs(est - scale * true), axis=1)
    v_est = model.wheel_radius_m * (est[:, 0] + est[:, 1]) / 2
    after1 = run.window(1.0)
    out: dict[str, Any] = {
        "scenario": scenario, "case": case, "duration_s": float(t[-1]),
        "settle_1cm_s": run.settling_time(0.01),
        "settle_1mm_s": run.settling_time(0.001),
        "settle_1cm_model_s": _stays_below(t, e_model, 0.01),
        "settle_1mm_model_s": _stays_below(t, e_model, 0.001),
        "error_initial_m": float(run.error_norm[0]),
        "error_rms_late_m": run.rms_error(T_FROM_S) if late.any() else math.nan,
        "error_max_late_m": run.max_error(T_FROM_S) if late.any() else math.nan,
        "error_final_m": float(run.error_norm[-1]),
        "error_model_rms_late_m": _rms(e_model[late]),
        "error_model_final_m": float(e_model[-1]),
        "heading_initial_deg": float(hdg[0]), "heading_final_deg": float(hdg[-1]),
        "heading_min_deg": float(hdg.min()), "heading_max_deg": float(hdg.max()),
        "heading_min_t_s": float(t[int(np.argmin(hdg))]),
        "v_min_m_s": float(run.v[1:].min()) if len(t) > 1 else math.nan,  # t > 0
        "v_min_after_1s_m_s": float(run.v[after1].min()) if after1.any() else math.nan,
        "v_final_m_s": float(run.v[-1]),
        "v_est_final_m_s": float(v_est[-1]),
        "est_reaches_true_s": _stays_below(t, est_err, EST_TOL_RAD_S),
        "est_reaches_scaled_s": _stays_below(t, est_err_scaled, EST_TOL_RAD_S),
        "est_scale_expected": scale,
        "est_ratio_right_final": float(est[-1, 0] / true[-1, 0]) if true[-1, 0] else math.nan,
        "est_ratio_left_final": float(est[-1, 1] / true[-1, 1]) if true[-1, 1] else math.nan,
        "wheel_right_min_rad_s": float(true[:, 0].min()),
        "wheel_left_min_rad_s": float(true[:, 1].min()),
        "wheel_right_final_rad_s": float(true[-1, 0]),
        "wheel_left_final_rad_s": float(true[-1, 1]),
        "saturations": int(run.saturations),
    }
    if scenario == "line":
        out["heading_within_2deg_s"] = _stays_below(t, np.abs(hdg - 45.0), 2.0)
        out["heading_within_1deg_s"] = _stays_below(t, np.abs(hdg - 45.0), 1.0)
    else:
        steady = np.degrees(_steady_circle_heading(run, PLANT.lookahead_m))
        out["heading_offset_final_deg"] = float(hdg[-1] - steady[-1])
        omega = math.degrees(1.0 / 31.0)  # U / R of the seed circle, deg/s
        if late.sum() > 2:
            slope, icpt = np.polyfit(t[late], hdg[late], 1)
            out["heading_rate_deg_s"] = float(slope)
            out["heading_rate_ref_deg_s"] = omega
            out["heading_linear_dev_max_deg"] = float(
                np.max(np.abs(hdg[late] - (slope * t[late] + icpt))))
    return out


def summarize(runs: dict[str, dict[str, PaperRun]]) -> list[dict[str, Any]]:
    """:func:`summarize_run` of every run, scenario-major."""
    return [summarize_run(s, c, r) for s, by_case in runs.items() for c, r in by_case.items()]


def _ms(v: float) -> str:
    return "never" if math.isinf(v) else f"{v:.2f} s"


def _mm(v: float) -> str:
    return "—" if math.isnan(v) else f"{1e3 * v:.2f} mm"


def write_summary(rows: list[dict[str, Any]], out: pathlib.Path) -> None:
    """``summary.json`` (every number, inf as the string "inf") and ``summary.md``."""
    def clean(v: Any) -> Any:
        return str(v) if isinstance(v, float) and not math.isfinite(v) else v

    (out / "summary.json").write_text(json.dumps(
        {"t_from_s": T_FROM_S, "est_tol_rad_s": EST_TOL_RAD_S, "figures": list(FIGURES),
         "runs": [{k: clean(v) for k, v in r.items()} for r in rows]}, indent=2) + "\n")
    lines = ["# Seed 000's simulation figures, reproduced", "",
             ("Paper mode (`control.paper.run_paper`): true plant, linearizing controller "
              "(K_p 3, K_v 7), wheel rates from the ENN observer (α 0.8, β 0.3, n_h 5, seed 0) "
              "fed the axle pose every 10 ms. `+10 %`: r, b, d, m, I_G, I_w of the controller "
              "and the observer 10 % high. Error = |P − P_ref| of the true look-ahead point; "
              "P_model = the point the controller tracks (its own ℓ). "
              f"Late statistics over t ≥ {T_FROM_S:g} s. An estimate \"reaches\" a value "
              f"once it stays within {EST_TOL_RAD_S} rad/s of it on both wheels."), ""]
    for scen in SCENARIOS:
        sub = [r for r in rows if r["scenario"] == scen]
        if not sub:
            continue
        lines += [f"## {scen} ({sub[0]['duration_s']:g} s)", "",
                  "| quantity | " + " | ".join(r["case"] for r in sub) + " |",
                  "|---|" + "---|" * len(sub)]

        def row(label: str, fmt: Any, key: str, sub: list[dict[str, Any]] = sub,
                lines: list[str] = lines) -> None:
            vals = [fmt(r[key]) if key in r else "—" for r in sub]
            lines.append(f"| {label} | " + " | ".join(vals) + " |")

        row("initial error \\|P − P_ref\\|", _mm, "error_initial_m")
        row("\\|e\\| < 1 cm after", _ms, "settle_1cm_s")
        row("\\|e\\| < 1 mm after", _ms, "settle_1mm_s")
        row("P_model: \\|e\\| < 1 cm after", _ms, "settle_1cm_model_s")
        row("P_model: \\|e\\| < 1 mm after", _ms, "settle_1mm_model_s")
        lines.append(f"| RMS / max \\|e\\|, t ≥ {T_FROM_S:g} s | " + " | ".join(
            f"{1e3 * r['error_rms_late_m']:.2f} / {1e3 * r['error_max_late_m']:.2f} mm"
            for r in sub) + " |")
        row("final \\|e\\|", _mm, "error_final_m")
        row(f"P_model: RMS \\|e\\|, t ≥ {T_FROM_S:g} s", _mm, "error_model_rms_late_m")
        lines.append("| heading initial → final | " + " | ".join(
            f"{r['heading_initial_deg']:.1f}° → {r['heading_final_deg']:.2f}°" for r in sub)
            + " |")
        lines.append("| heading min (at t) / max | " + " | ".join(
            f"{r['heading_min_deg']:.2f}° ({r['heading_min_t_s']:.2f} s) / "
            f"{r['heading_max_deg']:.2f}°" for r in sub) + " |")
        if scen == "line":
            row("heading within ±2° of 45° after", _ms, "heading_within_2deg_s")
            row("heading within ±1° of 45° after", _ms, "heading_within_1deg_s")
        else:
            row("heading − steady (polar + 90° − γ), final",
                lambda v: f"{v:+.3f}°", "heading_offset_final_deg")
            row(f"heading rate, fit t ≥ {T_FROM_S:g} s (Ω = {math.degrees(1 / 31):.4f}°/s)",
                lambda v: f"{v:.4f}°/s", "heading_rate_deg_s")
            row("heading: max deviation from that line", lambda v: f"{v:.3f}°",
                "heading_linear_dev_max_deg")
        row("min forward velocity, t > 0", lambda v: f"{v:.4f} m/s", "v_min_m_s")
        row("min forward velocity, t ≥ 1 s", lambda v: f"{v:.4f} m/s", "v_min_after_1s_m_s")
        lines.append("| final forward velocity, true / estimated | " + " | ".join(
            f"{r['v_final_m_s']:.4f} / {r['v_est_final_m_s']:.4f} m/s" for r in sub) + " |")
        lines.append("| true ω right / left: min, final | " + " | ".join(
            f"{r['wheel_right_min_rad_s']:.3f} / {r['wheel_left_min_rad_s']:.3f}, "
            f"{r['wheel_right_final_rad_s']:.4f} / {r['wheel_left_final_rad_s']:.4f} rad/s"
            for r in sub) + " |")
        row("estimate reaches the true ω after", _ms, "est_reaches_true_s")
        row("estimate reaches (r_true/r_model)·ω after", _ms, "est_reaches_scaled_s")
        lines.append("| final ω̂/ω right, left (r_true/r_model) | " + " | ".join(
            f"{r['est_ratio_right_final']:.4f}, {r['est_ratio_left_final']:.4f} "
            f"({r['est_scale_expected']:.4f})" for r in sub) + " |")
        row("controller clamps", str, "saturations")
        lines.append("")
    lines += ["Figures: " + ", ".join(f"[{f}]({f})" for f in FIGURES), ""]
    (out / "summary.md").write_text("\n".join(lines))


# ------------------------------------------------------------------------------ figures

def plot(runs: dict[str, dict[str, PaperRun]], out: pathlib.Path, *, dpi: int = 90  # noqa: C901 - a panel after another
         ) -> list[pathlib.Path]:
    """Write the twelve figures (fewer if ``runs`` lacks a scenario); returns their paths."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    written: list[pathlib.Path] = []

    def save(fig: Any, scen: str, kind: str, title: str) -> None:
        fig.suptitle(title, fontsize=9)
        fig.tight_layout()
        p = out / figure_name(scen, kind)
        fig.savefig(p, dpi=dpi)
        plt.close(fig)
        written.append(p)

    for scen, by_case in runs.items():
        sc = SCENARIOS[scen]
        what = ("line: G from (0, 0, 90°), 45° line, U 0.3 m/s" if scen == "line"
                else "circle: G from (5, 30.6, 225°), R 31 m, U 1 m/s")
        n = sc.fig_path

        def title(off: int, text: str, n: int = n, what: str = what) -> str:
            return f"cf. seed 000 fig. {n + off}: {text}\n{what}; ENN velocities"

        any_run = next(iter(by_case.values()))

        # path against reference (figs 6, 7), with a zoom on the start
        fig, ax = plt.subplots(figsize=(5.6, 5.0))
        ax.plot(any_run.p_ref[:, 0], any_run.p_ref[:, 1], "k--", lw=1.2, label="reference")
        for case, run in by_case.items():
            col, lab = _CASE_STYLE[case]
            ax.plot(run.p[:, 0], run.p[:, 1], col, lw=_CASE_LW[case], label=f"P, {lab}")
        ex = by_case.get("exact", any_run)
        ax.plot(ex.pose_axle[:, 0], ex.pose_axle[:, 1], "C2:", lw=1.0, label="axle A, exact")
        ax.plot([ex.p[0, 0]], [ex.p[0, 1]], "ko", ms=4)
        ax.set_xlabel("x (m)")
        ax.set_ylabel("y (m)")
        ax.set_aspect("equal", adjustable="datalim")
        ax.grid(True, alpha=0.3)
        if scen == "line":
            ax.legend(loc="lower right", fontsize=8)
        else:
            ax.legend(loc="center", bbox_to_anchor=(0.62, 0.62), fontsize=8)
        ins = ax.inset_axes([0.05, 0.55, 0.4, 0.4] if scen == "line"
                            else [0.55, 0.07, 0.42, 0.38])
        zoom_s = 6.0 if scen == "line" else 3.0
        zoom = any_run.window(0.0, zoom_s)
        ins.plot(any_run.p_ref[zoom, 0], any_run.p_ref[zoom, 1], "k--", lw=1.0)
        for case, run in by_case.items():
            ins.plot(run.p[zoom, 0], run.p[zoom, 1], _CASE_STYLE[case][0],
                     lw=0.8 * _CASE_LW[case])
        ins.plot(ex.pose_axle[zoom, 0], ex.pose_axle[zoom, 1], "C2:", lw=0.9)
        ins.set_aspect("equal", adjustable="datalim")
        ins.tick_params(labelsize=6)
        ins.grid(True, alpha=0.3)
        ins.set_title(f"first {zoom_s:g} s", fontsize=7)
        save(fig, scen, "path", title(0, "path against reference"))

        # distance error (figs 8, 9): linear and log
        fig, axes = plt.subplots(2, 1, figsize=(6.4, 4.6), sharex=True)
        for case, run in by_case.items():
            col, lab = _CASE_STYLE[case]
            e_model = np.hypot(run.error_model[:, 0], run.error_model[:, 1])
            for ax, f in ((axes[0], 100.0), (axes[1], 1.0)):
                ax.plot(run.t, f * run.error_norm, col, lw=_CASE_LW[case],
                        label=f"|P − P_ref|, {lab}")
                if CASES[case] != 1.0:
                    ax.plot(run.t, f * e_model, col, ls="--", lw=1.0,
                            label=f"|P_model − P_ref|, {lab}")
        axes[0].set_ylabel("distance error (cm)")
        axes[0].legend(loc="upper right", fontsize=8)
        axes[1].set_yscale("log")
        axes[1].set_ylim(1e-6, 1.0)
        axes[1].axhline(0.01, color="k", lw=0.6, ls=":")
        axes[1].set_ylabel("distance error (m, log)")
        axes[1].set_xlabel("t (s)")
        for ax in axes:
            ax.grid(True, alpha=0.3)
        save(fig, scen, "error", title(2, "distance error"))

        # heading (figs 10, 11)
        fig, ax = plt.subplots(figsize=(6.4, 3.4))
        if scen == "line":
            ax.axhline(45.0, color="k", ls="--", lw=1.0, label="45° (the line's direction)")
        else:
            ax.plot(any_run.t, np.degrees(_steady_circle_heading(any_run, PLANT.lookahead_m)),
                    "k--", lw=1.0, label="steady heading (polar angle + 90° − γ)")
        for case, run in by_case.items():
            col, lab = _CASE_STYLE[case]
            ax.plot(run.t, np.degrees(run.heading), col, lw=_CASE_LW[case], label=f"φ, {lab}")
        ax.set_xlabel("t (s)")
        ax.set_ylabel("heading φ (deg)")
        ax.grid(True, alpha=0.3)
        ax.legend(loc="best", fontsize=8)
        save(fig, scen, "heading", title(4, "heading"))

        # forward velocity (figs 12, 13)
        fig, ax = plt.subplots(figsize=(6.4, 3.4))
        speed = 0.3 if scen == "line" else 1.0
        ax.axhline(speed, color="k", ls=":", lw=0.8, label=f"reference speed {speed:g} m/s")
        for case, run in by_case.items():
            col, lab = _CASE_STYLE[case]
            r_model = PLANT.perturbed(CASES[case], "all").wheel_radius_m
            v_est = r_model * (run.wheel_rates_est[:, 0] + run.wheel_rates_est[:, 1]) / 2
            ax.plot(run.t, run.v, col, lw=_CASE_LW[case], label=f"v true, {lab}")
            ax.plot(run.t, v_est, col, ls="--", lw=0.9, label=f"v estimated, {lab}")
        ax.set_xlabel("t (s)")
        ax.set_ylabel("forward velocity v (m/s)")
        ax.grid(True, alpha=0.3)
        ax.legend(loc="best", fontsize=7)
        save(fig, scen, "velocity", title(6, "forward velocity"))

        # wheel speeds, estimated against measured (figs 14-17), with a zoom on the start
        for kind, j, off in (("right-wheel", 0, 8), ("left-wheel", 1, 10)):
            side = "right" if j == 0 else "left"
            fig, ax = plt.subplots(figsize=(6.4, 3.6))
            ins = ax.inset_axes([0.58, 0.1, 0.38, 0.42])
            for case, run in by_case.items():
                col, lab = _CASE_STYLE[case]
                zoom = run.window(0.0, 2.0)
                for a, m in ((ax, slice(None)), (ins, zoom)):
                    a.plot(run.t[m], run.wheel_rates[m, j], col, lw=_CASE_LW[case],
                           alpha=0.6, label=f"measured (true), {lab}")
                    a.plot(run.t[m], run.wheel_rates_est[m, j], col, ls="--", lw=0.9,
                           label=f"ENN estimate, {lab}")
            ax.set_xlabel("t (s)")
            ax.set_ylabel(f"{side} wheel ω (rad/s)")
            ax.grid(True, alpha=0.3)
            ax.legend(loc="lower left", bbox_to_anchor=(0.08, 0.04), fontsize=7)
            ins.tick_params(labelsize=6)
            ins.grid(True, alpha=0.3)
            ins.set_title("first 2 s", fontsize=7)
            save(fig, scen, kind, title(off, f"{side} wheel speed, estimated and measured"))
    return written


# ------------------------------------------------------------------------------ command

def render(out: pathlib.Path, durations: dict[str, float] | None = None, *, dpi: int = 90,
           img_dir: pathlib.Path | None = None) -> tuple[list[dict[str, Any]],
                                                       list[pathlib.Path]]:
    """Run, summarise and draw into ``out``; optionally copy :data:`DOC_FIGURES` to
    ``img_dir`` as ``paper-<scenario>-<kind>.png``. Returns (summary rows, figure paths)."""
    out.mkdir(parents=True, exist_ok=True)
    runs = compute(durations)
    rows = summarize(runs)
    write_summary(rows, out)
    figs = plot(runs, out, dpi=dpi)
    if img_dir is not None:
        img_dir.mkdir(parents=True, exist_ok=True)
        for scen, kind in DOC_FIGURES:
            shutil.copyfile(out / figure_name(scen, kind), img_dir / f"paper-{scen}-{kind}.png")
    return rows, figs


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m benchmarks.paper_figures``: seed 000's figures 6-17 and their numbers."""
    ap = argparse.ArgumentParser(prog="python -m benchmarks.paper_figures",
                                 description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", type=pathlib.Path, default=DEFAULT_OUT,
                    help=f"output directory (default {DEFAULT_OUT})")
    ap.add_argument("--line-duration", type=float, default=SCENARIOS["line"].default_duration_s,
                    metavar="S", help="simulated seconds on the line")
    ap.add_argument("--circle-duration", type=float,
                    default=SCENARIOS["circle"].default_duration_s, metavar="S",
                    help="simulated seconds on the circle")
    ap.add_argument("--dpi", type=int, default=90)
    ap.add_argument("--img-dir", type=pathlib.Path, default=None,
                    help="also copy the docs' figures here as paper-*.png (e.g. docs/img)")
    args = ap.parse_args(argv)
    for name in ("line_duration", "circle_duration"):
        if not getattr(args, name) > 0:
            ap.error(f"--{name.replace('_', '-')}: expected a positive number of seconds, "
                     f"found {getattr(args, name)}")
    try:
        import matplotlib  # noqa: F401 - is the report extra installed?
    except ImportError:
        print("paper_figures: matplotlib is not installed; it is the optional 'report' extra",
              file=sys.stderr)
        return 2
    _, figs = render(args.out, {"line": args.line_duration, "circle": args.circle_duration},
                     dpi=args.dpi, img_dir=args.img_dir)
    print(f"wrote {args.out / 'summary.md'}, {args.out / 'summary.json'} and {len(figs)} "
          f"figures in {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
