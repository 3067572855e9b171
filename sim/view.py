"""``powerbot view``: a live picture of a run, drawn from the JSON-lines logs as they grow.

Owns the subcommand (``HELP``, ``configure``, ``run``), :class:`Follower` (reads the complete
lines a growing file has gained since the last call; a file that does not exist yet is
waited for), :class:`ViewState` (what the picture shows, fed record by record) and
:class:`Renderer` (matplotlib; artists made once and updated per frame).

Inputs, each optional, so one tool serves a simulator, a daemon against a real robot (no
truth) and a recorded run:

* ``--truth PATH`` -- the simulator's truth log (``powerbot sim --truth-log``,
  ``sim.truthlog``): true footprint and heading, the true trail, laser rays of each scan;
* ``--field PATH`` -- the daemon's field log (``powerbot run --log``): odometry pose and trail,
  the controlled point P and its reference, sonar rays from the SIPs and laser rays from the
  0x60/0x61 packets it received (``rx`` records, decoded with ``arcos.packets``);
* ``--map FILE.map`` / ``--wall X0,Y0,X1,Y1`` -- the world (``sim.mapfile``).

Time: the field log's ``t``; truth ``t_s`` is moved onto it with the session's ``truth_t0_s``
(as ``powerbot report`` does). Live (default) draws the newest state ``--fps`` times a second
until interrupted (or ``--idle-exit S`` without new data); ``--replay`` reads the files whole
and plays them back at ``--speed`` 1 or 2 x their own time, or 0 = as fast as frames can be
drawn. ``--out-dir DIR`` writes every frame as ``frame-NNNNN.png`` (no display needed, Agg);
without it a window opens (any interactive matplotlib backend, ``MPLBACKEND`` chooses; with
no display that is one error line and exit 2). The window is blitted like the PNG frames:
shown once, then each frame restores the static background and draws the moving artists
(no full redraw per frame); a full render the toolkit does itself (resize, expose, toolbar
zoom) takes the new background. Between frames the window's event loop runs, so it stays
responsive; closing it ends the view, and a replay keeps its last frame until then. No port
is opened (a web backend, ``MPLBACKEND=WebAgg``, is held to 127.0.0.1).

Why matplotlib: it is already the ``report`` extra, draws the same figures headless (tests
and screenshots are PNG) and interactively, and redraws a few hundred artists in tens of
milliseconds, well inside a 10 Hz log period (``benchmarks/bench_view.py``).
"""

from __future__ import annotations

import argparse
import contextlib
import json
import math
import pathlib
import signal
import sys
import time
from collections import deque
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from types import FrameType
from typing import IO, TYPE_CHECKING, TypeAlias

from powerbot.arcos.codec import Decoder
from powerbot.arcos.jsontypes import JsonObject
from powerbot.arcos.packets import SimLaserPacket, Sip, decode_packet

from .errors import SimError
from .mapfile import MapError, load_map
from .world import Bumpers, SonarUnit, Wall, WorldError, parse_wall, sonar_layout

if TYPE_CHECKING:   # matplotlib is optional (powerbot[report]) and imported lazily
    from matplotlib.artist import Artist
    from matplotlib.axes import Axes
    from matplotlib.figure import Figure

__all__ = ["HELP", "Follower", "Renderer", "ViewError", "ViewState", "configure", "run"]

HELP = "live view of a run from its truth and/or field log (world, robot, rays, trail)"

#: trail length kept (points)
TRAIL = 5000
#: SIP sonar readings at this range or more are "no echo" and not drawn (m)
SONAR_MAX_M = 4.99
#: matplotlib backends that cannot open a window
_NON_INTERACTIVE = frozenset({"agg", "cairo", "pdf", "pgf", "ps", "svg", "template"})


class ViewError(SimError):
    """The view cannot run as asked (no window can open, ...)."""


