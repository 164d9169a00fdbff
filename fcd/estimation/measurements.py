"""Sensor samples to the Kalman filter's measurements (thesis 4.4.1-4.4.2, eq. 4.45, 4.46, 4.52).

Each converter takes one typed sample (:mod:`fcd.messages`) and returns the
measurement in the filter's variables, or ``None`` when the sample cannot be a
measurement (NaN or infinite fields, no fix, a quaternion far from unit norm, a
non-positive pressure).  The filter counts a ``None`` as a rejected sample; it
never reaches the state.

========== ========================= ======================================= ===========
sensor     measurement               conversion                              thesis
========== ========================= ======================================= ===========
attitude   psi_m, theta_m, phi_m     quaternion -> Euler angles              eq. 4.45
barometer  z_m (AMSL, then - ground) 44330 (1 - (p / p0)^(1/5.255))          eq. 4.46
GNSS       x_m, y_m                  WGS84 -> local East, North (projection) 4.4.2
gyroscope  psi', theta', phi'        FLU body rates through T_b^w (exact)    beyond
accel      world acceleration        R_b^w f - [0, 0, g], an input           beyond
========== ========================= ======================================= ===========

The last two are used only by the ``'imu'`` prediction of
:class:`fcd.estimation.kalman.KalmanFilter`.  Their kernels are compiled with
numba so that the filter's step kernel can inline them; they are callable from
Python as well.

Frames and angles are those of :mod:`fcd.frames`: ENU world, FLU body, and the
thesis's (psi, theta, phi) with phi = -roll_rh, R_b^w = Rz(psi) Ry(theta) Rx(-phi).
"""

from __future__ import annotations

import math


from fcd.frames import thesis_euler_from_quaternion
from fcd.geodesy.projection import Projection
from fcd.kernels import kernel
from fcd.messages import AccelSample, AttitudeSample, BaroSample, GnssSample, GyroSample
from fcd.models.rigid_body import rotation_body_to_world
from fcd.models.state import DPHI, DPSI, DTHETA, DX, DY, DZ, PHI, PSI, THETA, X, Y, Z

__all__ = [
    "X", "DX", "Y", "DY", "Z", "DZ", "PSI", "DPSI", "THETA", "DTHETA", "PHI", "DPHI",
    "MEASURED_STATES",
    "QUATERNION_NORM_TOLERANCE",
    "MIN_GNSS_FIX_TYPE",
    "attitude_measurement",
    "baro_altitude_amsl_m",
    "gnss_measurement",
    "gyro_rates_flu",
    "accel_flu",
    "thesis_euler_rates",
    "world_acceleration",
]

#: The states measured directly, in the order of eq. 4.52: the non-zero columns of H (eq. 4.53).
MEASURED_STATES = (X, Y, Z, PSI, THETA, PHI)

#: An attitude quaternion whose norm is further than this from 1 is rejected as corrupt.
#: Android's rotation vector is unit to float precision; 0.1 tolerates any
#: rounding and catches a zeroed or garbled sample.
QUATERNION_NORM_TOLERANCE = 0.1

#: Smallest GNSS fix type that gives x and y (MAVLink GPS_FIX_TYPE: 2 = 2D fix).
MIN_GNSS_FIX_TYPE = 2

_BARO_SCALE_M = 44330.0  # eq. 4.46
_BARO_INV_EXPONENT = 1.0 / 5.255  # eq. 4.46


def _finite3(v) -> bool:
    return math.isfinite(v[0]) and math.isfinite(v[1]) and math.isfinite(v[2])


def attitude_measurement(sample: AttitudeSample) -> tuple[float, float, float] | None:
    """(psi_m, theta_m, phi_m) [rad] of a rotation-vector quaternion by eq. 4.45, or None.

    Rejected (None): any non-finite component, or a norm outside
    1 +- :data:`QUATERNION_NORM_TOLERANCE`.  psi_m is in [-pi, pi]; the filter
    wraps its innovation, not the measurement.

    Examples
    --------
    >>> from fcd.frames import quaternion_from_thesis_euler
    >>> q = quaternion_from_thesis_euler(3.1, 0.02, -0.01)
    >>> [round(a, 9) for a in attitude_measurement(AttitudeSample(0.0, q))]
    [3.1, 0.02, -0.01]
    >>> attitude_measurement(AttitudeSample(0.0, (0.0, 0.0, 0.0, 0.0))) is None
    True
    """
    q = sample.quat_xyzw
    q0, q1, q2, q3 = q
    if not (math.isfinite(q0) and math.isfinite(q1) and math.isfinite(q2) and math.isfinite(q3)):
        return None
    norm = math.sqrt(q0 * q0 + q1 * q1 + q2 * q2 + q3 * q3)
    if abs(norm - 1.0) > QUATERNION_NORM_TOLERANCE:
        return None
    return thesis_euler_from_quaternion(q)


