"""The thesis's non-linear 6-DOF rigid-body models, compiled with numba.

Two models, selected by an integer so that one compiled kernel serves both:

``NEWTON_EULER`` (thesis 2.2.1, eq. 2.15-2.31)
    Translational velocity in the body frame, body angular rates, attitude
    kinematics through R_b^w (eq. 2.19) and T_b^w (eq. 2.20), and the rigid-body
    equations M_B nu' + S_nu = G + u (eq. 2.21-2.26) solved in full.
``EULER_LAGRANGE`` (thesis 2.2.2, eq. 2.32-2.41)
    Earth-frame translation driven by the thrust along R_b^w e_z, and the thesis's
    rotational rows in which the Euler-angle rates stand for body rates.

Internal state layout, 12 floats, right-handed (frames in :mod:`fcd.frames`):
``[x, y, z, v1, v2, v3, roll_rh, theta, psi, w1, w2, w3]`` where (v1, v2, v3) is the
body-frame velocity (Newton-Euler) or the ENU velocity (Euler-Lagrange), and
(w1, w2, w3) the body rates (p, q, r) or the Euler-angle rates.  The thesis's phi
is -roll_rh; :func:`thesis_state` converts to the thesis's eq. 2.30 vector.

Deviations from the printed equations, each needed for a consistent model:

- eq. 2.23 / 2.27 print the body z gravity term as ``-g sin(theta)``; it is
  ``-g cos(theta) cos(phi)`` (otherwise u_bar = [m g 0 0 0] of eq. 2.43 is no
  equilibrium).
- eq. 2.19 / 2.41 use a right-handed phi, which contradicts eq. 2.27 and 2.47
  (ydd = +g phi); the clockwise phi of 2.1.1 is used throughout, so the
  y-acceleration row of eq. 2.41 reads ``(u1/m)(c_phi s_theta s_psi + s_phi c_psi)``.
- the gyroscopic products are those of a right-handed body; in the thesis's phi
  their sign in the phi-related rows follows from phi = -roll_rh.

Inputs u = [T_u, tau_psi, tau_theta, tau_phi] (eq. 2.24) in N and N m, thesis signs.
Disturbances: a force in the ENU frame [N] and a torque in thesis axes
(tau_psi, tau_theta, tau_phi) [N m].
"""

from __future__ import annotations

import math

import numpy as np

from fcd.kernels import kernel

__all__ = [
    "NEWTON_EULER",
    "EULER_LAGRANGE",
    "MODEL_NAMES",
    "STATE_SIZE",
    "derivative",
    "thesis_state",
    "internal_from_thesis",
    "body_rates",
    "specific_force",
    "pack_params",
    "rotation_body_to_world",
]

NEWTON_EULER = 0
EULER_LAGRANGE = 1
MODEL_NAMES = {"newton-euler": NEWTON_EULER, "euler-lagrange": EULER_LAGRANGE}
STATE_SIZE = 12


def pack_params(mass_kg: float, gravity_mps2: float, jxx: float, jyy: float, jzz: float) -> np.ndarray:
    """Pack the physical parameters into the kernels' parameter array [m, g, Jxx, Jyy, Jzz]."""
    return np.array([mass_kg, gravity_mps2, jxx, jyy, jzz], dtype=np.float64)


@kernel("UniTuple(f8, 9)(f8, f8, f8)", inline="always")
def rotation_body_to_world(roll_rh, theta, psi):
    """R_b^w = Rz(psi) Ry(theta) Rx(roll_rh) (eq. 2.19, right-handed roll), row-major 9-tuple."""
    cr, sr = math.cos(roll_rh), math.sin(roll_rh)
    ct, st = math.cos(theta), math.sin(theta)
    cp, sp = math.cos(psi), math.sin(psi)
    return (ct * cp, cp * st * sr - cr * sp, sr * sp + cr * cp * st,
            ct * sp, sp * st * sr + cr * cp, cr * sp * st - sr * cp,
            -st, ct * sr, ct * cr)


