"""The simulated laser rangefinder, streamed as MobileSim streams it to ARIA's
``ArSimulatedLaser`` (spec arcos-protocol §9.5, §3 commands 35-38 and 230-233).

Owns :class:`LaserConfig` (mounting pose and scan defaults, from the robot's parameter file:
``laser.x_mm``; a SICK LMS200 sweeping -90..+90 deg at 1 deg by default) and
:class:`SimLaser`, the sans-IO device the firmware drives:

* **Commands** (:meth:`SimLaser.command`). The old SRISim set ARIA sends (§9.5): 36 = start
  angle (deg), 37 = end angle (deg), 38 = increment x 100 (deg), 35 = enable (0 off, 1 =
  0x60 packets, 2 = extended 0x61 packets). The newer SIM_LRF set: 230 = SIM_LRF_ENABLE
  (same values; a trailing laser-index byte is ignored, there is one laser), 231/232/233 =
  FOV start/end (deg) and resolution (deg x 100).
* **Packets** (:meth:`SimLaser.packets`, called by the firmware after each SIP while enabled):
  the whole scan, ``total = (end - start) / increment + 1`` readings from the smaller angle
  to the larger, counter-clockwise (ARIA places reading i at start + i x increment from the
  sensor heading), in packets of at most 32 readings (MobileSim's ``MaxReadingsPerPacket``).
  0x60 leads with the odometry pose (mm, mm, deg, i16; ARIA skips it); 0x61 gives
  reflectance 0 and ends with laser index 0 and flags 0. :func:`encode_scan` writes the whole
  scan in one numpy conversion, byte for byte what ``arcos.packets.encode_sim_laser`` (the
  codec, which decodes them too) makes of each packet.
* **Ranges** are ray casts from the laser's true position (robot true pose + mounting
  offset) against the world's walls (``World.index.cast_fan``: each wall near enough is
  tested only against the rays inside the angle it subtends), in mm, plus optional Gaussian
  range noise (``noise_m``, seeded, drawn afresh each scan); a ray that hits nothing within
  ``max_range_m`` reads ``max_range_m``. While the true pose does not change (a robot at
  rest) the last cast is reused.

Choices: the laser is on the robot whether or not the client ever asks for it (it costs
nothing until enabled). ``flipped`` in the parameter file is recorded but does not reverse the
reading order: ARIA's simulated-laser path places readings from the start angle
counter-clockwise regardless. Enabling with start > end swaps them (ARIA sends min, max).
An increment that does not divide the span ends the scan at the last whole step.
"""

from __future__ import annotations

import math
import struct
from dataclasses import dataclass, replace

import numpy as np
import numpy.typing as npt

from powerbot.arcos.codec import encode_packet
from powerbot.arcos.constants import PacketType
from powerbot.arcos.params import RobotParams

from .world import World

__all__ = ["MAX_READINGS_PER_PACKET", "LaserConfig", "LaserScan", "SimLaser", "encode_scan"]

#: readings per 0x60/0x61 packet (MobileSim LaserPacketGenerator, spec §9.5)
MAX_READINGS_PER_PACKET = 32

#: command numbers (spec §3, §9.5)
OLD_ENABLE, OLD_START, OLD_END, OLD_INCREMENT = 35, 36, 37, 38
LRF_ENABLE, LRF_START, LRF_END, LRF_RES = 230, 231, 232, 233
COMMANDS = frozenset({OLD_ENABLE, OLD_START, OLD_END, OLD_INCREMENT, LRF_ENABLE, LRF_START,
                      LRF_END, LRF_RES})