class Follower:
    """The complete JSON lines a growing file has gained since the last :meth:`read`.

    A rotated field log (``PATH``, then ``PATH.1``, ``PATH.2`` ..., ``app.fieldlog``) is
    followed across its parts: once the next part exists, the current one is read to its end
    and the follower moves on."""

    def __init__(self, path: str | pathlib.Path) -> None:
        self.path = pathlib.Path(path)
        self._fh: IO[str] | None = None
        self._partial = ""
        self._part = 0
        self.records = 0

    def _part_path(self, part: int) -> pathlib.Path:
        return self.path if part == 0 else self.path.with_name(f"{self.path.name}.{part}")

    def read(self) -> list[JsonObject]:
        out = self._read_current()
        while self._part_path(self._part + 1).exists():
            out += self._read_current()         # the rest of the finished part
            if self._fh is not None:
                self._fh.close()
            self._fh, self._partial = None, ""
            self._part += 1
            out += self._read_current()
        return out

    def _read_current(self) -> list[JsonObject]:
        if self._fh is None:
            try:
                self._fh = self._part_path(self._part).open(encoding="utf-8", errors="replace")
            except FileNotFoundError:
                return []
        chunk = self._fh.read()
        if not chunk:
            return []
        text = self._partial + chunk
        lines = text.split("\n")
        self._partial = lines.pop()          # an unfinished last line waits for its end
        out = []
        for line in lines:
            try:
                rec = json.loads(line)
            except ValueError:
                continue
            if isinstance(rec, dict):
                out.append(rec)
        self.records += len(out)
        return out

    def close(self) -> None:
        if self._fh is not None:
            self._fh.close()


def _num(rec: JsonObject, *keys: str) -> tuple[float, ...] | None:
    vals = [rec.get(k) for k in keys]
    if all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in vals):
        return tuple(float(v) for v in vals)  # type: ignore[arg-type]  # all numbers (above)
    return None


