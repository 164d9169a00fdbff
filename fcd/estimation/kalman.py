"""The thesis's 12-state linear Kalman filter (4.4.3, eq. 4.47-4.53), multi-rate and guarded.

:class:`KalmanFilter` is a pure class: no clock, no I/O.  Once per control period
the caller hands it the input deviation it applied and every sensor sample
received since the last period, and gets back an :class:`Estimate`::

    kf = KalmanFilter(vehicle, KalmanConfig())
    kf.set_ground_reference(pressure_hpa)          # optional, see "Barometer"
    est = kf.step(t_s, du, samples)                # every period_s (0.01 s)
    x_hat = est.state                              # eq. 2.30 order

Model
    x = [x x' y y' z z' psi psi' theta theta' phi phi'] (eq. 2.30), positions in
    the ENU world frame [m] with home at the origin, thesis Euler angles
    (:mod:`fcd.frames`).  The linearization about hover (eq. 2.47) is
    ZOH-discretized at ``period_s`` (:func:`fcd.models.reduced.reduced_model`,
    mode ``'gnss'``), so A_k, B_k, Q_k are constant and computed once.
Input
    ``du = u - u_bar``, the controller's input [T, tau_psi, tau_theta, tau_phi]
    [N, N m] minus u_bar = [m g, 0, 0, 0] (eq. 2.43): the deviation the linear
    model of eq. 2.47 is written in (B_k u of eq. 4.47 is B_k du).  Pass it
    *before* the thrust compensation of eq. 2.49, which exists precisely so that
    the plant's vertical response matches the linear model's.  A non-finite
    ``du`` is replaced by zeros and counted (``KalmanStatus.rejected_inputs``).
    It is the input held over the period that ends at ``t_s`` (zero-order hold).
    On the ground with the motors stopped pass ``du = 0``: the ground, not the
    thrust, then balances the weight, and the linear model knows no ground.
Prediction (eq. 4.47-4.48)
    ``'thesis'``: x <- A_k x + B_k du, P <- A_k P A_k^T + Q_k.
    ``'imu'`` (beyond the thesis): the translational states are driven by the
    accelerometer instead of the model's thrust and g-coupling: the period's mean
    specific force is rotated to ENU with the estimated attitude and gravity is
    removed (:func:`fcd.estimation.measurements.world_acceleration`); this sees
    what the model cannot (wind, thrust-curve errors, motor lag, the true
    direction of the thrust at any heading, whereas eq. 2.47's x'' = g theta,
    y'' = g phi hold at psi = 0 only).  The rotational states keep the model,
    and the gyroscope's latest sample becomes a measurement of (psi', theta',
    phi') through the exact T_b^w kinematics
    (:func:`fcd.estimation.measurements.thesis_euler_rates`).  Three states are
    appended (internally; :attr:`Estimate.state` stays eq. 2.30): a random-walk
    bias b of the accelerometer-derived ENU acceleration, x'' = a_meas - b,
    observable through GNSS and barometer.  It absorbs the accelerometer's bias
    and, more importantly, the gravity that the attitude sensor's slow drift
    (0.01-0.04 rad, Fig. 4.18b) leaks into the rotated specific force, g *
    0.02 rad = 0.2 m/s^2; without it the 'imu' prediction loses to the thesis's
    model in still air.  A period without a valid accelerometer sample falls
    back to the model's translational input (g theta, g phi, du_T / m).
Update (eq. 4.49-4.50), multi-rate
    H of eq. 4.53 has one row per measured state; each period H and R are built
    from the rows that are fresh: GNSS x, y (1 Hz), barometer z (10 Hz), attitude
    psi, theta, phi (100 Hz), and in ``'imu'`` the gyro rates.  One batch update
    with the accepted rows, covariance by the Joseph form
    P = (I - K H) P (I - K H)^T + K R K^T, which stays symmetric positive
    semi-definite under rounding where eq. 4.50's (I - K H) P does not.  The psi
    innovation is wrapped to [-pi, pi), so a heading near +-pi never gives a
    2 pi innovation; the estimate of psi itself is continuous (not wrapped),
    like the plant's.  Measurements are applied at the step's ``t_s``: sensor
    latency is not compensated.
Measurement noise R_k (1-sigma defaults, :class:`KalmanConfig`)
    GNSS: ``gnss_sigma_per_h_acc * h_acc_m`` per axis, from the receiver's own
    reported accuracy in each sample.  Android's ``getAccuracy()`` is the radius
    of 68 % confidence; for a circular Gaussian that radius is 1.51 sigma, so
    the default factor is 1 / 1.51 = 0.662 (the thesis phone's "always more
    than 9 m", Fig. 4.18c, then gives 6..10 m per axis).  A sample without a
    finite, positive ``h_acc_m`` uses ``gnss_fallback_sigma_m`` = 10 m.
    Barometer: 1.0 m (Fig. 4.18a: jumps, but errors < 2.5 m, read as 2.5 sigma).
    Attitude: psi 0.005, theta 0.003, phi 0.003 rad (Fig. 4.18b: stable, drift
    of 0.01-0.04 rad over minutes that no filter can see; heading noisier, it is
    magnetometer-referenced).  Gyro: 0.005 rad/s (smartphone-class white noise
    ~0.002 rad/s per sample plus a residual bias of the same order).
Process noise Q_k
    Continuous white acceleration on the velocity and Euler-rate rows,
    discretized exactly with the model (Van Loan): translational
    ``translational_accel_noise_mps2_per_rthz`` = 1.0 m/s^2/sqrt(Hz) in
    ``'thesis'`` (everything the linear model misses: wind, thrust errors,
    tilt nonlinearity, and the attitude drift's g * 0.02 rad = 0.2 m/s^2
    through x'' = g theta), ``imu_accel_noise_mps2_per_rthz`` = 0.5 in
    ``'imu'`` (accelerometer noise and the fast part of the attitude error's
    leak of gravity) with the bias random walk
    ``imu_accel_bias_random_walk_mps3_per_rthz`` = 0.01 (initial sigma
    0.3 m/s^2); angular ``angular_accel_noise_rads2_per_rthz`` = 0.5
    rad/s^2/sqrt(Hz) (torque disturbances over J ~ 0.01 kg m^2).  The
    translational figures were chosen by SITL runs with the 'thesis-phone'
    noise profile (GNSS error ~4 m correlated over 30 s, so a larger process
    noise that follows GNSS sooner pays off; half or twice these change the
    position RMS by a few per cent).
Innovation gate
    Per sensor, on the whole sample: the normalized innovation squared
    NIS = nu^T S^-1 nu, S = H P^- H^T + R, against the chi-square quantile of
    ``gate_probability`` = 0.9999 with the sensor's number of rows as degrees of
    freedom (1: 15.1, 2: 18.4, 3: 21.1), so a consistent filter rejects one good
    sample in 10^4.  All sensors of a period are gated against the same
    predicted P^-.  A rejected sample is counted and dropped.  A sensor whose
    samples have all been rejected for more than ``realign_after_s`` = 3 s is
    believed over the estimate: the next rejected sample *realigns* its states
    (the state is set to the measurement, its covariance rows to R) and is
    counted as a realignment, so a real jump (a GNSS glitch that persists, a
    vehicle moved by hand) cannot lock the filter out for ever.  Before that,
    a sensor whose samples have all been rejected for more than
    ``gate_inflation_after_s`` = 0.5 s (from the first rejected one, so that a
    single outlier of a 1 Hz receiver does not count) has the
    covariance of the states it measures doubled at each further rejection
    (rows and columns scaled by sqrt 2, so P stays positive definite), which
    widens its gate: when the prediction, not the sensor, went wrong (an
    unmodelled torque driving a model-based prediction), the healthy sensor
    is accepted again within a few samples instead of once per realignment.
    A gate that can only reject would lock it out.
Robustness
    NaN, infinite or impossible samples are rejected before the filter sees
    them (:mod:`fcd.estimation.measurements`).  After every prediction and
    every update the state must be finite and the covariance finite and
    positive definite (a Cholesky factorization); otherwise the filter resets:
    positions and angles from the most recent good measurements (this period's
    valid ones first), velocities and rates from the last healthy estimate (or
    zero), and the covariance to the documented initial one
    (``initial_*_sigma`` fields), and the reset is counted with its reason
    (:class:`ResetReason`).  Variances are capped (``variance_cap``) so that
    states no sensor observes (x, y without GNSS) cannot grow until the
    covariance is too ill-conditioned to factor.
Zero-velocity update
    While the caller says the vehicle stands at rest (``step(..., at_rest=True)``:
    the daemon does from power-up to a take-off, and after each landing), the
    velocity is measured as zero with ``rest_velocity_sigma_mps`` = 0.05 m/s per
    axis after every step, as PX4's EKF2 does when landed and still.  The filter
    has no GNSS velocity; without this the accelerometer's bias and the attitude
    error's leak of gravity drift the velocity estimate on the ground (measured:
    0.5 m/s after 3 s standing, ``gnss-module`` noise), and the take-off starts
    from that error.  Through the covariance it also trims the accelerometer's
    bias states.  It runs in Python, not in the compiled step: a vehicle at rest
    is not flying.
Alignment
    The first valid sample of a sensor sets its states directly (no gate):
    attitude -> psi, theta, phi; GNSS -> x, y; barometer -> z (after the ground
    reference is known).  Until then those states keep their initial value 0
    with the initial covariance; :attr:`Estimate.flags` says which are aligned.
Barometer
    z is the height above the ground reference: eq. 4.46 with the sea-level p0
    gives an altitude above mean sea level, and the altitude read at the ground
    is subtracted.  The reference is the mean of the first
    ``baro_calibration_samples`` valid samples (the vehicle is on the ground at
    initialisation), or is set explicitly with :meth:`set_ground_reference`
    (at arming, or in a simulation that starts airborne).  While calibrating,
    barometer samples are not measurements.
GNSS
    Through the projection (default ``'local'``, exact ENU at ``home``;
    ``'magna-sirgas'`` is the thesis's EPSG:3115).  x, y are relative to home.
    The GNSS altitude is not used (the thesis measures z with the barometer).
Timing
    A step predicts ``round((t_s - t_model) / period_s)`` periods, where the
    model's clock t_model advances by whole periods (so call jitter neither
    loses nor adds periods), at most ``max_catch_up_periods`` (beyond that the
    clock resynchronizes to ``t_s``); periods beyond one are counted as missed.
    A late call thus does not slow the estimate's clock, and a repeated (or
    earlier) ``t_s`` only updates.  Samples not newer than the last used sample
    of their sensor are ignored and counted as stale.
Cost
    The numerics (prediction, gating, update, health check) are one compiled
    numba kernel on preallocated arrays, exploiting the sparsity of A_k (the
    model is four small decoupled blocks); it also checks ``du``, keeps the last
    healthy state and accepted measurements, and fills the buffer behind the
    Estimate's arrays.  The Python side reads and converts the samples, counts,
    and builds the :class:`Estimate`.  Measured on the development VM with the
    'thesis-phone' stream at 100 Hz (4 accel, 2 gyro, 1 attitude, a baro every
    10th and a GNSS fix every 100th period): a step's median is about 11.5 us
    ('thesis') and 18 us ('imu'), p99 25-60 us (interpreter and VM jitter); the
    kernel alone is about 5 us, where the same numerics in generic numpy cost
    about 40 us.  Compiled on first use (cached on disk by numba).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields
from enum import Enum, IntFlag
from typing import Iterable, Literal

import numpy as np
import scipy.linalg
import scipy.special

from fcd.errors import ParameterError
from fcd.estimation.measurements import (
    DPHI,
    DPSI,
    DTHETA,
    DX,
    DY,
    DZ,
    PHI,
    PSI,
    THETA,
    X,
    Y,
    Z,
    accel_flu,
    attitude_measurement,
    baro_altitude_amsl_m,
    gnss_measurement,
    gyro_rates_flu,
    thesis_euler_rates,
    world_acceleration,
)
from fcd.geodesy.projection import (
    PROJECTION_NAMES,
    STANDARD_SEA_LEVEL_PRESSURE_HPA,
    THESIS_HOME,
    HomeLocation,
    Projection,
    make_projection,
)
from fcd.kernels import kernel
from fcd.messages import AccelSample, AttitudeSample, BaroSample, GnssSample, GyroSample, SensorSample
from fcd.models.linearization import linearize
from fcd.models.rigid_body import MODEL_NAMES
from fcd.models.vehicle import VehicleParameters

__all__ = [
    "Prediction",
    "KalmanConfig",
    "EstimateFlag",
    "Estimate",
    "ResetReason",
    "SensorCounters",
    "KalmanStatus",
    "KalmanFilter",
    "gate_thresholds",
]

Prediction = Literal["thesis", "imu", "ins"]
PREDICTIONS = ("thesis", "imu", "ins")

#: States of eq. 2.30; 'imu' appends the accelerometer bias (3), 'ins' also the gyro bias (3).
N_STATES = 12
_N_IMU = 15
_N_INS = 18
_BIAS = 12  # first accelerometer bias index ('imu', 'ins')
_GBIAS = 15  # first gyro bias index ('ins'): of the gyro-derived (psi', theta', phi')

# Sensor groups: the index of each sensor's counters, and its rows' group id in the kernel.
_GNSS, _BARO, _ATT, _GYRO, _ACCEL = range(5)
_GATED = 4  # groups 0..3 go through the gate; the accelerometer is an input
_SQRT2 = math.sqrt(2.0)  # a persistently rejected sensor's covariance rows and columns grow by this

# Layout of the kernel's float input vector.
_IN_DU = 0  # 4 values
_IN_HAVE_ACCEL = 4
_IN_ACCEL = 5  # 3 values
_IN_HAVE_GYRO = 8
_IN_GYRO = 9  # 3 values
_IN_GYRO_VAR = 12
_IN_G = 13
_IN_MASS = 14
_IN_IMU = 15
_IN_INS = 16
_IN_RATE_PER_TORQUE = 17  # 3 values: t_k / J of (psi', theta', phi') per (tau_psi, tau_theta, tau_phi)
_IN_SIZE = 20

# Kernel return codes; 0 is healthy.
_OK, _STATE_NOT_FINITE, _COV_NOT_FINITE, _COV_NOT_PD = range(4)


@dataclass(frozen=True)
class KalmanConfig:
    """Settings of :class:`KalmanFilter`; every sigma is 1-sigma, every density a PSD's square root.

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


