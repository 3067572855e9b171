"""The tx hook's name of a write (``Send.what``) gives the field log's label without parsing the
bytes: for every write a client session makes, ``send_label(what)`` equals what reading the
frame gives (``frame_command_names``), the name the log documents (docs/log-format.md)."""

from __future__ import annotations

from powerbot.arcos import commands as cmds
from powerbot.arcos.constants import (
    Command,
    command_label,
    frame_command_names,
    packet_type_name,
    send_label,
)

from ..support import lockstep_session


def test_every_write_of_a_session_is_named_as_its_frame_reads() -> None:
    sent: list[tuple[bytes, str]] = []
    s = lockstep_session(enable=True, settle_s=0.3,
                         client_kw={"on_tx": lambda data, t, what: sent.append((data, what))})
    c = s.client
    c.set_velocity_limits(0.8, 1.0)
    c.set_velocity_limits(w_max_rad_s=0.5)
    c.set_accel_limits(0.5, 0.6, 1.0, 1.1)
    c.set_accel_limits(decel_m_s2=0.4)
    c.set_velocity(0.2, 0.1)
    c.poll(1.2)            # keep-alives and the sticky velocity repeat
    c.stop()
    c.enable_motors(False)
    c.send_raw(cmds.vel(0.0), "VEL")
    c.close()
    whats = {w for _, w in sent}
    # the handshake, the keep-alive, the limits, the motion and the close path all appear
    assert {"SYNC0", "SYNC1", "SYNC2", "ENABLE 1", "ENABLE 0", "velocity", "stop",
            "SETV+SETRV", "SETRV", "SETA+SETA+SETRA+SETRA", "SETA", "VEL"} <= whats, whats
    assert "PULSE" in whats or "velocity" in whats
    for data, what in sent:
        assert send_label(what) == frame_command_names(data), (what, data.hex())


def test_labels_and_names() -> None:
    assert send_label("PULSE") == "SYNC0/PULSE" == command_label(0)
    assert send_label("ENABLE 1") == "ENABLE"
    assert send_label("stop") == "VEL+RVEL"
    assert send_label("WMS2") == "WMS2"             # no command: kept
    assert command_label(14) == "0x0e"
    assert frame_command_names(b"WMS2\r") == "short"
    assert frame_command_names(cmds.vel(0.1) + cmds.rvel(0.0)) == "VEL+RVEL"
    assert packet_type_name(0x32) == "SIP_STOPPED"
    assert packet_type_name(0x03) == "0x03"
    assert command_label(int(Command.CLOSE)) == "SYNC2/CLOSE"
