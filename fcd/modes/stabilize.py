"""Stabilize (thesis 1.3.2): self-level, attitude from the sticks, heading held, pilot's thrust."""

from __future__ import annotations

import math

import numpy as np

from fcd.modes.base import PHI, PSI, THETA, FlightMode, HeadingHold, ModeInputs, PilotInput, Setpoint
from fcd.params.registry import ParameterSet, declare

__all__ = ["Stabilize", "stick_attitude_rad", "pilot_attitude_reference", "pilot_thrust_n"]

declare("ANGLE_MAX", float, 20.0, "deg", 5.0, 45.0, "Tilt at full roll or pitch stick.")
declare("PILOT_YAW_RATE", float, 60.0, "deg/s", 5.0, 360.0, "Heading rate at full yaw stick.")


def stick_attitude_rad(pilot: PilotInput, params: ParameterSet) -> tuple[float, float]:
    """(theta, phi) for the sticks: +pitch tilts the thrust forward, +roll to the right (phi < 0)."""
    angle_max = math.radians(params["ANGLE_MAX"])
    return pilot.pitch * angle_max, -pilot.roll * angle_max


def pilot_attitude_reference(pilot: PilotInput, heading: HeadingHold, params: ParameterSet,
                             dt_s: float) -> np.ndarray:
    """A reference state (eq. 2.30 order) with the sticks' theta and phi and ``heading``'s psi."""
    r = np.zeros(12)
    r[THETA], r[PHI] = stick_attitude_rad(pilot, params)
    r[PSI] = heading.update(pilot.yaw, math.radians(params["PILOT_YAW_RATE"]), dt_s)
    return r


def pilot_thrust_n(pilot: PilotInput, hover_thrust_n: float) -> float:
    """Total thrust for the throttle stick: 0 -> 0, 0.5 -> hover, 1 -> twice hover."""
    return 2.0 * hover_thrust_n * min(max(pilot.throttle, 0.0), 1.0)


class Stabilize(FlightMode):
    """Attitude references from the pilot (level by default), thrust straight from the throttle.

    The throttle's centre is the hover thrust the core has learned (:mod:`fcd.flight.hover_thrust`).
    """

    name, number, manual_throttle, piloted = "stabilize", 0, True, True

    def __init__(self) -> None:
        super().__init__()
        self.heading = HeadingHold()

    def enter(self, inputs: ModeInputs) -> str | None:
        self.heading = HeadingHold(float(inputs.estimate[PSI]))
        return None

    def update(self, inputs: ModeInputs) -> Setpoint:
        pilot = inputs.pilot
        r = pilot_attitude_reference(pilot, self.heading, inputs.params, inputs.dt_s)
        thrust = pilot_thrust_n(pilot, inputs.hover_thrust_n)
        return Setpoint("stabilize", r, thrust_n=thrust, wants_airborne=pilot.throttle > 0.05)