@dataclass
class ViewState:
    """Everything the picture shows; :meth:`add_truth` / :meth:`add_field` feed it."""

    walls: list[Wall] = field(default_factory=list)
    bumpers: Bumpers = field(default_factory=Bumpers)
    sonar: tuple[SonarUnit, ...] = field(default_factory=lambda: sonar_layout("powerbot"))
    laser_x_m: float = 0.251
    truth_t0_s: float = 0.0
    #: where the odometry frame's origin lies in the map (x, y, th): the field log's session
    #: ``odometry_origin`` (``powerbot run --sim-map``) or ``--odom-origin``
    odom_origin: tuple[float, float, float] = (0.0, 0.0, 0.0)
    t: float = 0.0
    true_pose: tuple[float, float, float] | None = None
    true_trail: deque[tuple[float, float]] = field(default_factory=lambda: deque(maxlen=TRAIL))
    odom_pose: tuple[float, float, float] | None = None
    odom_trail: deque[tuple[float, float]] = field(default_factory=lambda: deque(maxlen=TRAIL))
    point: tuple[float, float] | None = None
    ref: tuple[float, float] | None = None
    ref_trail: deque[tuple[float, float]] = field(default_factory=lambda: deque(maxlen=TRAIL))
    sonar_m: dict[int, float] = field(default_factory=dict)
    laser_rays: list[tuple[float, float, float, float]] = field(default_factory=list)
    laser_source: str = ""
    newest_t: float = -math.inf
    _scan: list[int] = field(default_factory=list)
    _scan_total: int = 0
    _laser_cfg: dict[str, float] = field(default_factory=dict)

    # ------------------------------------------------------------------ truth log
    def add_truth(self, rec: JsonObject) -> None:
        p = _num(rec, "t_s", "x_a_m", "y_a_m", "phi_rad")
        if p is None:
            return
        t = p[0] + self.truth_t0_s
        self.t = max(self.t, t)
        self.newest_t = max(self.newest_t, t)
        self.true_pose = (p[1], p[2], p[3])
        if not self.true_trail or math.hypot(p[1] - self.true_trail[-1][0],
                                             p[2] - self.true_trail[-1][1]) > 0.005:
            self.true_trail.append((p[1], p[2]))
        las = rec.get("laser")
        if isinstance(las, dict):
            pose, rng = las.get("pose"), las.get("ranges_m")
            a0, da = las.get("start_rad"), las.get("increment_rad")
            lpose = ([float(v) for v in pose if isinstance(v, (int, float))]
                     if isinstance(pose, list) and len(pose) == 3 else [])
            if (len(lpose) == 3 and isinstance(rng, list)
                    and isinstance(a0, (int, float)) and isinstance(da, (int, float))):
                lx, ly, lth = lpose
                self.laser_rays = [(lx, ly, lx + r * math.cos(lth + a0 + i * da),
                                    ly + r * math.sin(lth + a0 + i * da))
                                   for i, r in enumerate(rng) if isinstance(r, (int, float))
                                   and r < 31.9]
                self.laser_source = "truth"

    # ------------------------------------------------------------------ field log
    def add_field(self, rec: JsonObject) -> None:
        ev = rec.get("event")
        if ev == "session":
            self._add_session(rec)
            return
        if ev == "tick":
            p = _num(rec, "t", "x", "y", "th")
            if p is None:
                return
            self.t = max(self.t, p[0])
            self.newest_t = max(self.newest_t, p[0])
            x, y = self._to_map(p[1], p[2])
            self.odom_pose = (x, y, p[3] + self.odom_origin[2])
            self.odom_trail.append((x, y))
            pt = _num(rec, "px", "py")
            self.point = None if pt is None else self._to_map(pt[0], pt[1])
            rf = _num(rec, "px_ref", "py_ref")
            if rf is not None:
                self.ref = self._to_map(rf[0], rf[1])
                self.ref_trail.append(self.ref)
            return
        hex_ = rec.get("hex")
        if ev == "rx" and isinstance(hex_, str):
            try:
                raw = bytes.fromhex(hex_)
            except ValueError:
                return
            for pkt in Decoder().feed(raw):
                d = decode_packet(pkt)
                if isinstance(d, Sip):
                    for num, rng in d.sonar:
                        self.sonar_m[num] = rng / 1000.0
                elif isinstance(d, SimLaserPacket):
                    self._laser_packet(d)

    def _add_session(self, rec: JsonObject) -> None:
        t0 = rec.get("truth_t0_s")
        if isinstance(t0, (int, float)):
            self.truth_t0_s = float(t0)
        ident = rec.get("identity")
        sub = ident.get("subclass") if isinstance(ident, dict) else None
        if isinstance(sub, str):
            self.sonar = sonar_layout(sub)
        las = rec.get("laser")
        if isinstance(las, dict):
            self._laser_cfg = {k: float(v) for k, v in las.items()
                               if isinstance(v, (int, float))}
        org = rec.get("odometry_origin")
        if isinstance(org, list):
            o = [float(v) for v in org if isinstance(v, (int, float))]
            if len(org) == 3 and len(o) == 3:
                self.odom_origin = (o[0], o[1], o[2])

    def _to_map(self, x: float, y: float) -> tuple[float, float]:
        ox, oy, oth = self.odom_origin
        c, s = math.cos(oth), math.sin(oth)
        return ox + c * x - s * y, oy + s * x + c * y

    def _laser_packet(self, p: SimLaserPacket) -> None:
        if p.first == 0:
            self._scan, self._scan_total = [], p.total
        if p.first != len(self._scan) or p.total != self._scan_total:
            self._scan = []
            return
        self._scan += p.ranges_mm
        if len(self._scan) != p.total or self.odom_pose is None:
            return
        if self.laser_source == "truth":
            self._scan = []
            return                              # the truth's own rays are better
        x, y, th = self.odom_pose
        n = len(self._scan)
        a0 = math.radians(self._laser_cfg.get("start_deg", -90.0))
        da = math.radians(self._laser_cfg.get("increment_deg", 180.0 / max(1, n - 1)))
        off = self._laser_cfg.get("x_m", self.laser_x_m)
        lx, ly = x + off * math.cos(th), y + off * math.sin(th)
        self.laser_rays = [(lx, ly, lx + mm / 1000 * math.cos(th + a0 + i * da),
                            ly + mm / 1000 * math.sin(th + a0 + i * da))
                           for i, mm in enumerate(self._scan) if mm < 31_900]
        self.laser_source = "field"
        self._scan = []

    # ------------------------------------------------------------------ derived
    def footprint(self) -> list[tuple[float, float]] | None:
        """Corners of the true body rectangle (closed), world frame."""
        if self.true_pose is None:
            return None
        x, y, th = self.true_pose
        b = self.bumpers
        c, s = math.cos(th), math.sin(th)
        hw = b.width_m / 2
        pts = [(b.front_x_m, hw), (b.front_x_m, -hw), (b.rear_x_m, -hw), (b.rear_x_m, hw),
               (b.front_x_m, hw)]
        return [(x + c * px - s * py, y + s * px + c * py) for px, py in pts]

    def sonar_rays(self) -> list[tuple[float, float, float, float]]:
        """Sonar readings of the SIPs, drawn from the odometry pose (what the robot thinks)."""
        if self.odom_pose is None:
            return []
        x, y, th = self.odom_pose
        c, s = math.cos(th), math.sin(th)
        out = []
        for u in self.sonar:
            r = self.sonar_m.get(u.number)
            if u.placeholder or r is None or r >= SONAR_MAX_M:
                continue
            ox, oy = x + c * u.x_m - s * u.y_m, y + s * u.x_m + c * u.y_m
            a = th + u.heading_rad
            out.append((ox, oy, ox + r * math.cos(a), oy + r * math.sin(a)))
        return out


