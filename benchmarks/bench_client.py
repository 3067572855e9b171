"""Client-side figures: per-SIP processing cost of Connection + SI conversion, handshake time
over a real pty and TCP against the tests' scripted peer, and the keep-alive's worst gap.

Run: ``.venv/bin/python -m benchmarks client``.
"""

from __future__ import annotations

import contextlib
import itertools
import os
import socket
import sys
import time
from pathlib import Path

from powerbot.arcos.client import ArcosClient
from powerbot.arcos.connection import Connected, Connection
from powerbot.arcos.packets import Sip, encode_sip
from powerbot.arcos.units import OdometryUnwrapper, sip_to_state

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))
from tests.arcos.scripted_peer import (
    FakeClock,
    PeerRunner,
    PeerScript,
    PeerTransport,
    ScriptedPeer,
    deliver,
    pump,
)

N_SIPS = 20000


def _full_sip(k: int) -> bytes:
    return encode_sip(Sip(
        type=0x33, xpos=(k * 7) & 0x7FFF, ypos=(k * 3) & 0x7FFF, th_counts=(k % 4096) - 2048,
        left_vel=300, right_vel=320, battery_dv=128, flags=0x1F,
        sonar=tuple((i, 500 + (i * 37 + k) % 4500) for i in range(32)), grip_state=0, anport=0,
        analog=0, digin=0xFF, digout=0xFF, battery_x10=128, charge_state=0, rotvel_ddeg_s=15,
        fault_flags=0, latvel=0, temperature=-127, state_of_charge=100))


def bench_sip_processing() -> None:
    conn = Connection()
    peer = ScriptedPeer()
    deliver(conn.start(0.0), peer, 0.0)
    t, _ = pump(conn, peer, t0=0.0, until=10.0, stop=lambda e: isinstance(e, Connected))
    params = conn.params
    sips = [_full_sip(k) for k in range(N_SIPS)]
    unwrap = OdometryUnwrapper()
    t0 = time.perf_counter()
    c0 = time.process_time()
    now = t
    for data in sips:
        now += 0.1
        for e in conn.receive_data(data, now):
            sip = getattr(e, "sip", None)
            if sip is not None:
                sip_to_state(sip, params, unwrap, now)
    dt = time.perf_counter() - t0
    cpu = time.process_time() - c0
    print(f"client_sip_processing: {N_SIPS / dt:.0f} SIPs/s (137-byte PowerBot SIPs, decode + "
          f"state machine + SI; the wire at 115200 baud carries 84/s)")
    print(f"client_sip_cost: {dt / N_SIPS * 1e6:.1f} us/SIP")
    print(f"client_sip_cost_cpu: {cpu / N_SIPS * 1e6:.1f} us/SIP (per CPU second; goal 15)")


def bench_virtual_handshake() -> None:
    clock = FakeClock(0.0)
    c = ArcosClient(PeerTransport(ScriptedPeer(), clock), clock=clock)
    c.connect()
    print(f"handshake_virtual_tcp: {clock.now():.3f} s (ARIA timing: 2 x 80 ms pauses, 100 ms "
          f"before OPEN, prompt peer)")
    c.close()


def _real_handshake(url_fn) -> float:
    best = float("inf")
    for _ in range(3):
        url, runner, cleanup = url_fn()
        with runner:
            t0 = time.perf_counter()
            c = ArcosClient.open(url)
            c.connect(timeout_s=5)
            best = min(best, time.perf_counter() - t0)
            c.close()
        cleanup()
    return best


def bench_real_handshakes() -> None:
    def pty():
        master, slave = os.openpty()
        runner = PeerRunner(ScriptedPeer(), fd=master)

        def cleanup() -> None:
            for fd in (master, slave):
                with contextlib.suppress(OSError):
                    os.close(fd)
        return os.ttyname(slave), runner, cleanup

    def tcp():
        srv = socket.socket()
        srv.bind(("127.0.0.1", 0))
        srv.listen(1)
        return (f"tcp://127.0.0.1:{srv.getsockname()[1]}",
                PeerRunner(ScriptedPeer(PeerScript(hangup_on_close=True)), listener=srv),
                srv.close)

    print(f"handshake_pty: {_real_handshake(pty):.3f} s (best of 3; serial adds WMS2 + 200 ms "
          f"drain)")
    print(f"handshake_tcp: {_real_handshake(tcp):.3f} s (best of 3)")


def bench_keepalive_gap() -> None:
    master, slave = os.openpty()
    peer = ScriptedPeer()
    try:
        with PeerRunner(peer, fd=master), ArcosClient.open(os.ttyname(slave)) as c:
            for _ in c.stream(3.0):
                pass
        times = [t for t, _ in peer.received]
        t_conn = next(t for t, p in peer.received if p.type == 62)  # BATTERYINFO: connected
        idle = [t for t in times if t >= t_conn]
        gap = max(b - a for a, b in itertools.pairwise(idle))
        print(f"keepalive_max_gap_pty: {gap * 1000:.0f} ms (idle client over 3 s; firmware "
              f"watchdog 2000 ms, target < 500 ms)")
    finally:
        for fd in (master, slave):
            with contextlib.suppress(OSError):
                os.close(fd)


def main() -> None:
    import structlog

    structlog.configure(wrapper_class=structlog.make_filtering_bound_logger(40))
    bench_sip_processing()
    bench_virtual_handshake()
    bench_real_handshakes()
    bench_keepalive_gap()


if __name__ == "__main__":
    main()
