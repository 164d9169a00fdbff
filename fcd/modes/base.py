"""The flight-mode interface: what a mode sees each period and what it returns.

As ArduPilot's ``Mode`` classes, each mode has ``enter`` (refuse with a reason or
initialise), ``update`` (one control period) and ``exit``, and capability flags
(``requires_position``) that the mode manager checks before switching.  A mode
is pure: it reads :class:`ModeInputs` and returns a :class:`Setpoint` (which
reduced model to fly, the eq. 2.30 reference, the pilot's thrust in Stabilize).
The mode manager (:mod:`fcd.modes.manager`) is the only place modes change.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from fcd.models.state import DX, DY, DZ, PHI, PSI, THETA, X, Y, Z
from fcd.params.registry import ParameterSet

__all__ = ["PilotInput", "ModeInputs", "Setpoint", "FlightMode", "PositionMode", "ModeRequest",
           "X", "DX", "Y", "DY", "Z", "DZ", "PSI", "THETA", "PHI"]



@dataclass(frozen=True, slots=True)
class PilotInput:
    """Sticks, normalized.

    Attributes
    ----------
    t_s : float
        When the input arrived [s] (the RC timeout counts from here).
    roll, pitch, yaw : float
        -1..1; +pitch accelerates forward, +roll to the right, +yaw turns clockwise
        seen from above (as the sticks of a mode-2 transmitter).
    throttle : float
        0..1; 0.5 is hover in Stabilize and zero climb rate in the altitude modes.
    """

    t_s: float
    roll: float = 0.0
    pitch: float = 0.0
    yaw: float = 0.0
    throttle: float = 0.5


#: Sticks centred, throttle at mid: what the modes see without a pilot.
NEUTRAL = PilotInput(0.0)


@dataclass
class ModeInputs:
    """What a mode sees in one period.

    Attributes
    ----------
    t_s, dt_s : float
        Time and period [s].
    estimate : ndarray, shape (12,)
        x_hat (eq. 2.30): ENU from home [m, m/s], thesis angles [rad, rad/s].
    pilot : PilotInput
        The pilot's sticks (neutral when there is none or it timed out).
    params : ParameterSet
    landed : bool
        The land detector's verdict.
    position_ok : bool
        Whether the horizontal position is trustworthy (GNSS fix, filter aligned).
    hover_thrust_n : float
        The thrust the vehicle hovers at [N], learned in flight (:mod:`fcd.flight.hover_thrust`):
        Stabilize's throttle centre.
    home_enu_m : ndarray, shape (3,)
        Home in the estimate's frame [m] (set at arming).
    to_local : callable
        (lat_deg, lon_deg) -> (east_m, north_m) in the estimate's frame.
    rally_enu_m : tuple of ndarray
        The rally points in the estimate's frame, (east, north) [m] each: where RTL may go instead of home.
    """

    t_s: float
    dt_s: float
    estimate: np.ndarray
    pilot: PilotInput
    params: ParameterSet
    landed: bool
    position_ok: bool
    hover_thrust_n: float
    home_enu_m: np.ndarray = field(default_factory=lambda: np.zeros(3))
    to_local: Callable[[float, float], tuple[float, float]] | None = None
    rally_enu_m: tuple = ()


@dataclass
class Setpoint:
    """A mode's output for one period.

    Attributes
    ----------
    model : {'stabilize', 'althold', 'gnss'}
        Which reduced model's controller flies it.
    reference : ndarray, shape (12,)
        The eq. 2.30 reference; the model's states are used.
    thrust_n : float or None
        Stabilize: the pilot's total thrust [N] (its controller has no thrust row).
    wants_airborne : bool
        False when the mode is content on the ground (Land after touchdown, a
        takeoff not yet asked for); the core then idles the motors.
    touchdown_disarms : bool
        Land: disarm once the land detector sees touchdown.
    """

    model: str
    reference: np.ndarray
    thrust_n: float | None = None
    wants_airborne: bool = True
    touchdown_disarms: bool = False


@dataclass(frozen=True)
class ModeRequest:
    """A mode's request to the manager, e.g. Auto at the end of its mission asking for RTL."""

    mode: str
    reason: str