class Renderer:
    """One matplotlib figure; :meth:`draw` updates its artists from a :class:`ViewState`.

    Blitting: the static part (axes, grid, legend, walls) is rendered once into a background
    and restored each frame; only the moving artists (``animated=True``) are drawn on top. The
    background is re-rendered only when the view limits change (no map: the limits grow with
    the trail, in steps)."""

    fig: Figure
    ax: Axes
    dynamic: list[Artist]

    def __init__(self, state: ViewState, *, interactive: bool = False,
                 size_in: float = 7.0, dpi: float = 90.0) -> None:
        import matplotlib

        # a web backend (MPLBACKEND=WebAgg) serves the figure: on the loopback only
        matplotlib.rcParams["webagg.address"] = "127.0.0.1"
        if not interactive:
            matplotlib.use("Agg")
        try:
            import matplotlib.pyplot as plt
        except ImportError as exc:     # MPLBACKEND names a GUI toolkit that cannot load
            raise ViewError(f"no window can open: {exc}") from None
        from matplotlib.collections import LineCollection

        self.plt = plt
        self.interactive = interactive
        if interactive:
            backend = str(matplotlib.get_backend()).lower()
            if backend in _NON_INTERACTIVE:
                raise ViewError(f"no window can open: matplotlib's backend is {backend!r} "
                                "(no display?); expected an interactive one (set DISPLAY or "
                                "MPLBACKEND), or --out-dir DIR for PNG frames")
        # a known world sets the figure's shape (a wide map, a wide figure: no blank bands)
        xs = [v for w in state.walls for v in (w.x0, w.x1)]
        ys = [v for w in state.walls for v in (w.y0, w.y1)]
        aspect = 1.0
        if xs:
            aspect = min(1.5, max(0.5, (max(ys) - min(ys) + 1.0) / (max(xs) - min(xs) + 1.0)))
        try:
            self.fig, self.ax = plt.subplots(figsize=(size_in, size_in * aspect + 0.8),
                                             dpi=dpi)
        except ImportError as exc:     # the backend loads with the first figure
            raise ViewError(f"no window can open: {exc}") from None
        ax = self.ax
        ax.set_aspect("equal", adjustable="box")
        ax.grid(True, alpha=0.25)
        ax.set_xlabel("x (m)")
        ax.set_ylabel("y (m)")
        self.walls = LineCollection([((w.x0, w.y0), (w.x1, w.y1)) for w in state.walls],
                                    colors="0.2", linewidths=1.2, label="world")
        ax.add_collection(self.walls)
        self.laser = LineCollection([], colors="tab:red", linewidths=0.4, alpha=0.45,
                                    label="laser", animated=True)
        ax.add_collection(self.laser)
        self.sonar = LineCollection([], colors="tab:green", linewidths=0.9, alpha=0.7,
                                    label="sonar", animated=True)
        ax.add_collection(self.sonar)
        (self.true_trail,) = ax.plot([], [], "-", color="0.45", lw=1.0, label="true trail",
                                     animated=True)
        (self.odom_trail,) = ax.plot([], [], ":", color="tab:orange", lw=1.2,
                                     label="odometry trail", animated=True)
        (self.ref_trail,) = ax.plot([], [], "--", color="k", lw=0.8, label="reference",
                                    animated=True)
        (self.body,) = ax.plot([], [], "-", color="tab:blue", lw=1.8, label="true footprint",
                               animated=True)
        (self.heading,) = ax.plot([], [], "-", color="tab:blue", lw=2.5, animated=True)
        (self.odom,) = ax.plot([], [], "o", color="tab:orange", ms=5, label="odometry pose",
                               animated=True)
        (self.odom_dir,) = ax.plot([], [], "-", color="tab:orange", lw=1.5, animated=True)
        (self.point,) = ax.plot([], [], "o", color="tab:purple", ms=5, label="controlled P",
                                animated=True)
        (self.ref,) = ax.plot([], [], "x", color="k", ms=7, label="P reference", animated=True)
        self.clock = ax.text(0.01, 0.99, "", transform=ax.transAxes, va="top", fontsize=8,
                             family="monospace", animated=True)
        self.dynamic = [self.laser, self.sonar, self.true_trail, self.odom_trail,
                        self.ref_trail, self.body, self.heading, self.odom, self.odom_dir,
                        self.point, self.ref, self.clock]
        ax.legend(loc="upper right", fontsize=7, framealpha=0.8)
        ax.set_title("powerbot view")
        self.fig.tight_layout()
        self._background: object | None = None
        self.fig.canvas.mpl_connect("resize_event", self._invalidate)
        # any full render (ours, or the GUI's after a resize, an expose, a toolbar zoom)
        # takes the new static background and puts the moving artists back on it
        self.fig.canvas.mpl_connect("draw_event", self._on_draw)
        self._limits: tuple[float, float, float, float] | None = None
        self._fixed = bool(xs)
        if xs:
            self._set_limits((min(xs) - 0.5, max(xs) + 0.5, min(ys) - 0.5, max(ys) + 0.5))
        self.frames = 0
        if interactive:
            manager = self.fig.canvas.manager
            if manager is not None:
                manager.set_window_title("powerbot view")
            plt.show(block=False)
            self.fig.canvas.flush_events()

    def _invalidate(self, _event: object = None) -> None:
        """A resized window: render the static background again on the next frame."""
        self._background = None

    def _on_draw(self, _event: object = None) -> None:
        canvas = self.fig.canvas
        # Agg canvases (every backend that blits) have this; FigureCanvasBase doesn't
        self._background = canvas.copy_from_bbox(self.fig.bbox)  # type: ignore[attr-defined]
        for a in self.dynamic:
            self.ax.draw_artist(a)

    def _set_limits(self, lim: tuple[float, float, float, float]) -> None:
        if lim != self._limits:
            self._limits = lim
            self.ax.set_xlim(lim[0], lim[1])
            self.ax.set_ylim(lim[2], lim[3])
            self._background = None

    def draw(self, state: ViewState) -> None:
        self.laser.set_segments([((a, b), (c, d)) for a, b, c, d in state.laser_rays])
        self.sonar.set_segments([((a, b), (c, d)) for a, b, c, d in state.sonar_rays()])
        for line, pts in ((self.true_trail, state.true_trail), (self.odom_trail, state.odom_trail),
                          (self.ref_trail, state.ref_trail)):
            line.set_data([p[0] for p in pts], [p[1] for p in pts])
        fp = state.footprint()
        if fp is not None and state.true_pose is not None:
            x, y, th = state.true_pose
            self.body.set_data([p[0] for p in fp], [p[1] for p in fp])
            L = state.bumpers.front_x_m + 0.25
            self.heading.set_data([x, x + L * math.cos(th)], [y, y + L * math.sin(th)])
        if state.odom_pose is not None:
            x, y, th = state.odom_pose
            self.odom.set_data([x], [y])
            self.odom_dir.set_data([x, x + 0.4 * math.cos(th)], [y, y + 0.4 * math.sin(th)])
        self.point.set_data(*(([state.point[0]], [state.point[1]]) if state.point else ([], [])))
        self.ref.set_data(*(([state.ref[0]], [state.ref[1]]) if state.ref else ([], [])))
        if not self._fixed:
            self._autoscale(state)
        self.clock.set_text(f"t = {state.t:7.2f} s" + (
            f"  laser {len(state.laser_rays)} rays ({state.laser_source})"
            if state.laser_rays else ""))
        canvas = self.fig.canvas
        if self._background is None:
            canvas.draw()                     # the static part; _on_draw keeps it
        # Agg canvases (every backend that blits) have this; FigureCanvasBase doesn't
        canvas.restore_region(self._background)  # type: ignore[attr-defined]
        for a in self.dynamic:
            self.ax.draw_artist(a)
        canvas.blit(self.fig.bbox)
        self.frames += 1

    def _autoscale(self, state: ViewState) -> None:
        pts = list(state.true_trail) + list(state.odom_trail) + list(state.ref_trail)
        pts += [(c, d) for _, _, c, d in state.laser_rays]
        if not pts:
            return
        xs, ys = [p[0] for p in pts], [p[1] for p in pts]
        lim = self._limits
        if lim is not None and lim[0] <= min(xs) and max(xs) <= lim[1] and lim[2] <= min(ys) \
                and max(ys) <= lim[3]:
            return                            # still inside: keep the background
        step = 2.0                            # grow in 2 m steps, so re-renders stay rare
        span = math.ceil((max(max(xs) - min(xs), max(ys) - min(ys), 2.0) / 2 + 1.0) / step) \
            * step
        cx = round((max(xs) + min(xs)) / 2 / step) * step
        cy = round((max(ys) + min(ys)) / 2 / step) * step
        self._set_limits((cx - span, cx + span, cy - span, cy + span))

    def save(self, path: pathlib.Path) -> None:
        """The current frame (the blitted canvas buffer) as an RGB PNG (fast zlib level:
        the encoding is most of a headless frame's cost)."""
        import numpy as np
        from PIL import Image

        buf = self.fig.canvas.buffer_rgba()  # type: ignore[attr-defined]  # an Agg canvas
        Image.fromarray(np.asarray(buf)[:, :, :3]).save(path, format="PNG", compress_level=1)

    def show(self) -> None:
        """Put the blitted frame on the screen (the window's pending events are handled;
        no full redraw, which ``plt.pause`` would force every frame)."""
        self.fig.canvas.flush_events()

    @property
    def closed(self) -> bool:
        """The window was closed (never, headless)."""
        return self.interactive and not self.plt.fignum_exists(self.fig.number)

    def wait(self, seconds: float) -> None:
        """Let ``seconds`` pass: with a window, in its event loop (it stays responsive)."""
        if seconds <= 0:
            return
        if self.interactive and not self.closed:
            self.fig.canvas.start_event_loop(seconds)
        else:
            time.sleep(seconds)

    def close(self) -> None:
        self.plt.close(self.fig)


