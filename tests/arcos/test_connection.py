"""The sans-IO client state machine against the scripted peer, in virtual time (spec §4, §8)."""

from __future__ import annotations

import dataclasses
import itertools

import pytest

from powerbot.arcos import commands as cmds
from powerbot.arcos.codec import Decoder
from powerbot.arcos.commands import decode_command
from powerbot.arcos.connection import (
    TRANSITIONS,
    WMS2,
    Closed,
    ConfigReceived,
    Connected,
    Connection,
    HandshakeFailed,
    IdentityReceived,
    LinkDown,
    RobotReset,
    Send,
    SetBaud,
    SipReceived,
    State,
)
from powerbot.arcos.constants import Command
from powerbot.arcos.errors import ArcosError, LinkLost
from powerbot.arcos.params import load_robot_params

from .scripted_peer import PeerScript, ScriptedPeer, deliver, make_config, pump

T0 = 100.0
PARAMS = dataclasses.replace(load_robot_params("powerbot"), switch_to_baud=38400)


def _conn(**kw) -> Connection:
    kw.setdefault("params", PARAMS)
    return Connection(**kw)


def _run(script: PeerScript | None = None, *, until: float = T0 + 30, stop=None, **kw):
    conn = _conn(**kw)
    peer = ScriptedPeer(script or PeerScript())
    tx: list[tuple[float, bytes]] = []
    bauds: list[tuple[float, int]] = []
    evs = conn.start(T0)
    deliver(evs, peer, T0, tx, bauds)
    stop = stop or (lambda e: isinstance(e, (Connected, HandshakeFailed)))
    t, more = pump(conn, peer, t0=T0, until=until, stop=stop, tx_log=tx, bauds=bauds)
    return conn, peer, evs + more, tx, bauds, t


def _sent_names(tx) -> list[str]:
    """Name each client packet: bare 0/1/2 before OPEN(1) are SYNCn, bare 0 after is PULSE."""
    out = []
    opened = False
    for _, data in tx:
        if data == WMS2:
            out.append("WMS2")
            continue
        for pkt in Decoder().feed(data):
            c = decode_command(pkt)
            if c.cmd in (0, 1, 2) and c.value is None:
                out.append("PULSE" if opened and c.cmd == 0 else f"SYNC{c.cmd}")
            elif c.cmd == 1:
                out.append("OPEN")
                opened = True
            elif c.cmd == 2:
                out.append("CLOSE")
            else:
                out.append(Command(c.cmd).name)
    return out


def _times(tx, data: bytes) -> list[float]:
    return [t for t, d in tx if d == data]


def test_happy_path_tcp_follows_aria_sequence_and_timing():
    conn, peer, evs, tx, _, t = _run()
    assert conn.state is State.CONNECTED
    assert _sent_names(tx) == ["SYNC0", "SYNC1", "SYNC2", "OPEN", "CONFIG", "BATTERYINFO"]
    # exact bytes of ARIA's OPEN(1), CONFIG(1), BATTERYINFO(1) (spec §1.6)
    assert tx[3][1].hex(" ").upper() == "FA FB 06 01 3B 01 00 02 3B"
    assert tx[4][1].hex(" ").upper() == "FA FB 06 12 3B 01 00 13 3B"
    assert tx[5][1].hex(" ").upper() == "FA FB 06 3E 3B 01 00 3F 3B"
    # 80 ms between a reply and the next SYNC, 100 ms between the SYNC2 reply and OPEN
    assert tx[1][0] - tx[0][0] == pytest.approx(0.08)
    assert tx[3][0] - tx[2][0] == pytest.approx(0.1)
    ident = next(e for e in evs if isinstance(e, IdentityReceived)).identity
    assert (ident.name, ident.robot_class, ident.subclass) == ("PeerBot", "Pioneer", "powerbot")
    done = next(e for e in evs if isinstance(e, Connected))
    assert done.config is not None and done.config.trans_vel_top == 2000
    assert done.baud is None  # TCP has no line speed
    assert any(isinstance(e, ConfigReceived) for e in evs)


def test_serial_link_sends_wms2_then_drains_200ms_before_sync0():
    conn, peer, evs, tx, bauds, _ = _run(serial=True, switch_baud=False)
    assert conn.state is State.CONNECTED
    assert tx[0] == (T0, WMS2)
    assert tx[1][0] == pytest.approx(T0 + 0.2)
    assert _sent_names(tx)[1] == "SYNC0"


