"""Brake: stop as fast as the controller can and hold the point where the vehicle stopped."""

from __future__ import annotations

import numpy as np

from fcd.modes.base import PSI, X, Y, Z, FlightMode, ModeInputs, PositionTarget, Setpoint, gnss_setpoint

__all__ = ["Brake"]


class Brake(FlightMode):
    """Hold the position at entry with a zero velocity reference; the leash bounds the error."""

    name, number, requires_position = "brake", 17, True

    def __init__(self) -> None:
        super().__init__()
        self.target = PositionTarget()
        self.psi_rad = 0.0

    def enter(self, inputs: ModeInputs) -> str | None:
        x = inputs.estimate
        self.target.hold_state(x)
        self.psi_rad = float(x[PSI])
        return None

    def update(self, inputs: ModeInputs) -> Setpoint:
        if inputs.landed:
            x = inputs.estimate
            self.target.hold_state(x)
        setpoint = gnss_setpoint(self.target, np.zeros(3), self.psi_rad)
        setpoint.wants_airborne = not inputs.landed
        return setpoint