# ---------------------------------------------------------------------- CLI


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--truth", metavar="TRUTH.jsonl",
                        help="simulator truth log (powerbot sim --truth-log)")
    parser.add_argument("--field", metavar="LOG.jsonl", help="daemon field log (powerbot run "
                        "--log)")
    parser.add_argument("--map", metavar="FILE.map", help="ARIA map to draw as the world")
    parser.add_argument("--wall", action="append", default=[], metavar="X0,Y0,X1,Y1",
                        help="a wall segment to draw (metres; repeatable)")
    parser.add_argument("--odom-origin", type=_origin, default=None,
                        metavar="X_M,Y_M,TH_DEG",
                        help="where odometry 0,0,0 lies in the map (default: the field log's "
                             "session, else 0,0,0; for powerbot sim --map it is the RobotHome)")
    parser.add_argument("--replay", action="store_true",
                        help="play recorded logs back instead of following them live")
    parser.add_argument("--speed", type=float, default=1.0, choices=[0.0, 1.0, 2.0],
                        help="replay speed: 1, 2 (x log time) or 0 = as fast as possible")
    parser.add_argument("--fps", type=float, default=10.0, help="frames per second (default "
                        "10)")
    parser.add_argument("--out-dir", metavar="DIR",
                        help="write frames as PNG into DIR (headless) instead of a window")
    parser.add_argument("--idle-exit", type=float, default=None, metavar="S",
                        help="live: stop after S seconds without new records")
    parser.add_argument("--max-frames", type=int, default=None, metavar="N",
                        help="stop after N frames")


