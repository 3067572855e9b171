"""ArcosClient: in virtual time against the scripted peer, and end to end over a pty and TCP."""

from __future__ import annotations

import itertools
import math
import os
import signal
import socket
import time

import pytest
import serial
from structlog.testing import capture_logs

from powerbot.arcos import commands as cmds
from powerbot.arcos.client import ArcosClient, compute_limits
from powerbot.arcos.codec import Decoder
from powerbot.arcos.commands import decode_command
from powerbot.arcos.connection import State
from powerbot.arcos.constants import Command
from powerbot.arcos.errors import ArcosError, ConnectError, LinkLost

from ..support import lockstep_session, open_pty
from .scripted_peer import (
    FakeClock,
    PeerRunner,
    PeerScript,
    PeerTransport,
    ScriptedPeer,
    make_config,
)


def _client(script: PeerScript | None = None, *, connect: bool = True, **kw):
    clock = FakeClock()
    peer = ScriptedPeer(script or PeerScript())
    tr = PeerTransport(peer, clock)
    c = ArcosClient(tr, clock=clock, url="peer://test", **kw)
    if connect:
        c.connect()
    return c, peer, tr, clock


def _cmds_after(tr: PeerTransport, n: int) -> list[tuple[int, object]]:
    """Commands in the writes from index ``n`` on."""
    out = []
    for _, data in tr.writes[n:]:
        for pkt in Decoder().feed(data):
            c = decode_command(pkt)
            out.append((c.cmd, c.value))
    return out


SHUTDOWN = [(Command.VEL, 0), (Command.RVEL, 0), (Command.ENABLE, 0), (Command.CLOSE, 1)]


def test_connect_gives_identity_config_params_and_si_states():
    seen = []
    c, peer, tr, clock = _client(on_sip=seen.append)
    assert c.is_connected
    assert c.identity.subclass == "powerbot"
    assert c.config.trans_vel_top == 2000
    assert c.params.subclass == "powerbot" and c.params.dist_conv_mm == pytest.approx(0.5813)
    t_before = clock.now()
    states = c.poll(1.0)
    assert len(states) == 1
    st = states[0]
    assert st.t_s == clock.now() and st.t_s - t_before <= 0.1 + 1e-9
    assert st.battery_v == pytest.approx(13.0)
    assert st.x_m == pytest.approx(st.sip.xpos * 0.5813e-3)
    assert c.state is st and seen == [st]


def test_stream_yields_every_sip_for_the_duration():
    c, *_ , clock = _client()
    t0 = clock.now()
    got = list(c.stream(2.0))
    assert len(got) == pytest.approx(20, abs=1)
    assert all(b.t_s > a.t_s for a, b in itertools.pairwise(got))
    assert clock.now() - t0 == pytest.approx(2.0, abs=0.1)


def test_hooks_see_every_packet_and_every_write():
    rx, tx = [], []
    c, peer, tr, clock = _client(on_rx=lambda p, t: rx.append((p.type, t)),
                                 on_tx=lambda d, t, what: tx.append(d))
    c.poll(0.5)
    assert tx == [d for _, d in tr.writes]
    assert [t for t, _ in rx][:3] == [0, 1, 2]  # SYNC replies, then CONFIG and SIPs
    assert 0x20 in [t for t, _ in rx] and 0x32 in [t for t, _ in rx]


def test_velocity_is_vel_plus_rvel_and_clamped_to_config_with_a_log_and_a_count():
    c, peer, tr, clock = _client()
    t = len(tr.writes)
    c.set_velocity(0.3, math.radians(30))
    assert tr.writes[-1][1] == bytes.fromhex("FAFB060B3B2C01373C" "FAFB06153B1E00333B")
    with capture_logs() as logs:
        c.set_velocity(5.0, -10.0)  # CONFIG: TransVelMax 1000 mm/s, RotVelMax 100 deg/s
    assert _cmds_after(tr, t)[-2:] == [(Command.VEL, 1000), (Command.RVEL, -100)]
    assert c.stats.clamps == {"VEL": 1, "RVEL": 1}
    assert [e["command"] for e in logs if e["event"] == "arcos command clamped"] == ["VEL", "RVEL"]


def test_velocity_limits_are_sent_and_capped_at_the_config_tops():
    c, peer, tr, clock = _client()
    t = len(tr.writes)
    c.set_velocity_limits(0.5, math.radians(50))
    c.set_velocity(0.8, 0.0)
    c.set_velocity_limits(10.0)  # TransVelTop 2000 mm/s
    assert _cmds_after(tr, t) == [(Command.SETV, 500), (Command.SETRV, 50), (Command.VEL, 500),
                                  (Command.RVEL, 0), (Command.SETV, 2000)]
    assert c.limits.v_max_m_s == pytest.approx(2.0)
    assert c.stats.clamps == {"VEL": 1, "SETV": 1}


