"""Loiter (thesis 1.3.2): position and altitude held from entry; the sticks move them."""

from __future__ import annotations

import math

import numpy as np

from fcd.modes.althold import AltitudeReference
from fcd.modes.base import DZ, PSI, Z, FlightMode, HeadingHold, ModeInputs, PositionTarget, Setpoint, gnss_setpoint
from fcd.params.registry import declare

__all__ = ["Loiter"]

declare("LOIT_SPEED", float, 2.0, "m/s", 0.1, 10.0, "Horizontal speed at full stick in Loiter.")


class Loiter(FlightMode):
    """Hold where the vehicle is; the pitch and roll sticks move the hold point in the heading's frame."""

    name, number, requires_position, piloted = "loiter", 5, True, True

    def __init__(self) -> None:
        super().__init__()
        self.target = PositionTarget()
        self.heading = HeadingHold()
        self.altitude = AltitudeReference()

    def enter(self, inputs: ModeInputs) -> str | None:
        x = inputs.estimate
        self.target.hold_state(x)
        self.heading = HeadingHold(float(x[PSI]))
        self.altitude = AltitudeReference(float(x[Z]), float(x[DZ]))
        return None

    def update(self, inputs: ModeInputs) -> Setpoint:
        pilot, params, dt = inputs.pilot, inputs.params, inputs.dt_s
        x = inputs.estimate
        psi = self.heading.update(pilot.yaw, math.radians(params["PILOT_YAW_RATE"]), dt)
        z, climb, airborne = self.altitude.update(pilot, params, dt, inputs.landed, float(x[Z]))
        velocity = np.zeros(3)
        if inputs.landed and not airborne:
            self.target.hold_state(x)
        else:
            speed = params["LOIT_SPEED"]
            forward, right = pilot.pitch * speed, pilot.roll * speed
            c, s = math.cos(x[PSI]), math.sin(x[PSI])
            velocity[0] = forward * c + right * s  # body forward is (cos psi, sin psi); right is (sin, -cos)
            velocity[1] = forward * s - right * c
            velocity[2] = climb
            velocity = self.target.steer(velocity, dt)
            self.target.position_m[2] = z
            velocity[2] = climb
            self.target.goal_m = self.target.position_m.copy()
        setpoint = gnss_setpoint(self.target, velocity, psi)
        setpoint.wants_airborne = airborne
        return setpoint