def _origin(text: str) -> tuple[float, float, float]:
    try:
        x, y, th = (float(v) for v in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"expected X_M,Y_M,TH_DEG (three numbers), found {text!r}") from None
    return x, y, math.radians(th)


class _FixedOrigin(ViewState):
    """A state whose odometry origin the command line fixed (the session cannot move it)."""

    def add_field(self, rec: JsonObject) -> None:
        keep = self.odom_origin
        super().add_field(rec)
        self.odom_origin = keep


def _state(args: argparse.Namespace) -> ViewState:
    walls: list[Wall] = []
    if args.map:
        walls += load_map(args.map).walls()
    walls += [parse_wall(w) for w in args.wall]
    if args.odom_origin is not None:
        return _FixedOrigin(walls=walls, odom_origin=args.odom_origin)
    return ViewState(walls=walls)


def _stream(follower: Follower | None) -> list[JsonObject]:
    return follower.read() if follower is not None else []


def _replay_events(truth: list[JsonObject], fieldlog: list[JsonObject],
                   t0: float) -> Iterator[tuple[float, str, JsonObject]]:
    """Both logs merged in log time (field ``t``; truth ``t_s + truth_t0_s``); records
    without a time (header, session) come first."""
    ev: list[tuple[float, int, str, JsonObject]] = []
    for k, r in enumerate(fieldlog):
        t = r.get("t")
        ev.append((float(t) if isinstance(t, (int, float)) else -math.inf, k, "field", r))
    for k, r in enumerate(truth):
        t = r.get("t_s")
        ev.append((float(t) + t0 if isinstance(t, (int, float)) else -math.inf,
                   len(fieldlog) + k, "truth", r))
    ev.sort(key=lambda e: (e[0], e[1]))
    for t, _, kind, r in ev:
        yield t, kind, r


