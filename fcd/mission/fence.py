"""Geofence and rally items, numbered as MAVLink's MAV_CMD, checked before they are accepted.

The fence list (MAVLink mission_type 1) and the rally list (mission_type 2)
are held as :class:`fcd.mission.items.MissionItem` lists, as ArduCopter stores
them: from seq 0 on, no home item.  Every field stays as it came, so that a
download returns what was uploaded; what a fence item means is in ``p1``
(a polygon's vertex count, a circle's radius) and its latitude and longitude.

A polygon is a run of consecutive vertices of one command, each carrying the
polygon's vertex count in ``p1``: at least 3, the same on every vertex, and the
run exactly that long.  The vehicle must stay inside every inclusion polygon and
circle and outside every exclusion one (:mod:`fcd.flight.fence`).  A rally point
is a position with its altitude above home; RTL goes to the nearest
(:mod:`fcd.modes.rtl`).  A bad item raises :class:`fcd.mission.items.MissionError`
naming the field, so that the protocol answers with the MISSION_ACK result of that
parameter.
"""

from __future__ import annotations

import math
from enum import IntEnum

from fcd.mission.items import MissionError, MissionItem

__all__ = ["FenceCommand", "RallyCommand", "POLYGON_COMMANDS", "CIRCLE_COMMANDS", "check_fence_item",
           "validate_fence", "check_rally_item", "validate_rally"]


class FenceCommand(IntEnum):
    """The fence list's commands, numbered as MAVLink's MAV_CMD_NAV_FENCE_*."""

    RETURN_POINT = 5000               #: where a fixed-wing returns to; kept, not flown by a copter (as ArduCopter)
    POLYGON_VERTEX_INCLUSION = 5001   #: p1 vertex count; stay inside
    POLYGON_VERTEX_EXCLUSION = 5002   #: p1 vertex count; stay outside
    CIRCLE_INCLUSION = 5003           #: p1 radius [m]; stay inside
    CIRCLE_EXCLUSION = 5004           #: p1 radius [m]; stay outside


class RallyCommand(IntEnum):
    """The rally list's one command."""

    RALLY_POINT = 5100                #: a place RTL may return to, altitude above home [m]


POLYGON_COMMANDS = {FenceCommand.POLYGON_VERTEX_INCLUSION, FenceCommand.POLYGON_VERTEX_EXCLUSION}
CIRCLE_COMMANDS = {FenceCommand.CIRCLE_INCLUSION, FenceCommand.CIRCLE_EXCLUSION}


def _check_position(seq: int, item: MissionItem) -> None:
    for name in ("lat_deg", "lon_deg", "alt_rel_m", "p1", "p2", "p3", "p4"):
        if not math.isfinite(getattr(item, name)):
            raise MissionError(seq, f"{name} is NaN or infinite", name)
    if not -90.0 <= item.lat_deg <= 90.0:
        raise MissionError(seq, f"latitude {item.lat_deg:g} is not a valid WGS84 position", "lat_deg")
    if not -180.0 <= item.lon_deg <= 180.0:
        raise MissionError(seq, f"longitude {item.lon_deg:g} is not a valid WGS84 position", "lon_deg")


def check_fence_item(seq: int, item: MissionItem) -> None:
    """The checks one fence item passes alone (command, finite fields, position, count or radius).

    Examples
    --------
    >>> check_fence_item(0, MissionItem(5003, 47.4, 8.5, p1=-5.0))
    Traceback (most recent call last):
    ...
    fcd.mission.items.MissionError: mission item 0: circle radius -5 m is not positive
    """
    try:
        command = FenceCommand(item.command)
    except ValueError:
        raise MissionError(seq, f"command {item.command} is not a fence item (5000..5004)", "command") from None
    _check_position(seq, item)
    if command in POLYGON_COMMANDS and not (float(item.p1).is_integer() and item.p1 >= 3):
        raise MissionError(seq, f"a polygon needs a whole vertex count of at least 3, not {item.p1:g}", "p1")
    if command in CIRCLE_COMMANDS and not item.p1 > 0.0:
        raise MissionError(seq, f"circle radius {item.p1:g} m is not positive", "p1")


def validate_fence(items: list[MissionItem]) -> None:
    """Refuse a fence list with a bad item or polygon, naming the first; raises MissionError.

    Examples
    --------
    >>> square = [MissionItem(5001, 47.0 + dy, 8.0 + dx, p1=4) for dy, dx in ((0, 0), (0, 1e-3), (1e-3, 1e-3))]
    >>> validate_fence(square)
    Traceback (most recent call last):
    ...
    fcd.mission.items.MissionError: mission item 2: the polygon from item 0 has 3 vertices, its items say 4
    """
    start, return_points = None, 0  # start: the first vertex of the polygon being read
    for seq, item in enumerate(items):
        check_fence_item(seq, item)
        if item.command == FenceCommand.RETURN_POINT:
            return_points += 1
            if return_points > 1:
                raise MissionError(seq, "more than one return point")
        if start is not None:
            first = items[start]
            if item.command == first.command and item.p1 == first.p1:
                if seq - start + 1 == first.p1:  # its last vertex
                    start = None
                continue
            raise MissionError(seq, f"the polygon from item {start} has {seq - start} vertices, its items say "
                               f"{first.p1:g}", "p1")
        if item.command in POLYGON_COMMANDS:
            start = seq
    if start is not None:
        raise MissionError(len(items) - 1, f"the polygon from item {start} has {len(items) - start} vertices, "
                           f"its items say {items[start].p1:g}", "p1")


def check_rally_item(seq: int, item: MissionItem) -> None:
    """The checks one rally point passes (command, finite fields, position, altitude within +-32767 m)."""
    if item.command != RallyCommand.RALLY_POINT:
        raise MissionError(seq, f"command {item.command} is not a rally point (5100)", "command")
    _check_position(seq, item)
    if item.lat_deg == 0.0 and item.lon_deg == 0.0:
        raise MissionError(seq, "latitude 0, longitude 0 is not a rally point", "lat_deg")
    if not -32767.0 <= item.alt_rel_m <= 32767.0:  # ArduPilot stores it in an int16
        raise MissionError(seq, f"altitude {item.alt_rel_m:g} m outside -32767..32767 m", "alt_rel_m")


def validate_rally(items: list[MissionItem]) -> None:
    """Refuse a rally list with a bad point, naming the first; raises MissionError."""
    for seq, item in enumerate(items):
        check_rally_item(seq, item)
