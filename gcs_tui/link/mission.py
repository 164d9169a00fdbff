"""Waypoints and the mission protocol, ground-station side.

A :class:`Waypoint` is what the pilot edits (latitude, longitude, altitude above
home, hold time); :func:`mission_items` turns a list of them into the items a
vehicle stores, as QGroundControl does: item 0 is home (ArduPilot's convention),
item 1 a take-off to the first waypoint's altitude, then one NAV_WAYPOINT each.
:class:`MissionTransfer` runs upload (MISSION_COUNT, then the vehicle's
MISSION_REQUEST_INT, one MISSION_ITEM_INT each, MISSION_ACK), download and clear,
resending on silence and raising :class:`~gcs_tui.link.errors.MissionError` with
the vehicle's MISSION_RESULT.
"""

from __future__ import annotations

import asyncio
import math
from dataclasses import dataclass
from typing import Callable

from pymavlink import mavutil

from gcs_tui.link.errors import MissionError

__all__ = ["Waypoint", "WaypointError", "validate_waypoint", "mission_items", "waypoints_of", "MissionTransfer",
           "ALTITUDE_RANGE_M", "HOLD_RANGE_S"]

M = mavutil.mavlink
#: Allowed altitude above home [m] and hold time [s] of a waypoint.
ALTITUDE_RANGE_M = (1.0, 120.0)
HOLD_RANGE_S = (0.0, 3600.0)
#: Per-step silence before a resend [s], and resends before giving up.
STEP_TIMEOUT_S, STEP_RETRIES = 1.5, 5
ProgressCallback = Callable[[int, int], None]
_RESULT_NAMES = {k: v.name.replace("MAV_MISSION_", "") for k, v in M.enums["MAV_MISSION_RESULT"].items()}


class WaypointError(ValueError):
    """An invalid waypoint field: ``field`` and the one-line reason."""

    def __init__(self, field: str, reason: str) -> None:
        super().__init__(f"{field}: {reason}")
        self.field, self.reason = field, reason


@dataclass(frozen=True)
class Waypoint:
    """One waypoint: WGS84 degrees, altitude above home [m], hold time [s]."""

    lat_deg: float
    lon_deg: float
    alt_m: float
    hold_s: float = 0.0


def _number(field: str, text, lo: float, hi: float, unit: str) -> float:
    try:
        value = float(text)
    except (TypeError, ValueError):
        raise WaypointError(field, f"{text!r} is not a number") from None
    if not math.isfinite(value) or not lo <= value <= hi:
        raise WaypointError(field, f"{value:g} outside {lo:g}..{hi:g}{unit}")
    return value


def validate_waypoint(lat, lon, alt, hold=0.0) -> Waypoint:
    """A :class:`Waypoint` from the table's texts or numbers.

    Raises
    ------
    WaypointError
        The first invalid field, naming it and the allowed range.

    Examples
    --------
    >>> validate_waypoint("4.6", "-74.1", "10", "0")
    Waypoint(lat_deg=4.6, lon_deg=-74.1, alt_m=10.0, hold_s=0.0)
    >>> validate_waypoint("91", "0", "10")
    Traceback (most recent call last):
    ...
    gcs_tui.link.mission.WaypointError: lat: 91 outside -90..90 deg
    """
    return Waypoint(_number("lat", lat, -90.0, 90.0, " deg"), _number("lon", lon, -180.0, 180.0, " deg"),
                    _number("alt", alt, *ALTITUDE_RANGE_M, " m"), _number("hold", hold, *HOLD_RANGE_S, " s"))


def _item(mav, target: int, seq: int, frame: int, command: int, lat: float = 0.0, lon: float = 0.0, alt: float = 0.0,
          param1: float = 0.0):
    return mav.mission_item_int_encode(target, 1, seq, frame, command, 0, 1, param1, 0.0, 0.0, math.nan,
                                       int(round(lat * 1e7)), int(round(lon * 1e7)), alt, M.MAV_MISSION_TYPE_MISSION)


def mission_items(mav, target: int, waypoints: list[Waypoint], home: tuple[float, float]) -> list:
    """The MISSION_ITEM_INT messages for ``waypoints``: home, take-off, then the waypoints."""
    if not waypoints:
        raise MissionError("no waypoints to upload")
    relative = M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT
    home_lat, home_lon = (0.0, 0.0) if not all(map(math.isfinite, home)) else home
    items = [_item(mav, target, 0, M.MAV_FRAME_GLOBAL_INT, M.MAV_CMD_NAV_WAYPOINT, home_lat, home_lon),
             _item(mav, target, 1, relative, M.MAV_CMD_NAV_TAKEOFF, alt=waypoints[0].alt_m)]
    for i, w in enumerate(waypoints):
        items.append(_item(mav, target, 2 + i, relative, M.MAV_CMD_NAV_WAYPOINT, w.lat_deg, w.lon_deg, w.alt_m,
                           param1=w.hold_s))
    return items


