"""The geofence, as ArduCopter's AC_Fence: which of its limits the vehicle is beyond, period by period.

Pure geometry in the estimate's local frame (ENU metres, :mod:`fcd.geodesy`): the
uploaded fence (:mod:`fcd.mission.fence`) is projected once, when it is accepted,
into polygons and circles of east/north metres, and each period
:meth:`FenceMonitor.check` compares the estimate with them and with the
parameters.  ``FENCE_TYPE`` says which limits count:

====  =================================================================================
bit   limit
====  =================================================================================
1     altitude above home over ``FENCE_ALT_MAX``
2     horizontal distance from home over ``FENCE_RADIUS``
4     the uploaded fence: outside any inclusion polygon or circle, or inside an
      exclusion one (the vehicle must be inside every inclusion zone, as ArduPilot's)
8     altitude above home under ``FENCE_ALT_MIN``; as ArduCopter's floor, only once the
      vehicle has been above it in this flight, and not while it is landing
====  =================================================================================

Nothing is checked while ``FENCE_ENABLE`` is 0.  A breach is reported once when it
begins (the core's STATUSTEXT "Fence breached: ..."), counted and timed for
FENCE_STATUS; its action (``FENCE_ACTION``, :func:`fence_action`) is a failsafe
(:mod:`fcd.flight.failsafe`) that the core carries out in the same period.  As
ArduCopter, a breach more than :data:`GIVE_UP_DISTANCE_M` beyond the fence lands
whatever the action, and a breach that goes on does not act again: a pilot who takes
over may fly back in.  ``FENCE_MARGIN`` keeps RTL under the ceiling
(:mod:`fcd.modes.rtl`) and must be smaller than ``FENCE_RADIUS`` to arm.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from fcd.mission.fence import CIRCLE_COMMANDS, POLYGON_COMMANDS, FenceCommand
from fcd.mission.items import MissionItem
from fcd.flight.response import Response
from fcd.params.registry import ParameterSet, declare

__all__ = ["Polygon", "FenceGeometry", "FenceStatus", "FenceMonitor", "fence_action", "ALT_MAX", "CIRCLE", "POLYGON",
           "ALT_MIN", "ACTIONS", "GIVE_UP_DISTANCE_M"]

#: FENCE_TYPE's bits.
ALT_MAX, CIRCLE, POLYGON, ALT_MIN = 1, 2, 4, 8
#: FENCE_ACTION's values fcd flies, with the response each asks for (None: report only).
ACTIONS = {0: None, 1: Response.RTL, 2: Response.LAND, 4: Response.BRAKE}
#: Beyond the fence by more than this, the vehicle lands whatever FENCE_ACTION says [m] (ArduCopter's).
GIVE_UP_DISTANCE_M = 100.0

declare("FENCE_ENABLE", int, 0, "", 0, 1, "Geofence: 0 off, 1 on (ArduCopter's default: off).",
        values={0: "Disabled", 1: "Enabled"})
declare("FENCE_TYPE", int, ALT_MAX | CIRCLE | POLYGON, "", 0, 15,
        "Limits the fence checks (bitmask): 1 maximum altitude, 2 circle of FENCE_RADIUS about home, "
        "4 the uploaded polygons and circles, 8 minimum altitude.",
        display_name="Fence types", bitmask={0: "Max altitude", 1: "Circle", 2: "Polygon", 3: "Min altitude"})
declare("FENCE_ACTION", int, 1, "", 0, 4,
        "What a breach does: 0 report only, 1 RTL (Land where RTL cannot fly), 2 Land, 4 Brake (Land where "
        "Brake cannot fly). ArduCopter's 3 and 5 (SmartRTL) are refused: fcd has no SmartRTL.",
        display_name="Fence action", values={0: "Report only", 1: "RTL or Land", 2: "Land", 4: "Brake or Land"})
declare("FENCE_ALT_MAX", float, 100.0, "m", 10.0, 1000.0, "Highest altitude above home (FENCE_TYPE bit 1).")
declare("FENCE_ALT_MIN", float, -10.0, "m", -100.0, 100.0, "Lowest altitude above home (FENCE_TYPE bit 8).")
declare("FENCE_RADIUS", float, 300.0, "m", 30.0, 10000.0, "Largest distance from home (FENCE_TYPE bit 2).")
declare("FENCE_MARGIN", float, 2.0, "m", 1.0, 10.0, "Distance kept from the fence: RTL returns this far under "
        "FENCE_ALT_MAX.")


class Polygon:
    """A polygon's edges, taken apart once so that a period's test is a few array operations.

    Parameters
    ----------
    vertices_en : array (n x 2)
        East, north of each vertex [m], in order (closed: the last joins the first).

    Examples
    --------
    >>> square = Polygon([[0.0, 0.0], [10.0, 0.0], [10.0, 10.0], [0.0, 10.0]])
    >>> square.contains(5.0, 5.0), square.contains(15.0, 5.0), square.distance_m(15.0, 5.0)
    (True, False, 5.0)
    """

    def __init__(self, vertices_en) -> None:
        self.vertices_en = np.asarray(vertices_en, dtype=float)
        a, b = self.vertices_en, np.roll(self.vertices_en, 1, axis=0)
        self._ax, self._ay, self._by = a[:, 0], a[:, 1], b[:, 1]
        dy = b[:, 1] - a[:, 1]
        self._slope = np.where(dy != 0.0, (b[:, 0] - a[:, 0]) / np.where(dy != 0.0, dy, 1.0), 0.0)
        self._start, self._edge = b, a - b
        self._length2 = np.where((length2 := np.einsum("ij,ij->i", a - b, a - b)) > 0.0, length2, 1.0)

    def contains(self, x_m: float, y_m: float) -> bool:
        """Whether (east, north) is inside, by ray casting: an odd number of edges cross the ray to the east."""
        crosses = (self._ay > y_m) != (self._by > y_m)
        return bool(np.count_nonzero(crosses & (x_m < self._ax + (y_m - self._ay) * self._slope)) % 2)

    def distance_m(self, x_m: float, y_m: float) -> float:
        """Distance from (east, north) to the nearest edge [m]."""
        ap = np.array([x_m, y_m]) - self._start
        t = np.clip(np.einsum("ij,ij->i", ap, self._edge) / self._length2, 0.0, 1.0)
        nearest = ap - t[:, None] * self._edge
        return float(np.sqrt(np.einsum("ij,ij->i", nearest, nearest).min()))


@dataclass(frozen=True)
class FenceGeometry:
    """The uploaded fence in the estimate's frame: :class:`Polygon` s of east/north vertices [m], circles as
    ((east, north) [m], radius [m]), each with the seq of its first item (how a breach names it)."""

    inclusion_polygons: tuple = ()
    exclusion_polygons: tuple = ()
    inclusion_circles: tuple = ()
    exclusion_circles: tuple = ()

    @classmethod
    def from_items(cls, items: list[MissionItem],
                   to_local: Callable[[float, float], tuple[float, float]]) -> "FenceGeometry":
        """Project a valid fence list with ``to_local`` (lat_deg, lon_deg) -> (east_m, north_m)."""
        found: dict[FenceCommand, list] = {command: [] for command in FenceCommand}
        seq = 0
        while seq < len(items):
            item = items[seq]
            command = FenceCommand(item.command)
            if command in POLYGON_COMMANDS:
                count = int(item.p1)
                vertices = [to_local(v.lat_deg, v.lon_deg) for v in items[seq:seq + count]]
                found[command].append((seq, Polygon(vertices)))
                seq += count
                continue
            if command in CIRCLE_COMMANDS:
                east, north = to_local(item.lat_deg, item.lon_deg)
                found[command].append((seq, ((float(east), float(north)), float(item.p1))))
            seq += 1
        return cls(tuple(found[FenceCommand.POLYGON_VERTEX_INCLUSION]),
                   tuple(found[FenceCommand.POLYGON_VERTEX_EXCLUSION]),
                   tuple(found[FenceCommand.CIRCLE_INCLUSION]), tuple(found[FenceCommand.CIRCLE_EXCLUSION]))

    @property
    def empty(self) -> bool:
        return not (self.inclusion_polygons or self.exclusion_polygons or self.inclusion_circles
                    or self.exclusion_circles)

    def breaches(self, point_en) -> list[tuple[str, float]]:
        """Every zone ``point_en`` violates, as (what, how far into the wrong side [m])."""
        x, y = float(point_en[0]), float(point_en[1])
        found = []
        for seq, polygon in self.inclusion_polygons:
            if not polygon.contains(x, y):
                found.append((f"outside the inclusion polygon of item {seq}", polygon.distance_m(x, y)))
        for seq, polygon in self.exclusion_polygons:
            if polygon.contains(x, y):
                found.append((f"inside the exclusion polygon of item {seq}", polygon.distance_m(x, y)))
        for seq, ((cx, cy), radius) in self.inclusion_circles:
            distance = math.hypot(x - cx, y - cy)
            if distance > radius:
                found.append((f"outside the inclusion circle of item {seq}", distance - radius))
        for seq, ((cx, cy), radius) in self.exclusion_circles:
            distance = math.hypot(x - cx, y - cy)
            if distance < radius:
                found.append((f"inside the exclusion circle of item {seq}", radius - distance))
        return found


@dataclass(frozen=True)
class FenceStatus:
    """The fence in one period (FENCE_STATUS, SYS_STATUS's geofence bits, the pre-arm check).

    Attributes
    ----------
    enabled : bool
        ``FENCE_ENABLE`` is 1.
    breaches : int
        The FENCE_TYPE bits breached now (0: inside).
    breach_count : int
        Breaches since the daemon started (each time the vehicle went from inside to outside).
    breach_time_s : float
        When the last breach began [s, the core's clock] (0: none yet).
    reason : str
        The breach now, named ('' inside).
    outside_m : float
        How far beyond the fence the vehicle is [m] (0 inside).
    """

    enabled: bool = False
    breaches: int = 0
    breach_count: int = 0
    breach_time_s: float = 0.0
    reason: str = ""
    outside_m: float = 0.0


def fence_action(params: ParameterSet, outside_m: float) -> Response | None:
    """What a breach asks for under ``FENCE_ACTION`` (None: report only); Land beyond the give-up distance."""
    response = ACTIONS[params["FENCE_ACTION"]]
    if response is not None and outside_m > GIVE_UP_DISTANCE_M:
        return Response.LAND
    return response


@dataclass
class FenceMonitor:
    """The fence's state across periods: the geometry in force, the breach count, the floor's arming."""

    geometry: FenceGeometry = field(default_factory=FenceGeometry)
    status: FenceStatus = field(default_factory=FenceStatus)
    _above_floor: bool = False

    def reset(self) -> None:
        """A new flight (at disarm): the floor waits again for the vehicle to climb above it."""
        self._above_floor = False

    def check(self, t_s: float, position_enu_m, home_enu_m, params: ParameterSet, position_ok: bool,
              flying: bool, landing: bool) -> FenceStatus:
        """The fence now, from the estimate's position and home (both ENU [m]); kept as :attr:`status`.

        Parameters
        ----------
        position_ok : bool
            The horizontal position is trustworthy (the horizontal limits are checked only then).
        flying : bool
            Armed and in the air (the floor arms once the vehicle has flown above it).
        landing : bool
            Descending to land (the floor is not checked).
        """
        previous = self.status
        if not params["FENCE_ENABLE"]:
            self.status = FenceStatus(False, 0, previous.breach_count, previous.breach_time_s)
            return self.status
        types = params["FENCE_TYPE"]
        x, y, z = (float(v) for v in position_enu_m)
        home_x, home_y, home_z = (float(v) for v in home_enu_m)
        altitude = z - home_z
        found: list[tuple[int, str, float]] = []
        if types & ALT_MAX and altitude > params["FENCE_ALT_MAX"]:
            found.append((ALT_MAX, f"altitude {altitude:.1f} m above FENCE_ALT_MAX {params['FENCE_ALT_MAX']:g} m",
                          altitude - params["FENCE_ALT_MAX"]))
        if flying and altitude > params["FENCE_ALT_MIN"]:
            self._above_floor = True
        if types & ALT_MIN and self._above_floor and not landing and altitude < params["FENCE_ALT_MIN"]:
            found.append((ALT_MIN, f"altitude {altitude:.1f} m below FENCE_ALT_MIN {params['FENCE_ALT_MIN']:g} m",
                          params["FENCE_ALT_MIN"] - altitude))
        if position_ok:
            distance = math.hypot(x - home_x, y - home_y)
            if types & CIRCLE and distance > params["FENCE_RADIUS"]:
                found.append((CIRCLE, f"{distance:.0f} m from home, beyond FENCE_RADIUS {params['FENCE_RADIUS']:g} m",
                              distance - params["FENCE_RADIUS"]))
            if types & POLYGON:
                found.extend((POLYGON, what, depth) for what, depth in self.geometry.breaches((x, y)))
        breaches = 0
        for bit, _, _ in found:
            breaches |= bit
        count, since = previous.breach_count, previous.breach_time_s
        if breaches and not previous.breaches:
            count, since = min(count + 1, 0xFFFF), t_s
        self.status = FenceStatus(True, breaches, count, since, "; ".join(what for _, what, _ in found),
                                  max((depth for _, _, depth in found), default=0.0))
        return self.status

    def prearm_failure(self, params: ParameterSet, position_ok: bool) -> str:
        """Why the fence forbids arming now ('' when it does not), from the last :meth:`check`."""
        if not params["FENCE_ENABLE"]:
            return ""
        types = params["FENCE_TYPE"]
        horizontal = types & CIRCLE or (types & POLYGON and not self.geometry.empty)
        if horizontal and not position_ok:
            return "Fence: enabled, needs a position"
        if types & CIRCLE and params["FENCE_MARGIN"] >= params["FENCE_RADIUS"]:
            return "Fence: FENCE_MARGIN is not smaller than FENCE_RADIUS"
        if types & ALT_MAX and types & ALT_MIN and params["FENCE_ALT_MIN"] >= params["FENCE_ALT_MAX"]:
            return "Fence: FENCE_ALT_MIN is not below FENCE_ALT_MAX"
        if self.status.breaches:
            return f"Fence: vehicle outside the fence: {self.status.reason}"
        return ""
