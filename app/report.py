"""``powerbot report LOG.jsonl [--out DIR]``: figures and a summary table from a field log.

Owns: turning a field log (docs/log-format.md) into PNG figures in the style of seed 000's
figures 6-17 (path against reference, distance error, heading, forward velocity, estimated
against measured wheel speeds), ``summary.md`` and the same numbers in ``summary.json``.

matplotlib is the optional ``report`` extra: it is imported lazily, with the Agg backend, and a
clear message names the extra when it is missing. The numbers (:func:`summarize`) need no
matplotlib.
"""

from __future__ import annotations

import argparse
import json
import math
import pathlib
import sys
from collections.abc import Mapping
from typing import TYPE_CHECKING

from powerbot.app.fieldlog import FieldLogError, LogContents, Record, TrackStats, read_log

if TYPE_CHECKING:
    from matplotlib.figure import Figure

HELP = "plot a field log (path, error, heading, velocity, wheel speeds) and summarise it"

#: fallback wheel radius (m) when the log's session carries no robot parameters
_DEFAULT_WHEEL_RADIUS_M = 0.135

FIGURES = ("path.png", "error.png", "heading.png", "velocity.png", "wheels.png")


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("log", metavar="LOG.jsonl", help="field log written by powerbot run")
    parser.add_argument("--out", metavar="DIR", default=None,
                        help="output directory (default: LOG without .jsonl, plus _report)")


def truth_path_for(log_path: str | pathlib.Path) -> pathlib.Path:
    """Where the embedded simulator's ground truth sits beside a field log."""
    p = pathlib.Path(log_path)
    stem = p.name.removesuffix(".jsonl")
    return p.with_name(stem + ".truth.jsonl")


def _col(ticks: list[Record], key: str) -> list[float]:
    out = []
    for r in ticks:
        v = r.get(key)
        out.append(float(v) if isinstance(v, (int, float)) and not isinstance(v, bool)
                   else math.nan)
    return out


def _wheel_radius(contents: LogContents) -> float:
    s = contents.session or {}
    for src in (s.get("params") or {}, s.get("physical") or {}):
        for key in ("wheel_radius_m", "wheel_radius"):
            v = src.get(key)
            if isinstance(v, (int, float)) and v > 0:
                return float(v)
    return _DEFAULT_WHEEL_RADIUS_M


def _rms(values: list[float]) -> float | None:
    vals = [v for v in values if math.isfinite(v)]
    return math.sqrt(sum(v * v for v in vals) / len(vals)) if vals else None


def summarize(contents: LogContents) -> dict[str, object]:
    """The report's numbers: the logged summary (or one recomputed from the ticks) plus
    estimate-against-measurement errors over the same convergence window."""
    ticks = contents.of("tick")
    session = contents.session or {}
    cfg = session.get("config") or {}
    logged = contents.summary
    settle = (logged or {}).get("settle_s")
    if not isinstance(settle, (int, float)):
        settle = float((cfg.get("run") or {}).get("settle_s", 10.0))
    stats = TrackStats(float(settle))
    for r in ticks:
        e = r.get("e_track")
        stats.add(float(r["t_ref"] if "t_ref" in r else r["t"]),
                  e if isinstance(e, (int, float)) else None)
    out: dict[str, object] = {
        "log": str(contents.parts[0]) if contents.parts else None,
        "complete": logged is not None,
        "torn_line_skipped": contents.torn is not None,
        "controller": (cfg.get("run") or {}).get("controller"),
        "velocity_source": (cfg.get("run") or {}).get("velocity_source"),
        "trajectory": (cfg.get("run") or {}).get("trajectory"),
        "robot": ((session.get("identity") or {}).get("subclass")),
        "duration_s": (ticks[-1]["t"] - ticks[0]["t"]) if len(ticks) > 1 else 0.0,
        "settle_s": float(settle),
        "ticks": stats.ticks,
        "rmse_track": stats.rmse_track,
        "max_track": stats.max_track,
        "final_track": (ticks[-1].get("e_track") if ticks else None),
        "warnings": len(contents.of("warning")),
        "faults": len(contents.of("fault")),
    }
    if logged is not None:
        for k in ("exit", "overruns", "clamps", "reconnects", "time_without_link_s",
                  "rx_rejected", "rmse_track", "max_track", "ticks"):
            if k in logged:
                out[k] = logged[k]
    window = [r for r in ticks if float(r["t_ref"] if "t_ref" in r else r["t"]) >= settle]
    for side in ("r", "l"):
        est, meas = _col(window, f"w{side}_est"), _col(window, f"w{side}_meas")
        out[f"w{side}_est_rmse_vs_meas"] = _rms([a - b for a, b in zip(est, meas, strict=True)])
    return out


