"""The real-time server sleeps while nothing is open and the robot is at rest (issue 14).

Counts loop iterations, never times: an idle server must not wake up periodically, must wake
at once for stop() and for a client, and the idle time must cost no plant ticks.
"""

from __future__ import annotations

import os
import threading
import time

from powerbot.arcos import commands as C
from powerbot.sim.firmware import Firmware
from powerbot.sim.lockstep import make_plant
from powerbot.sim.serve import PtyEndpoint, ScaledClock, Server


def test_firmware_quiescent_until_a_session_opens_and_skip_idle_steps_no_plant_tick():
    plant = make_plant()
    fw = Firmware(plant)
    assert not fw.quiescent()  # no control tick yet: motors state not applied
    fw.advance(0.05)
    assert fw.quiescent()
    ticks = plant._ticks
    fw.skip_idle(100.0)
    assert fw.now == 100.0 and plant._ticks == ticks
    fw.advance(100.02)  # from the skipped-to time on, ticks as usual
    assert plant._ticks == ticks + 2
    for cmd in (C.sync0(), C.sync1(), C.sync2(), C.open_(1)):
        fw.receive(cmd, fw.now)
    fw.poll_packets(fw.now)
    assert not fw.quiescent()
    before = fw.now
    fw.skip_idle(before + 10.0)
    assert fw.now == before  # a no-op while a session is open


def test_idle_server_blocks_until_stop_or_client():
    # a clock 1000x real time: with periodic wake-ups the plant would tick ~5e4 times in 0.5 s
    plant = make_plant()
    fw = Firmware(plant)
    fw.advance(0.05)
    server = Server(fw, PtyEndpoint(), clock=ScaledClock(1000.0, start=fw.now))
    th = threading.Thread(target=server.serve_forever, daemon=True)
    th.start()
    try:
        time.sleep(0.5)
        assert server.loops <= 2, f"idle server woke {server.loops} times in 0.5 s"
        assert plant._ticks < 100, f"idle plant stepped {plant._ticks} ticks"
        fd = os.open(server.endpoint.path, os.O_RDWR | os.O_NOCTTY)
        try:
            os.write(fd, C.sync0())
            for _ in range(100):  # the bytes wake it: the SYNC0 echo comes back
                if fw.stats.rx_packets:
                    break
                time.sleep(0.01)
            assert fw.stats.rx_packets == 1
        finally:
            os.close(fd)
    finally:
        server.stop()
        th.join(2.0)
        server.close()
    assert not th.is_alive(), "stop() did not wake an idle server"