@kernel("void(i8, f8[::1], f8[::1], f8[::1], f8[::1], f8[::1], f8[::1])")
def derivative(model, s, u, params, force_enu_n, torque_thesis_nm, out):
    """Write ds/dt for internal state ``s`` and inputs ``u`` into ``out``.

    Parameters
    ----------
    model : int
        ``NEWTON_EULER`` or ``EULER_LAGRANGE``.
    s : ndarray, shape (12,)
        Internal state (module docstring).
    u : ndarray, shape (4,)
        [T_u, tau_psi, tau_theta, tau_phi] [N, N m].
    params : ndarray, shape (5,)
        [m kg, g m/s^2, Jxx, Jyy, Jzz kg m^2].
    force_enu_n : ndarray, shape (3,)
        External force (wind, pushes) in the world frame [N].
    torque_thesis_nm : ndarray, shape (3,)
        External torque (tau_psi, tau_theta, tau_phi) [N m].
    out : ndarray, shape (12,)
        Receives the derivative.
    """
    m, g, jxx, jyy, jzz = params[0], params[1], params[2], params[3], params[4]
    roll, theta = s[6], s[7]
    cr, sr, ct, st = math.cos(roll), math.sin(roll), math.cos(theta), math.sin(theta)
    r00, r01, r02, r10, r11, r12, r20, r21, r22 = rotation_body_to_world(roll, theta, s[8])
    thrust = u[0]
    # Right-handed body torques: tau_x = -tau_phi (phi is clockwise), tau_y = tau_theta, tau_z = tau_psi.
    tx = -(u[3] + torque_thesis_nm[2])
    ty = u[2] + torque_thesis_nm[1]
    tz = u[1] + torque_thesis_nm[0]
    fx, fy, fz = force_enu_n[0], force_enu_n[1], force_enu_n[2]
    if model == 0:
        vb0, vb1, vb2 = s[3], s[4], s[5]
        p, q, r = s[9], s[10], s[11]
        # eq. 2.18: position rate is R_b^w V_B
        out[0] = r00 * vb0 + r01 * vb1 + r02 * vb2
        out[1] = r10 * vb0 + r11 * vb1 + r12 * vb2
        out[2] = r20 * vb0 + r21 * vb1 + r22 * vb2
        # eq. 2.26: V_B' = -Omega x V_B + (R_w^b [0 0 -mg] + [0 0 T] + R_w^b F_ext) / m
        out[3] = (r * vb1 - q * vb2) + g * st + (r00 * fx + r10 * fy + r20 * fz) / m
        out[4] = (p * vb2 - r * vb0) - g * ct * sr + (r01 * fx + r11 * fy + r21 * fz) / m
        out[5] = (q * vb0 - p * vb1) - g * ct * cr + (thrust + r02 * fx + r12 * fy + r22 * fz) / m
        # eq. 2.20: Euler rates from body rates (T_b^w), singular at theta = +-90 deg.
        tt = st / ct
        out[6] = p + sr * tt * q + cr * tt * r
        out[7] = cr * q - sr * r
        out[8] = (sr * q + cr * r) / ct
        # eq. 2.26: J Omega' = tau - Omega x J Omega
        out[9] = ((jyy - jzz) * q * r + tx) / jxx
        out[10] = ((jzz - jxx) * p * r + ty) / jyy
        out[11] = ((jxx - jyy) * p * q + tz) / jzz
    else:
        out[0] = s[3]
        out[1] = s[4]
        out[2] = s[5]
        a = thrust / m
        # eq. 2.37 with the thrust along R_b^w e_z
        out[3] = a * r02 + fx / m
        out[4] = a * r12 + fy / m
        out[5] = a * r22 - g + fz / m
        droll, dtheta, dpsi = s[9], s[10], s[11]
        out[6] = droll
        out[7] = dtheta
        out[8] = dpsi
        out[9] = (dtheta * dpsi * (jyy - jzz) + tx) / jxx
        out[10] = (droll * dpsi * (jzz - jxx) + ty) / jyy
        out[11] = (droll * dtheta * (jxx - jyy) + tz) / jzz


