"""The SITL plant: rigid body, motors, ground contact and disturbances, stepped in lockstep.

The plant consumes four motor commands in 0..255 (what the thesis's gateway turns
into ESC pulses) and integrates the chosen non-linear model with a fixed-step
classical Runge-Kutta (RK4) at ``rate_hz`` (default 1 kHz).  It never looks at the
wall clock: the caller advances simulated time, so it runs in lockstep and as fast
as the machine allows.  Everything random lives in the sensor models; the plant is
deterministic.

Ground contact
    The ground is the plane z = 0 (home's ground level).  A vehicle on the ground
    is held there, level and at rest (friction holds it against yaw torque and
    wind) until its thrust's vertical component plus any vertical external force
    exceeds its weight.  Reaching z = 0 while descending is a touchdown: the
    vehicle comes to rest level, with its heading kept, and the vertical speed at
    contact is recorded in ``touchdown_speed_mps``.
Motors
    Thrust per motor from eq. 3.5 with the command saturated to 0..255 (a command
    of 0 stops the propeller, zero thrust), times that motor's
    ``vehicle.motor_thrust_scale``; yaw torque K_m F (eq. 2.3) through the input
    matrix (eq. 2.7 / 2.12).  Command i drives motor M(i+1), placed and turned as
    ``vehicle.motor_order``'s table says (:mod:`fcd.models.motors`), the same
    table the daemon's mixer uses.  Each motor's first-order lag
    ``vehicle.motor_time_constant_s`` (0 = none, the thesis's assumption) is
    discretised exactly at each step.  Commands are held constant over a step
    (zero-order hold).  With unit scales and no lag this is exactly the plant
    without them (a factor of 1 and a lag coefficient of 1 change no bits).
Centre of gravity
    The rigid body is written about the centre of mass; the motors are placed
    around the geometric centre, ``vehicle.cg_offset_flu_m`` from it (default 0).
    Each motor's thrust acts at (motor position - offset), so a horizontal offset
    adds the moment -offset x T e_z (a forward CG pitches the nose down,
    theta > 0); a vertical one adds nothing, the thrust being parallel to it.
    Disturbance forces act at the centre of mass.  The offset enters through the
    input matrix, so with zero offset the plant is exactly the plant without one.
IMU mount
    The truth carries what an ideal IMU at ``vehicle.imu_offset_m`` from the
    centre of mass, its axes turned by ``vehicle.imu_misalignment_deg``,
    measures (``PlantTruth.imu_specific_force_mps2``, ``imu_rate_rads``): the
    specific force there, f + omega' x r + omega x (omega x r), and the body
    rate, both in the IMU's axes.  omega' is Euler's equation
    J omega' = tau - omega x J omega of the body rates (zero on the ground),
    for either model.  At the centre of mass and aligned, these are the
    body's values, bit for bit.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import numpy as np

from fcd.errors import ParameterError
from fcd.kernels import kernel
from fcd.messages import PlantTruth
from fcd.mixing.mixer import input_matrix
from fcd.models import rigid_body as rb
from fcd.models.vehicle import VehicleParameters
from sitl.plant.disturbances import Disturbances

__all__ = ["PlantConfig", "Plant"]


@dataclass(frozen=True)
class PlantConfig:
    """Settings of the plant that are not properties of the vehicle.

    Parameters
    ----------
    model : {'newton-euler', 'euler-lagrange'}
        Which of the thesis's non-linear models to integrate.
    rate_hz : float
        Integration rate [Hz], 500..20000.
    disturbances : Disturbances
        Wind, gusts and pushes.
    """

    model: str = "newton-euler"
    rate_hz: float = 1000.0
    disturbances: Disturbances = field(default_factory=Disturbances)

    def __post_init__(self) -> None:
        if self.model not in rb.MODEL_NAMES:
            raise ParameterError("model", self.model, " or ".join(rb.MODEL_NAMES))
        if not (math.isfinite(self.rate_hz) and 500.0 <= self.rate_hz <= 20000.0):
            raise ParameterError("rate_hz", self.rate_hz, "500 <= rate_hz <= 20000 Hz")


@kernel
def _thrust_curve(command, a, b, c):
    # ``not command > 0`` also catches NaN: a NaN command stops the propeller, like 0.
    if not command > 0.0:
        return 0.0
    if command > 255.0:
        command = 255.0
    return (a * command + b) * command + c


@kernel
def _external(t, wind, pushes, force_out, torque_out):
    """External force (ENU) and torque (thesis axes) at time t."""
    force_out[0], force_out[1], force_out[2] = wind[0], wind[1], wind[2]
    torque_out[0] = torque_out[1] = torque_out[2] = 0.0
    start, period, duration, end = wind[6], wind[7], wind[8], wind[9]
    if duration > 0.0 and t >= start:
        phase = (t - start) % period
        if phase < duration and t - phase < end:
            shape = math.sin(math.pi * phase / duration)
            force_out[0] += shape * wind[3]
            force_out[1] += shape * wind[4]
            force_out[2] += shape * wind[5]
    for i in range(pushes.shape[0]):
        if pushes[i, 1] > 0.0 and pushes[i, 0] <= t < pushes[i, 0] + pushes[i, 1]:
            for k in range(3):
                force_out[k] += pushes[i, 2 + k]
                torque_out[k] += pushes[i, 5 + k]


@kernel("f8(i8, f8[::1], f8[::1], f8[::1], f8[::1], f8[:, ::1], f8[:, ::1], f8[::1], f8[::1], f8[:, ::1], f8, f8, i8, "
        "f8[::1], f8[:, ::1])")
def _step_n(model, s, motor_force, commands, curve, motors, mix, params, wind, pushes,
            t, dt, n, status, work):
    """Advance ``n`` RK4 steps of ``dt``; returns the new time.

    ``motors`` = [thrust scales, lag coefficients] (2, 4); ``status`` = [landed,
    touchdown_speed_mps]; ``work`` is a (7, 12) scratch array.
    """
    k1, k2, k3, k4, tmp = work[0], work[1], work[2], work[3], work[4]
    u = work[5, :4]
    force = work[5, 4:7]
    torque = work[5, 7:10]
    m, g = params[0], params[1]
    for _ in range(n):
        for i in range(4):
            target = _thrust_curve(commands[i], curve[0], curve[1], curve[2]) * motors[0, i]
            motor_force[i] += motors[1, i] * (target - motor_force[i])
        for r in range(4):
            acc = 0.0
            for c in range(4):
                acc += mix[r, c] * motor_force[c]
            u[r] = acc
        _external(t + 0.5 * dt, wind, pushes, force, torque)
        if status[0] > 0.5:
            # Resting level on the ground: lift off only when the thrust wins over weight.
            if u[0] + force[2] <= m * g:
                t += dt
                continue
            status[0] = 0.0
        rb.derivative(model, s, u, params, force, torque, k1)
        for i in range(12):
            tmp[i] = s[i] + 0.5 * dt * k1[i]
        rb.derivative(model, tmp, u, params, force, torque, k2)
        for i in range(12):
            tmp[i] = s[i] + 0.5 * dt * k2[i]
        rb.derivative(model, tmp, u, params, force, torque, k3)
        for i in range(12):
            tmp[i] = s[i] + dt * k3[i]
        rb.derivative(model, tmp, u, params, force, torque, k4)
        for i in range(12):
            s[i] += dt / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i])
        t += dt
        if s[2] < 0.0:
            rb.thesis_state(model, s, tmp)
            status[0] = 1.0
            status[1] = -tmp[5]
            s[2] = 0.0
            for i in (3, 4, 5, 6, 7, 9, 10, 11):
                s[i] = 0.0
    return t


#: A truth row: :class:`~fcd.messages.PlantTruth`'s fields flattened in their order, without
#: ``t_s`` (the step's time).  The kernels write rows; :meth:`Plant.truth` and the sensor
#: models (:meth:`sitl.sensors.suite.SensorSuite.measure`) read them by these offsets.
TRUTH_POSITION_ENU_M = 0
TRUTH_VELOCITY_ENU_MPS = 3
TRUTH_EULER_RAD = 6
TRUTH_EULER_RATE_RADS = 9
TRUTH_RATE_FLU_RADS = 12
TRUTH_SPECIFIC_FORCE_FLU_MPS2 = 15
TRUTH_MOTOR_FORCE_N = 18
TRUTH_LANDED = 22
TRUTH_IMU_SPECIFIC_FORCE_MPS2 = 23
TRUTH_IMU_RATE_RADS = 26
TRUTH_ROW_SIZE = 29
#: Layout of the kernels' IMU mount array: [mounted (0 or 1), lever arm FLU [m] (3),
#: body-to-IMU rotation, row-major (9)].
IMU_MOUNT_SIZE = 13


def imu_mount(offset_flu_m, misalignment_deg) -> np.ndarray:
    """The kernels' IMU mount array (layout above) of a lever arm [m] and a misalignment (roll, pitch, yaw) [deg].

    Examples
    --------
    >>> float(imu_mount((0.0, 0.0, 0.0), (0.0, 0.0, 0.0))[0])   # at the centre of mass, aligned: not mounted
    0.0
    >>> [round(float(v), 6) + 0.0 for v in imu_mount((0.1, 0.0, 0.0), (0.0, 0.0, 90.0))[4:7]]   # IMU x along body y
    [0.0, 1.0, 0.0]
    """
    out = np.zeros(IMU_MOUNT_SIZE)
    roll, pitch, yaw = (math.radians(a) for a in misalignment_deg)
    # rotation_body_to_world(roll, pitch, yaw) is Rz Ry Rx: here it takes IMU axes to body axes.
    r = np.array(rb.rotation_body_to_world(roll, pitch, yaw)).reshape(3, 3)
    out[1:4] = offset_flu_m
    out[4:13] = r.T.ravel()
    out[0] = 1.0 if any(offset_flu_m) or any(misalignment_deg) else 0.0
    return out


@kernel("void(i8, f8[::1], f8[::1], f8[:, ::1], f8[::1], f8[::1], f8[::1], f8[:, ::1], f8, b1, f8[:, ::1], f8[::1])")
def _truth_row(model, s, motor_force, mix, params, imu, wind, pushes, t, landed, work, out):
    """Write the truth at time ``t`` into ``out`` (layout ``TRUTH_*``); ``work`` is a (2, 12) scratch array."""
    x = work[0]
    rates = work[1, 0:3]
    force = work[1, 3:6]
    torque = work[1, 6:9]
    sf = work[1, 9:12]
    rb.thesis_state(model, s, x)
    rb.body_rates(model, s, rates)
    _external(t, wind, pushes, force, torque)
    # Row 0 of the input matrix is all ones: T is the sum of the motor forces, summed in the
    # order _step_n sums u[0] (and numpy's dot product of that row: bit for bit the same).
    thrust = 0.0
    for c in range(4):
        thrust += mix[0, c] * motor_force[c]
    rb.specific_force(s, thrust, params, force, landed, sf)
    out[0], out[1], out[2] = x[0], x[2], x[4]
    out[3], out[4], out[5] = x[1], x[3], x[5]
    out[6], out[7], out[8] = x[6], x[8], x[10]
    out[9], out[10], out[11] = x[7], x[9], x[11]
    out[12], out[13], out[14] = rates[0], rates[1], rates[2]
    out[15], out[16], out[17] = sf[0], sf[1], sf[2]
    for i in range(4):
        out[18 + i] = motor_force[i]
    out[22] = 1.0 if landed else 0.0
    if imu[0] == 0.0:
        for k in range(3):
            out[23 + k] = sf[k]
            out[26 + k] = rates[k]
        return
    # The IMU's lever arm r about the centre of mass adds omega' x r + omega x (omega x r).
    p, q, r = rates[0], rates[1], rates[2]
    ax = ay = az = 0.0
    if not landed:
        u1 = u2 = u3 = 0.0
        for c in range(4):
            u1 += mix[1, c] * motor_force[c]
            u2 += mix[2, c] * motor_force[c]
            u3 += mix[3, c] * motor_force[c]
        jxx, jyy, jzz = params[2], params[3], params[4]
        # Right-handed body torques from the thesis's (tau_psi, tau_theta, tau_phi), as rb.derivative.
        ax = ((jyy - jzz) * q * r - (u3 + torque[2])) / jxx
        ay = ((jzz - jxx) * p * r + (u2 + torque[1])) / jyy
        az = ((jxx - jyy) * p * q + (u1 + torque[0])) / jzz
    rx, ry, rz = imu[1], imu[2], imu[3]
    wx = q * rz - r * ry
    wy = r * rx - p * rz
    wz = p * ry - q * rx
    fx = sf[0] + (ay * rz - az * ry) + (q * wz - r * wy)
    fy = sf[1] + (az * rx - ax * rz) + (r * wx - p * wz)
    fz = sf[2] + (ax * ry - ay * rx) + (p * wy - q * wx)
    for k in range(3):
        m0, m1, m2 = imu[4 + 3 * k], imu[5 + 3 * k], imu[6 + 3 * k]
        out[23 + k] = m0 * fx + m1 * fy + m2 * fz
        out[26 + k] = m0 * p + m1 * q + m2 * r


@kernel("i8(i8, f8[::1], f8[::1], f8[::1], f8[::1], f8[:, ::1], f8[:, ::1], f8[::1], f8[::1], f8[::1], f8[:, ::1], i8, "
        "f8, i8[::1], f8[::1], f8[:, ::1], f8[:, ::1], f8[:, ::1])")
def _step_recording(model, s, motor_force, commands, curve, motors, mix, params, imu, wind, pushes,
                    step, dt, chunks, status, work, truth_work, rows):
    """Run ``chunks[j]`` steps after each other, writing the truth before each chunk and after the last.

    ``rows`` (len(chunks) + 1, TRUTH_ROW_SIZE) receives them.  Each chunk starts its clock
    from ``step * dt``, as :meth:`Plant.step` does: the same steps give the same bits.
    Returns the step count after the last chunk.
    """
    for j in range(chunks.shape[0]):
        if chunks[j] <= 0:
            raise ValueError("chunks must be step counts > 0")
    for j in range(chunks.shape[0]):
        t = step * dt
        _truth_row(model, s, motor_force, mix, params, imu, wind, pushes, t, status[0] > 0.5, truth_work,
                   rows[j])
        _step_n(model, s, motor_force, commands, curve, motors, mix, params, wind, pushes, t, dt, chunks[j],
                status, work)
        step += chunks[j]
    _truth_row(model, s, motor_force, mix, params, imu, wind, pushes, step * dt, status[0] > 0.5, truth_work,
               rows[chunks.shape[0]])
    return step


_kernels_compiled = False


def _compile_kernels() -> None:
    """Fly a scratch plant one step, so that the first plant built compiles the kernels, not its first period.

    Where numba's cache is empty (a new install) that takes about a second: in a
    daemon's first periods, commands would time out waiting for it.
    """
    global _kernels_compiled
    if _kernels_compiled:
        return
    _kernels_compiled = True
    scratch = Plant(VehicleParameters(), initial_state=np.r_[np.zeros(4), 1.0, np.zeros(7)])
    scratch.set_motor_commands([150.0] * 4)
    scratch.step(1)
    scratch.truth()
    scratch.step_recording([1])


class Plant:
    """The simulated quadrotor.

    Parameters
    ----------
    vehicle : VehicleParameters
        The true vehicle (which may differ from the one the controller assumes).
    config : PlantConfig
        Model, integration rate, disturbances.
    initial_state : array_like, optional
        Thesis state vector (eq. 2.30); default at rest on the ground at home.

    Examples
    --------
    >>> plant = Plant(VehicleParameters())
    >>> plant.advance(0.5)
    >>> plant.truth().landed, plant.time_s
    (True, 0.5)
    """

    def __init__(self, vehicle: VehicleParameters, config: PlantConfig | None = None,
                 initial_state=None) -> None:
        self.vehicle = vehicle
        self.config = config or PlantConfig()
        self.model = rb.MODEL_NAMES[self.config.model]
        self.dt_s = 1.0 / self.config.rate_hz
        # Per motor: the thrust scale, and the lag's coefficient exp-discretised (1: no lag).
        self._motors = np.array([vehicle.motor_thrust_scale,
                                 [1.0 if tau == 0.0 else 1.0 - math.exp(-self.dt_s / tau)
                                  for tau in vehicle.motor_time_constant_s]])
        self._imu = imu_mount(vehicle.imu_offset_m, vehicle.imu_misalignment_deg)
        # The true lever arms, about the centre of mass: a CG offset costs the kernel nothing.
        self._mix = input_matrix(vehicle.frame, vehicle.arm_length_m, vehicle.yaw_torque_constant_m,
                                 vehicle.cg_offset_flu_m, vehicle.motor_order)
        self._params = rb.pack_params(vehicle.mass_kg, vehicle.gravity_mps2, *vehicle.inertia_diag_kgm2)
        tc = vehicle.thrust
        self._curve = np.array([tc.a_n, tc.b_n, tc.c_n])
        self._wind, self._pushes = self.config.disturbances.pack()
        self._state = np.zeros(12)
        self._status = np.zeros(2)
        self._commands = np.zeros(4)
        self._motor_force = np.zeros(4)
        self._work = np.zeros((7, 12))
        self._truth_work = np.zeros((2, 12))
        self._row = np.zeros(TRUTH_ROW_SIZE)
        self._step = 0
        self.reset(initial_state)
        _compile_kernels()

    def reset(self, initial_state=None) -> None:
        """Put the vehicle back at ``initial_state`` (thesis vector) or on the ground, motors stopped."""
        x = np.zeros(12) if initial_state is None else np.asarray(initial_state, dtype=float)
        if x.shape != (12,) or not np.all(np.isfinite(x)):
            raise ParameterError("initial_state", initial_state, "12 finite numbers (eq. 2.30)")
        rb.internal_from_thesis(self.model, x, self._state)
        self._status[:] = 0.0
        if self._state[2] <= 0.0:
            self._state[2] = 0.0
            self._state[3:8] = 0.0
            self._state[9:12] = 0.0
            self._status[0] = 1.0
        self._commands[:] = 0.0
        self._motor_force[:] = 0.0
        self._step = 0

    @property
    def time_s(self) -> float:
        """Simulated time [s], an exact multiple of the step: ``step_count * dt_s``."""
        return self._step * self.dt_s

    @property
    def step_count(self) -> int:
        """Integration steps since the last :meth:`reset`."""
        return self._step

    @property
    def landed(self) -> bool:
        return bool(self._status[0] > 0.5)

    @property
    def touchdown_speed_mps(self) -> float:
        """Vertical speed at the last touchdown [m/s] (0 if none)."""
        return float(self._status[1])

    def set_motor_commands(self, commands) -> None:
        """Hold these four commands (0..255, saturated; NaN is treated as 0) from now on."""
        c = np.asarray(commands, dtype=float)
        if c.shape != (4,):
            raise ValueError("four motor commands expected")
        # Saturated where they are used (_thrust_curve), not here: np.clip and np.nan_to_num
        # cost 15 us a call, a sixth of a SITL control period.
        self._commands[:] = c

    def stand(self, roll_rad: float, pitch_rad: float, yaw_rad: float | None = None) -> None:
        """Turn the vehicle resting on the ground to ``roll_rad``, ``pitch_rad`` and ``yaw_rad`` (None: its heading kept).

        A person at the bench turning it (:mod:`sitl.bench_user`): it stays there, at rest, until
        turned again or lifted by its thrust.  Refused (ValueError) in the air.
        """
        if not self.landed:
            raise ValueError("only a vehicle on the ground can be turned by hand")
        self._state[6], self._state[7] = roll_rad, pitch_rad
        if yaw_rad is not None:
            self._state[8] = yaw_rad

    def set_disturbances(self, disturbances: Disturbances) -> None:
        """Fly on with ``disturbances`` instead of the configured ones (times stay absolute)."""
        self.config = replace(self.config, disturbances=disturbances)
        self._wind, self._pushes = disturbances.pack()

    def step(self, n: int = 1) -> None:
        """Advance ``n`` integration steps."""
        if n <= 0:
            return
        _step_n(self.model, self._state, self._motor_force, self._commands, self._curve, self._motors,
                self._mix, self._params, self._wind, self._pushes, self.time_s, self.dt_s, n,
                self._status, self._work)
        self._step += n

    def advance(self, duration_s: float) -> None:
        """Advance by ``duration_s`` rounded to whole steps."""
        self.step(int(round(duration_s / self.dt_s)))

    def thesis_state(self, out: np.ndarray | None = None) -> np.ndarray:
        """A copy of the eq. 2.30 state vector, written into ``out`` (shape (12,), float) when given."""
        if out is None:
            out = np.empty(12)
        rb.thesis_state(self.model, self._state, out)
        return out

    def step_recording(self, chunks) -> list[list[float]]:
        """Advance ``chunks[0]``, then ``chunks[1]``, ... steps; the truth before each chunk and after the last.

        The same as calling :meth:`truth` and :meth:`step` in turn, bit for bit, in one
        compiled call: what :class:`sitl.simulation.Simulation` does every control period.

        Parameters
        ----------
        chunks : sequence of int
            Step counts, each > 0 (else ValueError, before any step).

        Returns
        -------
        list of list of float
            ``len(chunks) + 1`` truth rows (layout ``TRUTH_*``: PlantTruth's fields
            flattened, without ``t_s``); row j at :attr:`time_s` before chunk j.
        """
        chunks = np.asarray(chunks, dtype=np.int64)
        if chunks.ndim != 1:
            raise ValueError("chunks must be a sequence of step counts")
        rows = np.empty((chunks.shape[0] + 1, TRUTH_ROW_SIZE))
        self._step = _step_recording(self.model, self._state, self._motor_force, self._commands, self._curve,
                                     self._motors, self._mix, self._params, self._imu, self._wind, self._pushes,
                                     self._step, self.dt_s, chunks, self._status, self._work, self._truth_work,
                                     rows)
        return rows.tolist()

    def truth(self) -> PlantTruth:
        """The true state now, as a typed message."""
        row = self._row
        _truth_row(self.model, self._state, self._motor_force, self._mix, self._params, self._imu, self._wind,
                   self._pushes, self.time_s, self.landed, self._truth_work, row)
        return truth_from_row(self.time_s, row.tolist())


def truth_from_row(t_s: float, row) -> PlantTruth:
    """The :class:`~fcd.messages.PlantTruth` at ``t_s`` [s] of a truth row (layout ``TRUTH_*``)."""
    return PlantTruth(
        t_s=t_s,
        position_enu_m=tuple(row[TRUTH_POSITION_ENU_M:TRUTH_POSITION_ENU_M + 3]),
        velocity_enu_mps=tuple(row[TRUTH_VELOCITY_ENU_MPS:TRUTH_VELOCITY_ENU_MPS + 3]),
        euler_rad=tuple(row[TRUTH_EULER_RAD:TRUTH_EULER_RAD + 3]),
        euler_rate_rads=tuple(row[TRUTH_EULER_RATE_RADS:TRUTH_EULER_RATE_RADS + 3]),
        rate_flu_rads=tuple(row[TRUTH_RATE_FLU_RADS:TRUTH_RATE_FLU_RADS + 3]),
        specific_force_flu_mps2=tuple(row[TRUTH_SPECIFIC_FORCE_FLU_MPS2:TRUTH_SPECIFIC_FORCE_FLU_MPS2 + 3]),
        motor_force_n=tuple(row[TRUTH_MOTOR_FORCE_N:TRUTH_MOTOR_FORCE_N + 4]),
        landed=bool(row[TRUTH_LANDED]),
        imu_specific_force_mps2=tuple(row[TRUTH_IMU_SPECIFIC_FORCE_MPS2:TRUTH_IMU_SPECIFIC_FORCE_MPS2 + 3]),
        imu_rate_rads=tuple(row[TRUTH_IMU_RATE_RADS:TRUTH_IMU_RATE_RADS + 3]),
    )


def truth_row(truth: PlantTruth) -> list[float]:
    """The truth row (layout ``TRUTH_*``) of a :class:`~fcd.messages.PlantTruth`: the inverse of :func:`truth_from_row`."""
    return [*truth.position_enu_m, *truth.velocity_enu_mps, *truth.euler_rad, *truth.euler_rate_rads,
            *truth.rate_flu_rads, *truth.specific_force_flu_mps2, *truth.motor_force_n, float(truth.landed),
            *truth.imu_specific_force(), *truth.imu_rate()]
