"""Server packets (spec §4.1, §5.2, §6.1, §6.2): worked packets decode and re-encode byte for
byte, short packets never raise, optional tail groups, and encode→decode identity."""

from __future__ import annotations

import dataclasses

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from powerbot.arcos.codec import Decoder, Packet, encode_packet
from powerbot.arcos.errors import ProtocolError
from powerbot.arcos.packets import (
    CONFIG_LAYOUT,
    SIP_TAIL_GROUPS,
    ConfigPacket,
    EncoderPacket,
    Identity,
    RawPacket,
    Sip,
    SyncReply,
    decode_packet,
    encode_config,
    encode_encoder,
    encode_identity,
    encode_sip,
    encode_sync_reply,
)

SYNC2_P3DX = ("FA FB 1A 02 4D 6F 62 69 6C 65 53 69 6D 00 50 69 6F 6E 65 65 72 00 70 33 64 78 00 "
              "93 45")
SYNC2_POWERBOT = ("FA FB 1E 02 4D 6F 62 69 6C 65 53 69 6D 00 50 69 6F 6E 65 65 72 00 70 6F 77 65 "
                  "72 62 6F 74 00 93 39")
MIN_SIP = ("FA FB 1B 32 00 00 00 00 00 00 00 00 00 00 82 00 00 00 00 00 00 00 00 00 00 00 FF FF "
           "33 7E")
SIP_EX = ("FA FB 28 32 E8 03 0C FE 00 04 64 00 78 00 7D 00 00 00 00 1F 00 00 02 00 DC 05 01 C4 09 "
          "00 00 00 FF FF 7D 00 00 17 00 00 00 39 B1")
CONFIG = """FA FB 7F 20 50 69 6F 6E 65 65 72 00 70 6F 77 65 72 62 6F 74 00 53 49 4D 00 00
68 01 D0 07
2C 01 E8 03 90 01 4D 6F 62 69 6C 65 53 69 6D 00 64 00 00 00 00 01 00 01 00 00 00 00 D0 07
00 00 00 00 00 00 00 00 00 64 00 E8 03 64 00 64 00 00 00 00 00 00 00 2C 01 2C 01 00 00 00
00 00 00 07 05 00 00 00 00 00 00 00 00 00 00 00 00 53 2E 30 00 00 00 00 00 00 00 00 00 00
00 00 00 00 00 00 00 00 61 CA"""


def one(raw: bytes) -> Packet:
    (pkt,) = Decoder().feed(raw)
    return pkt


def test_sync_replies() -> None:
    for n in (0, 1):
        raw = encode_sync_reply(n)
        assert raw == bytes((0xFA, 0xFB, 3, n, 0, n))
        assert decode_packet(one(raw)) == SyncReply(n)
    with pytest.raises(ProtocolError):
        encode_sync_reply(7)


@pytest.mark.parametrize("hexs,sub", [(SYNC2_P3DX, "p3dx"), (SYNC2_POWERBOT, "powerbot")])
def test_identity_worked(hexs: str, sub: str) -> None:
    raw = bytes.fromhex(hexs)
    ident = Identity("MobileSim", "Pioneer", sub)
    assert decode_packet(one(raw)) == ident
    assert encode_identity(ident) == raw


def test_bare_sync2_is_empty_identity() -> None:
    assert decode_packet(one(bytes.fromhex("FA FB 03 02 00 02"))) == Identity("", "", "")


def test_minimal_sip() -> None:
    raw = bytes.fromhex(MIN_SIP)
    sip = decode_packet(one(raw))
    expected = Sip(type=0x32, battery_dv=130, grip_state=0, anport=0, analog=0, digin=0xFF,
                   digout=0xFF)
    assert sip == expected
    assert encode_sip(expected) == raw


def test_sip_example() -> None:
    raw = bytes.fromhex(SIP_EX)
    sip = decode_packet(one(raw))
    expected = Sip(type=0x32, xpos=1000, ypos=0xFE0C, th_counts=1024, left_vel=100,
                   right_vel=120, battery_dv=125, stall_bumpers=0, control=0, flags=0x001F,
                   compass=0, sonar=((0, 1500), (1, 2500)), grip_state=0, anport=0, analog=0,
                   digin=0xFF, digout=0xFF, battery_x10=125, charge_state=0, rotvel_ddeg_s=23,
                   fault_flags=0)
    assert sip == expected
    assert encode_sip(expected) == raw
    # counters wrap: y = -500 encodes to the same bytes as 0xFE0C
    assert encode_sip(dataclasses.replace(expected, ypos=-500)) == raw