def _arg_error(args: argparse.Namespace) -> str | None:
    """What is wrong with the options (one line), or None."""
    if args.truth is None and args.field is None:
        return "expected --truth and/or --field, found neither"
    if not args.fps > 0:
        return f"--fps: expected > 0, found {args.fps}"
    for opt, path in (("--truth", args.truth), ("--field", args.field)):
        if args.replay and path is not None and not pathlib.Path(path).is_file():
            return f"{opt} {path}: expected a log file, found none"
    return None


def run(args: argparse.Namespace) -> int:
    error = _arg_error(args)
    if error is None:
        try:
            state = _state(args)
        except (MapError, WorldError) as exc:
            error = str(exc)
    if error is not None:
        print(f"powerbot view: {error}", file=sys.stderr)
        return 2
    out_dir = pathlib.Path(args.out_dir) if args.out_dir else None
    if out_dir is not None:
        out_dir.mkdir(parents=True, exist_ok=True)
    try:
        renderer = Renderer(state, interactive=out_dir is None)
    except ImportError as exc:
        print(f"powerbot view: matplotlib is needed (pip install 'powerbot[report]'): {exc}",
              file=sys.stderr)
        return 2
    except ViewError as exc:
        print(f"powerbot view: {exc}", file=sys.stderr)
        return 2
    stats: dict[str, float] = {"frames": 0, "records": 0, "max_lag_s": 0.0}
    stop: list[int] = []
    def frame() -> bool:
        """Draw one frame; True when the view should stop (frame limit, window closed,
        Ctrl-C)."""
        if stop or renderer.closed:
            return True
        renderer.draw(state)
        if out_dir is not None:
            renderer.save(out_dir / f"frame-{renderer.frames:05d}.png")
        else:
            renderer.show()
        stats["frames"] = renderer.frames
        return args.max_frames is not None and renderer.frames >= args.max_frames

    period = 1.0 / args.fps
    previous = _stop_on_signals(stop)
    try:
        if args.replay:
            _replay(args, state, frame, period, stats, renderer.wait)
            # a window keeps the last frame until it is closed (or Ctrl-C)
            while (args.max_frames is None and renderer.interactive and not renderer.closed
                   and not stop):
                renderer.wait(0.1)
        else:
            _live(args, state, frame, period, stats, renderer.wait)
    except KeyboardInterrupt:
        pass
    finally:
        renderer.close()
        for sig, handler in previous.items():
            signal.signal(sig, handler)
    print(json.dumps({"event": "view_done", **stats}), flush=True)
    return 0