class FlightMode:
    """Base class: one subclass per flight mode.

    Attributes
    ----------
    name : str
        Lower-case, as the command API and logs name it.
    number : int
        ArduCopter's custom mode number (what MAVLink's HEARTBEAT carries).
    requires_position : bool
        Needs a horizontal position (Loiter, Circle, Auto, Guided, RTL, Brake); a GNSS
        loss in it is a failsafe.
    manual_throttle : bool
        Arming needs the throttle low (Stabilize).
    piloted : bool
        Flown from the pilot's sticks (Stabilize, Alt Hold, Loiter): an RC loss in it
        is a failsafe.
    allows_arming : bool
        The vehicle may be armed in it (not in RTL, Land or Brake, as ArduCopter).
    """

    name = "base"
    number = -1
    requires_position = False
    manual_throttle = False
    piloted = False
    allows_arming = True

    def __init__(self) -> None:
        self.request: ModeRequest | None = None
        self.status = ""

    def enter(self, inputs: ModeInputs) -> str | None:
        """Initialise from the current state; return a refusal reason, or None to accept."""
        return None

    def update(self, inputs: ModeInputs) -> Setpoint:
        raise NotImplementedError

    def exit(self) -> None:
        """Leave the mode (nothing to undo by default)."""

    def take_request(self) -> ModeRequest | None:
        """The mode's pending request to the manager, cleared as it is taken."""
        request, self.request = self.request, None
        return request


class PositionMode(FlightMode):
    """A mode that flies a :class:`PositionTarget` with a heading, from the position and heading at entry.

    Brake, Guided, RTL and Land share this start and state only what they add.
    """

    requires_position = True

    def __init__(self) -> None:
        super().__init__()
        self.target = PositionTarget()
        self.psi_rad = 0.0

    def hold_here(self, x) -> None:
        """Hold the estimate's position and heading, braking from its velocity."""
        self.target.hold_state(x)
        self.psi_rad = float(x[PSI])

    def enter(self, inputs: ModeInputs) -> str | None:
        self.hold_here(inputs.estimate)
        return None


@dataclass
class HeadingHold:
    """A heading reference held on entry and turned by the pilot's yaw stick or a target.

    ``psi_rad`` is continuous (not wrapped), as the estimate's psi.
    """

    psi_rad: float = 0.0
    target_rad: float | None = None
    rate_rads: float = math.radians(30.0)

    def update(self, pilot_yaw: float, max_rate_rads: float, dt_s: float) -> float:
        if abs(pilot_yaw) > 0.05:
            self.target_rad = None
            self.psi_rad -= pilot_yaw * max_rate_rads * dt_s  # + yaw stick: clockwise, psi decreases
        elif self.target_rad is not None:
            error = math.remainder(self.target_rad - self.psi_rad, 2.0 * math.pi)
            step = math.copysign(min(abs(error), self.rate_rads * dt_s), error)
            self.psi_rad += step
        return self.psi_rad


