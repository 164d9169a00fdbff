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
Cost and modules
    The numerics (prediction, gating, update, health check) are one compiled
    kernel on preallocated arrays (:mod:`fcd.estimation.kalman_kernels`, with
    the figures measured); the Python side here reads the samples
    (:mod:`fcd.estimation.kalman_samples`), counts, and builds the
    :class:`Estimate`.  The settings are :mod:`fcd.estimation.kalman_config`,
    the outputs :mod:`fcd.estimation.kalman_output`, the model
    :mod:`fcd.estimation.kalman_model`; this module re-exports their public names.
"""

from __future__ import annotations

import math
from typing import Iterable

import numpy as np

from fcd.errors import ParameterError
from fcd.estimation.kalman_config import KalmanConfig, Prediction, gate_thresholds
from fcd.estimation.kalman_kernels import (
    COV_NOT_FINITE,
    COV_NOT_PD,
    IN_ACCEL,
    IN_GYRO,
    IN_HAVE_ACCEL,
    IN_HAVE_GYRO,
    OK,
    STATE_NOT_FINITE,
    fill_output,
    kernel_inputs,
    step_kernel,
)
from fcd.estimation.kalman_model import BIAS, GBIAS, N_STATES, filter_model, initial_covariance, state_count
from fcd.estimation.kalman_output import (
    Estimate,
    EstimateFlag,
    KalmanStatus,
    ResetReason,
    SensorBookkeeping,
    SensorCounters,
)
from fcd.estimation.kalman_samples import ACCEL, ATTITUDE, BARO, GATED, GNSS, GYRO, SampleReader, StepMeasurements
from fcd.estimation.measurements import DX, DY, DZ, PHI, PSI, THETA, X, Y, Z, baro_altitude_amsl_m
from fcd.geodesy.projection import Projection, make_projection
from fcd.messages import BaroSample, SensorSample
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

_SQRT2 = math.sqrt(2.0)  # a persistently rejected sensor's covariance rows and columns grow by this

# Plain ints for the step's bookkeeping: an IntFlag operation costs about a microsecond.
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
#: The gated groups (0..GATED-1) of each bit mask, in group order.
_GROUPS_OF_MASK = tuple(tuple(g for g in range(GATED) if mask >> g & 1) for mask in range(1 << GATED))

_REASON_OF_CODE = {
    STATE_NOT_FINITE: ResetReason.STATE_NOT_FINITE,
    COV_NOT_FINITE: ResetReason.COVARIANCE_NOT_FINITE,
    COV_NOT_PD: ResetReason.COVARIANCE_NOT_POSITIVE_DEFINITE,
}


def _load_vector(inp: np.ndarray, have: int, first: int, value: tuple[float, float, float] | None) -> None:
    """``inp[have] = 1`` and the 3 values from ``first`` on, or ``inp[have] = 0`` without a value."""
    if value is None:
        inp[have] = 0.0
    else:
        inp[have] = 1.0
        inp[first], inp[first + 1], inp[first + 2] = value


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
    >>> from fcd.messages import AttitudeSample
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
        # Settings the step reads every period, as plain attributes.
        self._period_s = cfg.period_s
        self._max_catch_up = cfg.max_catch_up_periods
        self._realign_after_s = cfg.realign_after_s
        self._gate_inflation_after_s = cfg.gate_inflation_after_s
        self._calibration_samples = cfg.baro_calibration_samples
        self._n = n = state_count(cfg)
        model = filter_model(vehicle, cfg)
        self._a, self._b, self._q = model.a, model.b, model.q
        self._a_nnz, self._a_cols = model.a_nnz, model.a_cols
        self._p0, self._cap = initial_covariance(cfg)
        self._gate = gate_thresholds(cfg.gate_probability)
        self._att_var = tuple(s * s for s in cfg.attitude_sigma_rad)
        self._baro_var = cfg.baro_sigma_m ** 2
        self._rest_var = cfg.rest_velocity_sigma_mps ** 2

        # Preallocated kernel arrays: a step allocates only its Estimate.
        self._x = np.zeros(n)
        self._p = self._p0.copy()
        self._inp = kernel_inputs(cfg.prediction, vehicle.gravity_mps2, vehicle.mass_kg, model.rate_per_torque,
                                  cfg.gyro_sigma_rads ** 2)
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

        self._counters = tuple(SensorBookkeeping() for _ in range(5))
        self._reader = SampleReader(self._counters, cfg, projection)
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
                     for g, dof in ((GNSS, 2), (BARO, 1), (ATTITUDE, 3)))

    def status(self) -> KalmanStatus:
        """A snapshot of the counters and health."""
        c = self._counters
        calib_left = 0 if self._ground_alt_m is not None else self.config.baro_calibration_samples - self._calib_n
        return KalmanStatus(
            gnss=c[GNSS].snapshot(), baro=c[BARO].snapshot(), attitude=c[ATTITUDE].snapshot(),
            gyro=c[GYRO].snapshot(), accel=c[ACCEL].snapshot(),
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
        du = self._checked_input(t_s, du)
        self._steps += 1
        n_predict = self._periods_to_predict(t_s)
        measured = self._reader.read(samples)
        self._barometer(measured)
        n_rows = self._measurement_rows(measured)
        if self._inertial:
            self._load_inertial_inputs(measured)
        result = self._compiled_period(du, n_predict, n_rows)
        code = result & 3
        if result & 4:
            self._rejected_inputs += 1
        present = result >> 3  # the gated sensors that had a sample
        changed = self._gate_bookkeeping(present, code, measured) if present else False  # x changed since
        if measured.align:
            changed = self._align_first_samples(measured) or changed
        if code != OK or at_rest or changed:
            self._check_health(code, t_s, measured, at_rest, changed)
        return self._publish(t_s, measured.flags)

    # -- the step's stages, in order -------------------------------------------------------

    @staticmethod
    def _checked_input(t_s: float, du) -> np.ndarray:
        """``du`` as the kernel takes it; its shape (and ``t_s``) checked before anything changes.

        Its values are checked in the kernel (a non-finite ``du`` counts as zeros).
        """
        if not math.isfinite(t_s):
            raise ValueError(f"t_s must be finite, not {t_s!r}")
        if type(du) is not np.ndarray or du.dtype != np.float64 or not du.flags.writeable:
            du = np.array(du, dtype=np.float64)  # a read-only array would compile the kernel a second time
        if du.shape != (4,):
            raise ValueError(f"du must be 4 numbers, not an array of shape {du.shape}")
        return du

    def _periods_to_predict(self, t_s: float) -> int:
        """How many periods to predict up to ``t_s``, advancing the model's clock ("Timing").

        The model's clock advances in whole periods, so jitter in the calls neither
        loses nor adds periods; a gap beyond max_catch_up_periods resynchronizes it.
        """
        if self._t_model_s is None:
            self._t_model_s = t_s
            return 1
        period = self._period_s
        n = int(round((t_s - self._t_model_s) / period))
        if n <= 0:
            return 0
        self._missed += n - 1
        if n > self._max_catch_up:
            self._t_model_s = t_s
            return self._max_catch_up
        self._t_model_s += n * period
        return n

    def _barometer(self, measured: StepMeasurements) -> None:
        """Calibrate the ground reference, then measure z as the height above it ("Barometer")."""
        baro_alt = measured.baro_alt_amsl_m
        if baro_alt is not None and self._ground_alt_m is None:
            self._calib_sum += baro_alt
            self._calib_n += 1
            self._counters[BARO].last_t_s = measured.baro_t_s
            if self._calib_n >= self._calibration_samples:
                self._ground_alt_m = self._calib_sum / self._calib_n
            baro_alt = None
        if self._ground_alt_m is None:
            measured.flags |= _F_BARO_CALIBRATING
        measured.z_m = None if baro_alt is None else baro_alt - self._ground_alt_m

    def _measurement_rows(self, measured: StepMeasurements) -> int:
        """The rows of H and R for the kernel, or the alignment a sensor's first valid sample makes; the row count."""
        idx, zm, rv, grp = self._idx, self._zm, self._rv, self._grp
        aligned = self._aligned
        n_rows = align = 0
        gnss_xy = measured.gnss_xy
        if gnss_xy is not None:
            if not aligned[0]:
                align = 1 << GNSS
            else:
                var = measured.gnss_var
                idx[0], zm[0], rv[0], grp[0] = X, gnss_xy[0], var, GNSS
                idx[1], zm[1], rv[1], grp[1] = Y, gnss_xy[1], var, GNSS
                n_rows = 2
        z_m = measured.z_m
        if z_m is not None:
            if not aligned[1]:
                align |= 1 << BARO
            else:
                idx[n_rows], zm[n_rows], rv[n_rows], grp[n_rows] = Z, z_m, self._baro_var, BARO
                n_rows += 1
        att = measured.attitude
        if att is not None:
            if not aligned[2]:
                align |= 1 << ATTITUDE
            else:
                j = n_rows
                idx[j], idx[j + 1], idx[j + 2] = PSI, THETA, PHI
                zm[j], zm[j + 1], zm[j + 2] = att
                rv[j], rv[j + 1], rv[j + 2] = self._att_var
                grp[j] = grp[j + 1] = grp[j + 2] = ATTITUDE
                n_rows += 3
        measured.align = align
        return n_rows

    def _load_inertial_inputs(self, measured: StepMeasurements) -> None:
        """'imu' and 'ins': the accelerometer's mean and the gyro into the kernel's inputs."""
        _load_vector(self._inp, IN_HAVE_ACCEL, IN_ACCEL, measured.accel)
        _load_vector(self._inp, IN_HAVE_GYRO, IN_GYRO, measured.gyro)

    def _compiled_period(self, du: np.ndarray, n_predict: int, n_rows: int) -> int:
        """The kernel's period (:func:`fcd.estimation.kalman_kernels.step_kernel`): its coded result."""
        return step_kernel(self._a, self._a_nnz, self._a_cols, self._b, self._q, self._cap, self._x, self._p,
                           du, self._inp, n_predict, n_rows, self._idx, self._zm, self._rv, self._grp, self._gate,
                           self._grp_status, self._grp_nis, self._w, self._vec, self._x_good, self._last_meas,
                           self._out)

    def _gate_bookkeeping(self, present: int, code: int, measured: StepMeasurements) -> bool:
        """Count the gate's verdicts; realign or widen a persistently rejected sensor.

        ``present``: the bit mask of the gated sensors that had a sample (not 0).
        Returns whether a realignment changed x.
        """
        c = self._counters
        status = self._grp_status.tolist()  # Python numbers: cheaper to test than numpy scalars
        nis = self._grp_nis.tolist()
        times = (measured.gnss_t_s, measured.baro_t_s, measured.attitude_t_s, measured.gyro_t_s)
        flags = measured.flags
        changed = False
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
                if code == OK and times[g] - k.last_accepted_t_s > self._realign_after_s:
                    self._realign(g)
                    flags |= _F_REALIGNED | _UPDATED_FLAG[g]
                    changed = True
                elif code == OK and times[g] - k.first_rejected_t_s > self._gate_inflation_after_s:
                    self._inflate(g)
                    k.gate_inflations += 1
        measured.flags = flags
        return changed

    def _align_first_samples(self, measured: StepMeasurements) -> bool:
        """Set the states of the sensors whose first valid sample this is ("Alignment"), after the
        kernel so that they are exact at t_s (``measured.align`` is not 0); True."""
        align = measured.align
        aligned = self._aligned
        if align & 1 << GNSS:
            var = measured.gnss_var
            self._align((X, Y), measured.gnss_xy, (var, var))
            aligned[0] = True
            self._mark_used(GNSS, measured.gnss_t_s)
            measured.flags |= _F_GNSS_UPDATED
        if align & 1 << BARO:
            self._align((Z,), (measured.z_m,), (self._baro_var,))
            aligned[1] = True
            self._mark_used(BARO, measured.baro_t_s)
            measured.flags |= _F_BARO_UPDATED
        if align & 1 << ATTITUDE:
            self._align((PSI, THETA, PHI), measured.attitude, self._att_var)
            aligned[2] = True
            self._mark_used(ATTITUDE, measured.attitude_t_s)
            measured.flags |= _F_ATTITUDE_UPDATED
        return True

    def _check_health(self, code: int, t_s: float, measured: StepMeasurements, at_rest: bool,
                      changed: bool) -> None:
        """Reset on the kernel's failure code, else the zero-velocity update at rest; keep x_good and the output.

        The kernel has kept x as the last healthy estimate if it is; ``changed``: x
        changed after the kernel (alignment, realignment).
        """
        if code != OK:
            fresh = []
            gnss_xy, z_m, att = measured.gnss_xy, measured.z_m, measured.attitude
            if gnss_xy is not None:
                fresh.append((GNSS, measured.gnss_t_s, ((X, gnss_xy[0]), (Y, gnss_xy[1]))))
            if z_m is not None:
                fresh.append((BARO, measured.baro_t_s, ((Z, z_m),)))
            if att is not None:
                fresh.append((ATTITUDE, measured.attitude_t_s, ((PSI, att[0]), (THETA, att[1]), (PHI, att[2]))))
            self._reset(_REASON_OF_CODE[code], t_s, fresh)
            measured.flags |= _F_RESET
            changed = True
        elif at_rest:
            self._zero_velocity_update()
            self._x_good[:] = self._x
            changed = True
        elif changed:
            self._x_good[:] = self._x
        if changed:
            fill_output(self._x, self._p, self._out)

    def _publish(self, t_s: float, flags: int) -> Estimate:
        """The step's :class:`Estimate`, with the alignment flags, kept as :attr:`estimate`."""
        aligned = self._aligned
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
        bias = tuple(self._x[BIAS:BIAS + 3].tolist()) if self._inertial else None
        gyro_bias = tuple(self._x[GBIAS:].tolist()) if self.ins else None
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