# Plain ints for the step's bookkeeping: an IntFlag operation costs about a microsecond.
_F_ACCEL_USED = int(EstimateFlag.ACCEL_USED)
_F_ATTITUDE_ALIGNED = int(EstimateFlag.ATTITUDE_ALIGNED)
_F_ATTITUDE_UPDATED = int(EstimateFlag.ATTITUDE_UPDATED)
_F_BARO_CALIBRATING = int(EstimateFlag.BARO_CALIBRATING)
_F_BARO_UPDATED = int(EstimateFlag.BARO_UPDATED)
_F_GNSS_UPDATED = int(EstimateFlag.GNSS_UPDATED)
_F_GYRO_UPDATED = int(EstimateFlag.GYRO_UPDATED)
_F_HORIZONTAL_ALIGNED = int(EstimateFlag.HORIZONTAL_ALIGNED)
_F_REALIGNED = int(EstimateFlag.REALIGNED)
_F_REJECTED = int(EstimateFlag.REJECTED)
_F_RESET = int(EstimateFlag.RESET)
_F_VERTICAL_ALIGNED = int(EstimateFlag.VERTICAL_ALIGNED)
_UPDATED_FLAG = (_F_GNSS_UPDATED, _F_BARO_UPDATED, _F_ATTITUDE_UPDATED, _F_GYRO_UPDATED)
#: The gated groups (0.._GATED-1) of each bit mask, in group order.
_GROUPS_OF_MASK = tuple(tuple(g for g in range(_GATED) if mask >> g & 1) for mask in range(1 << _GATED))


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