@dataclass
class PositionTarget:
    """A 3-D reference that moves towards a goal with bounded speed and acceleration (the carrot).

    The target accelerates at most ``*_accel_mps2``, cruises at most at
    ``*_speed_mps`` and decelerates so as to stop on the goal, so its position and
    velocity are always a trajectory the vehicle can follow (the controllers take
    both: the velocity is the reference's rate).

    Attributes
    ----------
    position_m, velocity_mps : ndarray (3,)
        The reference now, ENU from home [m, m/s].
    goal_m : ndarray (3,)
    horizontal_speed_mps, vertical_speed_mps : float
    horizontal_accel_mps2, vertical_accel_mps2 : float
    """

    position_m: np.ndarray = field(default_factory=lambda: np.zeros(3))
    goal_m: np.ndarray = field(default_factory=lambda: np.zeros(3))
    velocity_mps: np.ndarray = field(default_factory=lambda: np.zeros(3))
    horizontal_speed_mps: float = 1.0
    vertical_speed_mps: float = 0.5
    horizontal_accel_mps2: float = 1.0
    vertical_accel_mps2: float = 1.0

    def hold_at(self, position_m, velocity_mps=None) -> None:
        """Hold ``position_m``; moving at ``velocity_mps``, brake to the nearest stop instead."""
        self.position_m = np.array(position_m, dtype=float)
        self.velocity_mps = np.zeros(3) if velocity_mps is None else np.array(velocity_mps, dtype=float)
        v = self.velocity_mps
        stop = np.zeros(3)
        stop[:2] = v[:2] * np.hypot(*v[:2]) / (2.0 * self.horizontal_accel_mps2)
        stop[2] = v[2] * abs(v[2]) / (2.0 * self.vertical_accel_mps2)
        self.goal_m = self.position_m + stop

    def hold_state(self, estimate: np.ndarray) -> None:
        """:meth:`hold_at` where an eq. 2.30 estimate says the vehicle is and moves."""
        self.hold_at((estimate[X], estimate[Y], estimate[Z]), (estimate[DX], estimate[DY], estimate[DZ]))

    def steer(self, velocity_mps, dt_s: float) -> np.ndarray:
        """Move at the commanded velocity (the pilot's), reached within the acceleration limits."""
        self._accelerate(np.asarray(velocity_mps, dtype=float), dt_s)
        self.position_m = self.position_m + self.velocity_mps * dt_s
        self.goal_m = self.position_m.copy()
        return self.velocity_mps.copy()

    def _accelerate(self, desired: np.ndarray, dt_s: float) -> None:
        v = self.velocity_mps
        change = desired[:2] - v[:2]
        size, limit = float(np.hypot(*change)), self.horizontal_accel_mps2 * dt_s
        v[:2] += change if size <= limit else change * (limit / size)
        change_z, limit_z = desired[2] - v[2], self.vertical_accel_mps2 * dt_s
        v[2] += min(max(change_z, -limit_z), limit_z)

    def update(self, dt_s: float) -> np.ndarray:
        """Advance towards the goal; returns the velocity of the reference [m/s]."""
        desired = np.zeros(3)
        horizontal = self.goal_m[:2] - self.position_m[:2]
        distance = float(np.hypot(*horizontal))
        if distance > 1e-9:
            speed = min(self.horizontal_speed_mps, math.sqrt(2.0 * self.horizontal_accel_mps2 * distance))
            desired[:2] = horizontal / distance * min(speed, distance / dt_s)
        vertical = self.goal_m[2] - self.position_m[2]
        speed = min(self.vertical_speed_mps, math.sqrt(2.0 * self.vertical_accel_mps2 * abs(vertical)))
        desired[2] = math.copysign(min(speed, abs(vertical) / dt_s), vertical)
        self._accelerate(desired, dt_s)
        self.position_m = self.position_m + self.velocity_mps * dt_s
        if np.all(np.abs(self.goal_m - self.position_m) < 1e-3) and \
                np.all(np.abs(self.velocity_mps) < max(self.horizontal_accel_mps2, self.vertical_accel_mps2) * dt_s):
            self.position_m, self.velocity_mps = self.goal_m.copy(), np.zeros(3)
        return self.velocity_mps.copy()

    @property
    def arrived(self) -> bool:
        return bool(np.allclose(self.position_m, self.goal_m, atol=1e-6) and not self.velocity_mps.any())


def gnss_setpoint(target: PositionTarget, velocity_mps: np.ndarray, psi_rad: float) -> Setpoint:
    """A GNSS-model setpoint: position and its rate from the target, heading held, level."""
    r = np.zeros(12)
    r[X], r[Y], r[Z] = target.position_m
    r[DX], r[DY], r[DZ] = velocity_mps
    r[PSI] = psi_rad
    return Setpoint("gnss", r)
