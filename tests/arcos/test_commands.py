"""Command encoders (spec §2-3): worked packets byte for byte, the 0x1B rule, strings, VEL2,
range errors and server-side decoding."""

from __future__ import annotations

import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from powerbot.arcos import commands as c
from powerbot.arcos.codec import Decoder
from powerbot.arcos.constants import Command, command_names
from powerbot.arcos.errors import ArcosError, CommandError


def h(s: str) -> bytes:
    return bytes.fromhex(s)


# (encoder call, §1.6 bytes)
WORKED = [
    (c.sync0, "FA FB 03 00 00 00"),
    (c.sync1, "FA FB 03 01 00 01"),
    (c.sync2, "FA FB 03 02 00 02"),
    (lambda: c.open_(None), "FA FB 03 01 00 01"),
    (c.open_, "FA FB 06 01 3B 01 00 02 3B"),
    (c.pulse, "FA FB 03 00 00 00"),
    (lambda: c.close(None), "FA FB 03 02 00 02"),
    (c.close, "FA FB 06 02 3B 01 00 03 3B"),
    (lambda: c.enable(True), "FA FB 06 04 3B 01 00 05 3B"),
    (lambda: c.enable(False), "FA FB 06 04 3B 00 00 04 3B"),
    (c.config_request, "FA FB 06 12 3B 01 00 13 3B"),
    (lambda: c.sonar(True), "FA FB 06 1C 3B 01 00 1D 3B"),
    (lambda: c.vel(0.3), "FA FB 06 0B 3B 2C 01 37 3C"),
    (lambda: c.vel(-0.3), "FA FB 06 0B 1B 2C 01 37 1C"),
    (lambda: c.rvel(math.radians(30)), "FA FB 06 15 3B 1E 00 33 3B"),
    (lambda: c.rvel(math.radians(-30)), "FA FB 06 15 1B 1E 00 33 1B"),
    (lambda: c.head(math.pi / 2), "FA FB 06 0C 3B 5A 00 66 3B"),
    (lambda: c.dhead(-math.pi / 4), "FA FB 06 0D 1B 2D 00 3A 1B"),
    (lambda: c.seta(-0.3), "FA FB 06 05 1B 2C 01 31 1C"),
    (lambda: c.setv(1.5), "FA FB 06 06 3B DC 05 E2 40"),
    (c.seto, "FA FB 03 07 00 07"),
    (lambda: c.encoder(2), "FA FB 06 13 3B 02 00 15 3B"),
    (lambda: c.hostbaud(38400), "FA FB 06 32 3B 02 00 34 3B"),
    (lambda: c.batteryinfo(1), "FA FB 06 3E 3B 01 00 3F 3B"),
    (lambda: c.say("AB"), "FA FB 08 0F 2B 02 41 42 00 53 6C"),
    (lambda: c.vel2(0.1, 0.2, 20), "FA FB 06 20 3B 0A 05 2A 40"),
    (lambda: c.vel2(-0.1, 0.2, 20), "FA FB 06 20 1B F6 04 16 1F"),
    (lambda: c.encode_command(Command.VEL, 300), "FA FB 06 0B 3B 2C 01 37 3C"),
    (lambda: c.encode_command(Command.SAY, "AB"), "FA FB 08 0F 2B 02 41 42 00 53 6C"),
]


@pytest.mark.parametrize("i", range(len(WORKED)))
def test_worked_packets(i: int) -> None:
    fn, expected = WORKED[i]
    assert fn() == h(expected)


def test_aliases_share_numbers() -> None:
    assert Command.PULSE is Command.SYNC0
    assert Command.OPEN == 1 and Command.CLOSE == 2
    assert command_names(0) == ("SYNC0", "PULSE")
    assert Command(55).name == "ESTOP"


def test_zero_is_intarg() -> None:
    assert c.encode_command(Command.VEL, 0)[4] == 0x3B
    assert c.vel(-0.0001)[4] == 0x3B  # rounds to 0 → 0x3B 00 00


@pytest.mark.parametrize("v", [0, 1, 32767, -1, -32767])
def test_int_extremes_roundtrip(v: int) -> None:
    (pkt,) = Decoder().feed(c.encode_command(Command.VEL, v))
    assert c.decode_command(pkt) == c.ClientCommand(Command.VEL, v)


@pytest.mark.parametrize("v", [32768, -32768, 10**6])
def test_int_out_of_range_names_command(v: int) -> None:
    with pytest.raises(CommandError) as ei:
        c.encode_command(Command.VEL, v)
    msg = str(ei.value)
    assert "VEL(11)" in msg and "32767" in msg and str(v) in msg
    assert isinstance(ei.value, ArcosError)
    assert ei.value.found == v


def test_si_out_of_range() -> None:
    with pytest.raises(CommandError, match="MOVE"):
        c.move(40.0)  # 40000 mm
    with pytest.raises(CommandError):
        c.vel(float("nan"))


def test_string_limits() -> None:
    assert len(c.encode_command(Command.TTY2, "x" * 199)) == 3 + 1 + 1 + 1 + 199 + 1 + 2
    with pytest.raises(CommandError, match="199"):
        c.encode_command(Command.TTY2, "x" * 200)
    with pytest.raises(CommandError):
        c.encode_command(Command.TTY2, "é")


def test_bytes_argument_has_no_nul() -> None:
    raw = c.encode_command(Command.TTY2, b"\x01\x02")
    assert raw[3:-2] == bytes((42, 0x2B, 2, 1, 2))


