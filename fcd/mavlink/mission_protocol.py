"""MAVLink's mission protocol, as pure state: items on the wire and the upload session, per mission type.

No sockets, no pymavlink, no asyncio: the endpoint feeds received items and
the time in, and sends what comes out.  Three lists share the protocol, each
described by a :class:`MissionList`: the mission (mission_type 0,
:data:`MISSION`), the geofence (1, :data:`FENCE`) and the rally points (2,
:data:`RALLY`); what follows holds for all three unless it names one.
Conventions, as ArduCopter's:

* the mission's seq 0 is home; it is stored but never flown, and a download
  shows the vehicle's home there (frame GLOBAL, altitude above mean sea level).
  The fence and rally lists have no home item: they start at seq 0;
* mission positions are WGS84 with altitudes relative to home: frames
  GLOBAL_RELATIVE_ALT (3) and GLOBAL_RELATIVE_ALT_INT (6); absolute or terrain
  altitudes are refused with MAV_MISSION_UNSUPPORTED_FRAME.  So are a rally
  point's (ArduPilot's rule); a fence item's altitude is not used, and any
  global frame is taken (MAVProxy sends GLOBAL, QGroundControl and MAVSDK
  relative ones);
* a command a list does not hold is MAV_MISSION_UNSUPPORTED; a fence or rally
  item that fails its checks (:mod:`fcd.mission.fence`: a polygon of fewer
  than 3 vertices or with inconsistent vertex counts, a radius that is not
  positive, a latitude or longitude off the globe) gets the result of the
  offending parameter (INVALID_PARAM1 for counts and radii, INVALID_PARAM5_X,
  INVALID_PARAM6_Y); ArduPilot answers a bad polygon with MAV_MISSION_ERROR after
  the last item, fcd names the parameter;
* an item goes back out of a download as it came in, field by field (frame,
  command, param1..4, x, y, z, autocontinue), as PX4 stores it; ArduPilot's
  own exceptions are kept: seq 0 comes back as the vehicle's home, and NaN in
  param1..param4 means "default" (QGroundControl sends a NaN yaw) and is
  stored as 0, as are NaN x, y, z of an item without a position; NaN in x, y
  or z of a position item is refused;
* the vehicle asks for items in order (MISSION_REQUEST_INT, or legacy
  MISSION_REQUEST once the ground station has answered with a legacy
  MISSION_ITEM), re-asks after :data:`ITEM_RETRY_S` of silence, and gives up
  after :data:`ITEM_RETRIES` re-asks; a duplicate or early item is ignored and
  the expected one asked for again;
* the first bad item ends the upload with its specific MISSION_ACK result, and
  nothing of the stored mission changes; a partial write
  (MISSION_WRITE_PARTIAL_LIST) replaces a range of the stored mission, checked
  as a whole before it is kept.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from enum import IntEnum

from typing import Callable

from fcd.mission.fence import FenceCommand, RallyCommand, check_fence_item, check_rally_item, validate_fence, \
    validate_rally
from fcd.mission.items import NAV_COMMANDS, MissionCommand, MissionError, MissionItem, validate_mission

__all__ = ["MissionResult", "Frame", "WireItem", "MissionRefusal", "MissionList", "MISSION", "FENCE", "RALLY",
           "LISTS", "item_from_wire", "item_to_wire", "home_to_wire", "check_mission", "UploadSession", "RequestItem",
           "Finished", "Failed", "MAX_ITEMS", "ITEM_RETRY_S", "ITEM_RETRIES"]

#: Largest mission, home included.
MAX_ITEMS = 1000
#: Silence after which the vehicle asks again for the item it waits for [s].
ITEM_RETRY_S = 0.5
#: Re-asks for one item before the upload is cancelled.
ITEM_RETRIES = 6


class MissionResult(IntEnum):
    """MAV_MISSION_RESULT."""

    ACCEPTED = 0
    ERROR = 1
    UNSUPPORTED_FRAME = 2
    UNSUPPORTED = 3
    NO_SPACE = 4
    INVALID = 5
    INVALID_PARAM1 = 6
    INVALID_PARAM2 = 7
    INVALID_PARAM3 = 8
    INVALID_PARAM4 = 9
    INVALID_PARAM5_X = 10
    INVALID_PARAM6_Y = 11
    INVALID_PARAM7 = 12
    INVALID_SEQUENCE = 13
    DENIED = 14
    OPERATION_CANCELLED = 15


class Frame(IntEnum):
    """The MAV_FRAME values the mission protocol meets."""

    GLOBAL = 0
    MISSION = 2
    GLOBAL_RELATIVE_ALT = 3
    GLOBAL_INT = 5
    GLOBAL_RELATIVE_ALT_INT = 6
    GLOBAL_TERRAIN_ALT = 10
    GLOBAL_TERRAIN_ALT_INT = 11


_RELATIVE = {Frame.GLOBAL_RELATIVE_ALT, Frame.GLOBAL_RELATIVE_ALT_INT}
#: Commands whose x, y, z are a position (take-off uses only z).
_POSITIONED = NAV_COMMANDS | {MissionCommand.NAV_TAKEOFF}
_FIELD_RESULT = {"command": MissionResult.UNSUPPORTED, "p1": MissionResult.INVALID_PARAM1,
                 "p2": MissionResult.INVALID_PARAM2, "p3": MissionResult.INVALID_PARAM3,
                 "p4": MissionResult.INVALID_PARAM4, "lat_deg": MissionResult.INVALID_PARAM5_X,
                 "lon_deg": MissionResult.INVALID_PARAM6_Y, "alt_rel_m": MissionResult.INVALID_PARAM7,
                 "": MissionResult.INVALID}


@dataclass(frozen=True)
class MissionList:
    """What differs between the lists the protocol carries (MAV_MISSION_TYPE).

    Attributes
    ----------
    mission_type : int
        MAVLink's number for the list.
    name : str
        How refusals and STATUSTEXTs name it.
    home_first : bool
        Item 0 is home (the mission), not an item of the list.
    commands : frozenset of int
        The commands the list holds.
    frames : frozenset of int
        The frames its items may come in (the mission checks its own, per command).
    check_item : callable or None
        ``(seq, item)``: the checks one item passes alone, raising MissionError (None: the mission's own).
    validate : callable
        The whole list's checks, raising MissionError.
    """

    mission_type: int
    name: str
    home_first: bool
    commands: frozenset
    frames: frozenset
    check_item: Callable[[int, MissionItem], None] | None
    validate: Callable[[list[MissionItem]], None]


MISSION = MissionList(0, "mission", True, frozenset(MissionCommand), frozenset(_RELATIVE), None, validate_mission)
FENCE = MissionList(1, "fence", False, frozenset(FenceCommand),
                    frozenset({Frame.GLOBAL, Frame.GLOBAL_INT, *_RELATIVE, Frame.GLOBAL_TERRAIN_ALT,
                               Frame.GLOBAL_TERRAIN_ALT_INT}), check_fence_item, validate_fence)
RALLY = MissionList(2, "rally", False, frozenset(RallyCommand), frozenset(_RELATIVE), check_rally_item,
                    validate_rally)
#: The lists by mission_type.
LISTS = {kind.mission_type: kind for kind in (MISSION, FENCE, RALLY)}


@dataclass(frozen=True)
class WireItem:
    """One MISSION_ITEM_INT (or legacy MISSION_ITEM) with x, y in degrees for global frames."""

    seq: int
    frame: int
    command: int
    p1: float = 0.0
    p2: float = 0.0
    p3: float = 0.0
    p4: float = 0.0
    x_deg: float = 0.0
    y_deg: float = 0.0
    z_m: float = 0.0
    current: int = 0
    autocontinue: int = 1


class MissionRefusal(ValueError):
    """An item or mission refused: the MISSION_ACK ``result``, the item's ``seq`` and the reason."""

    def __init__(self, result: MissionResult, reason: str, seq: int = -1) -> None:
        super().__init__(reason)
        self.result, self.reason, self.seq = MissionResult(result), reason, seq


def _finite_or_default(value: float) -> float:
    return float(value) if math.isfinite(value) else 0.0


def _refusal(error: MissionError, kind: MissionList) -> MissionRefusal:
    reason = str(error) if kind.home_first else f"{kind.name} item {error.seq}: {error.reason}"
    return MissionRefusal(_FIELD_RESULT.get(error.field, MissionResult.INVALID), reason, error.seq)


def _listed_item_from_wire(wire: WireItem, kind: MissionList) -> MissionItem:
    """A fence or rally item: command, frame, then the list's own checks."""
    if wire.command not in kind.commands:
        raise MissionRefusal(MissionResult.UNSUPPORTED, f"item {wire.seq}: command {wire.command} is not a "
                             f"{kind.name} item", wire.seq)
    if wire.frame not in kind.frames:
        raise MissionRefusal(MissionResult.UNSUPPORTED_FRAME, f"item {wire.seq}: frame {wire.frame} is not "
                             f"supported for {kind.name} items", wire.seq)
    # NaN means "default" where the value is not used (p2..p4; a fence item's altitude); p1, x and y are checked.
    z = wire.z_m if kind is RALLY else _finite_or_default(wire.z_m)
    item = MissionItem(wire.command, float(wire.x_deg), float(wire.y_deg), float(z), float(wire.p1),
                       *(_finite_or_default(v) for v in (wire.p2, wire.p3, wire.p4)), frame=int(wire.frame),
                       autocontinue=int(wire.autocontinue))
    try:
        kind.check_item(wire.seq, item)
    except MissionError as error:
        raise _refusal(error, kind) from None
    return item


def item_from_wire(wire: WireItem, kind: MissionList = MISSION) -> MissionItem:
    """The stored item for a received one of list ``kind``; raises :class:`MissionRefusal` with the specific result.

    Examples
    --------
    >>> item_from_wire(WireItem(1, 3, 16, x_deg=47.4, y_deg=8.5, z_m=10.0)).alt_rel_m
    10.0
    >>> item_from_wire(WireItem(1, 0, 16, x_deg=47.4, y_deg=8.5, z_m=410.0))
    Traceback (most recent call last):
    ...
    fcd.mavlink.mission_protocol.MissionRefusal: item 1: frame 0 is not supported: altitudes are relative to home (frame 3 or 6)
    >>> item_from_wire(WireItem(0, 0, 5003, p1=0.0, x_deg=47.4, y_deg=8.5), FENCE).p1
    Traceback (most recent call last):
    ...
    fcd.mavlink.mission_protocol.MissionRefusal: fence item 0: circle radius 0 m is not positive
    """
    if not kind.home_first:
        return _listed_item_from_wire(wire, kind)
    p = [_finite_or_default(v) for v in (wire.p1, wire.p2, wire.p3, wire.p4)]
    if wire.seq == 0:  # home: stored, never flown (its command may be anything a tool puts there)
        return MissionItem(MissionCommand.NAV_WAYPOINT, *(_finite_or_default(v) for v in
                                                           (wire.x_deg, wire.y_deg, wire.z_m)))
    try:
        command = MissionCommand(wire.command)
    except ValueError:
        raise MissionRefusal(MissionResult.UNSUPPORTED, f"item {wire.seq}: command {wire.command} is not supported",
                             wire.seq) from None
    if command in _POSITIONED:
        if wire.frame not in _RELATIVE:
            raise MissionRefusal(MissionResult.UNSUPPORTED_FRAME,
                                 f"item {wire.seq}: frame {wire.frame} is not supported: altitudes are relative "
                                 "to home (frame 3 or 6)", wire.seq)
        for value, result, name in ((wire.x_deg, MissionResult.INVALID_PARAM5_X, "latitude"),
                                    (wire.y_deg, MissionResult.INVALID_PARAM6_Y, "longitude"),
                                    (wire.z_m, MissionResult.INVALID_PARAM7, "altitude")):
            if not math.isfinite(value):
                raise MissionRefusal(result, f"item {wire.seq}: {name} is NaN or infinite", wire.seq)
        position = (float(wire.x_deg), float(wire.y_deg), float(wire.z_m))
    else:
        position = tuple(_finite_or_default(v) for v in (wire.x_deg, wire.y_deg, wire.z_m))
    return MissionItem(command, *position, *p, frame=int(wire.frame), autocontinue=int(wire.autocontinue))


def item_to_wire(seq: int, item: MissionItem, current: bool = False) -> WireItem:
    """The wire form of a stored item (of any list): every field as it was uploaded.

    An item that never came over the wire (``frame`` None) goes out as ArduCopter
    sends one: relative frame for a position, else MAV_FRAME_MISSION.

    Examples
    --------
    >>> wire = WireItem(1, 6, 22, 1.0, 2.0, 3.0, 4.0, 47.4, 8.5, 10.0, 0, 0)
    >>> item_to_wire(1, item_from_wire(wire)) == wire
    True
    """
    command = int(item.command)
    frame = item.frame if item.frame is not None else \
        Frame.MISSION if command in MISSION.commands and command not in _POSITIONED else Frame.GLOBAL_RELATIVE_ALT
    return WireItem(seq, int(frame), command, item.p1, item.p2, item.p3, item.p4, item.lat_deg, item.lon_deg,
                    item.alt_rel_m, int(current), int(item.autocontinue))


def home_to_wire(lat_deg: float, lon_deg: float, alt_amsl_m: float, current: bool = False) -> WireItem:
    """Item 0 of a download: the vehicle's home, altitude above mean sea level."""
    return WireItem(0, int(Frame.GLOBAL), int(MissionCommand.NAV_WAYPOINT), x_deg=lat_deg, y_deg=lon_deg,
                    z_m=alt_amsl_m, current=int(current))


def check_mission(items: list[MissionItem], kind: MissionList = MISSION) -> None:
    """Whole-list checks (jumps, ranges; polygons) with the result of the offending field; raises MissionRefusal."""
    if len(items) > MAX_ITEMS:
        raise MissionRefusal(MissionResult.NO_SPACE, f"at most {MAX_ITEMS} items"
                             + (", home included" if kind.home_first else ""))
    try:
        kind.validate(items)
    except MissionError as error:
        raise _refusal(error, kind) from None


@dataclass(frozen=True)
class RequestItem:
    """Ask the ground station for item ``seq`` (legacy MISSION_REQUEST when ``legacy``)."""

    seq: int
    legacy: bool = False


@dataclass(frozen=True)
class Finished:
    """Every item arrived and passed the per-item checks: the whole mission to check and keep."""

    items: list[MissionItem]
    warnings: list[str] = field(default_factory=list)


@dataclass(frozen=True)
class Failed:
    """The upload ended without changing anything: acknowledge with ``result``."""

    result: MissionResult
    reason: str


class UploadSession:
    """One upload from one ground station.

    Parameters
    ----------
    count : int
        Items to receive (a full upload: seq 0 .. count - 1).
    now_s : float
        The time the upload began [s, any monotonic clock].
    base : list of MissionItem, optional
        The stored mission, for a partial write.
    first : int
        First seq to receive (a partial write's start index; 0 for a full upload).
    kind : MissionList
        The list uploaded (default the mission).

    Examples
    --------
    >>> session = UploadSession(2, now_s=0.0)
    >>> session.first_request()
    RequestItem(seq=0, legacy=False)
    >>> session.on_item(WireItem(0, 0, 16), 0.1)
    RequestItem(seq=1, legacy=False)
    >>> session.on_item(WireItem(1, 3, 16, x_deg=47.4, y_deg=8.5, z_m=10.0), 0.2).items[1].alt_rel_m
    10.0
    """

    def __init__(self, count: int, now_s: float, base: list[MissionItem] | None = None, first: int = 0,
                 kind: MissionList = MISSION) -> None:
        self.kind = kind
        self.count = count
        self.first = first
        self.base = list(base or [])
        self.expected = first
        self.received: list[MissionItem] = []
        self.legacy = False
        self.last_activity_s = now_s
        self.retries = 0
        self.done = False
        self.warnings: list[str] = []

    @classmethod
    def refusal(cls, count: int, first: int = 0, end: int | None = None, stored: int = 0) -> Failed | None:
        """Why an upload of ``count`` items (or a partial write of ``first``..``end``) cannot begin, or None.

        A partial write replaces items ``first``..``end`` of the ``stored`` ones;
        ``end`` may be one past the last stored item (an append).
        """
        if end is None:
            if count < 0:
                return Failed(MissionResult.INVALID, "negative item count")
            if count > MAX_ITEMS:
                return Failed(MissionResult.NO_SPACE, f"{count} items: at most {MAX_ITEMS}, home included")
            return None
        if not (0 <= first <= stored and first <= end <= stored):
            return Failed(MissionResult.INVALID_SEQUENCE,
                          f"partial write {first}..{end} does not fit the stored {stored} items")
        if end + 1 > MAX_ITEMS:
            return Failed(MissionResult.NO_SPACE, f"at most {MAX_ITEMS} items, home included")
        return None

    def first_request(self) -> RequestItem:
        return RequestItem(self.expected, self.legacy)

    def on_item(self, wire: WireItem, now_s: float, legacy: bool = False) -> RequestItem | Finished | Failed | None:
        """An item arrived: ask for the next, finish, fail, or (a duplicate or early one) ask again."""
        if self.done:
            return None
        self.last_activity_s = now_s
        self.legacy = self.legacy or legacy
        if wire.seq != self.expected:
            return RequestItem(self.expected, self.legacy)
        self.retries = 0
        try:
            item = item_from_wire(wire, self.kind)
        except MissionRefusal as refusal:
            self.done = True
            return Failed(refusal.result, refusal.reason)
        if self.kind.home_first and wire.seq == 0 and wire.command == MissionCommand.NAV_TAKEOFF:
            self.warnings.append("item 0 is home and is not flown: its take-off is lost (put it at item 1)")
        self.received.append(item)
        self.expected += 1
        if self.expected < self.first + self.count:
            return RequestItem(self.expected, self.legacy)
        self.done = True
        items = self.received if self.first == 0 else self._merged()
        return Finished(items, list(self.warnings))

    def _merged(self) -> list[MissionItem]:
        end = self.first + len(self.received)
        return self.base[:self.first] + self.received + self.base[end:]

    def on_tick(self, now_s: float) -> RequestItem | Failed | None:
        """Time passed: ask again after silence, or give up."""
        if self.done or now_s - self.last_activity_s < ITEM_RETRY_S:
            return None
        self.last_activity_s = now_s
        self.retries += 1
        if self.retries > ITEM_RETRIES:
            self.done = True
            return Failed(MissionResult.OPERATION_CANCELLED,
                          f"{self.kind.name} upload timed out waiting for item {self.expected}")
        return RequestItem(self.expected, self.legacy)

    def cancel(self) -> Failed:
        """The ground station acknowledged early (it gave up): nothing changes."""
        self.done = True
        return Failed(MissionResult.OPERATION_CANCELLED, f"{self.kind.name} upload cancelled by the ground station")
