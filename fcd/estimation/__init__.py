"""State estimation: the thesis's Kalman filter (4.4) and its measurement conversions.

:mod:`fcd.estimation.kalman` holds the filter (:class:`KalmanFilter`, configured by
:class:`KalmanConfig` from :mod:`~fcd.estimation.kalman_config`, producing :class:`Estimate`
and :class:`KalmanStatus` from :mod:`~fcd.estimation.kalman_output`); its model is
:mod:`~fcd.estimation.kalman_model`, its compiled numerics :mod:`~fcd.estimation.kalman_kernels`,
its reading of a step's samples :mod:`~fcd.estimation.kalman_samples`.
:mod:`fcd.estimation.measurements` turns typed sensor samples into its measurements
(eq. 4.45, 4.46, the GNSS projection); :mod:`fcd.estimation.ahrs` is the attitude estimator.
"""

from fcd.estimation.kalman import (
    Estimate,
    EstimateFlag,
    KalmanConfig,
    KalmanFilter,
    KalmanStatus,
    Prediction,
    ResetReason,
    SensorCounters,
    gate_thresholds,
)

__all__ = [
    "KalmanFilter",
    "KalmanConfig",
    "Prediction",
    "Estimate",
    "EstimateFlag",
    "KalmanStatus",
    "SensorCounters",
    "ResetReason",
    "gate_thresholds",
]