def test_vel2_range() -> None:
    assert c.vel2(2.54, -2.56, 20)  # 127, -128
    with pytest.raises(CommandError, match="left"):
        c.vel2(2.6, 0.0, 20)
    with pytest.raises(CommandError, match="right"):
        c.vel2(0.0, -2.6, 20)


def test_hostbaud_codes() -> None:
    for baud, code in [(9600, 0), (19200, 1), (38400, 2), (57600, 3), (115200, 4)]:
        (pkt,) = Decoder().feed(c.hostbaud(baud))
        assert c.decode_command(pkt).value == code
    with pytest.raises(CommandError, match="baud"):
        c.hostbaud(4800)


def test_digout_negative_high_byte() -> None:
    raw = c.digout(0xFF, 0x01)  # word 0xFF01 = -255 → NINTARG 255
    assert raw[4] == 0x1B
    (pkt,) = Decoder().feed(raw)
    cmd = c.decode_command(pkt)
    assert cmd.value == -255
    assert c.split_2bytes(cmd.value) == (-1, 1)


def test_every_typed_encoder_frames() -> None:
    calls = [
        c.polling(bytes(range(8))), c.rotate(0.5), c.setrv(1.0), c.joyinfo(2),
        c.setrvdir(-0.2), c.dchead(0.3), c.setra(-1.0), c.imurequest(1), c.stop(),
        c.pbioport(11, True), c.gripper(1), c.adsel(2), c.gripperval(3),
        c.gripper_request(2), c.iorequest(2), c.ptupos(1, 200), c.tty2("hi"), c.getaux(10),
        c.bumpstall(3), c.tcm2(1), c.joydrive(True), c.sonarcycle(0.05), c.movingblink(False),
        c.aux1baud(9600), c.aux2baud(19200), c.aux3baud(115200), c.estop(), c.estall(True),
        c.gyro(True), c.tty4(b"x"), c.getaux3(1), c.calcomp(0), c.tty3("y"), c.getaux2(2),
        c.charge(True), c.power(Command.POWER_LRF, True), c.latvel(0.1), c.lataccel(-0.3),
        c.sim_set_pose(1.0, -2.0, math.pi), c.sim_reset(), c.sim_message("hello"),
        c.sim_exit(0), c.sim_stat(2), c.battest(12.5), c.say([(10, 50), (20, 60)]),
        c.int_command(Command.ROTKP, 40),
    ]
    d = Decoder()
    for raw in calls:
        (pkt,) = d.feed(raw)
        assert pkt.raw == raw


def test_decode_sim_set_pose_str_like() -> None:
    (pkt,) = Decoder().feed(c.sim_set_pose(1.0, -2.0, math.pi))
    assert pkt.payload[0] == 0x2B
    assert int.from_bytes(pkt.payload[1:5], "little", signed=True) == 1000


def test_decode_string_trusts_length_byte() -> None:
    (pkt,) = Decoder().feed(c.say("AB"))
    assert c.decode_command(pkt) == c.ClientCommand(Command.SAY, b"AB")


def test_decode_short_and_odd() -> None:
    from powerbot.arcos.codec import Packet

    assert c.decode_command(Packet(4, b"", b"")).value is None
    assert c.decode_command(Packet(4, b"\x3b", b"")).value == 0
    assert c.decode_command(Packet(4, b"\x1b\x05", b"")).value == -5
    assert c.decode_command(Packet(4, b"\x2b\x09ab", b"")).value == b"ab"
    assert c.decode_command(Packet(4, b"\x99\x01\x02", b"")).value is None


# --- property tests ------------------------------------------------------------------------

cmd_numbers = st.integers(0, 255)


@settings(derandomize=True)
@given(cmd_numbers, st.integers(-32767, 32767))
def test_int_roundtrip(cmd: int, v: int) -> None:
    (pkt,) = Decoder().feed(c.encode_command(cmd, v))
    assert c.decode_command(pkt) == c.ClientCommand(cmd, v)


@settings(derandomize=True)
@given(cmd_numbers, st.text(alphabet=st.characters(max_codepoint=127), max_size=199))
def test_str_roundtrip(cmd: int, s: str) -> None:
    (pkt,) = Decoder().feed(c.encode_command(cmd, s))
    assert c.decode_command(pkt) == c.ClientCommand(cmd, s.encode())


@settings(derandomize=True)
@given(cmd_numbers, st.binary(max_size=199))
def test_bytes_roundtrip(cmd: int, b: bytes) -> None:
    (pkt,) = Decoder().feed(c.encode_command(cmd, b))
    assert c.decode_command(pkt) == c.ClientCommand(cmd, b)


@settings(derandomize=True)
@given(cmd_numbers)
def test_bare_roundtrip(cmd: int) -> None:
    (pkt,) = Decoder().feed(c.encode_command(cmd))
    assert c.decode_command(pkt) == c.ClientCommand(cmd, None)


@settings(derandomize=True)
@given(st.integers(-128, 127), st.integers(-128, 127))
def test_vel2_roundtrip(left: int, right: int) -> None:
    (pkt,) = Decoder().feed(c.vel2(left * 0.02, right * 0.02, 20))
    cmd = c.decode_command(pkt)
    assert c.split_2bytes(cmd.value) == (left, right)


@settings(derandomize=True)
@given(st.floats(-30.0, 30.0))
def test_vel_rounds_to_mm(v: float) -> None:
    (pkt,) = Decoder().feed(c.vel(v))
    assert c.decode_command(pkt).value == round(v * 1000)
