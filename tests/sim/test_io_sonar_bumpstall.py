"""IO packets (IOREQUEST/DIGOUT), sonar arrays on demand (SONAR) and bump stall (BUMPSTALL).

Sans-IO (tests/sim/_harness.py): every assertion is on decoded wire bytes; the IO packet is
decoded here the way ARIA's ``processIOPacket`` reads it (spec §6.3), independently of the
simulator's encoder.
"""

from __future__ import annotations

import math

import pytest

from powerbot.arcos import commands as C
from powerbot.arcos.packets import RawPacket, Sip
from powerbot.sim.firmware import FirmwareConfig
from powerbot.sim.world import Wall, World

from ._harness import Harness


def _aria_io(p: RawPacket) -> tuple[list[int], list[int], list[int]]:
    """ARIA's processIOPacket: u8 n + n digital inputs, u8 n + n outputs, u8 n + n u16."""
    b = p.payload
    i = 0
    out = []
    for width in (1, 1, 2):
        n = b[i]
        i += 1
        vals = [int.from_bytes(b[i + k * width:i + (k + 1) * width], "little") for k in range(n)]
        i += n * width
        out.append(vals)
    assert i == len(b), "nothing after the analog channels"
    return out[0], out[1], out[2]


def _io(packets: list) -> list[RawPacket]:
    return [p for p in packets if isinstance(p, RawPacket) and p.type == 0xF0]


# ---------------------------------------------------------------------------------- IO
def test_iorequest_one_then_stream_then_stop_each_right_after_a_sip():
    h = Harness()
    h.open()
    assert _io(h.run(0.5)) == []                      # nothing unasked
    h.send(C.iorequest(1))
    out = h.run(0.5)
    assert len(_io(out)) == 1
    i = out.index(_io(out)[0])
    assert isinstance(out[i - 1], Sip)                # sent after the SIP (§6.3, §8)
    h.send(C.iorequest(2))
    out = h.run(1.0)
    assert 9 <= len(_io(out)) <= 11
    assert len(_io(out)) == len([p for p in out if isinstance(p, Sip)])
    h.send(C.iorequest(0))
    h.run(0.1)
    assert _io(h.run(0.5)) == []


def test_io_packet_reports_the_robot_state_and_digout_sets_outputs():
    h = Harness()
    h.open()
    h.fw.set_digital_inputs(0b1010_0101)
    h.fw.set_analog_input(2, 2.5)
    h.send(C.iorequest(2))
    digin, digout, analog = _aria_io(_io(h.run(0.2))[-1])
    assert digin == [0b1010_0101] and digout == [0xFF]
    assert len(analog) == 8 and analog[2] == 512 and analog[0] == 0
    h.send(C.digout(0b0000_1111, 0b0000_0101))         # change outputs 0-3 only
    digin, digout, analog = _aria_io(_io(h.run(0.2))[-1])
    assert digout == [0b1111_0101]
    assert h.fw.digital_outputs == 0b1111_0101
    sip = [p for p in h.run(0.2) if isinstance(p, Sip)][-1]
    assert sip.digout == 0b1111_0101 and sip.digin == 0b1010_0101
    h.send(C.digout(0xFF, 0x80))                       # negative low byte arrives as 0x1B
    assert _aria_io(_io(h.run(0.2))[-1])[1] == [0x80]


def test_io_stream_ends_with_the_session():
    h = Harness()
    h.open()
    h.send(C.iorequest(2))
    h.run(0.3)
    h.send(C.close(1))
    h.run(0.1)
    h.open()
    assert _io(h.run(0.5)) == []


# ------------------------------------------------------------------------------- sonar
def _last_sip(h: Harness, dt: float = 0.1) -> Sip:
    return [p for p in h.run(dt) if isinstance(p, Sip)][-1]


def test_sonar_flag_and_readings_follow_within_one_sip_cycle():
    h = Harness()
    h.open()
    h.send(C.sonar(False))
    s = _last_sip(h)                                   # the very next SIP (100 ms)
    assert s.flags & 0x1E == 0 and s.sonar == ()
    h.send(C.sonar(True))
    s = _last_sip(h)
    assert s.flags & 0x1E == 0x1E and len(s.sonar) == 31


