"""``make_estimator(kind, **kw)``: build an estimator by its configuration name.

Owns the name table ``ESTIMATOR_KINDS`` (``enn``: seed 000's exact observer, ``enn-sg``: the
same network with a Savitzky-Golay teacher, ``kalman``, ``finite-difference``).
The ``sip`` source (firmware-measured wheel speeds) is not an estimator of the pose stream
and lives in ``control.velocity``.
"""

from __future__ import annotations

from typing import Any

from powerbot.observer.base import PoseStreamEstimator
from powerbot.observer.baselines import FiniteDifferenceEstimator, KalmanEstimator
from powerbot.observer.enn import EnnObserver
from powerbot.observer.enn_smooth import SmoothedEnnObserver
from powerbot.observer.errors import ObserverConfigError

__all__ = ["ESTIMATOR_KINDS", "make_estimator"]

ESTIMATOR_KINDS: dict[str, type[PoseStreamEstimator]] = {
    "enn": EnnObserver,
    "enn-sg": SmoothedEnnObserver,
    "kalman": KalmanEstimator,
    "finite-difference": FiniteDifferenceEstimator,
}


def make_estimator(kind: str, **kw: object) -> PoseStreamEstimator:
    """Build the estimator named ``kind``.

    Args:
        kind: one of ``ESTIMATOR_KINDS``.
        **kw: constructor arguments (``wheel_radius_m`` and ``half_track_m`` required).

    Raises:
        ObserverConfigError: unknown kind, or an argument the estimator does not take.
    """
    try:
        cls = ESTIMATOR_KINDS[kind]
    except KeyError:
        raise ObserverConfigError(
            "kind", f"one of {sorted(ESTIMATOR_KINDS)}", kind
        ) from None
    options: dict[str, Any] = kw   # Any: each estimator takes its own; a wrong one: TypeError
    try:
        return cls(**options)
    except TypeError as exc:
        raise ObserverConfigError(f"{kind} arguments", "arguments the estimator takes",
                                  str(exc)) from exc