def _fmt(v: object) -> str:
    if isinstance(v, float):
        return f"{v:.4g}"
    if isinstance(v, dict):
        return ", ".join(f"{k}={val}" for k, val in v.items()) or "none"
    return "—" if v is None else str(v)


_UNITS = {"duration_s": "s", "settle_s": "s", "rmse_track": "m", "max_track": "m",
          "final_track": "m", "time_without_link_s": "s", "wr_est_rmse_vs_meas": "rad/s",
          "wl_est_rmse_vs_meas": "rad/s"}


def write_summary(summary: Mapping[str, object], out: pathlib.Path) -> None:
    (out / "summary.json").write_text(json.dumps(summary, indent=2, allow_nan=False,
                                                 default=str) + "\n")
    lines = ["# Run summary", "",
             f"Tracking statistics use the ticks with t ≥ {summary['settle_s']:g} s "
             "(the convergence window, docs/log-format.md).", "",
             "| quantity | value | unit |", "|---|---|---|"]
    for k, v in summary.items():
        lines.append(f"| {k} | {_fmt(v)} | {_UNITS.get(k, '')} |")
    lines += ["", "Figures: " + ", ".join(f"[{f}]({f})" for f in FIGURES), ""]
    (out / "summary.md").write_text("\n".join(lines))


def truth_wheel_rates(path: pathlib.Path, t0_s: float = 0.0
                       ) -> tuple[list[float], list[float], list[float]] | None:
    """(t, w_r, w_l) from the simulator's truth log (``sim.truthlog``), if it is there and
    readable; ``t`` moved to log time (``t_s + t0_s``, ``t0_s`` = the session's
    ``truth_t0_s``)."""
    if not path.exists():
        return None
    t, wr, wl = [], [], []
    with path.open(encoding="utf-8", errors="replace") as fh:
        for line in fh:
            try:
                rec = json.loads(line)
            except ValueError:
                continue
            if not isinstance(rec, dict):
                continue
            tt = rec.get("t_s")
            r = rec.get("w_r_rad_s")
            lft = rec.get("w_l_rad_s")
            if (isinstance(tt, (int, float)) and isinstance(r, (int, float))
                    and isinstance(lft, (int, float))):
                t.append(float(tt) + t0_s)
                wr.append(float(r))
                wl.append(float(lft))
    return (t, wr, wl) if t else None


def unwrap_heading_deg(th_rad: list[float], th_ref_rad: list[float]
                       ) -> tuple[list[float], list[float]]:
    """Heading and reference heading in degrees, unwrapped (no jump at ±180°), the heading
    shifted by whole turns so that it starts within half a turn of the reference."""

    def unwrap(values: list[float]) -> list[float]:
        out: list[float] = []
        offset = 0.0
        prev: float | None = None
        for v in values:
            if not math.isfinite(v):
                out.append(math.nan)
                continue
            if prev is not None:
                jump = v - prev
                offset -= 2 * math.pi * round(jump / (2 * math.pi))
            prev = v
            out.append(v + offset)
        return out

    th, ref = unwrap(th_rad), unwrap(th_ref_rad)
    first = next(((a, b) for a, b in zip(th, ref, strict=True)
                  if math.isfinite(a) and math.isfinite(b)), None)
    if first is not None:
        turns = round((first[1] - first[0]) / (2 * math.pi))
        th = [v + 2 * math.pi * turns for v in th]
    return [math.degrees(v) for v in th], [math.degrees(v) for v in ref]


