"""What the Kalman filter reports: each step's :class:`Estimate` and its flags, its status and counters.

:class:`fcd.estimation.kalman.KalmanFilter` returns an :class:`Estimate` from
every step and a :class:`KalmanStatus` from ``status()``; each sensor's running
counts live in a :class:`SensorBookkeeping` whose snapshot is its
:class:`SensorCounters`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import Enum, IntFlag

import numpy as np

__all__ = ["EstimateFlag", "Estimate", "ResetReason", "SensorCounters", "KalmanStatus", "SensorBookkeeping"]


class EstimateFlag(IntFlag):
    """What happened in one step, and which states are backed by measurements."""

    NONE = 0
    GNSS_UPDATED = 1  #: a GNSS sample updated x, y (or aligned them)
    BARO_UPDATED = 2  #: a barometer sample updated z
    ATTITUDE_UPDATED = 4  #: an attitude sample updated psi, theta, phi
    GYRO_UPDATED = 8  #: a gyro sample updated the rates ('imu')
    ACCEL_USED = 16  #: the accelerometer drove the translational prediction ('imu')
    REJECTED = 32  #: some sample of this period was rejected (invalid or gated)
    REALIGNED = 64  #: a sensor realigned its states after persistent rejection
    RESET = 128  #: the filter reset in this step (see KalmanStatus)
    HORIZONTAL_ALIGNED = 256  #: x, y have been set from GNSS
    VERTICAL_ALIGNED = 512  #: z has been set from the barometer
    ATTITUDE_ALIGNED = 1024  #: psi, theta, phi have been set from the attitude sensor
    BARO_CALIBRATING = 2048  #: the ground reference is still being averaged



@dataclass(frozen=True, slots=True)
class Estimate:
    """The filter's output for one period.

    Attributes
    ----------
    t_s : float
        Time the estimate refers to [s] (the step's ``t_s``).
    state : ndarray, shape (12,), read-only
        x_hat = [x x' y y' z z' psi psi' theta theta' phi phi'] (eq. 2.30):
        ENU position [m] from home (z above the ground reference), velocity
        [m/s], thesis Euler angles [rad] (psi continuous, not wrapped) and their
        rates [rad/s].
    variance_diag : ndarray, shape (12,), read-only
        The diagonal of P_k, same order and units squared.
    flags : EstimateFlag
    accel_bias_enu_mps2 : tuple of 3 float or None
        ``'imu'`` and ``'ins'``: the estimated bias of the accelerometer-derived ENU
        acceleration [m/s^2] (accelerometer bias plus the gravity the attitude
        error leaks into it); None in ``'thesis'``.
    gyro_bias_rads : tuple of 3 float or None
        ``'ins'`` only: the estimated bias of the gyro-derived (psi', theta', phi')
        [rad/s]; None otherwise.
    """

    t_s: float
    state: np.ndarray
    variance_diag: np.ndarray
    flags: EstimateFlag
    accel_bias_enu_mps2: tuple[float, float, float] | None = None
    gyro_bias_rads: tuple[float, float, float] | None = None

    @property
    def position_enu_m(self) -> tuple[float, float, float]:
        s = self.state
        return (float(s[0]), float(s[2]), float(s[4]))

    @property
    def velocity_enu_mps(self) -> tuple[float, float, float]:
        s = self.state
        return (float(s[1]), float(s[3]), float(s[5]))

    @property
    def euler_rad(self) -> tuple[float, float, float]:
        """(psi, theta, phi) [rad]."""
        s = self.state
        return (float(s[6]), float(s[8]), float(s[10]))

    @property
    def euler_rate_rads(self) -> tuple[float, float, float]:
        s = self.state
        return (float(s[7]), float(s[9]), float(s[11]))

    @property
    def aligned(self) -> bool:
        """All of x, y, z and the attitude have been set from measurements."""
        need = EstimateFlag.HORIZONTAL_ALIGNED | EstimateFlag.VERTICAL_ALIGNED | EstimateFlag.ATTITUDE_ALIGNED
        return (self.flags & need) == need


class ResetReason(str, Enum):
    """Why the filter reset."""

    STATE_NOT_FINITE = "state-not-finite"
    COVARIANCE_NOT_FINITE = "covariance-not-finite"
    COVARIANCE_NOT_POSITIVE_DEFINITE = "covariance-not-positive-definite"
    REQUESTED = "requested"


@dataclass(frozen=True, slots=True)
class SensorCounters:
    """One sensor's sample counts since construction.

    Attributes
    ----------
    received : int
        Samples handed to :meth:`fcd.estimation.kalman.KalmanFilter.step`.
    used : int
        Samples that changed the estimate: updates, alignments, realignments,
        and for the accelerometer the samples averaged into the prediction.
    rejected_invalid : int
        NaN, infinite or impossible samples (no fix, zero quaternion, p <= 0).
    rejected_gate : int
        Samples that failed the innovation gate (including those that then realigned).
    realignments : int
        Times the sensor's states were set to its measurement after persistent rejection.
    gate_inflations : int
        Times the covariance of its states was doubled after persistent rejection.
    stale : int
        Samples not newer than the last used one of the same sensor (ignored).
    last_nis : float
        Normalized innovation squared of the last gated sample (NaN if none).
    """

    received: int
    used: int
    rejected_invalid: int
    rejected_gate: int
    realignments: int
    gate_inflations: int
    stale: int
    last_nis: float


@dataclass(frozen=True, slots=True)
class KalmanStatus:
    """A snapshot of the filter's health and counters (:meth:`fcd.estimation.kalman.KalmanFilter.status`).

    Attributes
    ----------
    gnss, baro, attitude, gyro, accel : SensorCounters
    steps : int
        Calls of :meth:`fcd.estimation.kalman.KalmanFilter.step`.
    missed_periods : int
        Periods predicted beyond one per step (late calls).
    rejected_inputs : int
        Steps whose ``du`` was not finite (zeros used).
    resets : int
        Resets since construction.
    last_reset_reason : ResetReason or None
    last_reset_t_s : float or None
    ground_altitude_amsl_m : float or None
        Barometric altitude of the ground reference [m], None while calibrating.
    baro_calibration_remaining : int
        Valid barometer samples still to average into the ground reference.
    """

    gnss: SensorCounters
    baro: SensorCounters
    attitude: SensorCounters
    gyro: SensorCounters
    accel: SensorCounters
    steps: int
    missed_periods: int
    rejected_inputs: int
    resets: int
    last_reset_reason: ResetReason | None
    last_reset_t_s: float | None
    ground_altitude_amsl_m: float | None
    baro_calibration_remaining: int


class SensorBookkeeping:
    """One sensor's running counts and sample times, which the filter's step updates (:meth:`snapshot`)."""

    __slots__ = ("received", "used", "rejected_invalid", "rejected_gate", "realignments", "gate_inflations",
                 "stale", "last_nis", "last_t_s", "last_accepted_t_s", "first_rejected_t_s")

    def __init__(self) -> None:
        self.received = self.used = self.rejected_invalid = self.rejected_gate = 0
        self.realignments = self.gate_inflations = self.stale = 0
        self.last_nis = math.nan
        self.last_t_s = -math.inf  # time of the last used sample (staleness)
        self.last_accepted_t_s = -math.inf  # time of the last sample the gate accepted (realignment)
        self.first_rejected_t_s = math.inf  # first of the rejections since then (gate inflation)

    def snapshot(self) -> SensorCounters:
        """The counts as they are now."""
        return SensorCounters(self.received, self.used, self.rejected_invalid, self.rejected_gate,
                              self.realignments, self.gate_inflations, self.stale, self.last_nis)