@dataclass(frozen=True, slots=True)
class LaserConfig:
    """Mounting pose on the robot (m, rad, axle frame) and the scan a client gets by default."""

    x_m: float = 0.251
    y_m: float = 0.0
    th_rad: float = 0.0
    start_deg: float = -90.0
    end_deg: float = 90.0
    increment_deg: float = 1.0
    max_range_m: float = 32.0
    noise_m: float = 0.0
    flipped: bool = False

    def __post_init__(self) -> None:
        if not (self.max_range_m > 0 and math.isfinite(self.max_range_m)):
            raise ValueError(f"LaserConfig.max_range_m: expected > 0, found {self.max_range_m!r}")
        if not (self.noise_m >= 0 and math.isfinite(self.noise_m)):
            raise ValueError(f"LaserConfig.noise_m: expected >= 0, found {self.noise_m!r}")
        if not self.increment_deg > 0:
            raise ValueError(f"LaserConfig.increment_deg: expected > 0, found "
                             f"{self.increment_deg!r}")

    @classmethod
    def from_params(cls, params: RobotParams | None, **overrides: float) -> LaserConfig:
        """The first laser of the robot parameters (x offset, flipped), else the PowerBot's
        (x = 251 mm, spec §7); ``overrides`` replace any field."""
        base = cls()
        if params is not None and params.laser is not None:
            base = replace(base, x_m=float(params.laser.x_m), flipped=params.laser.flipped)
        # float values for the float fields; mypy's replace() check also matches them against
        # the one bool field (flipped), which overrides never set
        return replace(base, **overrides) if overrides else base  # type: ignore[arg-type]


@dataclass(frozen=True, slots=True)
class LaserScan:
    """One scan as cast: the laser's true pose (m, m, rad), reading angles relative to the
    laser heading (rad), true ranges (m, before noise) and the ranges sent (mm). The arrays
    are the cast's own, made read-only (a scan is recorded after every SIP: no copies)."""

    t_s: float
    pose: tuple[float, float, float]
    angles_rad: npt.NDArray[np.float64]
    ranges_m: npt.NDArray[np.float64]
    sent_mm: npt.NDArray[np.int64]


_HEAD_BASIC = struct.Struct("<BhhhHHB")
_HEAD_EXT = struct.Struct("<BHHB")


def encode_scan(mm: npt.NDArray[np.int64], extended: bool,
                odometry_mm_deg: tuple[int, int, int] = (0, 0, 0)) -> list[bytes]:
    """A whole scan (ranges in mm, 0..65535) as framed 0x60 / 0x61 packets of at most
    :data:`MAX_READINGS_PER_PACKET` readings, byte for byte what
    ``arcos.packets.encode_sim_laser`` makes of each (the tests compare them): 0x60 leads with
    the odometry pose (i16 mm, mm, deg); 0x61 gives each reading reflectance 0 and two zero
    bytes, and ends with laser index 0 and flags 0. One numpy conversion for the scan instead
    of a packet object and a per-reading pack for each 32 readings."""
    total = len(mm)
    if extended:
        rec = np.zeros((total, 5), dtype=np.uint8)
        rec[:, :2] = mm.astype("<u2").view(np.uint8).reshape(total, 2)
        data, width, tail = rec.tobytes(), 5, b"\x00\x00"
    else:
        data, width, tail = mm.astype("<u2").tobytes(), 2, b""
    out = []
    for first in range(0, total, MAX_READINGS_PER_PACKET):
        n = min(MAX_READINGS_PER_PACKET, total - first)
        if extended:
            head = _HEAD_EXT.pack(PacketType.SIM_LASER_EXT, total, first, n)
        else:
            head = _HEAD_BASIC.pack(PacketType.SIM_LASER, *odometry_mm_deg, total, first, n)
        out.append(encode_packet(head + data[first * width:(first + n) * width] + tail))
    return out