def test_config_worked() -> None:
    raw = bytes.fromhex(CONFIG)
    cfg = decode_packet(one(raw))
    assert isinstance(cfg, ConfigPacket)
    assert (cfg.robot_class, cfg.subclass, cfg.serial, cfg.name) == (
        "Pioneer", "powerbot", "SIM", "MobileSim")
    assert (cfg.rot_vel_top, cfg.trans_vel_top, cfg.rot_accel_top, cfg.trans_accel_top) == (
        360, 2000, 300, 1000)
    assert cfg.pwm_max == 400 and cfg.sip_cycle_ms == 100 and cfg.watchdog_ms == 2000
    assert (cfg.front_sonar, cfg.rear_sonar) == (1, 1)
    assert (cfg.rot_vel_max, cfg.trans_vel_max, cfg.rot_accel, cfg.rot_decel) == (
        100, 1000, 100, 100)
    assert (cfg.trans_accel, cfg.trans_decel) == (300, 300)
    assert (cfg.front_bumps, cfg.rear_bumps, cfg.auto_baud) == (7, 5, 0)
    assert cfg.firmware_version == "S.0"
    assert cfg.powerbot_charge_threshold == 0
    assert cfg.pdb_port is None  # MobileSim stops after PowerbotChargeThreshold
    assert encode_config(cfg) == raw


def test_short_config_missing_fields_are_none() -> None:
    cfg = decode_packet(Packet(0x20, b"Pioneer\x00p3dx\x00", b""))
    assert cfg.robot_class == "Pioneer" and cfg.subclass == "p3dx"
    assert cfg.serial is None and cfg.trans_vel_top is None


def test_config_field_cut_in_middle_reads_zero_bytes() -> None:
    cfg = decode_packet(Packet(0x20, b"A\x00B\x00C\x00\x01\x68", b""))
    assert cfg.four_mots == 1 and cfg.rot_vel_top == 0x68 and cfg.trans_vel_top is None


def test_config_layout_covers_all_fields() -> None:
    assert [n for n, _ in CONFIG_LAYOUT] == [f.name for f in dataclasses.fields(ConfigPacket)]
    assert len(CONFIG_LAYOUT) == 67


def test_encoder_packet() -> None:
    enc = EncoderPacket(-123456, 2**31 - 1)
    raw = encode_encoder(enc)
    assert raw[3] == 0x90 and len(raw) == 3 + 1 + 8 + 2
    assert decode_packet(one(raw)) == enc
    assert decode_packet(Packet(0x90, b"\x01", b"")) == EncoderPacket(1, 0)


def test_unknown_type_is_raw() -> None:
    assert decode_packet(Packet(0x62, b"\x01\x02", b"")) == RawPacket(0x62, b"\x01\x02")


def test_sip_tail_stops_at_first_none() -> None:
    base = Sip(battery_dv=120, grip_state=1, anport=2, analog=3, digin=4, digout=5,
               battery_x10=121, charge_state=None, rotvel_ddeg_s=50)
    sip = decode_packet(one(encode_sip(base)))
    assert sip.battery_x10 == 121 and sip.charge_state is None and sip.rotvel_ddeg_s is None


def test_sip_partial_group_not_written() -> None:
    raw = encode_sip(Sip(grip_state=1, anport=None, analog=3, digin=4, digout=5))
    assert decode_packet(one(raw)).grip_state is None


def test_sip_max_sonar_and_count() -> None:
    sip = Sip(sonar=tuple((i, 100 + i) for i in range(32)), grip_state=0, anport=0, analog=0,
              digin=0, digout=0)
    raw = encode_sip(sip, max_sonar=5)
    assert raw[22] == 5  # §5.2: SONAR COUNT at packet offset 22
    assert decode_packet(one(raw)).sonar == sip.sonar[:5]


