"""Land: descend at ``LAND_SPEED`` holding position (or attitude without one), disarm at touchdown."""

from __future__ import annotations

from fcd.modes.base import Z, ModeInputs, PositionMode, PositionTarget, Setpoint, gnss_setpoint
from fcd.params.registry import declare

__all__ = ["Land", "DESCENT_LEAD_M", "descent_setpoint"]

declare("LAND_SPEED", float, 0.5, "m/s", 0.1, 2.0, "Descent rate of Land and of RTL's final descent.")

#: How far below the vehicle the descending altitude reference runs [m]: the
#: reference leads by this and no more, so the touchdown is at LAND_SPEED.
DESCENT_LEAD_M = 1.0


def descent_setpoint(target: PositionTarget, psi_rad: float, inputs: ModeInputs) -> Setpoint:
    """Move ``target`` down at ``LAND_SPEED`` over where it is; disarm at touchdown."""
    speed = inputs.params["LAND_SPEED"]
    target.goal_m[2] = target.position_m[2]
    velocity = target.update(inputs.dt_s)  # horizontally: brake to a stop and hold
    target.position_m[2] = max(target.position_m[2] - speed * inputs.dt_s, float(inputs.estimate[Z]) - DESCENT_LEAD_M)
    target.goal_m[2] = target.position_m[2]
    velocity[2] = -speed
    setpoint = gnss_setpoint(target, velocity, psi_rad)
    setpoint.wants_airborne = not inputs.landed
    setpoint.touchdown_disarms = True
    return setpoint


class Land(PositionMode):
    """Descend where the vehicle is; without a position, level in Altitude Hold's model."""

    name, number, requires_position, allows_arming = "land", 9, False, False

    def update(self, inputs: ModeInputs) -> Setpoint:
        setpoint = descent_setpoint(self.target, self.psi_rad, inputs)
        if not inputs.position_ok:
            setpoint.model = "althold"
        return setpoint