_REASON_OF_CODE = {
    _STATE_NOT_FINITE: ResetReason.STATE_NOT_FINITE,
    _COV_NOT_FINITE: ResetReason.COVARIANCE_NOT_FINITE,
    _COV_NOT_PD: ResetReason.COVARIANCE_NOT_POSITIVE_DEFINITE,
}


@dataclass(frozen=True, slots=True)
class SensorCounters:
    """One sensor's sample counts since construction.

    Attributes
    ----------
    received : int
        Samples handed to :meth:`KalmanFilter.step`.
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
    """A snapshot of the filter's health and counters (:meth:`KalmanFilter.status`).

    Attributes
    ----------
    gnss, baro, attitude, gyro, accel : SensorCounters
    steps : int
        Calls of :meth:`KalmanFilter.step`.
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


class _Counter:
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
        return SensorCounters(self.received, self.used, self.rejected_invalid, self.rejected_gate,
                              self.realignments, self.gate_inflations, self.stale, self.last_nis)


# ---------------------------------------------------------------------------------------
# Compiled numerics
# ---------------------------------------------------------------------------------------


@kernel
def _cholesky(a, n):
    """Lower Cholesky factor of a[:n, :n] in place; False if not positive definite (or NaN)."""
    for j in range(n):
        s = a[j, j]
        for k in range(j):
            s -= a[j, k] * a[j, k]
        if not s > 0.0:
            return False
        d = math.sqrt(s)
        a[j, j] = d
        for i in range(j + 1, n):
            s = a[i, j]
            for k in range(j):
                s -= a[i, k] * a[j, k]
            a[i, j] = s / d
    return True


@kernel
def _forward(lo, n, b):
    """Solve L y = b in place (L = lo[:n, :n] lower)."""
    for i in range(n):
        s = b[i]
        for k in range(i):
            s -= lo[i, k] * b[k]
        b[i] = s / lo[i, i]


@kernel
def _backward(lo, n, b):
    """Solve L^T y = b in place."""
    for i in range(n - 1, -1, -1):
        s = b[i]
        for k in range(i + 1, n):
            s -= lo[k, i] * b[k]
        b[i] = s / lo[i, i]


@kernel
def _health(x, p, work):
    """0 if x is finite and P finite and positive definite, else the failure code."""
    n = x.shape[0]
    for i in range(n):
        if not math.isfinite(x[i]):
            return 1
    for i in range(n):
        for j in range(n):
            v = p[i, j]
            if not math.isfinite(v):
                return 2
            work[i, j] = v
    if not _cholesky(work, n):
        return 3
    return 0


@kernel
def _cap_variances(p, cap):
    """Scale a row and column of P so that its variance stays <= cap (correlations kept)."""
    n = p.shape[0]
    for i in range(n):
        v = p[i, i]
        if v > cap[i]:
            s = math.sqrt(cap[i] / v)
            for j in range(n):
                p[i, j] *= s
                p[j, i] *= s


