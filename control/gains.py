"""Gains against the actuators: check the closed-loop bandwidth, scale it down if needed.

Owns :func:`check_gains` (a :class:`GainCheck` with the numbers), :func:`scale_gains` and
:func:`load_gains_file`, used by the daemon at the start of every connection (``--gains
auto|seed|FILE``, config ``controller.gains``; docs/robustness.md).

**Bandwidth.** Kanayama's error dynamics linearised about the reference (model.md §4.3, item
21) have the longitudinal pole ``-K_x`` and the lateral pair ``s^2 + v_r K_theta s + v_r^2
K_y``: natural frequency ``w_n = v_r sqrt(K_y)`` (it grows with the reference speed: 5.5 rad/s
on the R 31 m circle at 1 m/s with the seed's gains, 1.6 rad/s at 0.3 m/s), damping ``zeta =
K_theta / (2 sqrt(K_y))`` (0.55, speed-independent). The linearizing controller's outer loop
``s^2 + k_v s + k_p`` has its fastest pole at ``(k_v + sqrt(k_v^2 - 4 k_p)) / 2`` (6.5 rad/s
for the seed's 3 and 7), ``w_n = sqrt(k_p)``.

**Limits** (each gives a largest allowed bandwidth ``w_max``; the check fails if the
controller's is higher):

* *SIP rate*: a loop sampled every ``T`` with a delay ``D`` lags by ``w (T/2 + D)`` rad at
  ``w``; keep it <= ``PHASE_BUDGET_RAD`` (0.5 rad, about 30 deg of phase margin spent):
  ``w_max = 0.5 / (T/2 + D)``.
* *Rotational acceleration* (Kanayama): a heading error ``THETA_E`` (0.5 rad) asks a turn rate
  ``v_r K_theta THETA_E = 2 zeta w_n THETA_E`` that the lateral mode swings at ``w_n``; the
  firmware can follow only while ``2 zeta w_n^2 THETA_E <= rot_accel``:
  ``w_max = sqrt(rot_accel / (2 zeta THETA_E))``. That is the known failure: 5.5 rad/s needs
  16 rad/s^2 where the robot has 5.2 (absolute) or 1.75 (default).
* *Acceleration* (linearizing): a position error ``E`` (0.05 m) asks ``k_p E`` of P, and a
  lateral one needs ``k_p E / ell`` of rotation; ``w_max = sqrt(min(accel, ell rot_accel) / E)``.

**Automatic scaling** keeps the seed's ratios: every pole is multiplied by one factor
``s = min(1, w_max / w)``, i.e. ``K_x -> s K_x, K_theta -> s K_theta, K_y -> s^2 K_y`` and
``k_v -> s k_v, k_p -> s^2 k_p``: same damping, same pole pattern, slower. It never raises a
gain. ``seed`` keeps the configured (seed) values and only warns; ``FILE`` reads a YAML with
``kanayama: {kx, ky, kth}`` and/or ``linearizing: {kp, kv}`` and warns.

Imports: ``control`` siblings, stdlib, PyYAML (files only).
"""

from __future__ import annotations

import math
import pathlib
from collections.abc import Mapping
from dataclasses import dataclass, field

from powerbot.control.errors import ControlError
from powerbot.control.kanayama import KanayamaGains
from powerbot.control.linearizing import LinearizingGains
from powerbot.control.safety import Limits

__all__ = ["GAIN_MODES", "PHASE_BUDGET_RAD", "GainCheck", "GainsError", "check_gains",
           "load_gains_file", "scale_gains"]

GAIN_MODES = ("auto", "seed")   # or a FILE path
PHASE_BUDGET_RAD = 0.5
THETA_E_RAD = 0.5
E_POS_M = 0.05

Gains = KanayamaGains | LinearizingGains


class GainsError(ControlError, ValueError):
    """A gains file that cannot be used; names the file, the key, what was expected."""


@dataclass(frozen=True, slots=True)
class GainCheck:
    """The numbers of one check (SI): the controller's bandwidth and what each limit allows."""

    controller: str
    bandwidth_rad_s: float
    zeta: float
    allowed_rad_s: dict[str, float] = field(default_factory=dict)
    v_ref_m_s: float = 0.0

    @property
    def limit_rad_s(self) -> float:
        return min(self.allowed_rad_s.values(), default=math.inf)

    @property
    def ok(self) -> bool:
        return self.bandwidth_rad_s <= self.limit_rad_s * (1 + 1e-9)

    @property
    def scale(self) -> float:
        """The factor :func:`scale_gains` applies (1: nothing to do)."""
        return 1.0 if self.ok else self.limit_rad_s / self.bandwidth_rad_s

    def message(self) -> str:
        worst = min(self.allowed_rad_s, key=self.allowed_rad_s.__getitem__)
        parts = ", ".join(f"{k} {v:.2f}" for k, v in self.allowed_rad_s.items())
        return (f"{self.controller} closed-loop bandwidth {self.bandwidth_rad_s:.2f} rad/s "
                f"(zeta {self.zeta:.2f}, reference {self.v_ref_m_s:.2f} m/s) exceeds what the "
                f"robot can follow: {worst} allows {self.limit_rad_s:.2f} rad/s "
                f"(allowed: {parts}); scaling every pole by {self.scale:.2f} would fit")

    def to_dict(self) -> dict[str, object]:
        return {"controller": self.controller, "bandwidth_rad_s": round(self.bandwidth_rad_s, 4),
                "zeta": round(self.zeta, 4), "v_ref_m_s": round(self.v_ref_m_s, 4),
                "allowed_rad_s": {k: round(v, 4) for k, v in self.allowed_rad_s.items()},
                "ok": self.ok, "scale": round(self.scale, 4)}