#: what ``signal.signal`` returns and takes: a handler, SIG_DFL / SIG_IGN, or None
_Handler: TypeAlias = "Callable[[int, FrameType | None], object] | int | None"


def _stop_on_signals(stop: list[int]) -> dict[int, _Handler]:
    """Ctrl-C and SIGTERM append to ``stop`` (the loops end at their next frame) instead of
    raising KeyboardInterrupt, which a window toolkit's callback would report and swallow.
    Returns the handlers replaced (none off the main thread, where the defaults stay)."""
    previous: dict[int, _Handler] = {}
    for sig in (signal.SIGINT, signal.SIGTERM):
        with contextlib.suppress(ValueError):
            previous[sig] = signal.signal(sig, lambda signum, _frame: stop.append(signum))
    return previous


def _load_all(path: str | None) -> list[JsonObject]:
    if path is None:
        return []
    f = Follower(path)
    try:
        return f.read()
    finally:
        f.close()


def _replay(args: argparse.Namespace, state: ViewState, frame: Callable[[], bool],
            period: float, stats: dict[str, float], wait: Callable[[float], None]) -> None:
    fieldlog = _load_all(args.field)
    truth = _load_all(args.truth)
    t0 = next((float(v) for r in fieldlog if r.get("event") == "session"
               for v in (r.get("truth_t0_s"),) if isinstance(v, (int, float))), 0.0)
    state.truth_t0_s = t0
    events = list(_replay_events(truth, fieldlog, t0))
    timed = [e for e in events if math.isfinite(e[0])]
    if not timed:
        for _, kind, r in events:
            (state.add_field if kind == "field" else state.add_truth)(r)
        frame()
        return
    start_t = timed[0][0]
    wall0 = time.monotonic()
    next_frame = start_t
    for t, kind, r in events:
        if math.isfinite(t) and t >= next_frame - 1e-9:
            if frame():
                return
            next_frame = start_t + (math.floor((t - start_t) / period + 1e-9) + 1) * period
            if args.speed > 0:
                due = wall0 + (t - start_t) / args.speed
                wait(due - time.monotonic())
        (state.add_field if kind == "field" else state.add_truth)(r)
        stats["records"] += 1
    frame()


def _live(args: argparse.Namespace, state: ViewState, frame: Callable[[], bool],
          period: float, stats: dict[str, float], wait: Callable[[float], None]) -> None:
    truth = Follower(args.truth) if args.truth else None
    fieldlog = Follower(args.field) if args.field else None
    last_new = time.monotonic()
    lags: list[float] = []
    try:
        while True:
            tick = time.monotonic()
            got = 0
            for rec in _stream(fieldlog):      # the session record sets truth_t0_s first
                state.add_field(rec)
                got += 1
            for rec in _stream(truth):
                state.add_truth(rec)
                got += 1
            stats["records"] += got
            if got:
                last_new = tick
            if frame():
                return
            # lag: the time from reading the newest records to their frame being out (the
            # first frame also renders the static background once, so it is kept apart)
            lag = time.monotonic() - tick
            if stats["frames"] == 1:
                stats["first_frame_s"] = round(lag, 4)
            else:
                stats["max_lag_s"] = max(stats["max_lag_s"], round(lag, 4))
                lags.append(lag)
                stats["p95_lag_s"] = round(sorted(lags)[int(0.95 * (len(lags) - 1))], 4)
            if args.idle_exit is not None and time.monotonic() - last_new > args.idle_exit:
                return
            wait(period - (time.monotonic() - tick))
    finally:
        for f in (truth, fieldlog):
            if f is not None:
                f.close()
