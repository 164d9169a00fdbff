"""The mission executor: turns the item list into a moving position target, item by item.

Pure and period-driven, as the rest of the core: :meth:`MissionExecutor.update`
takes the mode's inputs and returns the setpoint, and says when the mission asks
for RTL or a landing.  Conventions, as ArduCopter's: an item with
``lat = lon = 0`` where a position is optional means "here"; a waypoint is
reached when the estimate is within its acceptance radius (``p2``, or
``WP_RADIUS``), then held ``p1`` seconds; DO_JUMP repeats ``p2`` times
(-1: for ever); the end of the list is followed by RTL, as the thesis's Auto does.
"""

from __future__ import annotations

import math

import numpy as np

from fcd.mission.items import MissionCommand, MissionItem
from fcd.modes.base import PSI, X, Y, Z, ModeInputs, PositionTarget, Setpoint, gnss_setpoint
from fcd.params.registry import declare

__all__ = ["MissionExecutor", "MissionEvent"]

declare("WP_SPEED", float, 1.0, "m/s", 0.1, 20.0, "Horizontal speed between waypoints.")
declare("WP_SPEED_UP", float, 1.0, "m/s", 0.1, 5.0, "Climb rate in missions, take-off and RTL.")
declare("WP_SPEED_DN", float, 0.5, "m/s", 0.1, 5.0, "Descent rate between waypoints.")
declare("WP_RADIUS", float, 0.5, "m", 0.1, 50.0, "Default acceptance radius of a waypoint.")
declare("WP_ALT_ACCEPT", float, 0.5, "m", 0.1, 10.0, "Altitude error within which a take-off is complete.")

#: Heading error within which CONDITION_YAW is complete [rad].
YAW_ACCEPT_RAD = math.radians(5.0)


class MissionEvent:
    """What the executor asks of its mode at the end of an item."""

    NONE, RTL, LAND = "none", "rtl", "land"


class MissionExecutor:
    """Fly ``items`` (item 0 is home and is skipped).

    Parameters
    ----------
    items : list of MissionItem
    start : int
        First item to fly (MISSION_START / DO_SET_MISSION_CURRENT).
    """

    def __init__(self, items: list[MissionItem], start: int = 1) -> None:
        self.items = list(items)
        self.current = max(1, start)
        self.target = PositionTarget()
        self.psi_rad = 0.0
        self.speed_mps: float | None = None
        self._jumps: dict[int, int] = {}
        self._started_item = False
        self._hold_since_s: float | None = None
        self.reached: list[int] = []
        self.event = MissionEvent.NONE

    def begin(self, inputs: ModeInputs) -> None:
        x = inputs.estimate
        self.target.hold_state(x)
        self.psi_rad = float(x[PSI])
        self._started_item = False

    @property
    def finished(self) -> bool:
        return self.current >= len(self.items)

    def _advance(self) -> None:
        self.reached.append(self.current)
        self.current += 1
        self._started_item = False
        self._hold_since_s = None

    def _goal(self, item: MissionItem, inputs: ModeInputs) -> np.ndarray:
        x = inputs.estimate
        if item.lat_deg == 0.0 and item.lon_deg == 0.0:
            east, north = float(x[X]), float(x[Y])
        else:
            east, north = inputs.to_local(item.lat_deg, item.lon_deg)
        return np.array([east, north, inputs.home_enu_m[2] + item.alt_rel_m])

    def update(self, inputs: ModeInputs) -> Setpoint:
        """One period: run instantaneous items, then move the target for the current nav item."""
        params = inputs.params
        self.target.horizontal_speed_mps = self.speed_mps or params["WP_SPEED"]
        for _ in range(len(self.items) + 1):  # instantaneous items, bounded (a jump loop cannot hang)
            if self.finished:
                self.event = MissionEvent.RTL
                break
            item = self.items[self.current]
            command = MissionCommand(item.command)
            if command == MissionCommand.DO_CHANGE_SPEED:
                self.speed_mps = item.p2
                self.target.horizontal_speed_mps = item.p2
                self._advance()
            elif command == MissionCommand.DO_JUMP:
                repeats = int(item.p2)
                done = self._jumps.get(self.current, 0)
                if repeats < 0 or done < repeats:
                    self._jumps[self.current] = done + 1
                    self.reached.append(self.current)
                    self.current = int(item.p1)
                    self._started_item = False
                else:
                    self._advance()
            elif command == MissionCommand.NAV_RETURN_TO_LAUNCH:
                if not self.reached or self.reached[-1] != self.current:
                    self.reached.append(self.current)  # reached when it begins: the mission is done (MAVSDK waits for it)
                self.event = MissionEvent.RTL
                break
            else:
                break
        if self.event == MissionEvent.NONE and not self.finished:
            self._fly(self.items[self.current], inputs)
        velocity = self.target.update(inputs.dt_s)
        setpoint = gnss_setpoint(self.target, velocity, self.psi_rad)
        setpoint.wants_airborne = not (inputs.landed and self.target.position_m[2] <= inputs.estimate[Z] + 0.2)
        return setpoint

    def _fly(self, item: MissionItem, inputs: ModeInputs) -> None:
        params, x = inputs.params, inputs.estimate
        command = MissionCommand(item.command)
        self.target.vertical_speed_mps = params["WP_SPEED_UP"]
        if command == MissionCommand.NAV_TAKEOFF:
            if not self._started_item:
                self.target.hold_state(x)
                self.target.goal_m[2] = inputs.home_enu_m[2] + item.alt_rel_m
                self._started_item = True
            if self.target.arrived and abs(x[Z] - self.target.goal_m[2]) <= params["WP_ALT_ACCEPT"]:
                self._advance()
            return
        if command == MissionCommand.CONDITION_YAW:
            heading = math.radians(item.p1)
            if item.p4 >= 0.5:  # relative: clockwise positive (p3 = -1 turns anticlockwise)
                target = self.psi_rad - (heading if item.p3 >= 0 else -heading)
            else:
                target = math.pi / 2 - heading  # heading clockwise from North -> psi from East
            error = math.remainder(target - self.psi_rad, 2.0 * math.pi)
            step = math.copysign(min(abs(error), math.radians(30.0) * inputs.dt_s), error)
            self.psi_rad += step
            if abs(error) <= YAW_ACCEPT_RAD and abs(math.remainder(target - x[PSI], 2 * math.pi)) <= YAW_ACCEPT_RAD:
                self.psi_rad += error - step
                self._advance()
            return
        if not self._started_item:
            self.target.goal_m = self._goal(item, inputs)
            if self.target.goal_m[2] < self.target.position_m[2]:
                self.target.vertical_speed_mps = params["WP_SPEED_DN"]
            self._started_item = True
        if command == MissionCommand.NAV_LAND:
            self.target.goal_m[2] = self.target.position_m[2]  # arrive at altitude, then land
            if self.target.arrived:
                self.event = MissionEvent.LAND
            return
        if command == MissionCommand.NAV_LOITER_UNLIM:
            return
        radius = item.p2 if command == MissionCommand.NAV_WAYPOINT and item.p2 > 0 else params["WP_RADIUS"]
        if not self.target.arrived or np.linalg.norm(x[[X, Y, Z]] - self.target.goal_m) > radius:
            return
        if self._hold_since_s is None:
            self._hold_since_s = inputs.t_s
        if inputs.t_s - self._hold_since_s >= item.p1:
            self._advance()
