"""Guided: what ground tools command directly: take off to an altitude, go to a position, hold."""

from __future__ import annotations

import numpy as np

from fcd.modes.base import PositionMode, ModeInputs, Setpoint, gnss_setpoint
from fcd.params.registry import declare

__all__ = ["Guided"]

declare("TKOFF_ALT", float, 2.5, "m", 1.0, 100.0, "Take-off altitude above home when a take-off command names none (0).")


class Guided(PositionMode):
    """Hold on entry; :meth:`takeoff` and :meth:`go_to` move the target at ``WP_SPEED``."""

    name, number = "guided", 4

    def __init__(self) -> None:
        super().__init__()
        self.speed_mps: float | None = None
        self._airborne_requested = False

    def enter(self, inputs: ModeInputs) -> str | None:
        self.hold_here(inputs.estimate)
        self._airborne_requested = not inputs.landed
        return None

    def takeoff(self, altitude_m: float) -> None:
        """Climb straight up to ``altitude_m`` (in the estimate's frame) and hold."""
        self.target.goal_m = np.array([self.target.position_m[0], self.target.position_m[1], altitude_m])
        self._airborne_requested = True

    def go_to(self, position_m, psi_rad: float | None = None) -> None:
        """Fly to ``position_m`` (ENU in the estimate's frame) and hold there."""
        self.target.goal_m = np.array(position_m, dtype=float)
        if psi_rad is not None:
            self.psi_rad = psi_rad
        self._airborne_requested = True

    def update(self, inputs: ModeInputs) -> Setpoint:
        x = inputs.estimate
        self.target.horizontal_speed_mps = self.speed_mps or inputs.params["WP_SPEED"]
        self.target.vertical_speed_mps = inputs.params["WP_SPEED_UP"]
        if inputs.landed and not self._airborne_requested:
            self.target.hold_state(x)
        velocity = self.target.update(inputs.dt_s)
        setpoint = gnss_setpoint(self.target, velocity, self.psi_rad)
        setpoint.wants_airborne = self._airborne_requested
        return setpoint