@pytest.mark.parametrize("array", [1, 2, 3, 4])
def test_sonar_one_array_off_and_on(array):
    h = Harness()
    h.open()
    h.send(C.int_command(28, (1 << array)))            # bit 0 = 0: array off
    s = _last_sip(h)
    assert s.flags & 0x1E == 0x1E & ~(1 << array)
    numbers = {n for n, _ in s.sonar}
    assert numbers and not numbers & set(range(8 * (array - 1), 8 * array))
    h.send(C.sonar(False))                             # all off
    h.send(C.int_command(28, (1 << array) | 1))        # this array on
    s = _last_sip(h)
    assert s.flags & 0x1E == 1 << array
    assert {n for n, _ in s.sonar} <= set(range(8 * (array - 1), 8 * array))
    assert s.sonar


def test_sonar_arrays_back_on_at_every_open():
    h = Harness()
    h.open()
    h.send(C.sonar(False))
    h.send(C.close(1))
    h.open()
    assert _last_sip(h).flags & 0x1E == 0x1E


# --------------------------------------------------------------------------- bumpstall
WALL = (Wall(1.0, -2.0, 1.0, 2.0),)     # 1 m ahead; the front bumper is 0.369 m ahead


def _toward_wall(mode: int, backwards: bool = False) -> tuple[Harness, list[Sip]]:
    walls = (Wall(-1.0, -2.0, -1.0, 2.0),) if backwards else WALL
    h = Harness(world=World(walls=walls, solid=False))   # ghost wall: only the bumper acts
    h.open()
    h.send(C.bumpstall(mode))
    h.send(C.vel(-0.3 if backwards else 0.3))
    sips = [p for p in h.run(4.0) if isinstance(p, Sip)]
    return h, sips


def _stall_bits(s: Sip) -> int:
    return s.stall_bumpers & 0x0101


@pytest.mark.parametrize("mode", [1, 3])
def test_front_bump_stall_cuts_the_motors_and_the_sip_shows_it(mode):
    h, sips = _toward_wall(mode)
    touched = [i for i, s in enumerate(sips) if s.stall_bumpers & 0xFE00]
    assert touched, "the front bumper reached the (ghost) wall"
    first = touched[0]
    assert _stall_bits(sips[first]) == 0x0101            # stall shown in the touching SIP
    x = h.fw.plant.true_pose()[0]
    assert x < 1.0 - 0.369 + 0.06                         # braked: the robot did not drive on
    assert sips[-1].left_vel == sips[-1].right_vel == 0
    assert h.fw.bump_stalled and _stall_bits(sips[-1]) == 0x0101
    # VEL forward again: stalls again at once; backing off releases the stall
    h.send(C.vel(0.3))
    assert _stall_bits(_last_sip(h)) == 0x0101
    h.send(C.vel(-0.2))
    sips = [p for p in h.run(2.0) if isinstance(p, Sip)]
    assert _stall_bits(sips[-1]) == 0 and sips[-1].stall_bumpers & 0xFE00 == 0
    assert h.fw.plant.true_pose()[0] < x - 0.1


@pytest.mark.parametrize("mode", [0, 2])
def test_front_bump_without_front_bumpstall_drives_on(mode):
    h, sips = _toward_wall(mode)
    assert any(s.stall_bumpers & 0xFE00 for s in sips)
    assert not any(_stall_bits(s) for s in sips)
    assert h.fw.plant.true_pose()[0] > 1.0                # ghost wall: it drove through


@pytest.mark.parametrize("mode,stalls", [(2, True), (3, True), (1, False)])
def test_rear_bump_stall(mode, stalls):
    h, sips = _toward_wall(mode, backwards=True)
    assert any(s.stall_bumpers & 0x00FE for s in sips)
    assert any(_stall_bits(s) == 0x0101 for s in sips) is stalls
    assert (h.fw.plant.true_pose()[0] > -1.0 + 0.542 - 0.06) is stalls


def test_bumpstall_default_comes_from_the_config_and_is_checked():
    h = Harness(FirmwareConfig(watchdog_s=1e6, bump_stall=1),
                world=World(walls=WALL, solid=False))
    h.open()
    h.send(C.vel(0.3))
    assert any(_stall_bits(s) for s in h.run(4.0) if isinstance(s, Sip))
    with pytest.raises(ValueError, match="bump_stall"):
        FirmwareConfig(bump_stall=4)


def test_turning_in_place_while_bump_stalled_is_free():
    h, _ = _toward_wall(1)
    th0 = h.fw.plant.true_pose()[2]
    h.send(C.rvel(math.radians(20)))
    h.run(2.0)
    assert h.fw.plant.true_pose()[2] - th0 > math.radians(15)
