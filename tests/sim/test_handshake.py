"""The firmware's sync handshake is strict (sim.handshake, docs/sim.md "Handshake").

Sans-IO: the firmware is driven directly on a manual time base (tests/sim/_harness.py), every
assertion is on decoded wire bytes. The property test drives random packet sequences and
checks the one rule that broke a third-party client (issue 12): an identity packet is only
ever sent in reply to a bare SYNC2 that follows an echoed SYNC1.
"""

from __future__ import annotations

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from powerbot.arcos import commands as C
from powerbot.arcos.codec import encode_packet
from powerbot.arcos.packets import Identity, Sip, SyncReply
from powerbot.sim.firmware import FirmwareConfig, SessionState
from powerbot.sim.handshake import HandshakeRules, SyncHandshake, SyncReplyKind

from ._harness import Harness

BARE_CLOSE = bytes.fromhex("FAFB03020002")   # == SYNC2 on the wire
BARE_OPEN = bytes.fromhex("FAFB03010001")    # == SYNC1 on the wire


def _synced(h: Harness) -> None:
    h.handshake()
    assert h.fw.state is SessionState.SYNCED


def test_bare_close_before_sync0_is_never_answered_and_sync_follows():
    h = Harness()
    assert h.send(BARE_CLOSE) == []
    assert h.fw.state is SessionState.WAIT_SYNC
    assert h.fw.stats.ignored["close_while_unsynced"] == 1
    _synced(h)


@pytest.mark.parametrize("pkt", [BARE_CLOSE, C.close(1)], ids=["bare", "CLOSE(1)"])
def test_close_after_sync0_restarts_the_handshake(pkt):
    h = Harness()
    assert h.send(C.sync0()) == [SyncReply(0)]
    assert h.send(pkt) == []                      # a CLOSE, not an out-of-order SYNC2
    assert h.send(C.sync1()) == []                # progress was reset: SYNC1 not in sequence
    _synced(h)


def test_sync1_and_sync2_count_only_in_sequence():
    h = Harness()
    assert h.send(C.sync1()) == []                # SYNC1 first: not answered
    assert h.send(C.sync2()) == []                # SYNC2 first: a CLOSE, not answered
    assert h.send(C.sync0()) == [SyncReply(0)]
    assert h.send(C.sync2()) == []                # SYNC2 right after SYNC0: not answered
    assert h.send(C.sync0()) == [SyncReply(0)]
    assert h.send(C.open_(1)) == []               # OPEN(1) is not a SYNC1
    assert h.send(C.sync1()) == [SyncReply(1)]
    assert h.send(C.sync2()) == [Identity("PowerBotSim", "Pioneer", "powerbot")]


def test_retries_whose_reply_was_in_flight_are_answered_idempotently():
    h = Harness()
    assert h.send(C.sync0() + C.sync0()) == [SyncReply(0), SyncReply(0)]
    assert h.send(C.sync1() + C.sync1()) == [SyncReply(1), SyncReply(1)]
    assert h.send(C.sync2() + C.sync2()) == [Identity("PowerBotSim", "Pioneer", "powerbot")]
    assert h.fw.state is SessionState.SYNCED     # the second SYNC2 changed nothing
    h.send(BARE_OPEN)
    assert h.fw.is_open and len(h.sips(0.5)) >= 4


def test_sync0_restarts_anywhere_before_open():
    h = Harness()
    assert h.send(C.sync0() + C.sync1()) == [SyncReply(0), SyncReply(1)]
    assert h.send(C.sync0()) == [SyncReply(0)]    # restart after SYNC1
    _synced(h)
    assert h.send(C.sync0()) == [SyncReply(0)]    # restart after the identity
    assert h.fw.state is SessionState.WAIT_SYNC
    assert h.send(C.sync1()) == [SyncReply(1)]
    assert isinstance(h.send(C.sync2())[0], Identity)


@pytest.mark.parametrize("open_cmd", [BARE_OPEN, C.open_(1), C.open_(7)],
                         ids=["bare", "OPEN(1)", "OPEN(7)"])
def test_open_bare_or_with_argument_then_pulse_in_the_same_read(open_cmd):
    """p2os and the CLOSE-first client: OPEN, then at once PULSE (from a second thread)."""
    h = Harness()
    _synced(h)
    assert h.send(open_cmd + C.pulse()) == []     # no echo of the PULSE: it is a command now
    assert h.fw.is_open
    sips = h.sips(0.5)
    assert len(sips) >= 4 and all(s.type == 0x32 for s in sips)


@pytest.mark.parametrize("close_cmd", [BARE_CLOSE, C.close(1), C.close(0)],
                         ids=["bare", "CLOSE(1)", "CLOSE(0)"])
def test_close_bare_or_with_argument_ends_an_open_session(close_cmd):
    h = Harness()
    h.open()
    assert h.sips(0.3)
    assert h.send(close_cmd) == []                # CLOSE is never answered with an identity
    assert h.fw.state is SessionState.WAIT_SYNC
    assert h.sips(0.5) == []
    _synced(h)


def test_close_with_argument_while_synced_returns_to_wait_bare_2_is_ignored():
    h = Harness()
    _synced(h)
    assert h.send(BARE_CLOSE) == []               # a SYNC2 retry or a bare CLOSE: ignored
    assert h.fw.state is SessionState.SYNCED
    assert h.send(C.close(1)) == []
    assert h.fw.state is SessionState.WAIT_SYNC
    assert h.send(BARE_OPEN) == []                # OPEN without a handshake: ignored
    assert not h.fw.is_open