def waypoints_of(items: list) -> list[Waypoint]:
    """The NAV_WAYPOINT items after home, as waypoints (take-off and other commands are not shown)."""
    return [Waypoint(round(m.x * 1e-7, 7), round(m.y * 1e-7, 7), m.z, m.param1) for m in items[1:]
            if m.command == M.MAV_CMD_NAV_WAYPOINT]


class MissionTransfer:
    """The mission protocol over one connection (see the module docstring)."""

    def __init__(self, connection) -> None:
        self.connection = connection

    async def upload(self, waypoints: list[Waypoint], home: tuple[float, float],
                     progress: ProgressCallback | None = None) -> None:
        c = self.connection
        target = c.target_system
        items = mission_items(c.mav, target, waypoints, home)
        count = c.mav.mission_count_encode(target, 1, len(items), M.MAV_MISSION_TYPE_MISSION)
        last_sent, retries, sent = count, 0, set()
        with c.subscribe("MISSION_REQUEST_INT", "MISSION_REQUEST", "MISSION_ACK") as answers:
            c.send(count)
            while True:
                try:
                    m = await answers.get(STEP_TIMEOUT_S)
                except asyncio.TimeoutError:
                    retries += 1
                    if retries > STEP_RETRIES:
                        raise MissionError(f"mission upload: no answer after {STEP_RETRIES} resends "
                                           f"({len(sent)} of {len(items)} items sent)") from None
                    c.send(last_sent)
                    continue
                if getattr(m, "mission_type", 0) != M.MAV_MISSION_TYPE_MISSION:
                    continue
                if m.get_type() == "MISSION_ACK":
                    if m.type == M.MAV_MISSION_ACCEPTED and len(sent) == len(items):
                        return
                    if m.type == M.MAV_MISSION_ACCEPTED:
                        continue  # a late ACK of an earlier transfer
                    raise MissionError(f"mission upload refused: {_RESULT_NAMES.get(m.type, m.type)}", m.type)
                if not 0 <= m.seq < len(items):
                    continue
                retries, last_sent = 0, items[m.seq]
                c.send(last_sent)
                sent.add(m.seq)
                if progress is not None:
                    progress(len(sent), len(items))

    async def download(self, progress: ProgressCallback | None = None) -> list[Waypoint]:
        c = self.connection
        target = c.target_system
        with c.subscribe("MISSION_COUNT", "MISSION_ITEM_INT") as answers:
            count = await self._ask(answers, c.mav.mission_request_list_encode(target, 1, M.MAV_MISSION_TYPE_MISSION),
                                    lambda m: m.get_type() == "MISSION_COUNT", "mission count")
            items = []
            for seq in range(count.count):
                item = await self._ask(answers, c.mav.mission_request_int_encode(target, 1, seq,
                                                                                 M.MAV_MISSION_TYPE_MISSION),
                                       lambda m, seq=seq: m.get_type() == "MISSION_ITEM_INT" and m.seq == seq,
                                       f"mission item {seq}")
                items.append(item)
                if progress is not None:
                    progress(seq + 1, count.count)
            c.send(c.mav.mission_ack_encode(target, 1, M.MAV_MISSION_ACCEPTED, M.MAV_MISSION_TYPE_MISSION))
        return waypoints_of(items)

    async def clear(self) -> None:
        c = self.connection
        target = c.target_system
        with c.subscribe("MISSION_ACK") as answers:
            ack = await self._ask(answers, c.mav.mission_clear_all_encode(target, 1, M.MAV_MISSION_TYPE_MISSION),
                                  lambda m: True, "mission clear")
        if ack.type != M.MAV_MISSION_ACCEPTED:
            raise MissionError(f"mission clear refused: {_RESULT_NAMES.get(ack.type, ack.type)}", ack.type)

    async def _ask(self, answers, request, wanted, what: str):
        for _ in range(STEP_RETRIES + 1):
            self.connection.send(request)
            m = await answers.first(lambda m: getattr(m, "mission_type", 0) == M.MAV_MISSION_TYPE_MISSION and wanted(m),
                                    STEP_TIMEOUT_S)
            if m is not None:
                return m
        raise MissionError(f"{what}: no answer after {STEP_RETRIES + 1} attempts")
