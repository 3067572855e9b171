"""The daemon's checks of a run's setup, each a warning with the numbers (or nothing).

- ``reference_too_fast``: the reference is faster than the speed limit lets the robot catch up;
- ``gains_check``: the controller's closed-loop bandwidth against the loop's acceleration
  limits and the SIP rate (``control.gains``), scaling the gains with ``--gains auto``;
- ``model_mismatch``: the robot is not one the controllers' model describes;
- ``line_saturated``: the SIP stream does not fit the serial line.

A warning is ``(kind, message, fields)``; the daemon writes it to the field log.

Imports: ``arcos``, ``control``, stdlib.
"""

from __future__ import annotations

from dataclasses import dataclass

from powerbot.arcos.client import LINE_LOAD_WARN, ArcosClient
from powerbot.arcos.limits import Limits
from powerbot.arcos.packets import Identity
from powerbot.control.gains import GainCheck, check_gains, scale_gains
from powerbot.control.kanayama import KanayamaController, KanayamaGains
from powerbot.control.linearizing import LinearizingController, LinearizingGains
from powerbot.control.loop import Controller, Reference

__all__ = ["MODELLED_SUBCLASSES", "GainsOutcome", "Warning_", "controller_geometry",
           "gains_check", "line_saturated", "model_mismatch", "peak_speed",
           "reference_too_fast"]

#: ``(kind, message, fields)`` of one warning record
Warning_ = tuple[str, str, dict[str, object]]

#: SYNC2 subclasses the shared dynamic model (``model.robot``: seed 000's PowerBot) describes
MODELLED_SUBCLASSES = ("powerbot", "powerbot-sh")


def peak_speed(ref: Reference) -> float:
    """The reference's highest speed, sampled every 0.1 s over (at most) its first 600 s."""
    horizon = min(float(ref.duration_s or 60.0), 600.0)
    return max((abs(ref.sample(0.1 * k).v_m_s) for k in range(int(horizon * 10) + 1)),
               default=0.0)


def reference_too_fast(ref: Reference, limits: Limits) -> Warning_ | None:
    """When the reference is at or above 95 % of the speed limit: the robot cannot catch up
    and would trail it for the whole run, every command clamped."""
    peak = peak_speed(ref)
    if peak < 0.95 * limits.v_max_m_s:
        return None
    return ("reference_too_fast",
            f"reference speed {peak:.2f} m/s is at or above the speed limit "
            f"{limits.v_max_m_s:.2f} m/s: the robot cannot catch up and will trail it "
            f"(raise limits.v_max_m_s / --v-max, within the robot's absolute limit)",
            {"peak_m_s": round(peak, 4), "v_max_m_s": limits.v_max_m_s})


def controller_geometry(controller: Controller) -> tuple[float, float]:
    """(wheel radius, half track) the controller maps (v, w) with: its model's
    (``LinearizingController.params``) or its own (``KanayamaController``)."""
    if isinstance(controller, LinearizingController):
        return controller.params.wheel_radius_m, controller.params.half_track_m
    if isinstance(controller, KanayamaController):
        return controller.wheel_radius_m, controller.half_track_m
    return 0.135, 0.313     # the PowerBot's (model.md §1.4)


@dataclass(frozen=True, slots=True)
class GainsOutcome:
    """What :func:`gains_check` found: the check, the gains the run uses, a warning."""

    check: GainCheck
    used: LinearizingGains | KanayamaGains
    warning: Warning_ | None


def gains_check(controller: Controller, ref: Reference, limits: Limits, *, period_s: float,
                delay_s: float, mode: str) -> GainsOutcome | None:
    """``controller.gains``: check the closed-loop bandwidth against ``limits`` and the SIP
    rate; when it is too fast, a warning with the numbers and, with ``mode == "auto"``, every
    pole scaled down by one factor (the controller's gains are replaced). None for a
    controller without gains."""
    if not isinstance(controller, (KanayamaController, LinearizingController)):
        return None
    ell = controller.ell if isinstance(controller, LinearizingController) else 0.43
    check = check_gains(controller.gains, limits, period_s=period_s,
                        v_ref_m_s=peak_speed(ref), delay_s=delay_s, lookahead_m=ell)
    if check.ok:
        return GainsOutcome(check, controller.gains, None)
    if mode != "auto":
        return GainsOutcome(check, controller.gains, (
            "gains_too_fast", check.message() + f"; --gains {mode}: kept (pass --gains auto "
            "to scale)", {"check": check.to_dict()}))
    scaled = scale_gains(controller.gains, check.scale)
    if isinstance(controller, LinearizingController):
        assert isinstance(scaled, LinearizingGains)  # scale_gains keeps the kind
        controller.gains = scaled
    else:
        assert isinstance(scaled, KanayamaGains)
        controller.gains = scaled
    return GainsOutcome(check, controller.gains, (
        "gains_scaled", check.message() + f"; --gains auto: scaled to {controller.gains}",
        {"check": check.to_dict()}))


def model_mismatch(identity: Identity | None) -> Warning_ | None:
    """When the robot is not one the controllers' model describes: the dynamic model
    (``model.robot``) and the estimators' wheel geometry are the PowerBot's for every robot."""
    sub = (identity.subclass if identity is not None else "").lower()
    if not sub or sub in MODELLED_SUBCLASSES:
        return None
    return ("model_mismatch",
            f"robot subclass {sub!r} is not a PowerBot: the controller's dynamic "
            "model and the estimators' wheel geometry are the PowerBot's "
            "(sim.model), so expect larger tracking and estimate errors",
            {"subclass": sub, "modelled": list(MODELLED_SUBCLASSES)})


def line_saturated(client: ArcosClient) -> Warning_ | None:
    """When the SIP stream does not fit the serial line (a failed HOSTBAUD switch, a slow
    ``link.baud``): SIPs then queue up and arrive late."""
    load = client.line_load
    if load is None or load <= LINE_LOAD_WARN:
        return None
    baud = client.baud
    return ("line_saturated",
            f"the SIP stream takes {load:.0%} of the {baud}-baud line: SIPs will "
            "arrive late and the control acts on stale state (use a faster baud, "
            "fewer sonar or a longer SIP cycle)", {"load": round(load, 3), "baud": baud})
