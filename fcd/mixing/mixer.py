"""The motor mixer: the inverse of the thesis's input matrices, with saturation.

The matrices are the thesis's eq. 2.7 ('+') and eq. 2.12 ('X'), with their
columns in the vehicle's motor numbering and each column's yaw entry signed by
that motor's spin: :mod:`fcd.models.motors` states where each motor sits and
which way it turns (ArduCopter's numbering by default, the thesis's as an option).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from fcd.kernels import kernel
from fcd.models.motors import arm_projection_m, motor_table
from fcd.models.thrust import ThrustCurve, command_from_fit, command_from_root
from fcd.models.vehicle import VehicleParameters

__all__ = ["input_matrix", "compensate_thrust", "Mixer", "MixResult"]

#: Largest tilt for which the thrust compensation (eq. 2.49) is applied in full [rad];
#: beyond it the factor is held, so a vehicle on its side never asks for infinite thrust.
MAX_COMPENSATED_TILT_RAD = math.radians(60.0)


def input_matrix(frame: str, arm_length_m: float, yaw_torque_constant_m: float,
                 cg_offset_flu_m: tuple[float, float, float] = (0.0, 0.0, 0.0),
                 motor_order: str = "ardupilot") -> np.ndarray:
    """The 4x4 matrix M with u = M F (eq. 2.7 for '+', eq. 2.12 for 'X').

    Column n - 1 is motor Mn of :func:`fcd.models.motors.motor_table`: at body
    (x, y) it adds -x F to tau_theta and -y F to tau_phi, and +-K_m F to tau_psi
    as it turns clockwise or counter-clockwise.  With ``motor_order = 'thesis'``
    these are the thesis's matrices entry for entry.

    Parameters
    ----------
    frame : {'+', 'X'}
    arm_length_m : float
        Distance L from the geometric centre to each motor [m].
    yaw_torque_constant_m : float
        K_m [m].
    cg_offset_flu_m : tuple of float
        The centre of mass relative to the geometric centre, body FLU [m].  Motor
        i's thrust F_i e_z then acts at r_i = p_i - c from the centre of mass, and
        its moment r_i x F_i e_z = (r_iy F_i, -r_ix F_i, 0): the roll and pitch rows
        gain c_y and c_x times the total thrust (tau_phi = -tau_x).  The z component
        is parallel to the thrust and changes nothing; the reaction torques are
        couples, independent of where they act.  The plant uses the true offset;
        the mixer the default zero, not knowing its vehicle's CG.
    motor_order : {'ardupilot', 'thesis'}
        The numbering (:data:`fcd.models.motors.MOTOR_ORDERS`).

    Returns
    -------
    ndarray, shape (4, 4)
        Rows T, tau_psi, tau_theta, tau_phi [N, N m] per motor force [N].

    Examples
    --------
    >>> input_matrix("+", 0.244, 0.021, motor_order="thesis")[2]
    array([ 0.   , -0.244,  0.   ,  0.244])
    >>> input_matrix("+", 0.244, 0.021, cg_offset_flu_m=(0.01, 0.0, 0.0), motor_order="thesis")[2]
    array([ 0.01 , -0.234,  0.01 ,  0.254])
    >>> input_matrix("X", 0.244, 0.021)[1]  # ArduCopter's Quad X: M1 and M2 turn counter-clockwise
    array([-0.021, -0.021,  0.021,  0.021])
    """
    motors = motor_table(frame, motor_order)
    arm = arm_projection_m(frame, arm_length_m)
    km = yaw_torque_constant_m
    # An entry of a motor on an axis is 0.0, never -0.0, so the thesis's matrices come out exactly.
    matrix = np.array([
        [1.0] * 4,
        [m.yaw_sign * km for m in motors],
        [-m.forward * arm if m.forward else 0.0 for m in motors],
        [-m.left * arm if m.left else 0.0 for m in motors],
    ])
    # Adding a zero offset leaves every entry exactly as it was (no entry is -0.0).
    matrix[2] += cg_offset_flu_m[0]
    matrix[3] += cg_offset_flu_m[1]
    return matrix


def compensate_thrust(thrust_n: float, theta_rad: float, phi_rad: float) -> float:
    """Thrust compensation u1* = u1 / (cos(theta) cos(phi)) (eq. 2.49).

    The divisor is held at its value for a tilt of ``MAX_COMPENSATED_TILT_RAD``
    (a factor of at most 2), so large tilts never demand unbounded thrust.
    """
    factor = math.cos(theta_rad) * math.cos(phi_rad)
    return thrust_n / max(factor, math.cos(MAX_COMPENSATED_TILT_RAD))


@dataclass(frozen=True)
class MixResult:
    """Outcome of one mix.

    ``motor_force_n`` is what the motors are asked for, ``achieved_u`` the inputs
    those forces produce (equal to the request unless ``saturated``), and
    ``motor_command`` the 0..255 commands.
    """

    motor_force_n: np.ndarray
    motor_command: np.ndarray
    achieved_u: np.ndarray
    saturated: bool


class Mixer:
    """Inputs u to motor forces and 0..255 commands for one vehicle.

    Saturation strategy, in priority order: (1) the roll and pitch torques
    (tau_theta, tau_phi) are kept, scaled down uniformly only when their spread
    alone exceeds the motors' range; (2) the total thrust is moved as little as
    possible to fit the motors around that spread; (3) the yaw torque gets what
    room is left, scaled down uniformly.  Attitude authority therefore survives
    before total thrust, and heading is the first to give.

    Parameters
    ----------
    vehicle : VehicleParameters
        Geometry, K_m and thrust curve.
    inverse : {'fit', 'exact'}
        Force to command by the thesis's fitted inverse (eq. 3.6) or by the exact
        root of eq. 3.5.
    """

    def __init__(self, vehicle: VehicleParameters, inverse: str = "fit") -> None:
        if inverse not in ("fit", "exact"):
            raise ValueError(f"inverse must be 'fit' or 'exact', not {inverse!r}")
        self.vehicle = vehicle
        self.matrix = input_matrix(vehicle.frame, vehicle.arm_length_m, vehicle.yaw_torque_constant_m,
                                   motor_order=vehicle.motor_order)
        self.inverse_matrix = np.linalg.inv(self.matrix)
        self.thrust: ThrustCurve = vehicle.thrust
        self.force_min_n = 0.0
        self.force_max_n = vehicle.thrust.max_force_n
        tc = vehicle.thrust
        self._curve = np.array([tc.a_n, tc.b_n, tc.c_n, tc.inv_a, tc.inv_b, tc.inv_c])
        self._exact = inverse == "exact"

    def forces(self, u: np.ndarray) -> tuple[np.ndarray, bool]:
        """Motor forces [N] for u, saturated by the documented priorities."""
        forces, commands, achieved = np.empty(4), np.empty(4), np.empty(4)
        saturated = _mix(np.asarray(u, dtype=float), self.inverse_matrix, self.matrix, self.force_min_n,
                         self.force_max_n, self._curve, self._exact, forces, commands, achieved)
        return forces, saturated

    def mix(self, u: np.ndarray) -> MixResult:
        """Motor forces, commands and the achieved inputs for the requested u."""
        forces, commands, achieved = np.empty(4), np.empty(4), np.empty(4)
        saturated = _mix(np.asarray(u, dtype=float), self.inverse_matrix, self.matrix, self.force_min_n,
                         self.force_max_n, self._curve, self._exact, forces, commands, achieved)
        return MixResult(forces, commands, achieved, saturated)


@kernel("b1(f8[::1], f8[:, ::1], f8[:, ::1], f8, f8, f8[::1], b1, f8[::1], f8[::1], f8[::1])")
def _mix(u, inv, matrix, lo, hi, curve, exact, forces, commands, achieved):
    """The saturating mix (see :class:`Mixer`), compiled: it runs every control period."""
    f_rp = np.empty(4)
    f_yaw = np.empty(4)
    collective = u[0] / 4.0  # every input matrix's inverse spreads T equally
    saturated = False
    for i in range(4):
        f_rp[i] = inv[i, 2] * u[2] + inv[i, 3] * u[3]
        f_yaw[i] = inv[i, 1] * u[1]
        forces[i] = f_rp[i] + f_yaw[i] + collective
        if forces[i] < lo or forces[i] > hi:
            saturated = True
    if saturated:
        spread = f_rp.max() - f_rp.min()
        if spread > hi - lo:
            f_rp *= (hi - lo) / spread
        collective = min(max(collective, lo - f_rp.min()), hi - f_rp.max())
        scale = 1.0
        for i in range(4):
            base = f_rp[i] + collective
            if f_yaw[i] > 1e-12:
                scale = min(scale, (hi - base) / f_yaw[i])
            elif f_yaw[i] < -1e-12:
                scale = min(scale, (lo - base) / f_yaw[i])
        scale = max(scale, 0.0)
        for i in range(4):
            forces[i] = min(max(f_rp[i] + collective + scale * f_yaw[i], lo), hi)
    for i in range(4):
        if exact:
            commands[i] = command_from_root(forces[i], curve[0], curve[1], curve[2], hi)
        else:
            commands[i] = command_from_fit(forces[i], curve[3], curve[4], curve[5], hi)
    for r in range(4):
        acc = 0.0
        for c in range(4):
            acc += matrix[r, c] * forces[c]
        achieved[r] = acc
    return saturated