def test_missing_replies_are_retried_after_one_second():
    conn, peer, evs, tx, _, _ = _run(PeerScript(drop_replies={0: 2, 2: 1}))
    assert conn.state is State.CONNECTED
    names = _sent_names(tx)
    assert names[:3] == ["SYNC0", "SYNC0", "SYNC0"]
    sync0_times = _times(tx, cmds.sync0())
    assert sync0_times[1] - sync0_times[0] == pytest.approx(1.08)  # 1 s timeout + 80 ms pause
    # a SYNC2 miss restarts at SYNC0 (ARIA: state 0 after every miss)
    assert names[3:] [:5] == ["SYNC1", "SYNC2", "SYNC0", "SYNC1", "SYNC2"]
    assert conn.stats.sent["SYNC0"] == 4


def test_wrong_reply_id_restarts_at_sync0():
    conn, peer, evs, tx, _, _ = _run(PeerScript(wrong_id={1: 0x07}))
    assert conn.state is State.CONNECTED
    assert _sent_names(tx)[:6] == ["SYNC0", "SYNC1", "SYNC0", "SYNC1", "SYNC2", "OPEN"]
    assert conn.stats.unexpected["SYNC1 answered with id 0x07"] == 1


def test_stale_open_session_gets_close_then_resync():
    conn, peer, evs, tx, _, _ = _run(PeerScript(stale_open=True))
    assert conn.state is State.CONNECTED
    names = _sent_names(tx)
    assert names[0] == "SYNC0"  # answered by a SIP
    close_at = names.index("CLOSE")
    assert names[close_at + 1:close_at + 5] == ["SYNC0", "SYNC1", "SYNC2", "OPEN"]
    close_bytes = [d for _, d in tx if decode_command(Decoder().feed(d)[0]).cmd == 2
                   and len(d) == 9]
    assert close_bytes[0].hex(" ").upper() == "FA FB 06 02 3B 01 00 03 3B"  # CLOSE(1)
    assert any("answered with id 0x32" in k for k in conn.stats.unexpected)
    # no SIP from the stale session leaks out: only SIPs after our OPEN are reported
    assert all(not isinstance(e, SipReceived) or e.t_s > tx[names.index("OPEN")][0]
               for e in evs)


def test_slow_peer_replying_after_600ms_still_connects_first_time():
    conn, peer, evs, tx, _, _ = _run(PeerScript(reply_delay_s=0.6))
    assert conn.state is State.CONNECTED
    assert conn.stats.sent["SYNC0"] == 1 and conn.stats.sent["SYNC2"] == 1
    assert conn.stats.sent["CONFIG"] >= 3  # re-requested every 200 ms while waiting


def test_nobody_answers_fails_with_what_was_tried_and_heard():
    conn, peer, evs, tx, bauds, t = _run(PeerScript(silent_from_s=0.0))
    fail = evs[-1]
    assert isinstance(fail, HandshakeFailed)
    assert conn.state is State.FAILED
    assert fail.tried.startswith("SYNC0 ×6")
    assert fail.heard == "nothing"
    assert "OPEN ×2" in fail.tried  # dislodge attempts from the 4th miss on
    assert t - T0 == pytest.approx(6 * 1.0 + 5 * 0.08)


def test_serial_silence_triggers_blind_close_burst_at_five_bauds():
    conn, peer, evs, tx, bauds, t = _run(PeerScript(silent_from_s=0.0), serial=True)
    assert isinstance(evs[-1], HandshakeFailed)
    assert [b for _, b in bauds] == [9600, 38400, 115200, 19200, 57600, 9600]
    assert conn.stats.sent["CLOSE"] == 5


def test_garbage_is_reported_as_garbage():
    conn, peer, evs, tx, _, _ = _run(PeerScript(garbage_only=True))
    fail = evs[-1]
    assert isinstance(fail, HandshakeFailed)
    assert "bytes of garbage, 0 valid packets" in fail.heard


def test_wrong_ids_forever_give_up_after_50_tries_and_say_which():
    script = PeerScript(wrong_id={})
    peer_wrong = {0: 0x05}

    class Stubborn(ScriptedPeer):
        def _handle(self, pkt, now):
            self._wrong = dict(peer_wrong)
            super()._handle(pkt, now)

    conn = _conn()
    peer = Stubborn(script)
    evs = conn.start(T0)
    deliver(evs, peer, T0)
    _, more = pump(conn, peer, t0=T0, until=T0 + 100)
    fail = more[-1]
    assert isinstance(fail, HandshakeFailed)
    assert "50 attempts" in fail.reason
    assert "SYNC0 answered with id 0x05 ×50" in fail.heard


def test_give_up_deadline_is_honoured():
    conn = _conn()
    peer = ScriptedPeer(PeerScript(drop_replies={0: 999}))
    deliver(conn.start(T0, give_up_after_s=2.5), peer, T0)
    t, evs = pump(conn, peer, t0=T0, until=T0 + 30)
    assert isinstance(evs[-1], HandshakeFailed)
    assert t == pytest.approx(T0 + 2.5)
    assert "gave up after 2.5 s" in evs[-1].reason