class SimLaser:
    """The laser device the firmware talks to. Sans-IO; see the module docstring."""

    def __init__(self, config: LaserConfig | None = None, seed: int = 0) -> None:
        self.config = config or LaserConfig()
        self._rng = np.random.default_rng(seed)
        self.mode = 0
        self.start_deg = self.config.start_deg
        self.end_deg = self.config.end_deg
        self.increment_deg = self.config.increment_deg
        self.last_scan: LaserScan | None = None
        self.scans = 0
        #: scans actually cast (fewer than ``scans`` while the robot rests)
        self.casts = 0
        self._angles: tuple[tuple[float, float, float], npt.NDArray[np.float64]] | None = None
        #: the last cast, (world, true pose, angles) -> ranges: a robot at rest is cast once
        self._last_cast: tuple[World, tuple[float, float, float], npt.NDArray[np.float64],
                               tuple[tuple[float, float, float], npt.NDArray[np.float64]]
                               ] | None = None

    @property
    def active(self) -> bool:
        return self.mode != 0

    def reset(self) -> None:
        """Session start/end: off, scan back to the defaults."""
        self.mode = 0
        self.start_deg = self.config.start_deg
        self.end_deg = self.config.end_deg
        self.increment_deg = self.config.increment_deg

    def command(self, number: int, value: int | None) -> bool:
        """Apply a laser command; False when ``number`` is not one."""
        if number not in COMMANDS:
            return False
        v = value if isinstance(value, int) else 0
        if number in (OLD_ENABLE, LRF_ENABLE):
            self.mode = v if v in (0, 1, 2) else (2 if v > 2 else 0)
        elif number in (OLD_START, LRF_START):
            self.start_deg = float(v)
        elif number in (OLD_END, LRF_END):
            self.end_deg = float(v)
        elif v > 0:   # OLD_INCREMENT, LRF_RES; 0 would be an endless scan: ignored
            self.increment_deg = v / 100.0
        return True

    def angles_rad(self) -> npt.NDArray[np.float64]:
        """Reading angles relative to the laser heading, smaller angle first (read-only,
        shared by the scans until the commands change them)."""
        key = (self.start_deg, self.end_deg, self.increment_deg)
        if self._angles is None or self._angles[0] != key:
            lo, hi = sorted((self.start_deg, self.end_deg))
            n = math.floor((hi - lo) / self.increment_deg + 1e-9) + 1
            angles = np.radians(lo + self.increment_deg * np.arange(n))
            angles.flags.writeable = False
            self._angles = (key, angles)
        return self._angles[1]

    def cast(self, world: World, x_m: float, y_m: float, th_rad: float
             ) -> tuple[tuple[float, float, float], npt.NDArray[np.float64],
                        npt.NDArray[np.float64]]:
        """(laser pose, angles, true ranges in m) for the robot's TRUE axle pose."""
        cfg = self.config
        c, s = math.cos(th_rad), math.sin(th_rad)
        lx = x_m + c * cfg.x_m - s * cfg.y_m
        ly = y_m + s * cfg.x_m + c * cfg.y_m
        lth = th_rad + cfg.th_rad
        rel = self.angles_rad()
        ranges = world.index.cast_fan(lx, ly, lth + float(rel[0]),
                                      math.radians(self.increment_deg), len(rel),
                                      cfg.max_range_m)
        return (lx, ly, lth), rel, ranges

    def packets(self, world: World, true_pose: tuple[float, float, float],
                odometry: tuple[float, float, float], t_s: float = 0.0) -> list[bytes]:
        """One scan as 0x60/0x61 packets (empty list while disabled)."""
        if not self.mode:
            return []
        rel = self.angles_rad()
        last = self._last_cast
        if last is not None and last[0] is world and last[1] == true_pose and last[2] is rel:
            pose, ranges = last[3]
        else:
            pose, rel, ranges = self.cast(world, *true_pose)
            self.casts += 1
            ranges.flags.writeable = False
            self._last_cast = (world, true_pose, rel, (pose, ranges))
        cfg = self.config
        noisy = ranges
        if cfg.noise_m > 0:
            noisy = np.clip(ranges + self._rng.normal(0.0, cfg.noise_m, len(ranges)), 0.0,
                            cfg.max_range_m)
        mm = np.clip(np.rint(noisy * 1000.0), 0, 65535).astype(np.int64)
        mm.flags.writeable = False
        self.last_scan = LaserScan(t_s, pose, rel, ranges, mm)
        self.scans += 1
        if self.mode == 2:
            return encode_scan(mm, True)
        odo = (max(-32768, min(32767, round(odometry[0] * 1000.0))),
               max(-32768, min(32767, round(odometry[1] * 1000.0))),
               max(-32768, min(32767, round(math.degrees(odometry[2])))))
        return encode_scan(mm, False, odo)
