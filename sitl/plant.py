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
    of 0 stops the propeller, zero thrust); yaw torque K_m F (eq. 2.3) through the
    input matrix (eq. 2.7 / 2.12).  An optional first-order lag
    ``motor_time_constant_s`` (0 = none, the thesis's assumption; about 0.03 s is
    typical of a 2216-size motor with a 10" propeller) is discretised exactly at
    each step.  Commands are held constant over a step (zero-order hold).
Centre of gravity
    The rigid body is written about the centre of mass; the motors are placed
    around the geometric centre, ``vehicle.cg_offset_flu_m`` from it (default 0).
    Each motor's thrust acts at (motor position - offset), so a horizontal offset
    adds the moment -offset x T e_z (a forward CG pitches the nose down,
    theta > 0); a vertical one adds nothing, the thrust being parallel to it.
    Disturbance forces act at the centre of mass, and the accelerometer is taken
    to sit there.  The offset enters through the input matrix, so with zero
    offset the plant is exactly the plant without one.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numba import njit

from fcd.errors import ParameterError
from fcd.messages import PlantTruth
from fcd.mixing.mixer import input_matrix
from fcd.models import rigid_body as rb
from fcd.models.vehicle import VehicleParameters
from sitl.disturbances import Disturbances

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
    motor_time_constant_s : float
        First-order motor thrust lag [s], 0 (none) .. 1.
    disturbances : Disturbances
        Wind, gusts and pushes.
    """

    model: str = "newton-euler"
    rate_hz: float = 1000.0
    motor_time_constant_s: float = 0.0
    disturbances: Disturbances = field(default_factory=Disturbances)

    def __post_init__(self) -> None:
        if self.model not in rb.MODEL_NAMES:
            raise ParameterError("model", self.model, " or ".join(rb.MODEL_NAMES))
        if not (math.isfinite(self.rate_hz) and 500.0 <= self.rate_hz <= 20000.0):
            raise ParameterError("rate_hz", self.rate_hz, "500 <= rate_hz <= 20000 Hz")
        if not (math.isfinite(self.motor_time_constant_s) and 0.0 <= self.motor_time_constant_s <= 1.0):
            raise ParameterError("motor_time_constant_s", self.motor_time_constant_s, "0 <= tau <= 1 s")


@njit(cache=True)
def _thrust_curve(command, a, b, c):
    if command <= 0.0:
        return 0.0
    if command > 255.0:
        command = 255.0
    return (a * command + b) * command + c


@njit(cache=True)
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


@njit(cache=True)
def _step_n(model, s, motor_force, commands, curve, alpha, mix, params, wind, pushes,
            t, dt, n, status, work):
    """Advance ``n`` RK4 steps of ``dt``; returns the new time.

    ``status`` = [landed, touchdown_speed_mps]; ``work`` is a (7, 12) scratch array.
    """
    k1, k2, k3, k4, tmp = work[0], work[1], work[2], work[3], work[4]
    u = work[5, :4]
    force = work[5, 4:7]
    torque = work[5, 7:10]
    m, g = params[0], params[1]
    for _ in range(n):
        for i in range(4):
            target = _thrust_curve(commands[i], curve[0], curve[1], curve[2])
            motor_force[i] += alpha * (target - motor_force[i])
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


class Plant:
    """The simulated quadrotor.

    Parameters
    ----------
    vehicle : VehicleParameters
        The true vehicle (which may differ from the one the controller assumes).
    config : PlantConfig
        Model, integration rate, motor lag, disturbances.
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
        tau = self.config.motor_time_constant_s
        self._alpha = 1.0 if tau == 0.0 else 1.0 - math.exp(-self.dt_s / tau)
        # The true lever arms, about the centre of mass: a CG offset costs the kernel nothing.
        self._mix = input_matrix(vehicle.frame, vehicle.arm_length_m, vehicle.yaw_torque_constant_m,
                                 vehicle.cg_offset_flu_m)
        self._params = rb.pack_params(vehicle.mass_kg, vehicle.gravity_mps2, *vehicle.inertia_diag_kgm2)
        tc = vehicle.thrust
        self._curve = np.array([tc.a_n, tc.b_n, tc.c_n])
        self._wind, self._pushes = self.config.disturbances.pack()
        self._state = np.zeros(12)
        self._status = np.zeros(2)
        self._commands = np.zeros(4)
        self._motor_force = np.zeros(4)
        self._work = np.zeros((7, 12))
        self._out3 = np.zeros(3)
        self._out12 = np.zeros(12)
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
        """Simulated time [s], an exact multiple of the step."""
        return self._step * self.dt_s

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
        self._commands[:] = np.nan_to_num(np.clip(c, 0.0, 255.0), nan=0.0)

    def step(self, n: int = 1) -> None:
        """Advance ``n`` integration steps."""
        if n <= 0:
            return
        _step_n(self.model, self._state, self._motor_force, self._commands, self._curve, self._alpha,
                self._mix, self._params, self._wind, self._pushes, self.time_s, self.dt_s, n,
                self._status, self._work)
        self._step += n

    def advance(self, duration_s: float) -> None:
        """Advance by ``duration_s`` rounded to whole steps."""
        self.step(int(round(duration_s / self.dt_s)))

    def thesis_state(self) -> np.ndarray:
        """A copy of the eq. 2.30 state vector."""
        out = np.empty(12)
        rb.thesis_state(self.model, self._state, out)
        return out

    def truth(self) -> PlantTruth:
        """The true state now, as a typed message."""
        x = self._out12
        rb.thesis_state(self.model, self._state, x)
        rates = self._out3
        rb.body_rates(self.model, self._state, rates)
        rate_flu = (float(rates[0]), float(rates[1]), float(rates[2]))
        force = np.zeros(3)
        torque = np.zeros(3)
        _external(self.time_s, self._wind, self._pushes, force, torque)
        thrust = float(self._mix[0] @ self._motor_force)
        sf = np.zeros(3)
        rb.specific_force(self._state, thrust, self._params, force, self.landed, sf)
        return PlantTruth(
            t_s=self.time_s,
            position_enu_m=(float(x[0]), float(x[2]), float(x[4])),
            velocity_enu_mps=(float(x[1]), float(x[3]), float(x[5])),
            euler_rad=(float(x[6]), float(x[8]), float(x[10])),
            euler_rate_rads=(float(x[7]), float(x[9]), float(x[11])),
            rate_flu_rads=rate_flu,
            specific_force_flu_mps2=(float(sf[0]), float(sf[1]), float(sf[2])),
            motor_force_n=tuple(float(f) for f in self._motor_force),
            landed=self.landed,
        )