@kernel
def _period_kernel(a, a_nnz, a_cols, b, q, cap, x, p, inp, n_predict, n_rows, idx, zm, rv, grp, gate_by_dof,
                   grp_status, grp_nis, w, vec):
    """One filter period's numerics in place.  Returns 0 (healthy) or a failure code (1, 2, 3).

    n is 12 ('thesis'), 15 ('imu': + the accelerometer bias) or 18 ('ins': + the gyro bias).
    a, b, q : A_k (n, n), B_k (n, nu), Q_k (n, n); a_nnz (n,), a_cols (n, n): the
    count and columns of each row's non-zeros of A_k.
    cap : variance caps (n,).  x, p : state (n,) and covariance (n, n), updated.
    inp : float inputs, layout _IN_*.  n_predict : periods to predict (0 = update only).
    n_rows : measurement rows filled by the caller; idx, zm, rv, grp : their state
    index, value, variance and sensor group (rows of one group contiguous); gyro
    rows are appended here.  gate_by_dof : (4,) thresholds.  grp_status (4,) out:
    0 absent, 1 accepted, 2 rejected; grp_nis (4,) out.  w : (5, n, n) and
    vec : (8, n) scratch.
    """
    for g in range(4):
        grp_status[g] = 0
        grp_nis[g] = math.nan
    for r in range(n_rows, grp.shape[0]):
        grp[r] = -1  # unused rows: the caller finds this period's rows by group alone
    n = x.shape[0]
    imu = inp[15] > 0.5
    ins = inp[16] > 0.5
    nu = b.shape[1]
    gravity, mass = inp[13], inp[14]
    v = vec[0]
    xn = vec[1]
    for i in range(4):
        v[i] = inp[i]
    # ---- prediction, eq. 4.47-4.48 (held input, n_predict periods)
    ap = w[0]
    for _ in range(n_predict):
        if imu or ins:
            if inp[4] > 0.5:
                ax, ay, az = world_acceleration(inp[5], inp[6], inp[7], x[6], x[8], x[10], gravity)
                v[4], v[5], v[6] = ax, ay, az
            else:
                # No accelerometer this period: the model's translational input, plus the
                # bias estimate that the model (x'' = a - b) will take off again.
                v[4] = gravity * x[8] + x[12]
                v[5] = gravity * x[10] + x[13]
                v[6] = inp[0] / mass + x[14]
        if ins:
            # The rotation's input: the period's gyro as Euler rates at the predicted attitude,
            # which the model (x' = v - b) takes its bias off again.
            dpsi = dtheta = dphi = math.nan
            if inp[8] > 0.5:
                dpsi, dtheta, dphi = thesis_euler_rates(inp[9], inp[10], inp[11], x[8], x[10])
            if not (math.isfinite(dpsi) and math.isfinite(dtheta) and math.isfinite(dphi)):
                # No gyro (or Euler rates that do not exist, theta near +-pi/2): the model's
                # rates, advanced by the torques, plus the bias the model takes off again.
                dpsi = x[7] + x[15] + inp[17] * inp[1]
                dtheta = x[9] + x[16] + inp[18] * inp[2]
                dphi = x[11] + x[17] + inp[19] * inp[3]
            v[7], v[8], v[9] = dpsi, dtheta, dphi
        for i in range(n):
            s = 0.0
            for nz in range(a_nnz[i]):
                k = a_cols[i, nz]
                s += a[i, k] * x[k]
            for j in range(nu):
                s += b[i, j] * v[j]
            xn[i] = s
        for i in range(n):
            x[i] = xn[i]
        # A P A^T over A's non-zeros only: the model is four small decoupled blocks
        # (x-theta, y-phi, z, psi), 26 of 144 entries in 'thesis'.
        for i in range(n):
            for j in range(n):
                s = 0.0
                for nz in range(a_nnz[i]):
                    k = a_cols[i, nz]
                    s += a[i, k] * p[k, j]
                ap[i, j] = s
        for i in range(n):
            for j in range(i, n):
                s = 0.0
                for nz in range(a_nnz[j]):
                    k = a_cols[j, nz]
                    s += ap[i, k] * a[j, k]
                s += 0.5 * (q[i, j] + q[j, i])
                p[i, j] = s
                p[j, i] = s
        _cap_variances(p, cap)
    code = _health(x, p, w[1])
    if code != 0:
        return code
    # ---- gyro rows ('imu'): Euler rates of the body rates at the predicted attitude
    if imu and inp[8] > 0.5:
        dpsi, dtheta, dphi = thesis_euler_rates(inp[9], inp[10], inp[11], x[8], x[10])
        # Near theta = +-pi/2 the Euler rates do not exist: no gyro rows then.
        if math.isfinite(dpsi) and math.isfinite(dtheta) and math.isfinite(dphi):
            idx[n_rows], idx[n_rows + 1], idx[n_rows + 2] = 7, 9, 11
            zm[n_rows], zm[n_rows + 1], zm[n_rows + 2] = dpsi, dtheta, dphi
            for k in range(3):
                rv[n_rows + k] = inp[12]
                grp[n_rows + k] = 3
            n_rows += 3
    if n_rows == 0:
        return 0
    # ---- innovations; psi's wrapped to [-pi, pi)
    innov = vec[2]
    for r in range(n_rows):
        e = zm[r] - x[idx[r]]
        if idx[r] == 6:
            e = (e + math.pi) % (2.0 * math.pi) - math.pi
        innov[r] = e
    # ---- gate per sensor against the predicted P (NIS vs chi-square)
    s_mat = w[2]
    y = vec[3]
    r = 0
    while r < n_rows:
        g = grp[r]
        start = r
        while r < n_rows and grp[r] == g:
            r += 1
        m = r - start
        for i in range(m):
            for j in range(m):
                s_mat[i, j] = p[idx[start + i], idx[start + j]]
            s_mat[i, i] += rv[start + i]
            y[i] = innov[start + i]
        if not _cholesky(s_mat, m):
            grp_status[g] = 2
            grp_nis[g] = math.inf
            continue
        _forward(s_mat, m, y)
        nis = 0.0
        for i in range(m):
            nis += y[i] * y[i]
        grp_nis[g] = nis
        grp_status[g] = 1 if nis <= gate_by_dof[m] else 2
    # ---- the accepted rows: H and R of this period
    h_idx = vec[4]
    h_nu = vec[5]
    h_rv = vec[6]
    m = 0
    for r in range(n_rows):
        if grp_status[grp[r]] == 1:
            h_idx[m] = idx[r]
            h_nu[m] = innov[r]
            h_rv[m] = rv[r]
            m += 1
    if m == 0:
        return 0
    for i in range(m):
        for j in range(m):
            s_mat[i, j] = p[int(h_idx[i]), int(h_idx[j])]
        s_mat[i, i] += h_rv[i]
    if not _cholesky(s_mat, m):
        return 3
    # ---- K = P H^T S^-1 (eq. 4.49), row by row: S k_i = (H P)_i
    kg = w[3]
    for i in range(n):
        for j in range(m):
            y[j] = p[int(h_idx[j]), i]
        _forward(s_mat, m, y)
        _backward(s_mat, m, y)
        for j in range(m):
            kg[i, j] = y[j]
    # ---- x += K nu (eq. 4.50)
    for i in range(n):
        s = 0.0
        for j in range(m):
            s += kg[i, j] * h_nu[j]
        x[i] += s
    # ---- Joseph form: M = (I - K H) P; P = M (I - K H)^T + K R K^T
    mm = w[0]
    for i in range(n):
        for j in range(n):
            s = p[i, j]
            for k in range(m):
                s -= kg[i, k] * p[int(h_idx[k]), j]
            mm[i, j] = s
    for i in range(n):
        for j in range(n):
            s = mm[i, j]
            for k in range(m):
                s += kg[j, k] * (h_rv[k] * kg[i, k] - mm[i, int(h_idx[k])])
            w[4, i, j] = s
    for i in range(n):
        for j in range(i, n):
            s = 0.5 * (w[4, i, j] + w[4, j, i])
            p[i, j] = s
            p[j, i] = s
    return _health(x, p, w[1])


@kernel("i8(f8[:, ::1], i8[::1], i8[:, ::1], f8[:, ::1], f8[:, ::1], f8[::1], f8[::1], f8[:, ::1], f8[::1], f8[::1], "
        "i8, i8, i8[::1], f8[::1], f8[::1], i8[::1], f8[::1], i8[::1], f8[::1], f8[:, :, ::1], f8[:, ::1], f8[::1], "
        "f8[::1], f8[::1])")
def _step_kernel(a, a_nnz, a_cols, b, q, cap, x, p, du, inp, n_predict, n_rows, idx, zm, rv, grp, gate_by_dof,
                 grp_status, grp_nis, w, vec, x_good, last_meas, out):
    """One step's compiled part: the input, :func:`_period_kernel` and its bookkeeping.

    du : (4,) the step's input deviation; a non-finite one is replaced by zeros.
    x_good : (n,) set to x when the period is healthy.  last_meas : (n,) the
    measured values of the accepted position and attitude rows are stored in it.
    out : (24,) out, x[:12] then the diagonal of P[:12, :12].  The other
    arguments are :func:`_period_kernel`'s.

    Returns ``code | rejected_du << 2 | present << 3``: the period's health code
    (0..3), whether du was replaced (0 or 1), and the bit mask of the gated
    sensor groups (bit g for group g) that had a sample this period.
    """
    d0, d1, d2, d3 = du[0], du[1], du[2], du[3]
    rejected_du = 0
    if math.isfinite(d0) and math.isfinite(d1) and math.isfinite(d2) and math.isfinite(d3):
        inp[0], inp[1], inp[2], inp[3] = d0, d1, d2, d3
    else:
        inp[0] = inp[1] = inp[2] = inp[3] = 0.0
        rejected_du = 1
    code = _period_kernel(a, a_nnz, a_cols, b, q, cap, x, p, inp, n_predict, n_rows, idx, zm, rv, grp,
                          gate_by_dof, grp_status, grp_nis, w, vec)
    present = 0
    for g in range(4):
        if grp_status[g] != 0:
            present |= 1 << g
    for r in range(grp.shape[0]):
        g = grp[r]
        if 0 <= g < 3 and grp_status[g] == 1:  # GNSS, barometer, attitude rows (not the gyro's)
            last_meas[idx[r]] = zm[r]
    if code == 0:
        for i in range(x.shape[0]):
            x_good[i] = x[i]
    _fill_output(x, p, out)
    return code | rejected_du << 2 | present << 3


@kernel("void(f8[::1], f8[:, ::1], f8[::1])")
def _fill_output(x, p, out):
    """out[:12] = x[:12], out[12:24] = the diagonal of P[:12, :12]."""
    for i in range(12):
        out[i] = x[i]
        out[12 + i] = p[i, i]


# ---------------------------------------------------------------------------------------
# Model matrices
# ---------------------------------------------------------------------------------------