def test_config_resent_every_200ms_then_given_up_after_1s():
    conn, peer, evs, tx, _, t = _run(PeerScript(answer_config=False))
    assert conn.state is State.CONNECTED and conn.config is None
    cfg = cmds.config_request(1)
    times = _times(tx, cfg)
    open_t = _times(tx, cmds.open_(1))[0]
    assert [round(x - open_t, 3) for x in times] == [0.0, 0.2, 0.4, 0.6, 0.8, 1.0]
    # the last CONFIG(1) at 1.0 s is ARIA's connect-callback re-request, sent with BATTERYINFO
    assert _times(tx, cmds.batteryinfo(1)) == [pytest.approx(open_t + 1.0)]


def test_hostbaud_switch_on_serial_when_config_asks():
    script = PeerScript(config=make_config(auto_baud=2))
    conn, peer, evs, tx, bauds, _ = _run(script, serial=True)
    assert conn.state is State.CONNECTED
    hb = _times(tx, cmds.hostbaud(38400))
    assert len(hb) == 1
    assert bauds == [(pytest.approx(hb[0] + 0.01), 38400)]
    assert next(x for x in _times(tx, cmds.pulse()) if x > hb[0]) == pytest.approx(hb[0] + 0.02)
    assert conn.baud == 38400
    assert next(e for e in evs if isinstance(e, Connected)).baud == 38400
    assert peer.baud_requests == [38400]


def test_hostbaud_falls_back_after_900ms_when_nothing_comes_back():
    script = PeerScript(config=make_config(auto_baud=2), sip_period_s=1000.0)
    conn, peer, evs, tx, bauds, _ = _run(script, serial=True)
    hb = _times(tx, cmds.hostbaud(38400))[0]
    assert [b for _, b in bauds] == [38400, 9600]
    assert bauds[1][0] == pytest.approx(hb + 0.9, abs=0.011)
    assert conn.baud == 9600 and conn.state is State.CONNECTED
    pulses = _times(tx, cmds.pulse())
    assert len(pulses) >= 8  # probing every 100 ms


def test_no_hostbaud_over_tcp_or_without_autobaud_2():
    _, _, _, tx, bauds, _ = _run(PeerScript(config=make_config(auto_baud=2)))
    assert not _times(tx, cmds.hostbaud(38400)) and not bauds
    _, _, _, tx, bauds, _ = _run(PeerScript(config=make_config(auto_baud=1)), serial=True)
    assert not _times(tx, cmds.hostbaud(38400)) and not bauds


def _connected(script: PeerScript | None = None, **kw):
    conn, peer, evs, tx, bauds, t = _run(script, **kw)
    assert conn.state is State.CONNECTED
    return conn, peer, tx, t


def test_keepalive_never_leaves_half_a_second_of_silence():
    conn, peer, tx, t = _connected()
    _, evs = pump(conn, peer, t0=t, until=t + 5.0, tx_log=tx)
    times = [x for x, _ in tx if x >= t]
    gaps = [b - a for a, b in itertools.pairwise(times)]
    assert len(times) >= 10
    assert max(gaps) < 0.5
    assert all(d == cmds.pulse() for x, d in tx if x > t)
    assert sum(isinstance(e, SipReceived) for e in evs) == pytest.approx(50, abs=1)


def test_keepalive_repeats_the_sticky_velocity_setpoint_and_forgets_a_move():
    conn, peer, tx, t = _connected()
    setpoint = cmds.vel(0.3) + cmds.rvel(0.0)
    deliver(conn.send(setpoint, t, what="velocity", sticky=True), peer, t, tx)
    t, _ = pump(conn, peer, t0=t, until=t + 1.0, tx_log=tx)
    assert [d for x, d in tx if x > t - 1.0][-1] == setpoint
    deliver(conn.send(cmds.move(0.5), t, what="MOVE", sticky=False), peer, t, tx)
    t2, _ = pump(conn, peer, t0=t, until=t + 1.0, tx_log=tx)
    later = [d for x, d in tx if x > t]
    assert later and all(d == cmds.pulse() for d in later)  # MOVE is never repeated


def test_link_lost_when_no_sip_for_the_timeout():
    conn, peer, tx, t = _connected()
    peer.script.silent_from_s = t + 0.5
    t_end, evs = pump(conn, peer, t0=t, until=t + 10.0, stop=lambda e: isinstance(e, LinkDown))
    lost = [e for e in evs if isinstance(e, LinkDown)]
    assert len(lost) == 1 and "no SIP" in lost[0].reason
    assert conn.state is State.LOST
    last_sip = max(x for x, _ in [(e.t_s, 0) for e in evs if isinstance(e, SipReceived)])
    assert t_end == pytest.approx(last_sip + 2.0)
    with pytest.raises(LinkLost):
        conn.send(cmds.pulse(), t_end)


