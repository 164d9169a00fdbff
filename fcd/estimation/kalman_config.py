"""The Kalman filter's settings (:class:`KalmanConfig`) and its gate's chi-square thresholds.

What each setting means, and why its default is what it is, is told in
:mod:`fcd.estimation.kalman`'s module docstring ("Measurement noise R_k",
"Process noise Q_k", "Innovation gate", "Barometer", "GNSS", "Timing").
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields
from typing import Literal

import numpy as np
import scipy.special

from fcd.errors import ParameterError
from fcd.geodesy.projection import PROJECTION_NAMES, STANDARD_SEA_LEVEL_PRESSURE_HPA, THESIS_HOME, HomeLocation
from fcd.models.rigid_body import MODEL_NAMES

__all__ = ["Prediction", "PREDICTIONS", "KalmanConfig", "gate_thresholds"]

Prediction = Literal["thesis", "imu", "ins"]
#: The predictions :class:`KalmanConfig` accepts (module docstring of :mod:`fcd.estimation.kalman`).
PREDICTIONS = ("thesis", "imu", "ins")


@dataclass(frozen=True)
class KalmanConfig:
    """Settings of the Kalman filter; every sigma is 1-sigma, every density a PSD's square root.

    Parameters
    ----------
    prediction : {'thesis', 'imu', 'ins'}
        ``'thesis'``: eq. 4.47 with the model's input (the reference).
        ``'imu'``: accelerometer-driven translation and gyro rate measurements.
        ``'ins'``: accelerometer-driven translation and gyro-driven rotation,
        with both sensors' biases estimated (module docstring).
    period_s : float
        Filter period t_k [s], 0.0005..0.1; the thesis's 0.01.
    model : {'newton-euler', 'euler-lagrange'}
        The non-linear model whose linearization gives A and B.
    translational_accel_noise_mps2_per_rthz : float
        Process noise on x', y', z' in ``'thesis'`` [m/s^2/sqrt(Hz)], > 0.
    imu_accel_noise_mps2_per_rthz : float
        Process noise on x', y', z' in ``'imu'`` [m/s^2/sqrt(Hz)], > 0.
    imu_accel_bias_random_walk_mps3_per_rthz : float
        Random walk of the acceleration bias states in ``'imu'`` [m/s^3/sqrt(Hz)], > 0.
    imu_accel_bias_initial_sigma_mps2 : float
        Their initial sigma [m/s^2], > 0.
    angular_accel_noise_rads2_per_rthz : float
        Process noise on psi', theta', phi' [rad/s^2/sqrt(Hz)], > 0 (``'thesis'``,
        ``'imu'``, and ``'ins'`` in a period without a gyro sample).
    ins_gyro_bias_random_walk_rads2_per_rthz : float
        Random walk of the gyro bias states in ``'ins'`` [rad/s^2/sqrt(Hz)], > 0.
    ins_gyro_bias_initial_sigma_rads : float
        Their initial sigma [rad/s], > 0.
    gnss_sigma_per_h_acc : float
        Per-axis sigma of x_m, y_m per metre of reported ``h_acc_m``, > 0.
    gnss_fallback_sigma_m : float
        Per-axis sigma when a sample has no usable ``h_acc_m`` [m], > 0.
    gnss_min_sigma_m : float
        Floor of the GNSS sigma [m], > 0 (a receiver reporting 0 m is not exact).
    baro_sigma_m : float
        Sigma of z_m [m], > 0.
    attitude_sigma_rad : tuple of 3 float
        Sigmas of (psi_m, theta_m, phi_m) [rad], each > 0.
    gyro_sigma_rads : float
        Sigma of the gyro-derived (psi', theta', phi') [rad/s], > 0: a measurement's in
        ``'imu'``; in ``'ins'`` the period's mean drives the rotation with it as its noise.
    gate_probability : float
        Chi-square probability of the innovation gate, 0.9 <= p < 1.
    realign_after_s : float
        A sensor rejected by the gate for longer than this realigns its states [s], > 0.
    gate_inflation_after_s : float
        A sensor rejected by the gate for longer than this has the covariance of its states
        doubled at each further rejection [s], > 0 ("Innovation gate").
    rest_velocity_sigma_mps : float
        1-sigma of the zero-velocity update applied while the vehicle stands at rest
        (``step(..., at_rest=True)``) [m/s], > 0 ("Zero-velocity update").
    baro_calibration_samples : int
        Valid barometer samples averaged into the ground reference, >= 1.
    sea_level_pressure_hpa : float
        p0 of eq. 4.46 [hPa], > 0.
    projection : {'local', 'magna-sirgas'}
        GNSS projection (:func:`fcd.geodesy.projection.make_projection`).
    home : HomeLocation
        Origin of the world frame.
    initial_position_sigma_m, initial_velocity_sigma_mps : float
        Initial (and after-reset) sigmas of x, y, z [m] and x', y', z' [m/s], > 0.
    initial_angle_sigma_rad, initial_rate_sigma_rads : float
        The same for psi, theta, phi [rad] and their rates [rad/s], > 0.
    max_catch_up_periods : int
        Most periods one late step predicts, >= 1.
    variance_cap : tuple of 5 float
        Largest variance of (position [m^2], velocity [m^2/s^2], angle [rad^2],
        rate [rad^2/s^2], acceleration bias [m^2/s^4]); each > 0.  The gyro bias of
        ``'ins'`` is capped as a rate.
    """

    prediction: Prediction = "thesis"
    period_s: float = 0.01
    model: str = "newton-euler"
    translational_accel_noise_mps2_per_rthz: float = 1.0
    imu_accel_noise_mps2_per_rthz: float = 0.5
    imu_accel_bias_random_walk_mps3_per_rthz: float = 0.01
    imu_accel_bias_initial_sigma_mps2: float = 0.3
    angular_accel_noise_rads2_per_rthz: float = 0.5
    ins_gyro_bias_random_walk_rads2_per_rthz: float = 1e-3
    ins_gyro_bias_initial_sigma_rads: float = 0.02
    gnss_sigma_per_h_acc: float = 1.0 / 1.5096
    gnss_fallback_sigma_m: float = 10.0
    gnss_min_sigma_m: float = 0.005
    baro_sigma_m: float = 1.0
    attitude_sigma_rad: tuple[float, float, float] = (0.005, 0.003, 0.003)
    gyro_sigma_rads: float = 0.005
    gate_probability: float = 0.9999
    realign_after_s: float = 3.0
    rest_velocity_sigma_mps: float = 0.05
    gate_inflation_after_s: float = 0.5
    baro_calibration_samples: int = 10
    sea_level_pressure_hpa: float = STANDARD_SEA_LEVEL_PRESSURE_HPA
    projection: str = "local"
    home: HomeLocation = THESIS_HOME
    initial_position_sigma_m: float = 10.0
    initial_velocity_sigma_mps: float = 1.0
    initial_angle_sigma_rad: float = 0.5
    initial_rate_sigma_rads: float = 0.5
    max_catch_up_periods: int = 10
    variance_cap: tuple[float, float, float, float, float] = (1.0e6, 1.0e4, 40.0, 1.0e4, 4.0)

    def __post_init__(self) -> None:
        if self.prediction not in PREDICTIONS:
            raise ParameterError("prediction", self.prediction, " or ".join(repr(p) for p in PREDICTIONS))
        if self.model not in MODEL_NAMES:
            raise ParameterError("model", self.model, " or ".join(repr(m) for m in MODEL_NAMES))
        if self.projection not in PROJECTION_NAMES:
            raise ParameterError("projection", self.projection, " or ".join(repr(p) for p in PROJECTION_NAMES))
        if not isinstance(self.home, HomeLocation):
            raise ParameterError("home", self.home, "a HomeLocation")
        _check_number("period_s", self.period_s, 0.0005, 0.1)
        _check_number("gate_probability", self.gate_probability, 0.9, 1.0, high_open=True)
        for f in fields(self):
            value = getattr(self, f.name)
            if f.name in ("period_s", "gate_probability"):
                continue
            if f.name in ("attitude_sigma_rad", "variance_cap"):
                size = 3 if f.name == "attitude_sigma_rad" else 5
                if not (isinstance(value, tuple) and len(value) == size):
                    raise ParameterError(f.name, value, f"a tuple of {size} numbers > 0")
                for v in value:
                    _check_number(f.name, v, 0.0, math.inf, low_open=True, whole=value)
            elif f.name in ("baro_calibration_samples", "max_catch_up_periods"):
                if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                    raise ParameterError(f.name, value, "an integer >= 1")
            elif f.type in ("float", float):
                _check_number(f.name, value, 0.0, math.inf, low_open=True)


def _check_number(name, value, low, high, *, low_open=False, high_open=False, whole=None) -> None:
    ok = not isinstance(value, bool) and isinstance(value, (int, float)) and math.isfinite(value)
    if ok:
        ok = (value > low if low_open else value >= low) and (value < high if high_open else value <= high)
    if not ok:
        lo = "<" if low_open else "<="
        hi = "<" if high_open else "<="
        raise ParameterError(name, value if whole is None else whole, f"{low:g} {lo} {name} {hi} {high:g}")


def gate_thresholds(probability: float) -> np.ndarray:
    """Chi-square quantiles of ``probability`` for 0..3 degrees of freedom (index = dof; [0] unused).

    Examples
    --------
    >>> [round(float(v), 2) for v in gate_thresholds(0.9999)[1:]]
    [15.14, 18.42, 21.11]
    """
    out = np.zeros(4)
    out[1:] = scipy.special.chdtri([1, 2, 3], 1.0 - probability)  # chi2.ppf, without loading scipy.stats
    return out
