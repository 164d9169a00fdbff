"""Typed messages between the parts: sensor samples and the plant's ground truth.

Every message is a frozen, slotted dataclass with a monotonic timestamp
``t_s`` [s] and units and frames in its field names (frames: :mod:`fcd.frames`).
The SITL sensor models produce exactly these samples; real drivers will too.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Union

__all__ = [
    "BatterySample",
    "AccelSample",
    "GyroSample",
    "MagSample",
    "BaroSample",
    "GnssSample",
    "AttitudeSample",
    "PositionSample",
    "SensorSample",
    "PlantTruth",
]


@dataclass(frozen=True, slots=True)
class AccelSample:
    """Accelerometer: specific force (non-gravitational acceleration) in the body frame."""

    t_s: float
    accel_flu_mps2: tuple[float, float, float]


@dataclass(frozen=True, slots=True)
class GyroSample:
    """Gyroscope: right-handed body angular rate (p, q, r) about FLU axes."""

    t_s: float
    rate_flu_rads: tuple[float, float, float]


@dataclass(frozen=True, slots=True)
class MagSample:
    """Magnetometer: the Earth's field in the body frame."""

    t_s: float
    field_flu_ut: tuple[float, float, float]


@dataclass(frozen=True, slots=True)
class BaroSample:
    """Barometer: static pressure; the estimator turns it into altitude (eq. 4.46)."""

    t_s: float
    pressure_hpa: float


@dataclass(frozen=True, slots=True)
class GnssSample:
    """GNSS fix in WGS84 with the receiver's own accuracy estimates.

    ``h_acc_m`` is the horizontal accuracy as receivers report it (u-blox hAcc,
    Android's accuracy: a radius of about 68 %, sqrt(sigma_N^2 + sigma_E^2)),
    ``v_acc_m`` the vertical 1-sigma.  ``time_utc_s`` is the receiver's time of the
    fix, seconds since the UNIX epoch in UTC, NaN where the source does not know
    it (SITL); ``t_s`` is when the sample arrived, on the monotonic clock.
    ``ground_speed_mps`` and ``course_deg`` are the receiver's horizontal speed and
    its direction, degrees clockwise from true north in [0, 360) (NMEA RMC, UBX
    NAV-PVT gSpeed and headMot, gpsd TPV speed and track), NaN where the source
    gives none.
    """

    t_s: float
    lat_deg: float
    lon_deg: float
    alt_amsl_m: float
    h_acc_m: float
    v_acc_m: float
    fix_type: int  # MAVLink GPS_FIX_TYPE: 0 no receiver, 1 no fix, 2 2D, 3 3D, 4..8 DGPS / RTK
    satellites: int
    time_utc_s: float = float("nan")
    ground_speed_mps: float = float("nan")
    course_deg: float = float("nan")


@dataclass(frozen=True, slots=True)
class AttitudeSample:
    """Fused attitude quaternion (x, y, z, w), body to ENU world, as Android's rotation vector."""

    t_s: float
    quat_xyzw: tuple[float, float, float, float]


@dataclass(frozen=True, slots=True)
class PositionSample:
    """A position (and attitude, when given) from an external system: motion capture, visual odometry.

    ``position_enu_m`` is in the external system's local frame, converted to ENU
    (x East, y North, z Up) from MAVLink's local NED; its origin is the external
    system's, which is home only if that system was set up so.  ``quat_xyzw`` is
    body FLU to that ENU frame, scalar-last as :class:`AttitudeSample`, or None.
    ``position_variance_enu_m2`` is the variance per axis (E, N, U) [m^2], NaN
    where the sender gave none.  ``source`` names the message ("mocap" for
    ATT_POS_MOCAP, "vision" for VISION_POSITION_ESTIMATE); ``reset_counter``
    changes when the external estimate jumped (a loop closure, a re-initialised
    tracker).
    """

    t_s: float
    position_enu_m: tuple[float, float, float]
    quat_xyzw: tuple[float, float, float, float] | None
    position_variance_enu_m2: tuple[float, float, float]
    source: str
    reset_counter: int = 0


SensorSample = Union[AccelSample, GyroSample, MagSample, BaroSample, GnssSample, AttitudeSample, PositionSample]


@dataclass(frozen=True, slots=True)
class BatterySample:
    """The vehicle battery, as the ESC gateway measures it."""

    t_s: float
    voltage_v: float
    current_a: float  # NaN where the hardware has no current sensor


@dataclass(frozen=True, slots=True)
class PlantTruth:
    """The plant's true state at one instant, in the thesis's variables.

    ``euler_rad`` is (psi, theta, phi) and ``euler_rate_rads`` their time
    derivatives; ``rate_flu_rads`` is the right-handed body rate and
    ``specific_force_flu_mps2`` the specific force at the centre of mass.
    ``imu_rate_rads`` and ``imu_specific_force_mps2`` are what an ideal gyroscope
    and accelerometer at the vehicle's IMU mount measure, in the IMU's own axes
    (:mod:`sitl.plant.dynamics`); None: the IMU sits at the centre of mass, aligned with
    the body, and measures the two before.
    """

    t_s: float
    position_enu_m: tuple[float, float, float]
    velocity_enu_mps: tuple[float, float, float]
    euler_rad: tuple[float, float, float]
    euler_rate_rads: tuple[float, float, float]
    rate_flu_rads: tuple[float, float, float]
    specific_force_flu_mps2: tuple[float, float, float]
    motor_force_n: tuple[float, float, float, float]
    landed: bool
    imu_specific_force_mps2: tuple[float, float, float] | None = None
    imu_rate_rads: tuple[float, float, float] | None = None

    def imu_specific_force(self) -> tuple[float, float, float]:
        """What the accelerometer measures [m/s^2, IMU axes]: ``imu_specific_force_mps2`` or the body's."""
        return self.specific_force_flu_mps2 if self.imu_specific_force_mps2 is None else self.imu_specific_force_mps2

    def imu_rate(self) -> tuple[float, float, float]:
        """What the gyroscope measures [rad/s, IMU axes]: ``imu_rate_rads`` or the body's."""
        return self.rate_flu_rads if self.imu_rate_rads is None else self.imu_rate_rads

    def thesis_state(self) -> tuple[float, ...]:
        """The 12-vector x = [x x' y y' z z' psi psi' theta theta' phi phi'] (eq. 2.30)."""
        (x, y, z), (vx, vy, vz) = self.position_enu_m, self.velocity_enu_mps
        (psi, theta, phi), (dpsi, dtheta, dphi) = self.euler_rad, self.euler_rate_rads
        return (x, vx, y, vy, z, vz, psi, dpsi, theta, dtheta, phi, dphi)
