"""Frames, angle conventions and quaternions: the one place that states them.

World frame
    ENU local tangent plane at home: x East, y North, z Up [m].  The thesis's
    (X_W, Y_W, Z_W) are this frame (its GNSS x/y come from an east/north
    projection, EPSG:3115, and its z is barometric altitude, up).
Body frame
    FLU: x forward, y left, z up, right-handed.  Accelerometer, gyroscope and
    magnetometer samples are in this frame.
Thesis Euler angles (psi, theta, phi)
    psi: yaw, right-handed about z (counter-clockwise seen from above, zero = nose East).
    theta: right-handed about body y; positive tilts the thrust towards +x (nose down).
    phi: about body x, *clockwise* (the thesis, 2.1.1: "tau_phi positive when
    clock-wise rotation about the x-axis is caused"): positive tilts the thrust
    towards +y.  So phi = -roll_rh where roll_rh is the right-handed angle.
    This is the convention under which the thesis's linear model (eq. 2.47,
    ydd = +g phi) and its Newton-Euler model (eq. 2.27) hold.  The thesis's
    rotation matrix (eq. 2.19) and Euler-Lagrange model (eq. 2.41) are printed with
    a right-handed phi, which would flip the sign of ydd; we follow eq. 2.47 and
    write R_b^w = Rz(psi) Ry(theta) Rx(-phi).
Quaternions
    Scalar-last (x, y, z, w), rotating body vectors into the world frame, as the
    Android rotation-vector sensor delivers them (eq. 4.43).  Eq. 4.45 recovers the
    right-handed (yaw, pitch, roll_rh); :func:`thesis_euler_from_quaternion` applies
    the sign of phi above.
MAVLink
    NED / FRD with aviation angles: roll = -phi, pitch = -theta,
    yaw = pi/2 - psi (heading clockwise from North), see :func:`mavlink_attitude`.
"""

from __future__ import annotations

import math

__all__ = [
    "quaternion_from_thesis_euler",
    "thesis_euler_from_quaternion",
    "mavlink_attitude",
    "thesis_euler_from_mavlink",
    "wrap_pi",
]


def wrap_pi(angle_rad: float) -> float:
    """Wrap an angle to [-pi, pi)."""
    return (angle_rad + math.pi) % (2.0 * math.pi) - math.pi


def quaternion_from_thesis_euler(psi_rad: float, theta_rad: float, phi_rad: float) -> tuple[float, float, float, float]:
    """Quaternion (x, y, z, w) of R_b^w = Rz(psi) Ry(theta) Rx(-phi).

    Examples
    --------
    >>> q = quaternion_from_thesis_euler(0.3, -0.2, 0.1)
    >>> [round(a, 12) for a in thesis_euler_from_quaternion(q)]
    [0.3, -0.2, 0.1]
    """
    roll = -phi_rad
    cr, sr = math.cos(roll / 2), math.sin(roll / 2)
    cp, sp = math.cos(theta_rad / 2), math.sin(theta_rad / 2)
    cy, sy = math.cos(psi_rad / 2), math.sin(psi_rad / 2)
    w = cr * cp * cy + sr * sp * sy
    x = sr * cp * cy - cr * sp * sy
    y = cr * sp * cy + sr * cp * sy
    z = cr * cp * sy - sr * sp * cy
    return (x, y, z, w)


def thesis_euler_from_quaternion(q_xyzw: tuple[float, float, float, float]) -> tuple[float, float, float]:
    """(psi, theta, phi) [rad] from a scalar-last quaternion by eq. 4.45.

    The quaternion is normalised first; ``theta``'s arcsine argument is clipped to
    [-1, 1] so that rounding near +-90 degrees cannot produce NaN.
    """
    q0, q1, q2, q3 = q_xyzw
    n = math.sqrt(q0 * q0 + q1 * q1 + q2 * q2 + q3 * q3)
    q0, q1, q2, q3 = q0 / n, q1 / n, q2 / n, q3 / n
    psi = math.atan2(2.0 * (q3 * q2 + q0 * q1), 1.0 - 2.0 * (q1 * q1 + q2 * q2))
    theta = math.asin(max(-1.0, min(1.0, 2.0 * (q3 * q1 - q2 * q0))))
    roll_rh = math.atan2(2.0 * (q3 * q0 + q1 * q2), 1.0 - 2.0 * (q0 * q0 + q1 * q1))
    return (psi, theta, -roll_rh)


def mavlink_attitude(psi_rad: float, theta_rad: float, phi_rad: float) -> tuple[float, float, float]:
    """Aviation (roll, pitch, yaw) [rad] in NED/FRD from the thesis's angles; yaw in [-pi, pi)."""
    return (-phi_rad, -theta_rad, wrap_pi(math.pi / 2.0 - psi_rad))


def thesis_euler_from_mavlink(roll_rad: float, pitch_rad: float, yaw_rad: float) -> tuple[float, float, float]:
    """The thesis's (psi, theta, phi) [rad] from aviation (roll, pitch, yaw) in NED/FRD: the inverse of
    :func:`mavlink_attitude`.

    Examples
    --------
    >>> [round(a, 12) for a in thesis_euler_from_mavlink(*mavlink_attitude(0.3, -0.2, 0.1))]
    [0.3, -0.2, 0.1]
    """
    return (wrap_pi(math.pi / 2.0 - yaw_rad), -pitch_rad, -roll_rad)
