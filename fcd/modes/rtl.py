"""RTL (thesis 1.3.2): climb to ``RTL_ALT`` if below it, fly home, wait, descend and land, holding position."""

from __future__ import annotations

import numpy as np

from fcd.modes.base import X, Y, Z, PositionMode, ModeInputs, Setpoint, gnss_setpoint
from fcd.modes.land import descent_setpoint
from fcd.params.registry import declare

__all__ = ["ReturnToLaunch"]

declare("RTL_ALT", float, 15.0, "m", 0.0, 300.0, "Altitude above home RTL climbs to before it flies home.")
declare("RTL_SPEED", float, 0.0, "m/s", 0.0, 20.0, "Horizontal speed of RTL; 0 uses WP_SPEED.")
declare("RTL_LOIT_TIME", float, 2.0, "s", 0.0, 300.0, "Hold over home before the descent.")


class ReturnToLaunch(PositionMode):
    """Phases climb -> return -> loiter -> descend; the descent ends at touchdown, disarmed."""

    name, number = "rtl", 6
    PHASES = ("climb", "return", "loiter", "descend")

    def __init__(self) -> None:
        super().__init__()
        self.phase = "climb"
        self._loiter_since_s = 0.0

    def enter(self, inputs: ModeInputs) -> str | None:
        x = inputs.estimate
        if inputs.landed:
            return "already landed"
        self.hold_here(x)
        altitude = max(float(x[Z]), inputs.home_enu_m[2] + inputs.params["RTL_ALT"])
        self.target.goal_m[2] = altitude
        self.phase = "climb"
        self.status = self.phase
        return None

    def update(self, inputs: ModeInputs) -> Setpoint:
        params, x = inputs.params, inputs.estimate
        home = inputs.home_enu_m
        self.target.horizontal_speed_mps = params["RTL_SPEED"] or params["WP_SPEED"]
        self.target.vertical_speed_mps = params["WP_SPEED_UP"]
        if self.phase == "climb" and self.target.arrived and abs(x[Z] - self.target.goal_m[2]) < 0.5:
            self.phase = "return"
            self.target.goal_m[:2] = home[:2]
        elif self.phase == "return" and self.target.arrived and np.hypot(*(x[[X, Y]] - home[:2])) < params["WP_RADIUS"]:
            self.phase, self._loiter_since_s = "loiter", inputs.t_s
        elif self.phase == "loiter" and inputs.t_s - self._loiter_since_s >= params["RTL_LOIT_TIME"]:
            self.phase = "descend"
        self.status = self.phase
        if self.phase == "descend":
            return descent_setpoint(self.target, self.psi_rad, inputs)
        velocity = self.target.update(inputs.dt_s)
        return gnss_setpoint(self.target, velocity, self.psi_rad)
