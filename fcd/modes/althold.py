"""Altitude Hold (thesis 1.3.2): Stabilize plus altitude; the throttle stick commands the climb rate."""

from __future__ import annotations

import math

from fcd.modes.base import DZ, PSI, Z, FlightMode, HeadingHold, ModeInputs, PilotInput, Setpoint
from fcd.modes.stabilize import pilot_attitude_reference
from fcd.params.registry import ParameterSet, declare

__all__ = ["AltHold", "climb_rate_mps", "TAKEOFF_THROTTLE"]

declare("PILOT_CLIMB_MAX", float, 1.0, "m/s", 0.1, 5.0, "Climb or descent rate at full throttle stick.")
declare("THR_DZ", float, 0.1, "", 0.0, 0.4, "Dead band of the throttle stick around mid, as a fraction of its travel.")

#: A throttle stick above this takes off from the ground in the altitude and position modes.
TAKEOFF_THROTTLE = 0.6


def climb_rate_mps(pilot: PilotInput, params: ParameterSet) -> float:
    """Climb rate for the throttle stick, with a dead band around mid [m/s]."""
    offset = 2.0 * (pilot.throttle - 0.5)  # -1..1
    band = params["THR_DZ"]
    if abs(offset) <= band:
        return 0.0
    return math.copysign((abs(offset) - band) / (1.0 - band), offset) * params["PILOT_CLIMB_MAX"]


class AltitudeReference:
    """An altitude reference held at entry and moved by the throttle stick.

    Its climb rate follows the stick's within ``vertical_accel_mps2``, and on entry
    it starts from the vehicle's own climb rate and brakes, so the reference never
    asks for a step the vehicle cannot fly.
    """

    def __init__(self, z_m: float = 0.0, rate_mps: float = 0.0, vertical_accel_mps2: float = 1.0) -> None:
        self.z_m, self.rate_mps, self.accel_mps2 = z_m, rate_mps, vertical_accel_mps2

    def update(self, pilot: PilotInput, params: ParameterSet, dt_s: float, landed: bool, z_hat_m: float):
        """Advance one period; returns (z_ref [m], climb rate [m/s], whether to be airborne)."""
        rate = climb_rate_mps(pilot, params)
        if landed:
            self.z_m, self.rate_mps = z_hat_m, 0.0
            if pilot.throttle < TAKEOFF_THROTTLE:
                return self.z_m, 0.0, False
            rate = max(rate, 0.5 * params["PILOT_CLIMB_MAX"])
        step = self.accel_mps2 * dt_s
        self.rate_mps += min(max(rate - self.rate_mps, -step), step)
        self.z_m += self.rate_mps * dt_s
        return self.z_m, self.rate_mps, True


class AltHold(FlightMode):
    """Altitude held at the value on entry; attitude and heading as in Stabilize."""

    name, number, piloted = "althold", 2, True

    def __init__(self) -> None:
        super().__init__()
        self.heading = HeadingHold()
        self.altitude = AltitudeReference()

    def enter(self, inputs: ModeInputs) -> str | None:
        self.heading = HeadingHold(float(inputs.estimate[PSI]))
        self.altitude = AltitudeReference(float(inputs.estimate[Z]), float(inputs.estimate[DZ]))
        return None

    def update(self, inputs: ModeInputs) -> Setpoint:
        pilot = inputs.pilot
        r = pilot_attitude_reference(pilot, self.heading, inputs.params, inputs.dt_s)
        r[Z], r[DZ], airborne = self.altitude.update(pilot, inputs.params, inputs.dt_s, inputs.landed,
                                                     float(inputs.estimate[Z]))
        return Setpoint("althold", r, wants_airborne=airborne)
