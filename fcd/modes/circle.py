"""Circle (ArduCopter's mode 7): fly round a centre at ``CIRCLE_RADIUS`` and ``CIRCLE_RATE``; DO_ORBIT flies it.

Entered as ArduCopter's Circle, the centre is ``CIRCLE_RADIUS`` ahead of the vehicle, so
the vehicle starts on the circle, facing the centre; a positive ``CIRCLE_RATE`` turns
clockwise seen from above.  MAV_CMD_DO_ORBIT (:meth:`Circle.orbit`, as PX4 answers it)
gives the centre, the radius (its sign the direction: positive clockwise), the tangential
speed and what the heading does; the vehicle then flies to the nearest point of that
circle first.  The angular rate builds up and is capped so that the reference's
acceleration stays within the position target's (1 m/s^2), the altitude is held from
entry (or the orbit's), and the throttle stick climbs and sinks as in Loiter.  A radius of 0
holds the centre, turning on the spot at the rate.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from fcd.modes.althold import AltitudeReference
from fcd.modes.base import (DZ, PSI, X, Y, Z, FlightMode, HeadingHold, ModeInputs, PositionTarget, Setpoint,
                            gnss_setpoint)
from fcd.params.registry import declare

__all__ = ["Circle", "Orbit", "YAW_BEHAVIOURS"]

declare("CIRCLE_RADIUS", float, 10.0, "m", 0.0, 2000.0, "Circle mode's radius.")
declare("CIRCLE_RATE", float, 20.0, "deg/s", -90.0, 90.0,
        "Circle mode's turn rate, positive clockwise seen from above.")

#: MAV_CMD_DO_ORBIT's yaw behaviours (ORBIT_YAW_BEHAVIOUR) this mode flies, by number.
YAW_BEHAVIOURS = {0: "face the centre", 1: "hold the heading at entry", 3: "face along the circle"}
#: Largest acceleration of the circling reference [m/s^2], the position target's.
_ACCEL_MPS2 = PositionTarget.horizontal_accel_mps2


@dataclass(frozen=True)
class Orbit:
    """A circle to fly: centre in the estimate's frame [m], radius [m], rate [rad/s, + clockwise], yaw behaviour."""

    center_enu_m: tuple[float, float, float]
    radius_m: float
    rate_rads: float
    yaw_behaviour: int = 0


class Circle(FlightMode):
    """Circle the centre; :meth:`orbit` before entering gives the circle, otherwise ArduCopter's default."""

    name, number, requires_position = "circle", 7, True

    def __init__(self) -> None:
        super().__init__()
        self.pending: Orbit | None = None
        self.orbit_now: Orbit | None = None
        self.altitude = AltitudeReference()
        self._approach = PositionTarget()
        self._on_circle_target = PositionTarget()  # the reference on the circle, moved each period
        self._angle_rad = 0.0       # where the reference is on the circle, counter-clockwise from east
        self._rate_rads = 0.0       # the reference's angular rate now, counter-clockwise
        self._psi0_rad = 0.0
        self.heading = HeadingHold()
        self._on_circle = False

    def orbit(self, orbit: Orbit) -> None:
        """Fly ``orbit`` from the next entry (or at once, when already circling)."""
        self.pending = orbit

    def enter(self, inputs: ModeInputs) -> str | None:
        x, params = inputs.estimate, inputs.params
        if self.pending is not None:
            orbit, self.pending = self.pending, None
        else:
            radius = params["CIRCLE_RADIUS"]
            ahead = (x[X] + radius * math.cos(x[PSI]), x[Y] + radius * math.sin(x[PSI]), float(x[Z]))
            orbit = Orbit(ahead, radius, math.radians(params["CIRCLE_RATE"]))
        self.orbit_now = orbit
        cx, cy, cz = orbit.center_enu_m
        self.altitude = AltitudeReference(cz, float(x[DZ]))
        self._angle_rad = math.atan2(x[Y] - cy, x[X] - cx) if orbit.radius_m > 0.0 else float(x[PSI])
        self._psi0_rad, self._rate_rads = float(x[PSI]), 0.0
        # The heading turns at least at HeadingHold's 30 deg/s, faster for a faster circle.
        self.heading = HeadingHold(self._psi0_rad, rate_rads=max(math.radians(30.0), 1.5 * abs(orbit.rate_rads)))
        start = self._point(orbit, self._angle_rad)
        self._on_circle = math.hypot(start[0] - x[X], start[1] - x[Y]) < 0.5
        self._approach.hold_state(x)
        self._approach.goal_m = np.array([start[0], start[1], cz])
        return None

    @staticmethod
    def _point(orbit: Orbit, angle_rad: float) -> tuple[float, float]:
        cx, cy, _ = orbit.center_enu_m
        return cx + orbit.radius_m * math.cos(angle_rad), cy + orbit.radius_m * math.sin(angle_rad)

    def update(self, inputs: ModeInputs) -> Setpoint:
        if self.pending is not None:  # a new orbit while circling: start it from here
            self.enter(inputs)
        orbit, dt, x = self.orbit_now, inputs.dt_s, inputs.estimate
        z, climb, airborne = self.altitude.update(inputs.pilot, inputs.params, dt, inputs.landed, float(x[Z]))
        if not self._on_circle:  # fly to the circle first, at the position target's pace, turning to its heading
            self._approach.goal_m[2] = z
            velocity = self._approach.update(dt)
            self._on_circle = self._approach.arrived
            setpoint = gnss_setpoint(self._approach, velocity, self._heading(orbit, dt))
            setpoint.wants_airborne = airborne
            return setpoint
        wanted = -orbit.rate_rads  # clockwise positive -> counter-clockwise angle decreasing
        if orbit.radius_m > 0.0:
            limit = math.sqrt(_ACCEL_MPS2 / orbit.radius_m)
            wanted = min(max(wanted, -limit), limit)
            step = _ACCEL_MPS2 / orbit.radius_m * dt
        else:
            step = math.radians(90.0) * dt  # on the spot: the heading's own ramp
        self._rate_rads += min(max(wanted - self._rate_rads, -step), step)
        self._angle_rad += self._rate_rads * dt
        target = self._on_circle_target
        east, north = self._point(orbit, self._angle_rad)
        target.position_m = np.array([east, north, z])
        r, w = orbit.radius_m, self._rate_rads
        velocity = np.array([-r * w * math.sin(self._angle_rad), r * w * math.cos(self._angle_rad), climb])
        setpoint = gnss_setpoint(target, velocity, self._heading(orbit, dt))
        setpoint.wants_airborne = airborne
        return setpoint

    def _heading(self, orbit: Orbit, dt_s: float) -> float:
        """psi of the yaw behaviour (thesis psi: counter-clockwise from east), reached at the heading's rate."""
        if orbit.yaw_behaviour == 1 or (orbit.radius_m <= 0.0 and orbit.yaw_behaviour != 0):
            wanted = self._psi0_rad
        elif orbit.radius_m <= 0.0:
            wanted = self._angle_rad  # on the spot: the angle is the heading, turning at the rate
        elif orbit.yaw_behaviour == 3:  # along the circle: the way the reference moves
            wanted = self._angle_rad + math.copysign(math.pi / 2.0, -orbit.rate_rads)
        else:
            wanted = self._angle_rad + math.pi  # towards the centre
        self.heading.target_rad = wanted
        return self.heading.update(0.0, 0.0, dt_s)