def test_full_powerbot_sip_is_137_bytes() -> None:
    sip = Sip(sonar=tuple((i, 5000) for i in range(32)), grip_state=0, anport=0, analog=0,
              digin=0xFF, digout=0xFF, battery_x10=130, charge_state=0, rotvel_ddeg_s=0,
              fault_flags=0, latvel=0, temperature=-127, state_of_charge=100)
    assert len(encode_sip(sip)) == 137  # §5.4


def test_sip_field_range_checked() -> None:
    with pytest.raises(ProtocolError, match="left_vel"):
        encode_sip(Sip(left_vel=40000))
    with pytest.raises(ProtocolError, match="0x32"):
        encode_sip(Sip(type=0x34))


@pytest.mark.parametrize("n", range(60))
def test_truncated_sip_never_raises(n: int) -> None:
    payload = bytes.fromhex(SIP_EX)[4:-2][:n]
    sip = decode_packet(Packet(0x32, payload, b""))
    assert isinstance(sip, Sip)


def test_sonar_count_larger_than_data() -> None:
    payload = bytes(18) + b"\x05" + b"\x01\x10\x00"  # claims 5 pairs, has 1
    sip = decode_packet(Packet(0x33, payload, b""))
    assert sip.sonar == ((1, 16),) and sip.grip_state is None


# --- property tests ------------------------------------------------------------------------

u8, i8 = st.integers(0, 255), st.integers(-128, 127)
u16, i16 = st.integers(0, 0xFFFF), st.integers(-32768, 32767)
u32 = st.integers(0, 2**32 - 1)
KIND = {"u8": u8, "i8": i8, "u16": u16, "i16": i16, "u32": u32,
        "i32": st.integers(-2**31, 2**31 - 1)}


@st.composite
def sips(draw: st.DrawFn) -> Sip:
    kw = {
        "type": draw(st.sampled_from([0x32, 0x33])), "xpos": draw(u16), "ypos": draw(u16),
        "th_counts": draw(i16), "left_vel": draw(i16), "right_vel": draw(i16),
        "battery_dv": draw(u8),
        "stall_bumpers": draw(u16), "control": draw(i16), "flags": draw(u16), "compass": draw(u8),
        "sonar": tuple(draw(st.lists(st.tuples(u8, u16), max_size=32))),
    }
    n_groups = draw(st.integers(0, len(SIP_TAIL_GROUPS)))
    for group in SIP_TAIL_GROUPS[:n_groups]:
        for name, kind in group:
            kw[name] = draw(KIND[kind])
    return Sip(**kw)


@settings(derandomize=True, max_examples=300)
@given(sips())
def test_sip_roundtrip(sip: Sip) -> None:
    raw = encode_sip(sip)
    if len(raw) > 258:
        return
    assert decode_packet(one(raw)) == sip


latin = st.text(alphabet=st.characters(min_codepoint=1, max_codepoint=255), max_size=12)


@st.composite
def configs(draw: st.DrawFn) -> ConfigPacket:
    n = draw(st.integers(0, len(CONFIG_LAYOUT)))
    kw = {}
    for name, kind in CONFIG_LAYOUT[:n]:
        kw[name] = draw(latin) if kind == "str" else draw(KIND[kind])
    return ConfigPacket(**kw)


@settings(derandomize=True)
@given(configs())
def test_config_roundtrip(cfg: ConfigPacket) -> None:
    raw = encode_config(cfg)
    got = decode_packet(one(raw))
    # a trailing empty string is indistinguishable from "absent" only if nothing follows it
    if cfg.bootloader_version == "" and cfg.config_flags is None:
        got = dataclasses.replace(got, bootloader_version="")
    assert got == cfg


@settings(derandomize=True)
@given(latin, latin, latin)
def test_identity_roundtrip(a: str, b: str, c: str) -> None:
    ident = Identity(a, b, c)
    assert decode_packet(one(encode_identity(ident))) == ident


@settings(derandomize=True)
@given(st.integers(0, 255), st.binary(max_size=250))
def test_decode_arbitrary_never_raises(t: int, payload: bytes) -> None:
    decode_packet(Packet(t, payload, encode_packet(bytes((t,)) + payload[:200])))
