"""Loop timing in real time against the simulated PowerBot over a pty (issue 4).

Starts ``powerbot sim`` as a child process (a real pty, real bytes, the real-time server),
connects an ``ArcosClient`` on ``MonotonicClock`` and runs ``ControlLoop`` with the Kanayama
controller on the compact seed circle (R 3.1 m, 0.3 m/s) and the SIP's velocities. Prints,
per configuration:

- ``period jitter``: |actual period - T| / T between consecutive ticks (median, p99, max);
- ``start lateness``: tick start - deadline, / T (scheduler wake-up + waiting for a SIP);
- ``SIP-to-command latency``: from the client reading a SIP to the command's ``write()``
  returning, for ticks that used a fresh SIP, in ms (the loop's own ``TickRecord.latency``,
  cross-checked against the client's ``on_rx``/``on_tx`` hook timestamps);
- ``compute``: tick start to command written, ms;
- overruns / skipped slots / stale ticks.

Configurations: 10 Hz loop on 10 Hz SIPs; 50 Hz loop on 50 Hz SIPs (``--sip-cycle 0.02``);
50 Hz loop on 10 Hz SIPs (4 ticks in 5 reuse the state); 10 Hz with ``sip_phase_s = 0``.
The loop's grid sits ``sip_phase_s`` (default 2 ms) after the SIPs, so with the default the
SIP-to-command latency includes those 2 ms by design; the ``phase0`` run shows the rest. ~12 s
each; set ``POWERBOT_BENCH_LOOP_S`` to change. Run: ``.venv/bin/python -m benchmarks loop``.
"""

from __future__ import annotations

import json
import os
import select
import signal
import subprocess
import sys
import time
from dataclasses import dataclass

DURATION_S = float(os.environ.get("POWERBOT_BENCH_LOOP_S", "12"))
CONFIGS = (  # (label, loop period, SIP cycle, sip_phase_s)
    ("10Hz", 0.1, 0.1, 0.002),
    ("50Hz", 0.02, 0.02, 0.002),
    ("50Hz-on-10Hz-SIP", 0.02, 0.1, 0.002),
    ("10Hz-phase0", 0.1, 0.1, 0.0),
)
SIP_TYPES = (0x32, 0x33)


@dataclass
class _Hooks:
    last_sip_rx: float | None = None
    sip_rx: list[float] | None = None
    tx: list[float] | None = None

    def __post_init__(self) -> None:
        self.sip_rx, self.tx = [], []

    def on_rx(self, pkt, t: float) -> None:
        if pkt.type in SIP_TYPES:
            self.sip_rx.append(t)

    def on_tx(self, data: bytes, t: float, what: str) -> None:
        self.tx.append(t)


def _start_sim(sip_cycle_s: float) -> tuple[subprocess.Popen, str]:
    cmd = [sys.executable, "-m", "powerbot.app.cli", "sim", "--sip-cycle", str(sip_cycle_s),
           "--sonar-per-sip", "0", "--pose", "0.5,3.06,225"]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
    deadline = time.monotonic() + 20.0
    while time.monotonic() < deadline:
        r, _, _ = select.select([proc.stdout], [], [], 0.5)
        if r:
            line = proc.stdout.readline()
            if not line:
                break
            try:
                msg = json.loads(line)
            except ValueError:
                continue
            if msg.get("event") == "ready" and msg.get("pty"):
                return proc, msg["pty"]
        if proc.poll() is not None:
            break
    proc.kill()
    raise RuntimeError("powerbot sim did not report a ready pty within 20 s")


def _stop_sim(proc: subprocess.Popen) -> None:
    if proc.poll() is None:
        proc.send_signal(signal.SIGINT)
        try:
            proc.wait(5.0)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(5.0)


def _pct(values: list[float], q: float) -> float:
    from powerbot.control.records import percentile

    return percentile(sorted(values), q)