def test_configurable_link_timeout():
    conn, peer, tx, t = _connected(link_timeout_s=0.5)
    peer.script.silent_from_s = t
    t_end, evs = pump(conn, peer, t0=t, until=t + 10.0, stop=lambda e: isinstance(e, LinkDown))
    assert any(isinstance(e, LinkDown) for e in evs)
    assert t_end - t <= 0.5 + 1e-9


def test_reset_packet_drops_the_link():
    conn, peer, tx, t = _connected()
    peer.script.reset_at_s = t + 0.35
    _, evs = pump(conn, peer, t0=t, until=t + 5.0)
    kinds = [type(e) for e in evs if isinstance(e, (RobotReset, LinkDown))]
    assert kinds == [RobotReset, LinkDown]
    assert conn.state is State.LOST


def test_shutdown_sequence_bytes_exact():
    conn, peer, tx, t = _connected()
    n = len(tx)
    evs = conn.close(t)
    deliver(evs, peer, t, tx)
    t_end, more = pump(conn, peer, t0=t, until=t + 5.0, tx_log=tx)
    sent = [(round(x - t, 3), d.hex(" ").upper()) for x, d in tx[n:]]
    assert sent == [
        (0.0, "FA FB 06 0B 3B 00 00 0B 3B FA FB 06 15 3B 00 00 15 3B"),  # VEL 0 + RVEL 0
        (0.0, "FA FB 06 04 3B 00 00 04 3B"),  # ENABLE 0
        (0.1, "FA FB 06 02 3B 01 00 03 3B"),  # CLOSE(1), 100 ms later (§4.3)
    ]
    assert isinstance(more[-1], Closed) and conn.state is State.CLOSED
    assert not peer.open
    assert conn.close(t_end) == []  # idempotent


def test_close_before_open_sends_nothing():
    conn = _conn()
    conn.start(T0)
    evs = conn.close(T0 + 0.01)
    assert [type(e) for e in evs] == [Closed]


def test_send_requires_a_connection():
    conn = _conn()
    with pytest.raises(ArcosError, match="expected connected"):
        conn.send(cmds.pulse(), T0)


def test_io_layer_hangup_becomes_link_down():
    conn, peer, tx, t = _connected()
    evs = conn.link_lost("EOF on /dev/pts/9", t + 0.01)
    assert evs == [LinkDown("EOF on /dev/pts/9")]
    # the shutdown still tries to stop a robot that may be deaf only one way
    assert [type(e) for e in conn.close(t + 0.02)] == [Send, Send]


def test_handshake_one_byte_at_a_time():
    conn = _conn()
    peer = ScriptedPeer()
    now = T0
    deliver(conn.start(now), peer, now)
    for _ in range(2000):
        cands = [c for c in (conn.next_deadline(), peer.next_due()) if c is not None]
        now = max(now, min(cands))
        data = peer.output(now)
        evs = conn.tick(now)
        for b in data:
            evs += conn.receive_data(bytes((b,)), now)
        deliver(evs, peer, now)
        if conn.is_connected:
            break
    assert conn.is_connected


def test_transition_table_is_closed_and_every_state_can_end():
    assert set(TRANSITIONS) == set(State)
    for src, dsts in TRANSITIONS.items():
        assert dsts <= set(State), src
    # from every state CLOSED is reachable
    for start in State:
        seen, todo = {start}, [start]
        while todo:
            for nxt in TRANSITIONS[todo.pop()]:
                if nxt not in seen:
                    seen.add(nxt)
                    todo.append(nxt)
        assert State.CLOSED in seen or start is State.CLOSED, start


def test_illegal_transition_is_refused():
    conn = _conn()
    with pytest.raises(AssertionError, match="illegal transition"):
        conn._goto(State.CONNECTED, None)


def test_setbaud_events_only_on_serial():
    _, _, evs, _, _, _ = _run()
    assert not any(isinstance(e, SetBaud) for e in evs)


def test_params_asking_for_encoder_and_io_packets_get_them_after_open():
    params = dataclasses.replace(PARAMS, switch_to_baud=0, request_io_packets=True,
                                 request_encoder_packets=True)
    conn, peer, evs, tx, _, _ = _run(params=params)
    names = _sent_names(tx)
    assert names[3:7] == ["OPEN", "IOREQUEST", "ENCODER", "CONFIG"]