def check_gains(gains: Gains, limits: Limits, *, period_s: float, v_ref_m_s: float,
                delay_s: float = 0.0, lookahead_m: float = 0.43) -> GainCheck:
    """The check of the module docstring for one controller's gains.

    Args:
        gains: :class:`KanayamaGains` or :class:`LinearizingGains`.
        limits: the loop's limits (its acceleration limits are the firmware's).
        period_s: control period T (the SIP cycle).
        v_ref_m_s: the reference's top speed (Kanayama's bandwidth grows with it).
        delay_s: the command-to-response delay the loop is known to have beyond T/2.
        lookahead_m: ell, the linearizing controller's look-ahead distance.
    """
    sip = PHASE_BUDGET_RAD / (0.5 * period_s + max(0.0, delay_s))
    if isinstance(gains, KanayamaGains):
        v = max(abs(v_ref_m_s), 1e-6)
        wn = v * math.sqrt(gains.k_y)
        zeta = gains.k_theta / (2 * math.sqrt(gains.k_y))
        bw = max(wn, gains.k_x)
        rot = math.sqrt(limits.rot_accel_rad_s2 / (2 * zeta * THETA_E_RAD))
        return GainCheck("kanayama", bw, zeta, {"sip_rate": sip, "rot_accel": rot}, v_ref_m_s)
    kp, kv = gains.k_p, gains.k_v
    bw = 0.5 * (kv + math.sqrt(max(kv * kv - 4 * kp, 0.0)))
    if kv * kv < 4 * kp:
        bw = math.sqrt(kp)
    zeta = kv / (2 * math.sqrt(kp))
    acc = math.sqrt(min(limits.accel_m_s2, lookahead_m * limits.rot_accel_rad_s2) / E_POS_M)
    # the acceleration limit bounds the natural frequency sqrt(k_p); the SIP rate the pole
    wn = math.sqrt(kp)
    allowed = {"sip_rate": sip, "accel": acc * bw / wn}
    return GainCheck("linearizing", bw, zeta, allowed, v_ref_m_s)


def scale_gains(gains: Gains, s: float) -> Gains:
    """Every pole times ``s`` (module docstring); ``s`` in (0, 1]."""
    if not (0 < s <= 1):
        raise GainsError(f"gain scale: expected 0 < s <= 1, found {s!r}")
    if isinstance(gains, KanayamaGains):
        return KanayamaGains(gains.k_x * s, gains.k_y * s * s, gains.k_theta * s)
    return LinearizingGains(gains.k_p * s * s, gains.k_v * s)


_KEYS: dict[str, tuple[str, ...]] = {"kanayama": ("kx", "ky", "kth"), "linearizing": ("kp", "kv")}


def load_gains_file(path: str | pathlib.Path, controller: str) -> Gains:
    """Gains for ``controller`` from a YAML file (``kanayama: {kx, ky, kth}`` /
    ``linearizing: {kp, kv}``); raises :class:`GainsError` naming the file and key."""
    import yaml

    p = pathlib.Path(path)
    try:
        data = yaml.safe_load(p.read_text(encoding="utf-8"))
    except (OSError, yaml.YAMLError) as exc:
        raise GainsError(f"{p}: expected a readable YAML gains file, found {exc}") from None
    if not isinstance(data, Mapping) or controller not in data:
        raise GainsError(f"{p}: expected a mapping with a {controller!r} section "
                         f"({', '.join(_KEYS[controller])}), found {data!r}")
    sec = data[controller]
    keys = _KEYS[controller]
    if not isinstance(sec, Mapping) or set(sec) - set(keys):
        raise GainsError(f"{p}: {controller}: expected keys among {', '.join(keys)}, "
                         f"found {sec!r}")
    vals: dict[str, float] = {}
    for k, v in sec.items():
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            raise GainsError(f"{p}: {controller}.{k}: expected a number, found {v!r}")
        vals[str(k)] = float(v)
    try:
        if controller == "kanayama":
            d = KanayamaGains()
            return KanayamaGains(vals.get("kx", d.k_x), vals.get("ky", d.k_y),
                                 vals.get("kth", d.k_theta))
        ld = LinearizingGains()
        return LinearizingGains(vals.get("kp", ld.k_p), vals.get("kv", ld.k_v))
    except ValueError as exc:
        raise GainsError(f"{p}: {controller}: {exc}") from None