def _zoh(a_c: np.ndarray, b_c: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
    n, m = b_c.shape
    big = np.zeros((n + m, n + m))
    big[:n, :n] = a_c
    big[:n, n:] = b_c
    e = scipy.linalg.expm(big * dt)
    return e[:n, :n], e[:n, n:]


def _gyro_driven_rotation(a_d: np.ndarray, b_d: np.ndarray, q_d: np.ndarray, dt: float, gyro_sigma_rads: float,
                          bias_walk: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The 'ins' model from the 'imu' one: the rotation driven by the gyro, three gyro bias states.

    Per axis, with the period's gyro as Euler rates w (inputs 7..9) and their bias b
    (states 15..17): angle <- angle + t_k (w - b), rate <- w - b, b <- b.  The torques
    no longer enter; the gyro's white noise (``gyro_sigma_rads`` on the period's
    mean) is the process noise of the rate and, through it, of the angle; the bias
    is a random walk.  The translation (rows of A, B and Q) is the 'imu' model's.
    """
    n = _N_INS
    a = np.zeros((n, n))
    a[:_N_IMU, :_N_IMU] = a_d
    b = np.zeros((n, 10))
    b[:_N_IMU, :7] = b_d
    q = np.zeros((n, n))
    q[:_N_IMU, :_N_IMU] = q_d
    var = gyro_sigma_rads ** 2
    for k, (angle, rate) in enumerate(((PSI, DPSI), (THETA, DTHETA), (PHI, DPHI))):
        bias = _GBIAS + k
        a[angle, :] = a[rate, :] = 0.0
        b[angle, :] = b[rate, :] = 0.0
        a[angle, angle] = 1.0
        a[angle, bias] = -dt
        a[rate, bias] = -1.0
        a[bias, bias] = 1.0
        b[angle, 7 + k] = dt
        b[rate, 7 + k] = 1.0
        q[angle, :] = q[:, angle] = q[rate, :] = q[:, rate] = 0.0
        q[angle, angle] = dt * dt * var
        q[angle, rate] = q[rate, angle] = dt * var
        q[rate, rate] = var
        q[bias, bias] = bias_walk ** 2 * dt
    return a, b, q


def _van_loan(a_c: np.ndarray, qc_diag: np.ndarray, dt: float) -> np.ndarray:
    """Q_k = int_0^dt e^{A s} Qc e^{A^T s} ds, exactly (Van Loan, 1978)."""
    n = a_c.shape[0]
    big = np.zeros((2 * n, 2 * n))
    big[:n, :n] = -a_c
    big[:n, n:] = np.diag(qc_diag)
    big[n:, n:] = a_c.T
    e = scipy.linalg.expm(big * dt)
    q = e[n:, n:].T @ e[:n, n:]
    return 0.5 * (q + q.T)


# ---------------------------------------------------------------------------------------
# The filter
# ---------------------------------------------------------------------------------------


class KalmanFilter:
    """The thesis's linear Kalman filter, multi-rate and guarded (module docstring).

    Parameters
    ----------
    vehicle : VehicleParameters
        Mass, gravity and inertias of the model (eq. 2.47).
    config : KalmanConfig, optional
        Defaults: the thesis's filter with the documented noise figures.
    projection : Projection, optional
        A ready GNSS projection around ``config.home``; default built from
        ``config.projection``.
    initial_state : array_like, optional
        x_0 (eq. 2.30), default zeros; alignment overrides the measured states.

    Raises
    ------
    fcd.errors.ParameterError
        If ``projection`` is around another home than ``config.home``, or
        ``initial_state`` is not 12 finite numbers.

    Examples
    --------
    >>> from fcd.frames import quaternion_from_thesis_euler
    >>> kf = KalmanFilter(VehicleParameters())
    >>> kf.set_ground_reference(950.0)
    >>> est = kf.step(0.01, [0.0, 0.0, 0.0, 0.0],
    ...               [AttitudeSample(0.01, quaternion_from_thesis_euler(0.5, 0.0, 0.0)),
    ...                BaroSample(0.01, 950.0)])
    >>> round(est.euler_rad[0], 6), round(est.position_enu_m[2], 6)
    (0.5, 0.0)
    >>> bool(est.flags & EstimateFlag.ATTITUDE_ALIGNED), est.aligned
    (True, False)
    """

    def __init__(self, vehicle: VehicleParameters, config: KalmanConfig | None = None,
                 projection: Projection | None = None, initial_state=None) -> None:
        cfg = config or KalmanConfig()
        self.config = cfg
        self.vehicle = vehicle
        if projection is None:
            projection = make_projection(cfg.projection, cfg.home)
        elif projection.home != cfg.home:
            raise ParameterError("projection", projection, f"a projection around config.home {cfg.home}")
        self.projection = projection
        self.imu = cfg.prediction == "imu"
        self.ins = cfg.prediction == "ins"
        self._inertial = self.imu or self.ins  # the accelerometer (and gyro) are read
        # sample type -> its sensor (counters and group); the step converts by sensor
        self._kinds = {AttitudeSample: _ATT, AccelSample: _ACCEL, GyroSample: _GYRO, BaroSample: _BARO,
                       GnssSample: _GNSS}
        # Settings the step reads every period, as plain attributes.
        self._sea_level_hpa = cfg.sea_level_pressure_hpa
        self._period_s = cfg.period_s
        self._max_catch_up = cfg.max_catch_up_periods
        self._realign_after_s = cfg.realign_after_s
        self._gate_inflation_after_s = cfg.gate_inflation_after_s
        self._n = _N_INS if self.ins else _N_IMU if self.imu else N_STATES
        self._build_model()

        sig = [cfg.initial_position_sigma_m, cfg.initial_velocity_sigma_mps] * 3 \
            + [cfg.initial_angle_sigma_rad, cfg.initial_rate_sigma_rads] * 3
        cap = [cfg.variance_cap[0], cfg.variance_cap[1]] * 3 + [cfg.variance_cap[2], cfg.variance_cap[3]] * 3
        if self._inertial:
            sig += [cfg.imu_accel_bias_initial_sigma_mps2] * 3
            cap += [cfg.variance_cap[4]] * 3
        if self.ins:
            sig += [cfg.ins_gyro_bias_initial_sigma_rads] * 3
            cap += [cfg.variance_cap[3]] * 3
        sig = np.array(sig)
        self._p0 = np.diag(sig * sig)
        self._cap = np.array(cap, dtype=float)
        self._gate = gate_thresholds(cfg.gate_probability)
        self._att_var = tuple(s * s for s in cfg.attitude_sigma_rad)
        self._baro_var = cfg.baro_sigma_m ** 2
        self._rest_var = cfg.rest_velocity_sigma_mps ** 2

        # Preallocated kernel arrays: a step allocates only its Estimate.
        n = self._n
        self._x = np.zeros(n)
        self._p = self._p0.copy()
        self._inp = np.zeros(_IN_SIZE)
        self._inp[_IN_G] = vehicle.gravity_mps2
        self._inp[_IN_MASS] = vehicle.mass_kg
        self._inp[_IN_IMU] = 1.0 if self.imu else 0.0
        self._inp[_IN_INS] = 1.0 if self.ins else 0.0
        self._inp[_IN_RATE_PER_TORQUE:_IN_RATE_PER_TORQUE + 3] = self._rate_per_torque
        self._inp[_IN_GYRO_VAR] = cfg.gyro_sigma_rads ** 2
        self._idx = np.zeros(9, dtype=np.int64)
        self._zm = np.zeros(9)
        self._rv = np.zeros(9)
        self._grp = np.zeros(9, dtype=np.int64)
        self._grp_status = np.zeros(4, dtype=np.int64)
        self._grp_nis = np.zeros(4)
        self._w = np.zeros((5, n, n))
        self._vec = np.zeros((8, n))
        self._x_good = np.zeros(n)
        self._out = np.zeros(2 * N_STATES)  # the kernel's x[:12] and diag(P)[:12], for the Estimate
        # Most recent good measurement of each directly measured state (NaN: none yet).
        self._last_meas = np.full(n, np.nan)

        self._counters = tuple(_Counter() for _ in range(5))
        self._aligned = [False, False, False]  # horizontal, vertical, attitude
        self._ground_alt_m: float | None = None
        self._calib_sum = 0.0
        self._calib_n = 0
        self._t_model_s: float | None = None
        self._steps = 0
        self._missed = 0
        self._rejected_inputs = 0
        self._resets = 0
        self._last_reset_reason: ResetReason | None = None
        self._last_reset_t_s: float | None = None
        self._flag_cache: dict[int, EstimateFlag] = {}
        self.estimate: Estimate | None = None
        if initial_state is not None:
            x0 = np.asarray(initial_state, dtype=float)
            if x0.shape != (N_STATES,) or not np.all(np.isfinite(x0)):
                raise ParameterError("initial_state", initial_state, "12 finite numbers (eq. 2.30)")
            self._x[:N_STATES] = x0
        self._x_good[:] = self._x

    # -- construction ---------------------------------------------------------------------

    def _build_model(self) -> None:
        cfg = self.config
        dt = cfg.period_s
        # The gnss mode's model, all twelve states (eq. 4.40), ZOH-discretized as the designs' is.
        linear = linearize(self.vehicle, cfg.model)
        a_c, b_c = linear.a, linear.b
        n = self._n
        # Per period, the rate each torque adds to its Euler rate (B's diagonal: 1 / J).
        self._rate_per_torque = dt * np.array([b_c[DPSI, 1], b_c[DTHETA, 2], b_c[DPHI, 3]])
        if not self._inertial:
            qc = np.zeros(n)
            qc[[DPSI, DTHETA, DPHI]] = cfg.angular_accel_noise_rads2_per_rthz ** 2
            qc[[1, 3, 5]] = cfg.translational_accel_noise_mps2_per_rthz ** 2
            a_d, b_d = _zoh(a_c, b_c, dt)
            self._a = np.ascontiguousarray(a_d, dtype=float)
            self._b = np.ascontiguousarray(b_d, dtype=float)
            self._q = np.ascontiguousarray(_van_loan(a_c, qc, dt))
        else:
            # Translation: double integrators driven by the measured world acceleration
            # (inputs 4..6) less its bias (states 12..14, random walks); the model's
            # g-coupling and thrust column are replaced by it.
            m = _N_IMU
            a_imu = np.zeros((m, m))
            a_imu[:N_STATES, :N_STATES] = a_c
            a_imu[[1, 3, 5], :] = 0.0
            a_imu[1, _BIAS] = a_imu[3, _BIAS + 1] = a_imu[5, _BIAS + 2] = -1.0
            b_imu = np.zeros((m, 7))
            b_imu[:N_STATES, :4] = b_c
            b_imu[[1, 3, 5], :4] = 0.0
            b_imu[1, 4] = b_imu[3, 5] = b_imu[5, 6] = 1.0
            a_d, b_d = _zoh(a_imu, b_imu, dt)
            qc = np.zeros(m)
            qc[[DPSI, DTHETA, DPHI]] = cfg.angular_accel_noise_rads2_per_rthz ** 2
            qc[[1, 3, 5]] = cfg.imu_accel_noise_mps2_per_rthz ** 2
            qc[_BIAS:] = cfg.imu_accel_bias_random_walk_mps3_per_rthz ** 2
            q_d = _van_loan(a_imu, qc, dt)
            if self.ins:
                a_d, b_d, q_d = _gyro_driven_rotation(a_d, b_d, q_d, dt, cfg.gyro_sigma_rads,
                                                      cfg.ins_gyro_bias_random_walk_rads2_per_rthz)
            self._a = np.ascontiguousarray(a_d)
            self._b = np.ascontiguousarray(b_d)
            self._q = np.ascontiguousarray(q_d)
        # Exact zeros of the discretized model (entries below 1e-14 of the largest are roundoff).
        self._a[np.abs(self._a) < 1e-14 * np.abs(self._a).max()] = 0.0
        self._a_nnz = np.zeros(n, dtype=np.int64)
        self._a_cols = np.zeros((n, n), dtype=np.int64)
        for i in range(n):
            cols = np.flatnonzero(self._a[i])
            self._a_nnz[i] = cols.size
            self._a_cols[i, :cols.size] = cols

    # -- public API ------------------------------------------------------------------------

    @property
    def state(self) -> np.ndarray:
        """A copy of x_hat (eq. 2.30), (12,)."""
        return self._x[:N_STATES].copy()

    @property
    def covariance(self) -> np.ndarray:
        """A copy of P: (12, 12), (15, 15) in 'imu' (the bias last), (18, 18) in 'ins' (the gyro's last)."""
        return self._p.copy()

    @property
    def ground_altitude_amsl_m(self) -> float | None:
        """Barometric altitude of the ground reference [m], None while calibrating."""
        return self._ground_alt_m

    def set_ground_reference(self, pressure_hpa: float | None = None) -> None:
        """Set the barometric ground reference, or restart its calibration.

        Parameters
        ----------
        pressure_hpa : float, optional
            Static pressure at the ground [hPa] (finite, > 0): z = 0 there.
            ``None`` restarts the averaging of the next
            ``config.baro_calibration_samples`` samples (call it at arming, on
            the ground).

        Either way z is realigned from the next barometer sample.

        Raises
        ------
        fcd.errors.ParameterError
            If ``pressure_hpa`` is not finite and > 0; the reference and the
            alignment are then left as they were.
        """
        if pressure_hpa is None:
            self._aligned[1] = False
            self._ground_alt_m = None
            self._calib_sum, self._calib_n = 0.0, 0
            return
        alt = baro_altitude_amsl_m(BaroSample(0.0, pressure_hpa), self.config.sea_level_pressure_hpa)
        if alt is None:
            raise ParameterError("pressure_hpa", pressure_hpa, "a finite pressure > 0 hPa")
        self._aligned[1] = False
        self._ground_alt_m = alt

    def reset(self, t_s: float | None = None) -> None:
        """Reset now, as after a failure (reason ``REQUESTED``); counted like any reset."""
        self._reset(ResetReason.REQUESTED, self._t_model_s if t_s is None else t_s, ())

    def test_ratios(self) -> tuple[float, float, float]:
        """The innovation test ratios of the last GNSS, barometer and attitude samples (0: none yet).

        A ratio is the sample's normalized innovation squared over its gate's threshold
        ("Innovation gate"): below 1 the gate accepts, as the test ratios of ArduPilot's
        EKF and of MAVLink's ESTIMATOR_STATUS mean.
        """
        c, gate = self._counters, self._gate
        return tuple(0.0 if math.isnan(c[g].last_nis) else c[g].last_nis / gate[dof]
                     for g, dof in ((_GNSS, 2), (_BARO, 1), (_ATT, 3)))

    def status(self) -> KalmanStatus:
        """A snapshot of the counters and health."""
        c = self._counters
        calib_left = 0 if self._ground_alt_m is not None else self.config.baro_calibration_samples - self._calib_n
        return KalmanStatus(
            gnss=c[_GNSS].snapshot(), baro=c[_BARO].snapshot(), attitude=c[_ATT].snapshot(),
            gyro=c[_GYRO].snapshot(), accel=c[_ACCEL].snapshot(),
            steps=self._steps, missed_periods=self._missed, rejected_inputs=self._rejected_inputs,
            resets=self._resets, last_reset_reason=self._last_reset_reason,
            last_reset_t_s=self._last_reset_t_s, ground_altitude_amsl_m=self._ground_alt_m,
            baro_calibration_remaining=calib_left,
        )

    def step(self, t_s: float, du, samples: Iterable[SensorSample] = (), at_rest: bool = False) -> Estimate:
        """Advance to ``t_s``: predict with ``du``, update with the fresh samples.

        Parameters
        ----------
        t_s : float
            Time of this period's end [s] (monotonic, the samples' clock).
        du : sequence of 4 float
            u - u_bar = [T - m g, tau_psi, tau_theta, tau_phi] [N, N m] held over
            the period (before the eq. 2.49 compensation).
        samples : iterable of SensorSample
            Every sample received since the last step, any order; magnetometer
            samples are ignored (the attitude sensor already fused them).
        at_rest : bool
            The vehicle stands still (on the ground, not taking off): the velocity is
            also measured as zero ("Zero-velocity update").

        Returns
        -------
        Estimate

        Raises
        ------
        ValueError
            If ``t_s`` is not finite, or ``du`` is not 4 numbers.
        """
        # Runs every control period: the numerics, the input's check and the gate's
        # bookkeeping are in _step_kernel; this side reads the samples and counts.
        if not math.isfinite(t_s):
            raise ValueError(f"t_s must be finite, not {t_s!r}")
        # ---- input: its shape here, before the clock moves (a refused step changes nothing);
        # its values are checked in the kernel
        if type(du) is not np.ndarray or du.dtype != np.float64 or not du.flags.writeable:
            du = np.array(du, dtype=np.float64)  # a read-only array would compile the kernel a second time
        if du.shape != (4,):
            raise ValueError(f"du must be 4 numbers, not an array of shape {du.shape}")
        self._steps += 1
        flags = 0
        # ---- how many periods to predict
        # The model's clock advances in whole periods, so jitter in the calls neither
        # loses nor adds periods; a gap beyond max_catch_up_periods resynchronizes it.
        if self._t_model_s is None:
            n_predict = 1
            self._t_model_s = t_s
        else:
            period = self._period_s
            n = int(round((t_s - self._t_model_s) / period))
            if n <= 0:
                n_predict = 0
            else:
                self._missed += n - 1
                if n > self._max_catch_up:
                    n_predict = self._max_catch_up
                    self._t_model_s = t_s
                else:
                    n_predict = n
                    self._t_model_s += n * period
        # ---- samples: the latest valid one per sensor; the accelerometer's mean
        c = self._counters
        kinds = self._kinds
        inertial, ins = self._inertial, self.ins
        att = baro_alt = gyro = gnss_xy = gnss_sample = None
        att_t = baro_t = gyro_t = gnss_t = -math.inf
        fx = fy = fz = 0.0
        wx = wy = wz = 0.0
        n_accel = n_gyro = 0
        accel_last_t = -math.inf
        for s in samples:
            slot = kinds.get(type(s))
            if slot is None:
                continue
            k = c[slot]
            k.received += 1
            if slot >= _GYRO and not inertial:  # gyro and accelerometer: 'imu' and 'ins' only
                continue
            st = s.t_s
            if st <= k.last_t_s:
                k.stale += 1
                continue
            # An older sample of this period than the latest kept one is superseded
            # (before its conversion); the accelerometer's samples are all averaged, and in
            # 'ins' the gyro's, which drive the prediction.
            if slot == _ATT:
                if st < att_t:
                    continue
                value = attitude_measurement(s)
            elif slot == _ACCEL:
                value = accel_flu(s)
            elif slot == _GYRO:
                if st < gyro_t and not ins:
                    continue
                value = gyro_rates_flu(s)
            elif slot == _BARO:
                if st < baro_t:
                    continue
                value = baro_altitude_amsl_m(s, self._sea_level_hpa)
            else:
                if st < gnss_t:
                    continue
                value = gnss_measurement(s, self.projection)
            if value is None:
                k.rejected_invalid += 1
                flags |= _F_REJECTED
                continue
            if slot == _ATT:
                att, att_t = value, st
            elif slot == _ACCEL:
                fx += value[0]
                fy += value[1]
                fz += value[2]
                n_accel += 1
                if st > accel_last_t:
                    accel_last_t = st
            elif slot == _GYRO:
                if ins:
                    wx += value[0]
                    wy += value[1]
                    wz += value[2]
                    n_gyro += 1
                    gyro_t = max(gyro_t, st)
                else:
                    gyro, gyro_t = value, st
            elif slot == _BARO:
                baro_alt, baro_t = value, st
            else:
                gnss_xy, gnss_t, gnss_sample = value, st, s
        cfg = self.config
        gnss_var = 0.0
        if gnss_sample is not None:
            h_acc = gnss_sample.h_acc_m
            sigma = cfg.gnss_sigma_per_h_acc * h_acc \
                if (math.isfinite(h_acc) and h_acc > 0.0) else cfg.gnss_fallback_sigma_m
            sigma = max(sigma, cfg.gnss_min_sigma_m)
            gnss_var = sigma * sigma
        # ---- barometer: calibration of the ground reference, then height above it
        if baro_alt is not None and self._ground_alt_m is None:
            self._calib_sum += baro_alt
            self._calib_n += 1
            c[_BARO].last_t_s = baro_t
            if self._calib_n >= cfg.baro_calibration_samples:
                self._ground_alt_m = self._calib_sum / self._calib_n
            baro_alt = None
        if self._ground_alt_m is None:
            flags |= _F_BARO_CALIBRATING
        z_m = None if baro_alt is None else baro_alt - self._ground_alt_m
        # ---- alignment (first valid sample of a sensor), else measurement rows
        idx, zm, rv, grp = self._idx, self._zm, self._rv, self._grp
        n_rows = 0
        aligned = self._aligned
        align_gnss = align_baro = align_att = False
        if gnss_xy is not None:
            if not aligned[0]:
                align_gnss = True
            else:
                idx[0], zm[0], rv[0], grp[0] = X, gnss_xy[0], gnss_var, _GNSS
                idx[1], zm[1], rv[1], grp[1] = Y, gnss_xy[1], gnss_var, _GNSS
                n_rows = 2
        if z_m is not None:
            if not aligned[1]:
                align_baro = True
            else:
                idx[n_rows], zm[n_rows], rv[n_rows], grp[n_rows] = Z, z_m, self._baro_var, _BARO
                n_rows += 1
        if att is not None:
            if not aligned[2]:
                align_att = True
            else:
                j = n_rows
                idx[j], idx[j + 1], idx[j + 2] = PSI, THETA, PHI
                zm[j], zm[j + 1], zm[j + 2] = att
                rv[j], rv[j + 1], rv[j + 2] = self._att_var
                grp[j] = grp[j + 1] = grp[j + 2] = _ATT
                n_rows += 3
        inp = self._inp
        if n_accel:
            inv = 1.0 / n_accel
            inp[_IN_HAVE_ACCEL] = 1.0
            inp[_IN_ACCEL], inp[_IN_ACCEL + 1], inp[_IN_ACCEL + 2] = fx * inv, fy * inv, fz * inv
            ka = c[_ACCEL]
            ka.used += n_accel
            ka.last_t_s = accel_last_t
            flags |= _F_ACCEL_USED
        elif inertial:
            inp[_IN_HAVE_ACCEL] = 0.0
        if n_gyro:
            inv = 1.0 / n_gyro
            gyro = (wx * inv, wy * inv, wz * inv)
            kg = c[_GYRO]
            kg.used += n_gyro
            kg.last_t_s = kg.last_accepted_t_s = gyro_t
            flags |= _F_GYRO_UPDATED
        if gyro is not None:
            inp[_IN_HAVE_GYRO] = 1.0
            inp[_IN_GYRO], inp[_IN_GYRO + 1], inp[_IN_GYRO + 2] = gyro
        elif inertial:
            inp[_IN_HAVE_GYRO] = 0.0
        # ---- the compiled period
        result = _step_kernel(self._a, self._a_nnz, self._a_cols, self._b, self._q, self._cap, self._x, self._p,
                              du, inp, n_predict, n_rows, idx, zm, rv, grp, self._gate, self._grp_status,
                              self._grp_nis, self._w, self._vec, self._x_good, self._last_meas, self._out)
        code = result & 3
        if result & 4:
            self._rejected_inputs += 1
        changed = False  # whether x changed after the kernel (alignment, realignment, reset)
        # ---- bookkeeping of the gated sensors
        present = result >> 3
        if present:
            status = self._grp_status.tolist()  # Python numbers: cheaper to test than numpy scalars
            nis = self._grp_nis.tolist()
            times = (gnss_t, baro_t, att_t, gyro_t)
            for g in _GROUPS_OF_MASK[present]:
                k = c[g]
                k.last_nis = nis[g]
                k.last_t_s = times[g]
                if status[g] == 1:
                    k.used += 1
                    k.last_accepted_t_s = times[g]
                    k.first_rejected_t_s = math.inf
                    flags |= _UPDATED_FLAG[g]
                else:
                    k.rejected_gate += 1
                    k.first_rejected_t_s = min(k.first_rejected_t_s, times[g])
                    flags |= _F_REJECTED
                    if code == _OK and times[g] - k.last_accepted_t_s > self._realign_after_s:
                        self._realign(g)
                        flags |= _F_REALIGNED | _UPDATED_FLAG[g]
                        changed = True
                    elif code == _OK and times[g] - k.first_rejected_t_s > self._gate_inflation_after_s:
                        self._inflate(g)
                        k.gate_inflations += 1
        # ---- alignments after the kernel, so that they are exact at t_s
        if align_gnss:
            self._align((X, Y), gnss_xy, (gnss_var, gnss_var))
            aligned[0] = True
            self._mark_used(_GNSS, gnss_t)
            flags |= _F_GNSS_UPDATED
            changed = True
        if align_baro:
            self._align((Z,), (z_m,), (self._baro_var,))
            aligned[1] = True
            self._mark_used(_BARO, baro_t)
            flags |= _F_BARO_UPDATED
            changed = True
        if align_att:
            self._align((PSI, THETA, PHI), att, self._att_var)
            aligned[2] = True
            self._mark_used(_ATT, att_t)
            flags |= _F_ATTITUDE_UPDATED
            changed = True
        # ---- health (the kernel has kept x as the last healthy estimate if it is)
        if code != _OK:
            fresh = []
            if gnss_xy is not None:
                fresh.append((_GNSS, gnss_t, ((X, gnss_xy[0]), (Y, gnss_xy[1]))))
            if z_m is not None:
                fresh.append((_BARO, baro_t, ((Z, z_m),)))
            if att is not None:
                fresh.append((_ATT, att_t, ((PSI, att[0]), (THETA, att[1]), (PHI, att[2]))))
            self._reset(_REASON_OF_CODE[code], t_s, fresh)
            flags |= _F_RESET
            changed = True
        elif at_rest:
            self._zero_velocity_update()
            self._x_good[:] = self._x
            changed = True
        elif changed:
            self._x_good[:] = self._x
        if changed:
            _fill_output(self._x, self._p, self._out)
        if aligned[0]:
            flags |= _F_HORIZONTAL_ALIGNED
        if aligned[1]:
            flags |= _F_VERTICAL_ALIGNED
        if aligned[2]:
            flags |= _F_ATTITUDE_ALIGNED
        flag = self._flag_cache.get(flags)
        if flag is None:
            flag = self._flag_cache[flags] = EstimateFlag(flags)
        # Read-only copies: arrays over one bytes object are cheaper than two copies made read-only.
        data = self._out.tobytes()
        state = np.frombuffer(data, count=N_STATES)
        var = np.frombuffer(data, offset=N_STATES * 8)
        bias = tuple(self._x[_BIAS:_BIAS + 3].tolist()) if inertial else None
        gyro_bias = tuple(self._x[_GBIAS:].tolist()) if ins else None
        self.estimate = Estimate(t_s, state, var, flag, bias, gyro_bias)
        return self.estimate

    # -- internals -------------------------------------------------------------------------

    def _mark_used(self, group: int, t_s: float) -> None:
        k = self._counters[group]
        k.used += 1
        k.last_t_s = t_s
        k.last_accepted_t_s = t_s

    def _zero_velocity_update(self) -> None:
        """Measure the velocity as zero ("Zero-velocity update"), Joseph form."""
        x, p = self._x, self._p
        rows = [DX, DY, DZ]
        s_mat = p[np.ix_(rows, rows)] + self._rest_var * np.eye(3)
        gain = np.linalg.solve(s_mat, p[rows, :]).T
        x -= gain @ x[rows]
        i_kh = np.eye(x.shape[0])
        i_kh[:, rows] -= gain
        p[:] = i_kh @ p @ i_kh.T + self._rest_var * gain @ gain.T

    def _align(self, rows, values, variances) -> None:
        """Set states to measured values; their covariance rows become the measurement's R."""
        x, p = self._x, self._p
        for row, value, var in zip(rows, values, variances):
            if row == PSI:
                # Keep psi continuous: move by the wrapped difference.
                value = x[PSI] + ((value - x[PSI] + math.pi) % (2.0 * math.pi) - math.pi) \
                    if self._aligned[2] else value
            x[row] = value
            p[row, :] = 0.0
            p[:, row] = 0.0
            p[row, row] = var
            self._last_meas[row] = value

    def _rows_of(self, group: int) -> list[int]:
        """This period's measurement rows of ``group`` (the kernel marks unused rows -1)."""
        grp = self._grp
        return [r for r in range(grp.shape[0]) if grp[r] == group]

    def _inflate(self, group: int) -> None:
        """Double the covariance of the states a persistently rejected sensor measures."""
        states = sorted({int(self._idx[r]) for r in self._rows_of(group)})
        p = self._p
        p[states, :] *= _SQRT2
        p[:, states] *= _SQRT2

    def _realign(self, group: int) -> None:
        """Believe a persistently rejected sensor: set its states to this period's measurement."""
        idx, zm, rv = self._idx, self._zm, self._rv
        rows = self._rows_of(group)
        self._align([int(idx[r]) for r in rows], [float(zm[r]) for r in rows], [float(rv[r]) for r in rows])
        k = self._counters[group]
        k.realignments += 1
        k.used += 1
        k.last_accepted_t_s = k.last_t_s
        k.first_rejected_t_s = math.inf

    def _reset(self, reason: ResetReason, t_s: float | None, fresh) -> None:
        """Restart from the last good measurements and the initial covariance (module docstring).

        ``fresh``: (group, t_s, ((row, value), ...)) of this period's valid samples
        whose update the failure pre-empted; they win over older measurements and
        count as used.
        """
        x = self._x
        good = self._x_good
        x[:] = good if np.all(np.isfinite(good)) else 0.0
        last = self._last_meas
        for group, sample_t_s, pairs in fresh:
            for row, value in pairs:
                last[row] = value
            if self._counters[group].last_t_s < sample_t_s:
                self._mark_used(group, sample_t_s)
        for row in (X, Y, Z, THETA, PHI):
            if math.isfinite(last[row]):
                x[row] = last[row]
        if math.isfinite(last[PSI]):
            # Keep psi continuous with the last healthy estimate.
            x[PSI] = x[PSI] + ((last[PSI] - x[PSI] + math.pi) % (2.0 * math.pi) - math.pi)
        self._p[:] = self._p0
        self._x_good[:] = x
        self._resets += 1
        self._last_reset_reason = reason
        self._last_reset_t_s = t_s