def baro_altitude_amsl_m(sample: BaroSample, sea_level_pressure_hpa: float) -> float | None:
    """Altitude above mean sea level [m] of a pressure by eq. 4.46, or None.

    Parameters
    ----------
    sample : BaroSample
    sea_level_pressure_hpa : float
        p0 of eq. 4.46 [hPa].  The filter subtracts the altitude read at the
        ground reference, so a wrong p0 changes only the scale (by about
        (p/p0)^(1/5.255), 1 % per 80 hPa), not the origin of z.

    Rejected (None): a non-finite or non-positive pressure.  (Eq. 4.46 is
    written here rather than called from :mod:`fcd.geodesy` because that
    function raises on bad input and the filter must count, not raise.)

    Examples
    --------
    >>> baro_altitude_amsl_m(BaroSample(0.0, 1013.25), 1013.25)
    0.0
    >>> baro_altitude_amsl_m(BaroSample(0.0, float("nan")), 1013.25) is None
    True
    """
    p = sample.pressure_hpa
    if not (math.isfinite(p) and p > 0.0):
        return None
    return _BARO_SCALE_M * (1.0 - (p / sea_level_pressure_hpa) ** _BARO_INV_EXPONENT)


def gnss_measurement(sample: GnssSample, projection: Projection) -> tuple[float, float] | None:
    """(x_m, y_m) = local (East, North) [m] of a GNSS fix through ``projection``, or None.

    Rejected (None): a fix type below :data:`MIN_GNSS_FIX_TYPE`, or a
    non-finite latitude, longitude, altitude or projected coordinate.  The
    altitude is not a measurement: the thesis measures z with the barometer.
    """
    if sample.fix_type < MIN_GNSS_FIX_TYPE:
        return None
    lat, lon, alt = sample.lat_deg, sample.lon_deg, sample.alt_amsl_m
    if not (math.isfinite(lat) and math.isfinite(lon) and math.isfinite(alt)):
        return None
    if not (-90.0 <= lat <= 90.0 and -180.0 <= lon <= 180.0):
        return None
    east, north, _up = projection.to_local(lat, lon, alt)
    if not (math.isfinite(east) and math.isfinite(north)):
        return None
    return (east, north)


def gyro_rates_flu(sample: GyroSample) -> tuple[float, float, float] | None:
    """The sample's (p, q, r) [rad/s] if all finite, else None."""
    w = sample.rate_flu_rads
    return w if _finite3(w) else None


def accel_flu(sample: AccelSample) -> tuple[float, float, float] | None:
    """The sample's specific force in FLU [m/s^2] if all finite, else None."""
    f = sample.accel_flu_mps2
    return f if _finite3(f) else None


@kernel(inline="always")
def thesis_euler_rates(p, q, r, theta, phi):
    """(psi', theta', phi') [rad/s] of right-handed FLU body rates (p, q, r) [rad/s].

    The exact inverse kinematics T_b^w (eq. 2.20) written for the right-handed
    roll = -phi and then mapped to the thesis's phi' = -roll'; singular at
    theta = +-pi/2 (the Euler angles are).  At small angles psi' ~ r,
    theta' ~ q, phi' ~ -p.

    Examples
    --------
    >>> [round(v, 12) for v in thesis_euler_rates(0.1, 0.2, 0.3, 0.0, 0.0)]
    [0.3, 0.2, -0.1]
    """
    roll = -phi
    cr, sr = math.cos(roll), math.sin(roll)
    ct, st = math.cos(theta), math.sin(theta)
    tt = st / ct
    droll = p + sr * tt * q + cr * tt * r
    dtheta = cr * q - sr * r
    dpsi = (sr * q + cr * r) / ct
    return dpsi, dtheta, -droll


@kernel(inline="always")
def world_acceleration(fx, fy, fz, psi, theta, phi, gravity_mps2):
    """ENU acceleration [m/s^2] R_b^w f - [0, 0, g] of a FLU specific force f [m/s^2].

    Examples
    --------
    >>> [round(v, 12) for v in world_acceleration(0.0, 0.0, 9.807, 1.0, 0.0, 0.0, 9.807)]
    [0.0, 0.0, 0.0]
    """
    r00, r01, r02, r10, r11, r12, r20, r21, r22 = rotation_body_to_world(-phi, theta, psi)
    return (r00 * fx + r01 * fy + r02 * fz,
            r10 * fx + r11 * fy + r12 * fz,
            r20 * fx + r21 * fy + r22 * fz - gravity_mps2)
