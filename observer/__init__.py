"""Velocity estimators from the measured pose stream (numpy only; no project imports).

Public API: ``WheelRates``, ``VelocityEstimator``, ``EnnObserver``, ``ElmanNetwork``,
``ElmanConfig``, ``LearningSchedule``, ``KalmanEstimator``, ``FiniteDifferenceEstimator``,
``make_estimator``, ``ESTIMATOR_KINDS``, the kinematics helpers and the errors
(``observer.errors``).
"""

from powerbot.observer.base import PoseStreamEstimator, VelocityEstimator, WheelRates
from powerbot.observer.baselines import FiniteDifferenceEstimator, KalmanEstimator
from powerbot.observer.elman import ElmanConfig, ElmanNetwork, LearningSchedule
from powerbot.observer.enn import EnnObserver
from powerbot.observer.errors import (
    ObserverConfigError,
    ObserverError,
    ObserverInputError,
    WeightsFileError,
)
from powerbot.observer.factory import ESTIMATOR_KINDS, make_estimator
from powerbot.observer.kinematics import (
    body_finite_difference,
    body_rates,
    lookahead_velocity,
    wheel_rates,
    wrap_angle,
)

__all__ = [
    "ESTIMATOR_KINDS",
    "ElmanConfig",
    "ElmanNetwork",
    "EnnObserver",
    "FiniteDifferenceEstimator",
    "KalmanEstimator",
    "LearningSchedule",
    "ObserverConfigError",
    "ObserverError",
    "ObserverInputError",
    "PoseStreamEstimator",
    "VelocityEstimator",
    "WeightsFileError",
    "WheelRates",
    "body_finite_difference",
    "body_rates",
    "lookahead_velocity",
    "make_estimator",
    "wheel_rates",
    "wrap_angle",
]