def test_syncs_while_open_are_pulse_open_and_close():
    """SYNC0 = PULSE (SIPs go on, no echo: ARIA's reconnect test keys on the SIP), SYNC1 =
    OPEN (already open: ignored), SYNC2 = CLOSE (the session ends, no identity)."""
    h = Harness()
    h.open()
    h.send(C.vel(0.2))
    out = h.send(C.sync0()) + h.run(0.25)
    assert out and all(isinstance(p, Sip) for p in out)
    out = h.send(C.sync1()) + h.run(0.25)
    assert out and all(isinstance(p, Sip) for p in out)
    assert h.fw.is_open and h.fw.stats.sessions == 1
    assert h.send(C.sync2()) == []
    assert h.fw.state is SessionState.WAIT_SYNC and h.sips(0.5) == []
    _synced(h)


def test_half_done_handshake_is_forgotten_after_silence_and_at_connection_loss():
    h = Harness()
    h.send(C.sync0()), h.send(C.sync1())
    h.run(2.5)                                    # longer than HandshakeRules.expire_s
    assert h.send(C.sync2()) == []                # a stale SYNC1 does not make this a SYNC2
    h.send(C.sync0()), h.send(C.sync1())
    h.fw.connection_lost()                        # pty hangup / new TCP client
    assert h.send(C.sync2()) == []
    _synced(h)
    h.fw.connection_lost()                        # synced but never opened: back to wait
    assert h.fw.state is SessionState.WAIT_SYNC
    assert h.send(BARE_OPEN) == []
    _synced(h)


def test_open_session_survives_connection_loss():
    h = Harness()
    h.open()
    h.fw.connection_lost()
    assert h.fw.is_open and h.sips(0.3)           # a real robot cannot notice (spec §4.4)


def test_the_issue_trace_close_first_type_matching_client():
    """Issue 12's trace: bare CLOSE, SYNC0..2 (each matched by type byte), bare OPEN, PULSE:
    SIPs flow."""
    h = Harness()
    replies = h.send(BARE_CLOSE)
    for n, pkt in enumerate((C.sync0(), C.sync1(), C.sync2())):
        replies += h.send(pkt)
        assert [type(p) for p in replies] == [SyncReply if n < 2 else Identity]
        replies = []
    h.send(BARE_OPEN)
    h.send(C.pulse())
    assert len(h.sips(1.0)) >= 9


def test_handshake_rules_reject_nonpositive_expiry():
    with pytest.raises(ValueError, match="expire_s"):
        HandshakeRules(expire_s=0)


def test_sync_handshake_unit():
    s = SyncHandshake()
    assert s.receive(2, True, 0.0) is SyncReplyKind.CLOSE
    assert s.receive(0, True, 0.1) is SyncReplyKind.ECHO0
    assert s.receive(1, False, 0.2) is SyncReplyKind.NONE      # OPEN(1) is not a SYNC1
    assert s.receive(1, True, 0.3) is SyncReplyKind.ECHO1
    assert s.receive(18, False, 0.4) is SyncReplyKind.NONE     # CONFIG: progress unchanged
    assert s.receive(2, True, 0.5) is SyncReplyKind.IDENTITY
    assert s.progress == 0


# ------------------------------------------------------------------------------ property
_PACKETS = {
    "SYNC0/PULSE": C.sync0(), "SYNC1/OPEN": C.sync1(), "SYNC2/CLOSE": C.sync2(),
    "OPEN(1)": C.open_(1), "CLOSE(1)": C.close(1), "PKT0(1)": encode_packet(bytes((0, 0x3B, 1, 0))),
    "PKT2(str)": encode_packet(bytes((2, 0x2B, 1, 65))), "CONFIG(1)": C.config_request(1),
    "ENABLE(1)": C.enable(True), "VEL": C.vel(0.2), "SONAR(0)": C.sonar(False),
    "junk": b"WMS2\r\xfa\xfb\x03", "IOREQ(2)": C.iorequest(2),
}
_STEP = st.one_of(st.sampled_from(sorted(_PACKETS)),
                  st.sampled_from([0.01, 0.05, 0.3, 1.2, 2.5]))


def _identity_violations(rules: HandshakeRules, steps: list) -> list[str]:
    """Run the steps; return the steps after which an identity appeared unasked."""
    h = Harness(FirmwareConfig(watchdog_s=1e6, handshake=rules))
    h.fw.receive(b"", 0.0)
    last_012: tuple[str, list] | None = None   # last packet numbered 0/1/2 and its replies
    bad = []
    for step in steps:
        if isinstance(step, float):
            if any(isinstance(p, Identity) for p in h.run(step, step=0.05)):
                bad.append(f"time {step}")
            continue
        was_open = h.fw.is_open
        replies = h.send(_PACKETS[step])
        if any(isinstance(p, Identity) for p in replies):
            in_sequence = (step == "SYNC2/CLOSE" and not was_open and last_012 is not None
                           and last_012[0] == "SYNC1/OPEN" and SyncReply(1) in last_012[1])
            if not in_sequence:
                bad.append(step)
        if step in ("SYNC0/PULSE", "SYNC1/OPEN", "SYNC2/CLOSE", "OPEN(1)", "CLOSE(1)",
                    "PKT0(1)", "PKT2(str)"):
            last_012 = (step, replies)
    return bad


@settings(max_examples=150, deadline=None)
@given(st.lists(_STEP, max_size=40))
def test_property_identity_only_in_reply_to_an_in_sequence_sync2(steps):
    assert _identity_violations(HandshakeRules(), steps) == []


def test_property_oracle_catches_the_lenient_firmware():
    """The oracle above is not vacuous: MobileSim's lenient reading fails it on issue 12's
    first step (a bare CLOSE before SYNC0 answered with an identity)."""
    assert _identity_violations(HandshakeRules(strict=False), ["SYNC2/CLOSE"]) == ["SYNC2/CLOSE"]
    assert _identity_violations(HandshakeRules(), ["SYNC2/CLOSE"]) == []