def path_frame_note(contents: LogContents) -> str:
    """Which frame the path figure is drawn in (the field log's positions, docs/log-format.md)."""
    frame = (contents.session or {}).get("frame") or {}
    dx, dy, dth = (frame.get(k, 0.0) for k in ("dx", "dy", "dth"))
    nums = [v for v in (dx, dy, dth) if isinstance(v, (int, float))]
    shifted = any(abs(v) > 1e-12 for v in nums)
    base = "drawn in the robot's odometry frame (x, y as the SIPs report them)"
    if shifted:
        return (f"{base}; reference moved into it by session.frame "
                f"(dx {dx:.3f} m, dy {dy:.3f} m, dth {math.degrees(dth):.1f}°)")
    return f"{base}; the reference's world frame coincides with it"


#: floor of the log-scale error panel (mm): an exact zero cannot be drawn on a log axis
_LOG_FLOOR_MM = 1e-3


def plot(contents: LogContents, out: pathlib.Path, truth_path: pathlib.Path | None = None
         ) -> list[pathlib.Path]:
    """Write the figures; returns their paths.

    Raises:
        ImportError: matplotlib is not installed (the ``report`` extra).
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    ticks = contents.of("tick")
    t = _col(ticks, "t")
    written: list[pathlib.Path] = []
    title = summarize_title(contents)

    def save(fig: Figure, name: str) -> None:
        fig.suptitle(title, fontsize=9)
        fig.tight_layout()
        p = out / name
        fig.savefig(p, dpi=110)
        plt.close(fig)
        written.append(p)

    # path against reference (seed 000 figs 6, 12)
    fig, ax = plt.subplots(figsize=(6, 6))
    ax.plot(_col(ticks, "px_ref"), _col(ticks, "py_ref"), "k--", lw=1.2, label="reference")
    ax.plot(_col(ticks, "px"), _col(ticks, "py"), "C0", lw=1.5, label="controlled point P")
    ax.plot(_col(ticks, "x"), _col(ticks, "y"), "C1:", lw=1.0, label="axle A (odometry)")
    if ticks:
        ax.plot([ticks[0].get("px", math.nan)], [ticks[0].get("py", math.nan)], "C0o", ms=5)
    scan = last_laser_scan(contents)
    if scan is not None:
        ts, (sx, sy, _), pts = scan
        for qx, qy in pts[::3]:
            ax.plot([sx, qx], [sy, qy], color="C2", lw=0.3, alpha=0.35)
        ax.plot([q[0] for q in pts], [q[1] for q in pts], ".", color="C2", ms=2,
                label=f"laser scan at t = {ts:.1f} s (odometry frame)")
    ax.set_xlabel("x (m), odometry frame")
    ax.set_ylabel("y (m), odometry frame")
    ax.set_aspect("equal", adjustable="datalim")
    ax.grid(True, alpha=0.3)
    ax.legend(loc="best", fontsize=8)
    ax.set_title("path against reference\n" + path_frame_note(contents).replace("; ", ";\n"),
                 fontsize=8)
    save(fig, "path.png")

    # distance error against time (figs 7, 13): linear in cm, and log-scale in mm so that a
    # converged error of a millimetre is as visible as the metre-sized start
    e_m = _col(ticks, "e_track")
    settle = summarize(contents)["settle_s"]
    fig, (ax, ax_log) = plt.subplots(2, 1, figsize=(7, 5.5), sharex=True,
                                     gridspec_kw={"height_ratios": [1, 1.2]})
    ax.plot(t, [e * 100 for e in e_m], "C3")
    ax.set_ylabel("|P − P_ref| (cm)")
    ax.grid(True, alpha=0.3)
    ax.set_title("tracking error (top: linear; bottom: log scale)")
    ax_log.semilogy(t, [max(e * 1000, _LOG_FLOOR_MM) if math.isfinite(e) else math.nan
                        for e in e_m], "C3")
    ax_log.axvline(settle, color="k", lw=0.8, ls=":",
                   label=f"settle_s = {settle:g} s (statistics after it)")
    ax_log.set_xlabel("t (s)")
    ax_log.set_ylabel("|P − P_ref| (mm, log)")
    ax_log.grid(True, which="both", alpha=0.3)
    ax_log.legend(loc="best", fontsize=8)
    save(fig, "error.png")

    # heading (figs 8, 14), unwrapped: a turn past ±180° is a continuous line
    th_deg, th_ref_deg = unwrap_heading_deg(_col(ticks, "th"), _col(ticks, "th_ref"))
    fig, ax = plt.subplots(figsize=(7, 3.5))
    ax.plot(t, th_deg, "C0", label="heading φ")
    ax.plot(t, th_ref_deg, "k--", lw=1, label="reference heading")
    ax.set_xlabel("t (s)")
    ax.set_ylabel("heading (deg, unwrapped)")
    ax.grid(True, alpha=0.3)
    ax.legend(loc="best", fontsize=8)
    ax.set_title("heading")
    save(fig, "heading.png")

    # forward velocity (figs 9, 15)
    r = _wheel_radius(contents)
    v_meas = [r * (a + b) / 2
              for a, b in zip(_col(ticks, "wr_meas"), _col(ticks, "wl_meas"), strict=True)]
    v_est = [r * (a + b) / 2
             for a, b in zip(_col(ticks, "wr_est"), _col(ticks, "wl_est"), strict=True)]
    fig, ax = plt.subplots(figsize=(7, 3.5))
    ax.plot(t, v_est, "C1", lw=0.8, alpha=0.7, label="estimated (velocity source)")
    ax.plot(t, v_meas, "C0", lw=1.4, label="measured (SIP wheel speeds)")
    ax.plot(t, _col(ticks, "v_cmd"), "k--", lw=1, label="commanded v")
    ax.set_xlabel("t (s)")
    ax.set_ylabel("forward velocity (m/s)")
    ax.grid(True, alpha=0.3)
    ax.legend(loc="best", fontsize=8)
    ax.set_title("forward velocity")
    save(fig, "velocity.png")

    # estimated against measured wheel speeds (figs 10-11, 16-17)
    t0 = (contents.session or {}).get("truth_t0_s")
    truth = truth_wheel_rates(truth_path, float(t0) if isinstance(t0, (int, float)) else 0.0) \
        if truth_path is not None else None
    fig, axes = plt.subplots(2, 1, figsize=(7, 5.5), sharex=True)
    for ax, side, name, idx in ((axes[0], "r", "right", 1), (axes[1], "l", "left", 2)):
        ax.plot(t, _col(ticks, f"w{side}_est"), "C1", lw=0.8, alpha=0.7, label="estimated")
        ax.plot(t, _col(ticks, f"w{side}_meas"), "C0", lw=1.4, label="measured (SIP)")
        if truth is not None:
            ax.plot(truth[0], truth[idx], "k:", lw=0.8, label="simulator truth")
        ax.set_ylabel(f"{name} wheel (rad/s)")
        ax.grid(True, alpha=0.3)
        ax.legend(loc="best", fontsize=8)
    axes[1].set_xlabel("t (s)")
    axes[0].set_title("estimated against measured wheel speeds")
    save(fig, "wheels.png")
    return written


#: field-log type names of the simulated laser packets (spec §9.5)
LASER_TYPES = ("SIM_LASER", "SIM_LASER_EXT")


def last_laser_scan(contents: LogContents
                    ) -> tuple[float, tuple[float, float, float], list[tuple[float, float]]] | None:
    """The last complete simulated-laser scan in the log's ``rx`` records, as world points.

    Returns ``(t, odometry pose (x, y, th), [(x, y), ...])`` or None when the log has no whole
    scan. Reading i lies at start + i x increment from the laser heading (the session's
    ``laser`` record, written by ``powerbot run --laser``; else -90 deg and 180 deg over the
    scan), the laser at ``x_m`` ahead of the axle; the pose is the odometry interpolated
    between the ticks around the scan (scans after the last tick are not used). Readings at
    the 32 m maximum (no echo) are left out.
    """
    from powerbot.arcos.angles import wrap_angle
    from powerbot.arcos.codec import Decoder
    from powerbot.arcos.packets import SimLaserPacket, decode_packet

    scans: list[tuple[float, list[int]]] = []
    cur: list[int] | None = None
    total = 0
    for rec in contents.of("rx"):
        if rec.get("type") not in LASER_TYPES:
            continue
        for pkt in Decoder().feed(bytes.fromhex(str(rec.get("hex", "")))):
            p = decode_packet(pkt)
            if not isinstance(p, SimLaserPacket):
                continue
            if p.first == 0:
                cur, total = [], p.total
                scans.append((float(rec.get("t", 0.0)), cur))
            if cur is None or p.first != len(cur) or p.total != total:
                cur = None
                continue
            cur += p.ranges_mm
    ticks = [r for r in contents.of("tick")
             if all(isinstance(r.get(k), (int, float)) for k in ("t", "x", "y", "th"))]
    if not ticks:
        return None
    t_first, t_last = float(ticks[0]["t"]), float(ticks[-1]["t"])
    whole = [(t, r) for t, r in scans if r and len(r) == total and t_first <= t <= t_last]
    if not whole:
        return None
    t, ranges = whole[-1]
    # the odometry at the scan's time, interpolated between the ticks around it
    k = next(i for i, r in enumerate(ticks) if float(r["t"]) >= t)
    a, b = ticks[max(0, k - 1)], ticks[k]
    ta, tb = float(a["t"]), float(b["t"])
    f = 0.0 if tb <= ta else (t - ta) / (tb - ta)
    dth = wrap_angle(float(b["th"]) - float(a["th"]))
    x = float(a["x"]) + f * (float(b["x"]) - float(a["x"]))
    y = float(a["y"]) + f * (float(b["y"]) - float(a["y"]))
    th = float(a["th"]) + f * dth
    las = (contents.session or {}).get("laser") or {}
    n = len(ranges)
    start = math.radians(float(las.get("start_deg", -90.0)))
    inc = math.radians(float(las.get("increment_deg", 180.0 / max(1, n - 1))))
    off = float(las.get("x_m", 0.251))
    lx, ly = x + off * math.cos(th), y + off * math.sin(th)
    pts = []
    for i, mm in enumerate(ranges):
        if mm >= 31_900:
            continue
        ang = th + start + i * inc
        pts.append((lx + mm / 1000.0 * math.cos(ang), ly + mm / 1000.0 * math.sin(ang)))
    return t, (x, y, th), pts


def summarize_title(contents: LogContents) -> str:
    cfg = (contents.session or {}).get("config") or {}
    run = cfg.get("run") or {}
    return (f"{run.get('trajectory', '?')} · {run.get('controller', '?')} · "
            f"velocity source {run.get('velocity_source', '?')}")


def run(args: argparse.Namespace) -> int:
    log = pathlib.Path(args.log)
    try:
        contents = read_log(log)
    except FieldLogError as exc:
        print(f"powerbot report: {exc}", file=sys.stderr)
        return 2
    if contents.torn is not None:
        print(f"powerbot report: {log}: skipped a torn last line ({len(contents.torn)} chars)",
              file=sys.stderr)
    if not contents.of("tick"):
        print(f"powerbot report: {log}: expected tick records, found none", file=sys.stderr)
        return 2
    if args.out is not None:
        out = pathlib.Path(args.out)
    else:
        stem = log.name.removesuffix(".jsonl")
        out = log.with_name(stem + "_report")
    try:
        import matplotlib  # noqa: F401 - is the report extra installed?
    except ImportError:
        print("powerbot report: matplotlib is not installed; it is the optional 'report' "
              "extra: pip install 'powerbot[report]'", file=sys.stderr)
        return 2
    out.mkdir(parents=True, exist_ok=True)
    summary = summarize(contents)
    write_summary(summary, out)
    truth = truth_path_for(log)
    figs = plot(contents, out, truth if truth.exists() else None)
    print(f"wrote {out / 'summary.md'}, {out / 'summary.json'} and "
          f"{len(figs)} figures in {out}", file=sys.stderr)
    return 0