def test_accel_limits_use_the_sign_for_decel():
    c, peer, tr, clock = _client()
    t = len(tr.writes)
    c.set_accel_limits(0.3, 0.5, math.radians(100), math.radians(90))
    assert _cmds_after(tr, t) == [(Command.SETA, 300), (Command.SETA, -500),
                                  (Command.SETRA, 100), (Command.SETRA, -90)]
    c.set_accel_limits(accel_m_s2=5.0)  # TransAccelTop 1000 mm/s2
    assert _cmds_after(tr, t)[-1] == (Command.SETA, 1000)


def test_wheel_velocities_heading_move_rotate_estop_enable_bytes():
    c, peer, tr, clock = _client()
    c.set_wheel_velocities(0.1, 0.2)
    assert tr.writes[-1][1].hex(" ").upper() == "FA FB 06 20 3B 0A 05 2A 40"  # spec §1.6
    t = len(tr.writes)
    c.set_heading(math.radians(270))  # wrapped to -90
    c.set_delta_heading(math.radians(-45))
    c.move(0.25)
    c.rotate(math.radians(-20))
    c.estop()
    c.enable_motors(True)
    c.set_wheel_velocities(3.0, -3.0)  # clamped to TransVelMax 1 m/s
    got = _cmds_after(tr, t)
    assert got[:6] == [(Command.HEAD, -90), (Command.DHEAD, -45), (Command.MOVE, 250),
                       (Command.ROTATE, -20), (Command.ESTOP, got[4][1]), (Command.ENABLE, 1)]
    assert c.stats.clamps["VEL2"] == 2


def test_keepalive_repeats_the_setpoint_and_never_leaves_half_a_second():
    c, peer, tr, clock = _client()
    c.set_velocity(0.2, 0.0)
    t = clock.now()
    for _ in c.stream(3.0):
        pass
    times = [x for x, _ in tr.writes if x >= t]
    assert max(b - a for a, b in itertools.pairwise(times)) < 0.5
    assert {d for x, d in tr.writes if x > t} == {cmds.vel(0.2) + cmds.rvel(0.0)}


def test_commands_need_a_connection_and_finite_numbers():
    c, peer, tr, clock = _client(connect=False)
    with pytest.raises(ArcosError, match="before connect"):
        c.set_velocity(0.1, 0.0)
    c.connect()
    with pytest.raises(ValueError, match="finite"):
        c.set_velocity(float("nan"), 0.0)


def test_poll_raises_link_lost_when_sips_stop():
    c, peer, tr, clock = _client()
    c.poll(0.5)
    peer.script.silent_from_s = clock.now()
    t = clock.now()
    n = len(tr.writes)
    with pytest.raises(LinkLost, match="no SIP"):
        while True:
            c.poll(0.5)
    assert clock.now() - t == pytest.approx(2.0, abs=0.11)
    with pytest.raises(LinkLost):
        c.poll(0.1)
    c.close()  # still tries the shutdown, never raises on a silent link
    assert _cmds_after(tr, n)[-4:] == SHUTDOWN


def test_hangup_mid_stream_is_link_lost_and_close_is_quiet():
    c, peer, tr, clock = _client()
    peer.script.hangup_at_s = clock.now() + 0.35
    with pytest.raises(LinkLost, match="EOF"):
        for _ in c.stream(5.0):
            pass
    c.close()
    assert tr.closed


def test_close_after_peer_closes_session_like_mobilesim():
    c, peer, tr, clock = _client(PeerScript(hangup_on_close=True))
    c.close()
    assert not peer.open and peer.hung_up
    assert _cmds_after(tr, 0)[-4:] == SHUTDOWN
    c.close()  # idempotent


def test_connect_failure_names_url_tried_and_heard():
    c, peer, tr, clock = _client(PeerScript(silent_from_s=0.0), connect=False)
    t = clock.now()
    with pytest.raises(ConnectError) as ei:
        c.connect(timeout_s=30)
    msg = str(ei.value)
    assert "peer://test" in msg and "SYNC0 ×6" in msg and "heard nothing" in msg
    assert "\n" not in msg
    assert clock.now() - t == pytest.approx(6.4, abs=0.01)


def test_connect_timeout_is_honoured():
    c, peer, tr, clock = _client(PeerScript(silent_from_s=0.0), connect=False)
    t = clock.now()
    with pytest.raises(ConnectError, match=r"gave up after 2\.0 s"):
        c.connect(timeout_s=2.0)
    assert clock.now() - t == pytest.approx(2.0, abs=0.01)


