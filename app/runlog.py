"""What one ``powerbot run`` writes: its field-log records on the log's time axis, the console
copies of its warnings, the progress line, and the counters of its ``summary``.

Log time ``t`` is the daemon's clock minus the run's start (:meth:`RunLog.start`); a tick is
placed by the clock time it carries (``TickRecord.clock_s``). Packets are named by what their
sender called them (``rx``: the ``PacketType``; ``tx``: ``Send.what`` through
``arcos.constants.send_label``), and hex-encoded only when the log records packets.

Imports: ``app.fieldlog``, ``arcos``, ``control.records``, stdlib, structlog.
"""

from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Callable, Mapping
from typing import TYPE_CHECKING

import structlog

from powerbot.app.exits import Outcome
from powerbot.app.fieldlog import FieldLog, TrackStats
from powerbot.arcos.client import ArcosClient
from powerbot.arcos.clock import Clock
from powerbot.arcos.codec import Packet
from powerbot.arcos.constants import packet_type_name, send_label
from powerbot.control.records import LoopSummary, TickRecord

if TYPE_CHECKING:
    from _typeshed import DataclassInstance

__all__ = ["RunLog", "dataclass_fields"]

log = structlog.get_logger("powerbot.app.daemon")


def dataclass_fields(obj: DataclassInstance | None) -> dict[str, object] | None:
    """A dataclass's fields, one level deep (``None`` stays ``None``)."""
    if obj is None:
        return None
    return {f.name: getattr(obj, f.name) for f in dataclasses.fields(obj)}


def _finite(x: float, ndigits: int) -> float | None:
    return round(x, ndigits) if math.isfinite(x) else None