def _run_one(label: str, period_s: float, sip_cycle_s: float, phase_s: float) -> None:
    import structlog

    from powerbot.arcos.client import ArcosClient
    from powerbot.arcos.clock import MonotonicClock
    from powerbot.control.kanayama import KanayamaController
    from powerbot.control.loop import ControlLoop
    from powerbot.control.references import seed000_circle_compact
    from powerbot.control.velocity import make_velocity_source
    from powerbot.model.robot import preset

    structlog.configure(wrapper_class=structlog.make_filtering_bound_logger(40))  # errors only
    params = preset("default")
    proc, pty = _start_sim(sip_cycle_s)
    hooks = _Hooks()
    clock = MonotonicClock()
    records = []
    try:
        client = ArcosClient.open(pty, clock=clock, on_rx=hooks.on_rx, on_tx=hooks.on_tx)
        with client:
            client.connect(timeout_s=10.0)
            client.enable_motors(True)
            client.poll(0.3)
            limits = client.limits
            ctrl = KanayamaController(limits=limits, wheel_radius_m=params.wheel_radius_m,
                                      half_track_m=params.half_track_m)
            st = client.state
            ref = _OdometryStart(seed000_circle_compact(duration_s=DURATION_S + 5.0),
                                 (st.x_m, st.y_m, st.th_rad))
            source = make_velocity_source("sip", wheel_radius_m=params.wheel_radius_m,
                                          half_track_m=params.half_track_m)
            tx_before = len(hooks.tx)
            loop = ControlLoop(clock, client, ctrl, ref, source, period_s=period_s,
                               sip_phase_s=phase_s, on_record=records.append,
                               convergence_s=0.0)
            summary = loop.run(duration_s=DURATION_S)
            tx_during = hooks.tx[tx_before:]
    finally:
        _stop_sim(proc)
    T = period_s
    jit = summary.jitter.scaled(1.0 / T)
    late = summary.late.scaled(1.0 / T)
    fresh = [r for r in records if r.fresh]
    lat = [r.latency * 1e3 for r in fresh]
    # hook cross-check: each command write minus the last SIP read before it
    import bisect

    hook_lat = []
    sip_rx, tx = hooks.sip_rx, tx_during
    for t_tx in tx:
        i = bisect.bisect_right(sip_rx, t_tx) - 1
        if i >= 0:
            hook_lat.append((t_tx - sip_rx[i]) * 1e3)
    comp = summary.compute.scaled(1e3)
    p = f"loop {label}"
    print(f"{p} ticks: {summary.ticks} count (T {T * 1e3:.0f} ms, SIP {sip_cycle_s * 1e3:.0f} ms, "
          f"phase {phase_s * 1e3:.0f} ms)")
    print(f"{p} period jitter median: {jit.median:.4f} of T")
    print(f"{p} period jitter p99: {jit.p99:.4f} of T")
    print(f"{p} period jitter max: {jit.max:.4f} of T")
    print(f"{p} start lateness median: {late.median:.4f} of T")
    print(f"{p} start lateness p99: {late.p99:.4f} of T")
    print(f"{p} start lateness max: {late.max:.4f} of T")
    if lat:
        print(f"{p} SIP-to-command latency median: {_pct(lat, 50):.3f} ms")
        print(f"{p} SIP-to-command latency p99: {_pct(lat, 99):.3f} ms")
        print(f"{p} SIP-to-command latency max: {max(lat):.3f} ms")
    if hook_lat and sip_cycle_s == period_s:
        print(f"{p} SIP-to-write latency (rx/tx hooks) median: {_pct(hook_lat, 50):.3f} ms")
    print(f"{p} compute median: {comp.median:.3f} ms")
    print(f"{p} compute p99: {comp.p99:.3f} ms")
    print(f"{p} compute max: {comp.max:.3f} ms")
    print(f"{p} overruns: {summary.overruns} count")
    print(f"{p} skipped: {summary.skipped} count")
    print(f"{p} stale ticks: {summary.stale_ticks} count")
    print(f"{p} tracking rmse (whole run, incl. transient): "
          f"{summary.rmse_track_all * 1e3:.1f} mm", flush=True)


class _OdometryStart:
    """The compact circle, moved so it starts at the robot's first odometry pose."""

    def __init__(self, ref, odo_pose) -> None:
        import math

        self.ref = ref
        self.duration_s = ref.duration_s
        wx, wy, wth = ref.initial_pose.axle()
        self.dth = odo_pose[2] - wth
        c, s = math.cos(self.dth), math.sin(self.dth)
        self.c, self.s = c, s
        self.dx = odo_pose[0] - (c * wx - s * wy)
        self.dy = odo_pose[1] - (s * wx + c * wy)

    def _v(self, x: float, y: float) -> tuple[float, float]:
        return self.c * x - self.s * y, self.s * x + self.c * y

    def sample(self, t: float):
        from powerbot.arcos.angles import wrap_angle

        r = self.ref.sample(t)
        x, y = self._v(r.x_m, r.y_m)
        vx, vy = self._v(r.vx_m_s, r.vy_m_s)
        ax, ay = self._v(r.ax_m_s2, r.ay_m_s2)
        th = wrap_angle(r.th_rad + self.dth)
        return type(r)(t=r.t, x_m=x + self.dx, y_m=y + self.dy, vx_m_s=vx, vy_m_s=vy,
                       ax_m_s2=ax, ay_m_s2=ay, th_rad=th, v_m_s=r.v_m_s, w_rad_s=r.w_rad_s,
                       finished=r.finished)


def main() -> None:
    try:
        import powerbot.arcos.client
        import powerbot.sim.serve  # noqa: F401 - are they in this build?
    except ImportError as exc:
        print(f"loop: skipped ({exc}): needs arcos.client and sim.serve")
        return
    for label, period, sip, phase in CONFIGS:
        try:
            _run_one(label, period, sip, phase)
        except (RuntimeError, OSError) as exc:
            print(f"loop {label}: skipped ({exc})")


if __name__ == "__main__":
    main()
