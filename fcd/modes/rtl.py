"""RTL (thesis 1.3.2): climb to ``RTL_ALT`` if below it, fly home (or to the nearest rally point), wait, descend and land.

Where it returns, as ArduCopter's ``AP_Rally``: to the rally point nearest the
vehicle when RTL begins, or home when home is nearer and ``RALLY_INCL_HOME`` is 1
(or when the nearest rally point is more than ``RALLY_LIMIT_KM`` away and home is
nearer; :func:`return_point`).  A rally point's altitude is kept for the ground
station; the vehicle returns at the RTL altitude and lands there.  With an altitude
fence (``FENCE_ENABLE``, ``FENCE_TYPE`` bit 1) RTL does not climb above
``FENCE_ALT_MAX`` - ``FENCE_MARGIN``, nor descend to it from higher, as ArduCopter's.
"""

from __future__ import annotations

import numpy as np

from fcd.modes.base import X, Y, Z, PositionMode, ModeInputs, Setpoint, gnss_setpoint
from fcd.modes.land import descent_setpoint
from fcd.params.registry import declare

__all__ = ["ReturnToLaunch", "return_point"]

declare("RTL_ALT", float, 15.0, "m", 0.0, 300.0, "Altitude above home RTL climbs to before it flies home.")
declare("RTL_SPEED", float, 0.0, "m/s", 0.0, 20.0, "Horizontal speed of RTL; 0 uses WP_SPEED.")
declare("RTL_LOIT_TIME", float, 2.0, "s", 0.0, 300.0, "Hold over home (or the rally point) before the descent.")
declare("RALLY_INCL_HOME", int, 1, "", 0, 1, "RTL may return home when home is nearer than every rally point (1), "
        "or always goes to the nearest rally point (0).", display_name="Rally includes home",
        values={0: "Rally points only", 1: "Home too"})
declare("RALLY_LIMIT_KM", float, 0.3, "km", 0.0, 100.0, "A nearest rally point further than this goes home instead "
        "when home is nearer (0: no limit).")


def return_point(position_en, home_en, rally_en, include_home: bool, limit_m: float) -> np.ndarray:
    """Where RTL returns to (east, north) [m]: the nearest rally point, or home (ArduCopter's choice).

    Examples
    --------
    >>> return_point((100.0, 0.0), (0.0, 0.0), [np.array([90.0, 0.0])], True, 300.0)
    array([90.,  0.])
    >>> return_point((10.0, 0.0), (0.0, 0.0), [np.array([90.0, 0.0])], True, 300.0)
    array([0., 0.])
    """
    here, home = np.asarray(position_en, dtype=float)[:2], np.asarray(home_en, dtype=float)[:2]
    if not len(rally_en):
        return home.copy()
    nearest = min((np.asarray(r, dtype=float)[:2] for r in rally_en), key=lambda r: float(np.hypot(*(r - here))))
    to_rally, to_home = float(np.hypot(*(nearest - here))), float(np.hypot(*(home - here)))
    if (include_home and to_home < to_rally) or (0.0 < limit_m < to_rally and to_home < to_rally):
        return home.copy()
    return nearest


class ReturnToLaunch(PositionMode):
    """Phases climb -> return -> loiter -> descend; the descent ends at touchdown, disarmed."""

    name, number, allows_arming = "rtl", 6, False
    PHASES = ("climb", "return", "loiter", "descend")

    def __init__(self) -> None:
        super().__init__()
        self.phase = "climb"
        self._loiter_since_s = 0.0
        #: Where this RTL returns to (east, north) [m]: home or a rally point, chosen at entry.
        self.destination_en_m = np.zeros(2)

    def enter(self, inputs: ModeInputs) -> str | None:
        x, params = inputs.estimate, inputs.params
        if inputs.landed:
            return "already landed"
        self.hold_here(x)
        home_z = inputs.home_enu_m[2]
        altitude = home_z + params["RTL_ALT"]
        if params["FENCE_ENABLE"] and params["FENCE_TYPE"] & 1:
            altitude = min(altitude, home_z + params["FENCE_ALT_MAX"] - params["FENCE_MARGIN"])
        self.target.goal_m[2] = max(float(x[Z]), altitude)
        self.destination_en_m = return_point(x[[X, Y]], inputs.home_enu_m, inputs.rally_enu_m,
                                             bool(params["RALLY_INCL_HOME"]), params["RALLY_LIMIT_KM"] * 1000.0)
        self.phase = "climb"
        self.status = self.phase
        return None

    def update(self, inputs: ModeInputs) -> Setpoint:
        params, x = inputs.params, inputs.estimate
        destination = self.destination_en_m
        self.target.horizontal_speed_mps = params["RTL_SPEED"] or params["WP_SPEED"]
        self.target.vertical_speed_mps = params["WP_SPEED_UP"]
        if self.phase == "climb" and self.target.arrived and abs(x[Z] - self.target.goal_m[2]) < 0.5:
            self.phase = "return"
            self.target.goal_m[:2] = destination
        elif self.phase == "return" and self.target.arrived and \
                np.hypot(*(x[[X, Y]] - destination)) < params["WP_RADIUS"]:
            self.phase, self._loiter_since_s = "loiter", inputs.t_s
        elif self.phase == "loiter" and inputs.t_s - self._loiter_since_s >= params["RTL_LOIT_TIME"]:
            self.phase = "descend"
        self.status = self.phase
        if self.phase == "descend":
            return descent_setpoint(self.target, self.psi_rad, inputs)
        velocity = self.target.update(inputs.dt_s)
        return gnss_setpoint(self.target, velocity, self.psi_rad)