class RunLog:
    """The records of one run.

    Args:
        clock: the daemon's clock (log time is measured on it).
        fieldlog: where records go (``None``: warnings and faults to the console only).
        settle_s: the summary's convergence window starts at this reference time.
        progress: called with a one-line status now and then (``None``: silent).
        total_s: the run's length for the progress line (None: open-ended).
    """

    def __init__(self, clock: Clock, fieldlog: FieldLog | None, settle_s: float,
                 progress: Callable[[str], None] | None = None,
                 total_s: float | None = None) -> None:
        self.clock = clock
        self.fieldlog = fieldlog
        self.progress = progress
        self.total_s = total_s
        self.t_start = 0.0
        self.stats = TrackStats(settle_s)
        #: decoder rejections over the run, by reason; ``_rej_seen``: the current client's
        self.rx_rejected: dict[str, int] = {}
        self._rej_seen: dict[str, int] = {}
        #: the last tick of the current loop run (None: none yet), its clamps, pose, error
        self.last_tick: int | None = None
        self._last_clamps: tuple[str, ...] = ()
        self.last_pose: tuple[float, float, float] | None = None
        self.last_e: float | None = None
        self.t_ref = 0.0          # reference time reached (s)
        self._progress_next = 0.0
        #: the summary's counters, kept by the daemon
        self.link_up = False
        self.reconnects = 0
        self.overruns = 0
        self.clamps = 0
        self.time_without_link_s = 0.0
        self._wall0, self._cpu0 = time.time(), time.process_time()

    def start(self) -> None:
        self.t_start = self.clock.now()
        self._wall0, self._cpu0 = time.time(), time.process_time()

    @property
    def failed(self) -> bool:
        """The field log can no longer be written."""
        return self.fieldlog is not None and self.fieldlog.error is not None

    def t(self, t: float | None = None) -> float:
        """Log time of clock time ``t`` (now when None), s, rounded to the microsecond."""
        return round((self.clock.now() if t is None else t) - self.t_start, 6)

    # ------------------------------------------------------------------ packets
    def on_rx(self, pkt: Packet, t: float) -> None:
        if self.fieldlog is not None and self.fieldlog.packets:  # names and hex only if wanted
            self.fieldlog.rx(self.t(t), pkt.raw, packet_type_name(pkt.type))

    def on_tx(self, data: bytes, t: float, what: str) -> None:
        if self.fieldlog is not None and self.fieldlog.packets:
            self.fieldlog.tx(self.t(t), data, send_label(what))

    # ------------------------------------------------------------------ events
    def warn(self, kind: str, message: str, **kw: object) -> None:
        if self.fieldlog is not None:
            self.fieldlog.warning(kind, message, t=self.t(), **kw)
        else:
            log.warning(message, kind=kind, **kw)

    def fault(self, kind: str, message: str, **kw: object) -> None:
        if self.fieldlog is not None:
            self.fieldlog.fault(kind, message, t=self.t(), **kw)
        else:
            log.error(message, kind=kind, **kw)

    def warning(self, w: tuple[str, str, Mapping[str, object]] | None) -> None:
        """A ``(kind, message, fields)`` warning (``app.runchecks``), if there is one."""
        if w is not None:
            self.warn(w[0], w[1], **w[2])

    def say(self, text: str) -> None:
        if self.progress is not None:
            self.progress(text)

    def stale(self, holding: bool, age_s: float, stale_stop_s: float) -> None:
        """The loop's stale-pose hold began (``holding``) or ended."""
        if holding:
            self.warn("stale_state", f"newest SIP is {age_s:.2f} s old (link.stale_stop_s = "
                      f"{stale_stop_s}): commanding zero until SIPs return",
                      age_s=round(age_s, 6))
        else:
            self.warn("fresh_state", "SIPs are back: controller reset from fresh state")

    def session(self, client: ArcosClient, *, version: str, config: Mapping[str, object],
                frame: Mapping[str, float] | None, extra: Mapping[str, object],
                latency: Mapping[str, object]) -> None:
        """The ``session`` record of the first connection: the robot's identity, CONFIG and
        parameters, the reference's frame, ``extra`` (whose ``truth_t0_clock``, the clock
        time of the truth log's 0, is written as log time ``truth_t0_s``), ``latency``."""
        if self.fieldlog is None:
            return
        more = dict(extra)
        t0 = more.pop("truth_t0_clock", None)
        if isinstance(t0, (int, float)):
            more["truth_t0_s"] = round(t0 - self.t_start, 6)
        more["latency"] = dict(latency)
        self.fieldlog.session(version=version, config=config,
                              identity=dataclass_fields(client.identity),
                              robot_config=dataclass_fields(client.config),
                              params=dataclass_fields(client.params), frame=frame, **more)

    # ------------------------------------------------------------------ rejections
    def account_rejections(self, client: ArcosClient) -> dict[str, int]:
        """Add what ``client``'s decoder rejected since the last look to the run's count;
        returns those new rejections, by reason."""
        rej, seen = client.stats.rx_rejected, self._rej_seen
        new = {k: n - seen.get(k, 0) for k, n in rej.items() if n > seen.get(k, 0)}
        for k, n in new.items():
            self.rx_rejected[k] = self.rx_rejected.get(k, 0) + n
        self._rej_seen = dict(rej)
        return new

    def new_client(self, client: ArcosClient) -> None:
        """A new connection: its decoder counts from zero (handshake rejections count)."""
        self._rej_seen = {}
        self.account_rejections(client)

    def _check_rejections(self, client: ArcosClient) -> None:
        new = self.account_rejections(client)
        if new:
            self.warn("bad_packet", "decoder rejected input: " +
                      ", ".join(f"{k} +{n}" for k, n in new.items()), rejected=new)

    # ------------------------------------------------------------------ ticks
    def tick(self, rec: TickRecord, t_ref: float, client: ArcosClient | None,
             extra: Mapping[str, float | None] | None = None) -> None:
        """One tick at reference time ``t_ref``: the ``tick`` record (``extra`` after its
        fields), an ``overrun`` warning after skipped slots, a ``clamp`` warning when the
        clamps change, the decoder's new rejections every 10 ticks, the progress line."""
        t = round(rec.clock_s - self.t_start, 6)
        self.t_ref = t_ref
        self.stats.add(t_ref, rec.e_track)
        self.last_pose = (rec.x, rec.y, rec.th)
        self.last_e = rec.e_track
        flog = self.fieldlog
        if flog is not None:
            d = rec.json_fields()
            d["t"] = t
            d["t_ref"] = round(t_ref, 6)
            if extra:
                d.update(extra)
            flog.tick(d)
            if self.last_tick is not None and rec.tick > self.last_tick + 1:
                flog.warning("overrun", f"skipped {rec.tick - self.last_tick - 1} "
                             "tick(s) after an overrun", t=t, tick=rec.tick)
            if rec.clamps != self._last_clamps:
                if rec.clamps:
                    flog.warning("clamp", "command clamped: " + ", ".join(rec.clamps),
                                 t=t, clamps=list(rec.clamps), v_req=rec.v_req,
                                 w_req=rec.w_req, v_cmd=rec.v_cmd, w_cmd=rec.w_cmd)
                self._last_clamps = rec.clamps
            if client is not None and rec.tick % 10 == 0:
                self._check_rejections(client)
        self.last_tick = rec.tick
        if self.progress is not None and t >= self._progress_next:
            self._progress_next = t + 0.5
            self.say(self.progress_line())

    def progress_line(self) -> str:
        total = self.total_s
        tot = f"/{total:.1f}" if total is not None else ""
        e = f"{self.last_e:.3f} m" if self.last_e is not None else "—"
        return (f"t {self.t_ref:6.1f}{tot} s  e_track {e}  link "
                f"{'up' if self.link_up else 'DOWN'}  reconnects {self.reconnects}")

    # ------------------------------------------------------------------ the end
    def account_loop(self, summary: LoopSummary | None, client: ArcosClient | None) -> None:
        """A loop run ended: its overruns and clamps, and the client's own clamps."""
        if summary is not None:
            self.overruns += summary.overruns
            self.clamps += summary.clamps_total
        if client is not None:
            self.clamps += sum(client.stats.clamps.values())

    def summary(self, outcome: Outcome, *, gains: Mapping[str, object],
                latency: Mapping[str, object]) -> None:
        """The ``summary`` record (docs/log-format.md), also kept as ``outcome.summary``."""
        st = self.stats
        outcome.summary = {
            "exit": outcome.exit, "ticks": st.ticks, "overruns": self.overruns,
            "clamps": self.clamps, "reconnects": self.reconnects,
            "time_without_link_s": round(self.time_without_link_s, 6),
            "rmse_track": st.rmse_track, "max_track": st.max_track, "settle_s": st.settle_s,
            "window_ticks": st.window_ticks, "rx_rejected": dict(self.rx_rejected),
            "duration_s": round(self.clock.now() - self.t_start, 6),
            "t_ref_end": round(self.t_ref, 6),
            "wall_s": round(time.time() - self._wall0, 6),
            "cpu_s": round(time.process_time() - self._cpu0, 6),
            "message": outcome.message, "gains": dict(gains), "latency": dict(latency),
        }
        if self.fieldlog is not None:
            self.fieldlog.summary(**outcome.summary)

    @staticmethod
    def compensator_fields(identified_delay_s: float, horizon_s: float, sip_age_s: float
                           ) -> dict[str, float | None]:
        """The latency compensator's ``delay_s``, ``horizon_s`` and ``sip_age_s`` of a tick
        record."""
        return {"delay_s": _finite(identified_delay_s, 4), "horizon_s": _finite(horizon_s, 4),
                "sip_age_s": _finite(sip_age_s, 4)}