@kernel
def body_rates(model, s, out):
    """Right-handed body rates (p, q, r) [rad/s] for internal state ``s``."""
    if model == 0:
        out[0], out[1], out[2] = s[9], s[10], s[11]
    else:
        roll, theta = s[6], s[7]
        cr, sr, ct, st = math.cos(roll), math.sin(roll), math.cos(theta), math.sin(theta)
        droll, dtheta, dpsi = s[9], s[10], s[11]
        out[0] = droll - st * dpsi
        out[1] = cr * dtheta + sr * ct * dpsi
        out[2] = -sr * dtheta + cr * ct * dpsi


@kernel
def specific_force(s, thrust_n, params, force_enu_n, landed, out):
    """Specific force in FLU [m/s^2]: what an accelerometer measures.

    Airborne it is (thrust + external force) / m; resting on the ground the
    ground's reaction balances gravity, so it is R_w^b [0, 0, g].
    """
    m, g = params[0], params[1]
    r00, r01, r02, r10, r11, r12, r20, r21, r22 = rotation_body_to_world(s[6], s[7], s[8])
    if landed:
        fx, fy, fz = 0.0, 0.0, m * g
        thrust_n = 0.0
    else:
        fx, fy, fz = force_enu_n[0], force_enu_n[1], force_enu_n[2]
    out[0] = (r00 * fx + r10 * fy + r20 * fz) / m
    out[1] = (r01 * fx + r11 * fy + r21 * fz) / m
    out[2] = (thrust_n + r02 * fx + r12 * fy + r22 * fz) / m


@kernel("void(i8, f8[::1], f8[::1])")
def thesis_state(model, s, out):
    """Convert internal state ``s`` to the thesis's eq. 2.30 vector in ``out`` (12,)."""
    roll, theta, psi = s[6], s[7], s[8]
    cr, sr, ct, st = math.cos(roll), math.sin(roll), math.cos(theta), math.sin(theta)
    if model == 0:
        r00, r01, r02, r10, r11, r12, r20, r21, r22 = rotation_body_to_world(roll, theta, psi)
        vb0, vb1, vb2 = s[3], s[4], s[5]
        vx = r00 * vb0 + r01 * vb1 + r02 * vb2
        vy = r10 * vb0 + r11 * vb1 + r12 * vb2
        vz = r20 * vb0 + r21 * vb1 + r22 * vb2
        p, q, r = s[9], s[10], s[11]
        droll = p + sr * st / ct * q + cr * st / ct * r
        dtheta = cr * q - sr * r
        dpsi = (sr * q + cr * r) / ct
    else:
        vx, vy, vz = s[3], s[4], s[5]
        droll, dtheta, dpsi = s[9], s[10], s[11]
    out[0], out[1] = s[0], vx
    out[2], out[3] = s[1], vy
    out[4], out[5] = s[2], vz
    out[6], out[7] = psi, dpsi
    out[8], out[9] = theta, dtheta
    out[10], out[11] = -roll, -droll


@kernel("void(i8, f8[::1], f8[::1])")
def internal_from_thesis(model, x, out):
    """Inverse of :func:`thesis_state`: internal state from an eq. 2.30 vector."""
    psi, theta, roll = x[6], x[8], -x[10]
    dpsi, dtheta, droll = x[7], x[9], -x[11]
    out[0], out[1], out[2] = x[0], x[2], x[4]
    out[6], out[7], out[8] = roll, theta, psi
    if model == 0:
        cr, sr, ct, st = math.cos(roll), math.sin(roll), math.cos(theta), math.sin(theta)
        r00, r01, r02, r10, r11, r12, r20, r21, r22 = rotation_body_to_world(roll, theta, psi)
        vx, vy, vz = x[1], x[3], x[5]
        out[3] = r00 * vx + r10 * vy + r20 * vz
        out[4] = r01 * vx + r11 * vy + r21 * vz
        out[5] = r02 * vx + r12 * vy + r22 * vz
        out[9] = droll - st * dpsi
        out[10] = cr * dtheta + sr * ct * dpsi
        out[11] = -sr * dtheta + cr * ct * dpsi
    else:
        out[3], out[4], out[5] = x[1], x[3], x[5]
        out[9], out[10], out[11] = droll, dtheta, dpsi
