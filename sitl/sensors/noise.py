"""Sensor noise profiles for the SITL sensor models, selected by name.

A profile is a frozen dataclass of figures, grouped by sensor, each with its unit
in its name and a comment saying where it comes from.  :mod:`sitl.sensors.suite` turns
them into noise; the processes are:

white noise
    Independent Gaussian per sample.  IMU figures are noise *densities*; the
    per-sample standard deviation at sample rate f is ``density * sqrt(f)``, the
    discrete equivalent of continuous white noise (the convention of Kalibr,
    rotorpy and PX4's SITL).
turn-on bias
    Drawn once per run (per seed) from N(0, sigma^2) per axis, then constant.
Gauss-Markov
    First-order, stationary: e_k = a e_{k-1} + sigma sqrt(1 - a^2) w_k with
    a = exp(-dt / tau), dt the actual time between samples; the initial value is
    drawn from N(0, sigma^2), so the statistics are the same at every sample.
    The change over an interval T has standard deviation
    sigma sqrt(2 (1 - exp(-T / tau))).
barometer jumps
    A piecewise-constant offset, re-drawn from N(0, jump_sigma^2) at the events
    of a Poisson process of mean interval ``jump_mean_interval_s``; the total
    barometric altitude error is clipped to +-``error_limit_m``.
attitude drift
    A deterministic offset approaching ``drift_final_rad`` as
    1 - exp(-t / drift_time_constant_s) from the start of the run.

Profiles
--------
``ideal``
    No noise, no bias: samples equal the truth.
``thesis-phone``
    The LG Nexus 5X of the thesis, calibrated to its 100-minute static test
    (thesis 4.4.2, Fig. 4.18): GNSS x/y change of about 6 m within 60 s,
    reported accuracy always > 9 m, barometer with jumps but errors < 2.5 m,
    attitude drift psi 0.04, theta -0.02, phi -0.01 rad.
``gnss-module``
    A typical hobby flight-controller sensor set: a u-blox M8-class GNSS
    receiver, a BMP280-class barometer and an MPU-9250-class IMU with its
    AK8963 magnetometer.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields

from fcd.errors import ParameterError

__all__ = [
    "ImuNoise",
    "MagNoise",
    "BaroNoise",
    "GnssNoise",
    "AttitudeNoise",
    "NoiseProfile",
    "IDEAL",
    "THESIS_PHONE",
    "GNSS_MODULE",
    "PROFILES",
    "PROFILE_NAMES",
    "get_profile",
]

_G0_MPS2 = 9.80665  # standard gravity, to turn datasheet micro-g into m/s^2
_DEG = math.pi / 180.0


def _check_fields(obj: object, prefix: str, positive: tuple[str, ...] = ()) -> None:
    """Every float field finite (or +inf for limits) and >= 0; those in ``positive`` > 0."""
    for f in fields(obj):
        value = getattr(obj, f.name)
        name = f"{prefix}.{f.name}"
        values = value if isinstance(value, tuple) else (value,)
        for v in values:
            if isinstance(v, bool) or not isinstance(v, (int, float)) or math.isnan(v):
                raise ParameterError(name, value, "a number")
            if f.name in positive:
                if not (math.isfinite(v) and v > 0.0):
                    raise ParameterError(name, value, "finite and > 0")
            elif f.name.endswith("drift_final_rad"):
                if not math.isfinite(v):
                    raise ParameterError(name, value, "finite")
            elif not (v >= 0.0 and (math.isfinite(v) or f.name == "error_limit_m")):
                raise ParameterError(name, value, ">= 0 and finite")


@dataclass(frozen=True, slots=True)
class ImuNoise:
    """Accelerometer and gyroscope noise, per body axis (FLU).

    Parameters
    ----------
    accel_noise_density_mps2_per_rthz : float
        White noise density [m/s^2/sqrt(Hz)]; per-sample sigma = density sqrt(rate).
    accel_bias_sigma_mps2 : float
        Turn-on bias, 1-sigma per axis [m/s^2], constant during a run.
    gyro_noise_density_rads_per_rthz : float
        White noise density [rad/s/sqrt(Hz)].
    gyro_bias_sigma_rads : float
        Turn-on bias, 1-sigma per axis [rad/s].
    """

    accel_noise_density_mps2_per_rthz: float
    accel_bias_sigma_mps2: float
    gyro_noise_density_rads_per_rthz: float
    gyro_bias_sigma_rads: float

    def __post_init__(self) -> None:
        _check_fields(self, "imu")


@dataclass(frozen=True, slots=True)
class MagNoise:
    """Magnetometer noise, per body axis.

    Parameters
    ----------
    white_sigma_ut : float
        White noise per sample, 1-sigma [uT].
    bias_sigma_ut : float
        Residual hard-iron offset after calibration, 1-sigma per axis [uT], constant.
    """

    white_sigma_ut: float
    bias_sigma_ut: float

    def __post_init__(self) -> None:
        _check_fields(self, "mag")


@dataclass(frozen=True, slots=True)
class BaroNoise:
    """Barometer noise, expressed as an altitude error (converted to pressure by eq. 4.46).

    Parameters
    ----------
    white_sigma_m : float
        White noise per sample, 1-sigma [m].
    drift_sigma_m : float
        Gauss-Markov drift (temperature, weather), steady-state 1-sigma [m].
    drift_time_constant_s : float
        Its correlation time [s], > 0.
    jump_sigma_m : float
        1-sigma of the piecewise-constant offset re-drawn at each jump [m] (0: no jumps).
    jump_mean_interval_s : float
        Mean time between jumps [s], > 0.
    error_limit_m : float
        The total altitude error is clipped to +- this [m]; ``math.inf`` for no clip.
    """

    white_sigma_m: float
    drift_sigma_m: float
    drift_time_constant_s: float
    jump_sigma_m: float
    jump_mean_interval_s: float
    error_limit_m: float

    def __post_init__(self) -> None:
        _check_fields(self, "baro", positive=("drift_time_constant_s", "jump_mean_interval_s"))


@dataclass(frozen=True, slots=True)
class GnssNoise:
    """GNSS position error and the accuracy the receiver reports.

    Parameters
    ----------
    horizontal_sigma_m : float
        Gauss-Markov position error, steady-state 1-sigma per horizontal axis (E, N) [m].
    vertical_sigma_m : float
        The same for the vertical axis [m].
    error_time_constant_s : float
        Correlation time of the position error [s], > 0.
    h_acc_mean_m : float
        Mean reported horizontal accuracy [m].
    h_acc_sigma_m : float
        Gauss-Markov variation of the reported accuracy, 1-sigma [m].
    h_acc_time_constant_s : float
        Its correlation time [s], > 0.
    h_acc_min_m, h_acc_max_m : float
        The reported horizontal accuracy is clipped to this range [m].
    v_acc_per_h_acc : float
        Reported vertical accuracy = this ratio times the reported horizontal one.
    satellites : int
        Satellites used in the fix (constant).
    speed_sigma_mps : float
        White error of the reported ground velocity, 1-sigma per horizontal axis [m/s].
    """

    horizontal_sigma_m: float
    vertical_sigma_m: float
    error_time_constant_s: float
    h_acc_mean_m: float
    h_acc_sigma_m: float
    h_acc_time_constant_s: float
    h_acc_min_m: float
    h_acc_max_m: float
    v_acc_per_h_acc: float
    satellites: int
    speed_sigma_mps: float = 0.0

    def __post_init__(self) -> None:
        _check_fields(self, "gnss", positive=("error_time_constant_s", "h_acc_time_constant_s"))
        if not self.h_acc_min_m <= self.h_acc_mean_m <= self.h_acc_max_m:
            raise ParameterError("gnss.h_acc_mean_m", self.h_acc_mean_m, "h_acc_min_m <= mean <= h_acc_max_m")
        if not isinstance(self.satellites, int):
            raise ParameterError("gnss.satellites", self.satellites, "an integer >= 0")


@dataclass(frozen=True, slots=True)
class AttitudeNoise:
    """Errors of the fused attitude (the Android rotation vector), thesis angles (psi, theta, phi).

    Parameters
    ----------
    drift_final_rad : tuple of 3 float
        Offsets (psi, theta, phi) the attitude drifts to [rad].
    drift_time_constant_s : float
        Time constant of the approach [s], > 0.
    white_sigma_rad : tuple of 3 float
        White noise per sample, 1-sigma, on (psi, theta, phi) [rad].
    """

    drift_final_rad: tuple[float, float, float]
    drift_time_constant_s: float
    white_sigma_rad: tuple[float, float, float]

    def __post_init__(self) -> None:
        for name in ("drift_final_rad", "white_sigma_rad"):
            value = getattr(self, name)
            if not (isinstance(value, tuple) and len(value) == 3):
                raise ParameterError(f"attitude.{name}", value, "a tuple (psi, theta, phi) of 3 numbers")
        _check_fields(self, "attitude", positive=("drift_time_constant_s",))


@dataclass(frozen=True, slots=True)
class NoiseProfile:
    """A named, complete set of sensor noise figures.

    Parameters
    ----------
    name : str
        The name :func:`get_profile` knows it by.
    description : str
        One line: which hardware it stands for.
    imu, mag, baro, gnss, attitude
        The figures of each sensor.
    """

    name: str
    description: str
    imu: ImuNoise
    mag: MagNoise
    baro: BaroNoise
    gnss: GnssNoise
    attitude: AttitudeNoise


IDEAL = NoiseProfile(
    name="ideal",
    description="no noise, no bias: every sample equals the truth",
    imu=ImuNoise(0.0, 0.0, 0.0, 0.0),
    mag=MagNoise(0.0, 0.0),
    baro=BaroNoise(white_sigma_m=0.0, drift_sigma_m=0.0, drift_time_constant_s=1.0,
                   jump_sigma_m=0.0, jump_mean_interval_s=1.0, error_limit_m=math.inf),
    gnss=GnssNoise(
        horizontal_sigma_m=0.0, vertical_sigma_m=0.0, error_time_constant_s=1.0,
        # The fix is exact, but a reported accuracy of 0 would give consumers that
        # weight by 1 / h_acc^2 an infinite weight; 1 cm keeps them finite.
        h_acc_mean_m=0.01, h_acc_sigma_m=0.0, h_acc_time_constant_s=1.0,
        h_acc_min_m=0.01, h_acc_max_m=0.01, v_acc_per_h_acc=1.0, satellites=12,
    ),
    attitude=AttitudeNoise(drift_final_rad=(0.0, 0.0, 0.0), drift_time_constant_s=1.0,
                           white_sigma_rad=(0.0, 0.0, 0.0)),
)

THESIS_PHONE = NoiseProfile(
    name="thesis-phone",
    description="LG Nexus 5X as measured in the thesis's static test (4.4.2, Fig. 4.18)",
    imu=ImuNoise(
        # The thesis does not name the phone's IMU; a smartphone-class Bosch BMI160
        # stands in: datasheet BST-BMI160-DS000-07, accel 180 ug/sqrt(Hz), gyro
        # 0.007 deg/s/sqrt(Hz) (typical, normal mode).
        accel_noise_density_mps2_per_rthz=180e-6 * _G0_MPS2,
        # Assumption: residual after factory trim, ~5 mg (the BMI160's untrimmed
        # zero-g offset is +-40 mg typ.).
        accel_bias_sigma_mps2=0.05,
        gyro_noise_density_rads_per_rthz=0.007 * _DEG,
        # Assumption: Android's run-time gyro calibration at rest removes most of the
        # +-3 deg/s zero-rate offset; ~0.1 deg/s remains.
        gyro_bias_sigma_rads=0.002,
    ),
    mag=MagNoise(
        # Assumption: smartphone AKM-class magnetometer, 0.15..0.6 uT/LSB; ~0.4 uT rms.
        white_sigma_ut=0.4,
        # Assumption: hard-iron residual after Android's figure-eight calibration.
        bias_sigma_ut=1.0,
    ),
    baro=BaroNoise(
        # Fig. 4.18a: "sudden changes in short periods of time, but without reaching
        # errors greater than 2.5 m".  Jump size and rate are read as plausible from
        # that description (about one jump per 20 s, 1 m 1-sigma); the clip enforces
        # the measured bound.  White part: BMP280-class, ~1.3 Pa rms ~ 0.11 m, rounded up.
        white_sigma_m=0.15,
        drift_sigma_m=0.0,
        drift_time_constant_s=600.0,
        jump_sigma_m=1.0,
        jump_mean_interval_s=20.0,
        error_limit_m=2.5,
    ),
    gnss=GnssNoise(
        # Fig. 4.18a: "a change of about 6 m in both the X_W and Y_W directions, after
        # just 60 s".  With sigma 4 m and tau 30 s the 60 s change has 1-sigma
        # 4 sqrt(2 (1 - e^-2)) = 5.3 m per axis; its horizontal magnitude has a median
        # of 6.2 m.
        horizontal_sigma_m=4.0,
        # Assumption: vertical GNSS error ~1.5x horizontal, as usual for the geometry
        # (the thesis uses the barometer for z, so this matters little).
        vertical_sigma_m=6.0,
        error_time_constant_s=30.0,
        # Fig. 4.18c: the reported accuracy "is always more than 9 m"; 9.5..15 m
        # around 11.5 m, wandering slowly.
        h_acc_mean_m=11.5,
        h_acc_sigma_m=1.5,
        h_acc_time_constant_s=30.0,
        h_acc_min_m=9.5,
        h_acc_max_m=15.0,
        v_acc_per_h_acc=1.5,
        # 4.4.2: "visibility of more than six satellites of the GPS and GLONASS
        # constellations"; 9 used is an assumption.
        satellites=9,
        # Assumption: Android's speed accuracy (getSpeedAccuracyMetersPerSecond) of a
        # phone's receiver, about 0.5 m/s.
        speed_sigma_mps=0.5,
    ),
    attitude=AttitudeNoise(
        # Fig. 4.18b: drift of about psi 0.04, theta -0.02 rad and an initial phi
        # drift of -0.01 rad.  Assumption: reached over the first minutes (tau 60 s,
        # 95 % after 3 min).
        drift_final_rad=(0.04, -0.02, -0.01),
        drift_time_constant_s=60.0,
        # Fig. 4.18b shows "stable signals"; assumption: ~0.1-0.2 deg of white noise,
        # heading (magnetometer-referenced) noisier than tilt.
        white_sigma_rad=(0.003, 0.0015, 0.0015),
    ),
)

GNSS_MODULE = NoiseProfile(
    name="gnss-module",
    description="hobby flight-controller sensors: u-blox M8-class GNSS, BMP280 baro, MPU-9250 IMU",
    imu=ImuNoise(
        # InvenSense PS-MPU-9250A-01 rev 1.0: accel noise power spectral density
        # 300 ug/sqrt(Hz), gyro rate noise spectral density 0.01 deg/s/sqrt(Hz).
        accel_noise_density_mps2_per_rthz=300e-6 * _G0_MPS2,
        # Assumption: residual after the usual six-position accelerometer calibration
        # (the datasheet's untrimmed zero-g offset is +-60..80 mg).
        accel_bias_sigma_mps2=0.08,
        gyro_noise_density_rads_per_rthz=0.01 * _DEG,
        # Assumption: residual after the flight stack's gyro calibration at boot
        # (datasheet zero-rate offset +-5 deg/s before it); ~0.17 deg/s.
        gyro_bias_sigma_rads=0.003,
    ),
    mag=MagNoise(
        # AK8963 (inside the MPU-9250): 0.15 uT/LSB in 16-bit mode; assumption ~2 LSB rms.
        white_sigma_ut=0.3,
        # Assumption: hard-iron residual after a compass calibration.
        bias_sigma_ut=1.0,
    ),
    baro=BaroNoise(
        # Bosch BST-BMP280-DS001-11: rms noise 1.3 Pa (standard resolution) ~ 0.11 m;
        # prop wash and filtering in flight make 0.1..0.2 m typical.
        white_sigma_m=0.15,
        # Same datasheet: relative accuracy +-0.12 hPa ~ +-1 m, offset temperature
        # coefficient 1.5 Pa/K ~ 12.6 cm/K; assumption: 0.5 m slow drift, tau 5 min.
        drift_sigma_m=0.5,
        drift_time_constant_s=300.0,
        jump_sigma_m=0.0,
        jump_mean_interval_s=1.0,
        error_limit_m=math.inf,
    ),
    gnss=GnssNoise(
        # u-blox NEO-M8 datasheet: 2.5 m CEP horizontal (GPS+GLONASS, 24 h static).
        # Short-term, clear sky, with SBAS, hobby receivers wander ~1-1.5 m per axis
        # with ~1 min correlation; 1.2 m per axis is ~1.4 m CEP.
        horizontal_sigma_m=1.2,
        # Assumption: vertical ~1.7x horizontal (typical VDOP / HDOP).
        vertical_sigma_m=2.0,
        error_time_constant_s=80.0,
        # Typical UBX-NAV-PVT hAcc of such a receiver under open sky: 1.5..2.5 m.
        h_acc_mean_m=2.0,
        h_acc_sigma_m=0.2,
        h_acc_time_constant_s=30.0,
        h_acc_min_m=1.5,
        h_acc_max_m=2.5,
        v_acc_per_h_acc=1.5,
        # Assumption: GPS+GLONASS under open sky.
        satellites=14,
        # u-blox NEO-M8 datasheet: velocity accuracy 0.05 m/s; NAV-PVT's sAcc of a
        # moving hobby vehicle is nearer 0.1 m/s.
        speed_sigma_mps=0.1,
    ),
    attitude=AttitudeNoise(
        # Assumption: an AHRS fused from the MPU-9250 (DMP or a Madgwick/Mahony
        # filter) after warm-up: no drift, ~0.1 deg tilt and ~0.3 deg heading noise.
        drift_final_rad=(0.0, 0.0, 0.0),
        drift_time_constant_s=60.0,
        white_sigma_rad=(0.005, 0.002, 0.002),
    ),
)

#: Profiles by name.
PROFILES = {p.name: p for p in (IDEAL, THESIS_PHONE, GNSS_MODULE)}

#: The names :func:`get_profile` accepts.
PROFILE_NAMES = tuple(PROFILES)


def get_profile(name: str) -> NoiseProfile:
    """The noise profile called ``name``.

    Parameters
    ----------
    name : {'ideal', 'thesis-phone', 'gnss-module'}

    Raises
    ------
    ParameterError
        For an unknown name; the message lists the valid ones.

    Examples
    --------
    >>> get_profile("thesis-phone").gnss.h_acc_min_m
    9.5
    """
    try:
        return PROFILES[name]
    except (KeyError, TypeError):
        raise ParameterError("noise_profile", name, " or ".join(repr(n) for n in PROFILE_NAMES)) from None
