"""Brake: stop as fast as the controller can and hold the point where the vehicle stopped."""

from __future__ import annotations

import numpy as np

from fcd.modes.base import PositionMode, ModeInputs, Setpoint, gnss_setpoint

__all__ = ["Brake"]


class Brake(PositionMode):
    """Hold the position at entry with a zero velocity reference; the leash bounds the error."""

    name, number, allows_arming = "brake", 17, False

    def update(self, inputs: ModeInputs) -> Setpoint:
        if inputs.landed:
            self.target.hold_state(inputs.estimate)
        setpoint = gnss_setpoint(self.target, np.zeros(3), self.psi_rad)
        setpoint.wants_airborne = not inputs.landed
        return setpoint