def test_context_manager_stops_and_closes_on_exception():
    clock = FakeClock()
    peer = ScriptedPeer()
    tr = PeerTransport(peer, clock)
    with pytest.raises(RuntimeError), ArcosClient(tr, clock=clock) as c:
        c.set_velocity(0.5, 0.0)
        t = len(tr.writes)
        raise RuntimeError("boom")
    assert _cmds_after(tr, t) == SHUTDOWN
    assert tr.closed and c.connection.state is State.CLOSED


def test_sigterm_inside_with_unwinds_through_close_and_restores_the_handler():
    assert signal.getsignal(signal.SIGTERM) is signal.SIG_DFL
    clock = FakeClock()
    peer = ScriptedPeer()
    tr = PeerTransport(peer, clock)
    with pytest.raises(SystemExit) as ei, ArcosClient(tr, clock=clock) as c:
        c.set_velocity(0.5, 0.0)
        t = len(tr.writes)
        os.kill(os.getpid(), signal.SIGTERM)
        for _ in range(100):  # the handler runs between bytecodes
            c.poll(0.05)
    assert ei.value.code == 143
    assert _cmds_after(tr, t)[-4:] == SHUTDOWN
    assert signal.getsignal(signal.SIGTERM) is signal.SIG_DFL


def test_keyboard_interrupt_inside_with_closes():
    c, peer, tr, clock = _client(connect=False)
    with pytest.raises(KeyboardInterrupt), c:
        t = len(tr.writes)
        raise KeyboardInterrupt
    assert _cmds_after(tr, t) == SHUTDOWN


def test_stale_session_through_the_client():
    c, peer, tr, clock = _client(PeerScript(stale_open=True))
    assert c.is_connected
    assert Command.CLOSE in [cmd for cmd, _ in _cmds_after(tr, 0)[:3]]


def test_limits_without_config_come_from_params():
    from powerbot.arcos.params import load_robot_params

    p = load_robot_params("p3dx")
    lim = compute_limits(None, p)
    assert lim.v_top_m_s == pytest.approx(2.2) and lim.v_max_m_s == pytest.approx(2.2)
    assert lim.w_top_rad_s == pytest.approx(math.radians(500))
    lim = compute_limits(make_config(trans_vel_top=0, trans_vel_max=0), p)
    assert lim.v_max_m_s == pytest.approx(2.2)


# --- end to end over real links --------------------------------------------------------------
@pytest.mark.slow
def test_end_to_end_over_a_real_pty():
    master, slave, path = open_pty()
    peer = ScriptedPeer()
    try:
        with PeerRunner(peer, fd=master) as runner:
            t0 = time.monotonic()
            with ArcosClient.open(path) as c:
                assert isinstance(c.transport._port, serial.Serial)  # a real serial port
                assert c.transport.is_serial and c.baud == 9600
                connected_in = time.monotonic() - t0
                states = list(c.stream(0.6))
                c.set_velocity(0.1, 0.0)
                c.poll(0.2)
            assert runner.error is None
        assert connected_in < 2.0
        assert len(states) >= 4
        assert states[-1].battery_v == pytest.approx(13.0)
        numbers = peer.command_numbers()
        assert peer.received[0][1].type == 0  # WMS2 junk was skipped by the peer's decoder
        assert numbers[:3] == [0, 1, 2] and Command.OPEN in numbers
        assert [(c_, v) for _, c_, v in peer.commands()][-4:] == SHUTDOWN
    finally:
        os.close(slave)


@pytest.mark.slow
def test_end_to_end_over_tcp_on_an_ephemeral_port():
    srv = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
    srv.bind(("127.0.0.1", 0))
    srv.listen(1)
    port = srv.getsockname()[1]
    peer = ScriptedPeer(PeerScript(hangup_on_close=True))
    try:
        with PeerRunner(peer, listener=srv) as runner:
            with ArcosClient.open(f"tcp://127.0.0.1:{port}") as c:
                assert not c.transport.is_serial and c.baud is None
                states = list(c.stream(0.5))
            assert runner.error is None
        assert len(states) >= 3
        assert [(c_, v) for _, c_, v in peer.commands()][-4:] == SHUTDOWN
        assert list(peer.command_numbers())[:3] == [0, 1, 2]  # no WMS2 over TCP
    finally:
        srv.close()


@pytest.mark.slow
def test_pty_hangup_mid_stream_raises_link_lost():
    master, slave, path = open_pty()
    peer = ScriptedPeer(PeerScript(hangup_at_s=0.9))
    try:
        with PeerRunner(peer, fd=master):
            c = ArcosClient.open(path)
            c.connect(timeout_s=3)
            t = time.monotonic()
            with pytest.raises(LinkLost):
                for _ in c.stream(5.0):
                    pass
            assert time.monotonic() - t < 2.5  # noticed at once or by the 2 s link timeout
            c.close()
    finally:
        os.close(slave)


