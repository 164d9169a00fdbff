"""Mission items, in the MAV_CMD numbering ground tools use, checked before they are accepted.

The mission is held by the runtime as a list of :class:`MissionItem` with
positions in WGS84 and altitudes relative to home (MAVLink's
MAV_FRAME_GLOBAL_RELATIVE_ALT), the frame QGroundControl plans in.  Item 0 is
home, as ArduPilot stores it, and is never flown.  An item keeps every field
it was given, those the executor does not read included (a take-off's
latitude and longitude, the frame, x, y, z of an item without a position,
autocontinue), so that a download returns what was uploaded.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import IntEnum

__all__ = ["MissionCommand", "MissionItem", "MissionError", "validate_mission", "NAV_COMMANDS"]


class MissionCommand(IntEnum):
    """The supported commands, numbered as MAVLink's MAV_CMD."""

    NAV_WAYPOINT = 16           #: p1 hold [s], p2 acceptance radius [m] (0: WP_RADIUS)
    NAV_LOITER_UNLIM = 17       #: hold at the position until the mission is changed
    NAV_LOITER_TIME = 19        #: p1 hold [s] at the position
    NAV_RETURN_TO_LAUNCH = 20   #: RTL (ends the mission)
    NAV_LAND = 21               #: land at the position (or here when lat = lon = 0)
    NAV_TAKEOFF = 22            #: climb to the item's altitude over the take-off point
    CONDITION_YAW = 115         #: p1 heading [deg, clockwise from North], p3 direction, p4 1 = relative
    DO_JUMP = 177               #: p1 item to jump to, p2 repeat count
    DO_CHANGE_SPEED = 178       #: p2 horizontal speed [m/s]


#: Commands that have a position.
NAV_COMMANDS = {MissionCommand.NAV_WAYPOINT, MissionCommand.NAV_LOITER_UNLIM, MissionCommand.NAV_LOITER_TIME,
                MissionCommand.NAV_LAND}


class MissionError(ValueError):
    """An invalid item: ``seq``, the reason, and the offending field when there is one.

    ``field`` is one of ``command``, ``p1`` .. ``p4``, ``lat_deg``, ``lon_deg``,
    ``alt_rel_m`` or '' (the item as a whole), so that a protocol can name it
    (MAVLink's MISSION_ACK has a result per parameter).
    """

    def __init__(self, seq: int, reason: str, field: str = "") -> None:
        super().__init__(f"mission item {seq}: {reason}")
        self.seq, self.reason, self.field = seq, reason, field


@dataclass(frozen=True)
class MissionItem:
    """One item.

    Attributes
    ----------
    command : MissionCommand
    lat_deg, lon_deg : float
        WGS84 (for position items; a take-off's are kept, not flown).  An item
        without a position keeps here the x and y it was given, unread.
    alt_rel_m : float
        Above home [m] (an item without a position: its z, unread).
    p1, p2, p3, p4 : float
        The command's parameters (:class:`MissionCommand`).
    frame : int or None
        The MAV_FRAME it was given in, kept for the round trip (None: the natural
        one, relative altitude for a position item, else MAV_FRAME_MISSION).
    autocontinue : int
        MAVLink's autocontinue flag as given, kept for the round trip (fcd always continues).
    """

    command: MissionCommand
    lat_deg: float = 0.0
    lon_deg: float = 0.0
    alt_rel_m: float = 0.0
    p1: float = 0.0
    p2: float = 0.0
    p3: float = 0.0
    p4: float = 0.0
    frame: int | None = None
    autocontinue: int = 1


#: Largest altitude above home a mission may ask for [m].
MAX_ALT_REL_M = 500.0


def validate_mission(items: list[MissionItem], max_distance_m: float = 10_000.0, home=None) -> None:
    """Refuse a mission with an item that cannot be flown, naming the first bad item.

    Parameters
    ----------
    items : list of MissionItem
        Item 0 is home and is not flown.
    max_distance_m : float
        Largest distance of a waypoint from home [m] (needs ``home``).
    home : (lat_deg, lon_deg), optional

    Raises
    ------
    MissionError
    """
    for seq, item in enumerate(items):
        try:
            command = MissionCommand(item.command)
        except ValueError:
            raise MissionError(seq, f"command {item.command} is not supported", "command") from None
        for name in ("p1", "p2", "p3", "p4", "lat_deg", "lon_deg", "alt_rel_m"):
            if not math.isfinite(getattr(item, name)):
                raise MissionError(seq, f"{name} is NaN or infinite", name)
        if seq == 0:
            continue
        if command in NAV_COMMANDS or command == MissionCommand.NAV_TAKEOFF:
            if not 0.0 <= item.alt_rel_m <= MAX_ALT_REL_M:
                raise MissionError(seq, f"altitude {item.alt_rel_m:g} m outside 0..{MAX_ALT_REL_M:g} m above home",
                                   "alt_rel_m")
        if command in NAV_COMMANDS and not (command == MissionCommand.NAV_LAND and item.lat_deg == item.lon_deg == 0):
            if not -90.0 <= item.lat_deg <= 90.0 or (item.lat_deg == 0.0 and item.lon_deg == 0.0):
                raise MissionError(seq, f"latitude {item.lat_deg:g} is not a valid WGS84 position", "lat_deg")
            if not -180.0 <= item.lon_deg <= 180.0:
                raise MissionError(seq, f"longitude {item.lon_deg:g} is not a valid WGS84 position", "lon_deg")
            if home is not None and _distance_m(home, (item.lat_deg, item.lon_deg)) > max_distance_m:
                raise MissionError(seq, f"more than {max_distance_m:g} m from home")
        if command == MissionCommand.NAV_TAKEOFF and item.alt_rel_m < 1.0:
            raise MissionError(seq, "take-off altitude below 1 m", "alt_rel_m")
        if command in (MissionCommand.NAV_WAYPOINT, MissionCommand.NAV_LOITER_TIME) and item.p1 < 0:
            raise MissionError(seq, "negative hold time", "p1")
        if command == MissionCommand.NAV_WAYPOINT and item.p2 < 0:
            raise MissionError(seq, "negative acceptance radius", "p2")
        if command == MissionCommand.DO_JUMP:
            if not (float(item.p1).is_integer() and 1 <= item.p1 < len(items) and item.p1 != seq):
                raise MissionError(seq, f"jump target {item.p1:g} is not another item of the mission", "p1")
            if not (float(item.p2).is_integer() and item.p2 >= -1):
                raise MissionError(seq, "repeat count must be a whole number >= -1", "p2")
        if command == MissionCommand.DO_CHANGE_SPEED and not 0.0 < item.p2 <= 20.0:
            raise MissionError(seq, f"speed {item.p2:g} m/s outside 0..20 m/s", "p2")
        if command == MissionCommand.CONDITION_YAW and not -360.0 <= item.p1 <= 360.0:
            raise MissionError(seq, f"heading {item.p1:g} deg outside -360..360", "p1")


def _distance_m(a, b) -> float:
    lat = math.radians((a[0] + b[0]) / 2)
    dn = math.radians(b[0] - a[0]) * 6_371_000.0
    de = math.radians(b[1] - a[1]) * 6_371_000.0 * math.cos(lat)
    return math.hypot(dn, de)