# --- against the simulated PowerBot (sim, issue 3) ---------------------------------------------
def test_client_drives_the_lockstep_robot_in_virtual_time():
    s = lockstep_session()
    clock = s.clock
    with s.client as c:
        assert c.identity.subclass == "powerbot" and c.config is not None
        c.enable_motors(True)
        c.poll(0.5)
        assert c.state.motors_enabled
        c.set_velocity(0.3, 0.0)
        x0 = c.state.x_m
        for _ in c.stream(3.0):  # keep-alive repeats VEL: the watchdog must not stop it
            pass
        assert c.state.v_m_s == pytest.approx(0.3, abs=0.03)
        assert c.state.x_m - x0 == pytest.approx(0.3 * 3.0, rel=0.25)
        c.set_velocity(0.0, math.radians(30))
        for _ in c.stream(2.0):
            pass
        assert c.state.w_rad_s == pytest.approx(math.radians(30), abs=math.radians(4))
    assert clock.now() < 30.0


@pytest.mark.slow
def test_a_late_poll_reads_the_backlog_before_judging_the_link():
    # the application was busy for 3 s while SIPs kept arriving: that is not a lost link
    master, slave, path = open_pty()
    try:
        with PeerRunner(ScriptedPeer(), fd=master):
            c = ArcosClient.open(path)
            c.connect(timeout_s=3)
            time.sleep(2.5)
            states = c.poll(0.0)
            assert states and c.is_connected
            c.close()
    finally:
        os.close(slave)


@pytest.mark.slow
def test_a_packet_split_across_reads_survives_a_slow_application():
    # bytes are stamped when read: 150 ms of application work between the two halves of one
    # SIP must not look like a mid-packet stall
    from powerbot.arcos.packets import Sip, encode_sip

    master, slave, path = open_pty()
    try:
        with PeerRunner(ScriptedPeer(PeerScript(sip_period_s=1000.0)), fd=master):
            c = ArcosClient.open(path)
            c.connect(timeout_s=3)
        sip = encode_sip(Sip(xpos=5, battery_dv=120))
        os.write(master, sip[:10])
        assert c.poll(0.05) == []
        time.sleep(0.15)
        os.write(master, sip[10:])
        states = c.poll(0.5)
        assert len(states) == 1 and states[0].battery_v == pytest.approx(12.0)
        assert c.stats.rx_rejected["truncated"] == 0
        c.close()
    finally:
        os.close(slave)


@pytest.mark.timeout(10)  # virtual time: ignoring the hangup spins forever (issue 17)
def test_peer_hanging_up_during_the_handshake_is_a_connect_error():
    c, peer, tr, clock = _client(PeerScript(hangup_at_s=1000.2, drop_replies={1: 99}),
                                 connect=False)
    with pytest.raises(ConnectError, match="SYNC1") as ei:
        c.connect()
    assert "EOF" in str(ei.value) or "hung up" in str(ei.value)
    c.close()


def test_a_second_sigterm_during_close_does_not_cut_the_stop_sequence_short():
    clock = FakeClock()
    peer = ScriptedPeer()
    tr = PeerTransport(peer, clock)

    def on_tx(data, t, what):
        if data == cmds.enable(False):
            os.kill(os.getpid(), signal.SIGTERM)

    with pytest.raises(SystemExit), ArcosClient(tr, clock=clock, on_tx=on_tx) as c:
        n = len(tr.writes)
        os.kill(os.getpid(), signal.SIGTERM)
        for _ in range(100):
            c.poll(0.05)
    assert _cmds_after(tr, n)[-4:] == SHUTDOWN
    assert signal.getsignal(signal.SIGTERM) is signal.SIG_DFL


def test_close_while_moving_brakes_to_rest_before_disabling_motors():
    """ENABLE 0 on a moving robot lets it coast; close() first stops and waits for rest."""
    sent: list[tuple[float, bytes]] = []
    s = lockstep_session(enable=True,
                         client_kw={"on_tx": lambda data, t, what: sent.append((t, data))})
    robot, c = s.robot, s.client
    c.set_velocity(0.8, 0.0)
    for _ in c.stream(4.0):
        pass
    assert c.state.v_m_s > 0.7
    c.close()
    truth = robot.truth()
    assert abs(truth["w_r_rad_s"]) < 0.05 and abs(truth["w_l_rad_s"]) < 0.05
    t_disable = next(t for t, data in sent if data == cmds.enable(False))
    t_stop = next(t for t, data in sent if t > 3.9 and cmds.vel(0.0) in data)
    # 0.8 m/s at the default 0.6 m/s^2 decel: about 1.3 s of braking before ENABLE 0
    assert t_disable - t_stop > 1.0
