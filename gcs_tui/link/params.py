"""Parameters, ground-station side: download with progress, checked edits, set with read-back.

Values travel as floats with a MAV_PARAM_TYPE (the "C cast" encoding ArduPilot and
fcd use).  A value is checked before it is sent: an integer type takes integers in
its type's range; where parameter metadata is loaded (ArduPilot's ``apm.pdef.json``
layout: ``{group: {NAME: {"Range": {"low", "high"}, "Units", "Default", ...}}}``,
which ``fcd params-metadata`` writes for fcd) the value must also lie in the
declared range, and the screen shows the differences from the defaults.
"""

from __future__ import annotations

import asyncio
import json
import math
import struct
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

from pymavlink import mavutil

from gcs_tui.link.errors import LinkError, ParamRefused
from gcs_tui.link.state import char_field, text_of

__all__ = ["ParamEntry", "ParamInfo", "ParamTransfer", "check_param_value", "load_metadata", "INTEGER_RANGES"]

M = mavutil.mavlink
#: Silence that ends a stream of PARAM_VALUE and triggers re-requests of the missing ones [s].
STREAM_GAP_S = 1.0
#: Re-request rounds before a download gives up, and the read-back wait of a set [s].
DOWNLOAD_ROUNDS, SET_TIMEOUT_S, SET_ATTEMPTS = 5, 1.5, 3
#: How long after a refused set the vehicle's reason (STATUSTEXT) is waited for [s].
REASON_WAIT_S = 0.5
#: MAV_PARAM_TYPE -> (low, high) of the integer types.
INTEGER_RANGES = {
    M.MAV_PARAM_TYPE_UINT8: (0, 255), M.MAV_PARAM_TYPE_INT8: (-128, 127),
    M.MAV_PARAM_TYPE_UINT16: (0, 65535), M.MAV_PARAM_TYPE_INT16: (-32768, 32767),
    M.MAV_PARAM_TYPE_UINT32: (0, 2**32 - 1), M.MAV_PARAM_TYPE_INT32: (-2**31, 2**31 - 1),
}
TYPE_NAMES = {k: v.name.replace("MAV_PARAM_TYPE_", "") for k, v in M.enums["MAV_PARAM_TYPE"].items()}


@dataclass(frozen=True)
class ParamInfo:
    """What the metadata says of one parameter."""

    low: float = -math.inf
    high: float = math.inf
    default: float | None = None
    units: str = ""
    description: str = ""


@dataclass(frozen=True)
class ParamEntry:
    """One parameter as the vehicle reported it."""

    name: str
    value: float
    param_type: int
    index: int

    @property
    def type_name(self) -> str:
        return TYPE_NAMES.get(self.param_type, str(self.param_type))

    @property
    def is_integer(self) -> bool:
        return self.param_type in INTEGER_RANGES


def _float32(value: float) -> float:
    return struct.unpack("<f", struct.pack("<f", value))[0]


def load_metadata(path: str | Path) -> dict[str, ParamInfo]:
    """Parameter metadata from ArduPilot's ``apm.pdef.json`` layout or MAVLink's component metadata.

    The first (``fcd params-metadata``) has ranges, units and descriptions; the second
    (``fcd params-metadata --format component``, the file the vehicle serves) defaults too.

    Raises
    ------
    LinkError
        The file is missing or is not such a document (naming the problem).
    """
    try:
        document = json.loads(Path(path).read_text())
    except (OSError, ValueError) as e:
        raise LinkError(f"parameter metadata {path}: {e}") from None
    if not isinstance(document, dict):
        raise LinkError(f"parameter metadata {path}: expected an object of groups")
    if isinstance(document.get("parameters"), list):
        entries = ((p.get("name"), p) for p in document["parameters"] if isinstance(p, dict))
        fields_of = _component_fields
    else:
        entries = ((name, fields) for key, group in document.items() if key != "json" and isinstance(group, dict)
                   for name, fields in group.items() if isinstance(fields, dict))
        fields_of = _pdef_fields
    metadata = {}
    for name, fields in entries:
        try:
            metadata[str(name)] = fields_of(fields)
        except (TypeError, ValueError):
            raise LinkError(f"parameter metadata {path}: {name} has a non-numeric range or default") from None
    return metadata


def _pdef_fields(fields: dict) -> ParamInfo:
    bounds = fields.get("Range") or {}
    default = fields.get("Default")
    return ParamInfo(float(bounds.get("low", -math.inf)), float(bounds.get("high", math.inf)),
                     None if default is None else float(default), str(fields.get("Units", "")),
                     str(fields.get("Description", fields.get("DisplayName", ""))))


def _component_fields(fields: dict) -> ParamInfo:
    default = fields.get("default")
    return ParamInfo(float(fields.get("min", -math.inf)), float(fields.get("max", math.inf)),
                     None if default is None else float(default), str(fields.get("units", "")),
                     str(fields.get("longDesc") or fields.get("shortDesc", "")))


def check_param_value(entry: ParamEntry, text: str, info: ParamInfo | None = None) -> float:
    """The value to send for ``entry`` from the pilot's ``text``.

    Raises
    ------
    ValueError
        Not a number, not an integer for an integer type, outside the type's range
        or outside the metadata's range; the message names the rule.

    Examples
    --------
    >>> e = ParamEntry("FS_GCS_ENABLE", 1.0, M.MAV_PARAM_TYPE_INT8, 0)
    >>> check_param_value(e, "2")
    2.0
    >>> check_param_value(e, "1.5")
    Traceback (most recent call last):
    ...
    ValueError: FS_GCS_ENABLE is INT8: 1.5 is not an integer
    """
    try:
        value = float(text)
    except ValueError:
        raise ValueError(f"{entry.name}: {text!r} is not a number") from None
    if not math.isfinite(value):
        raise ValueError(f"{entry.name}: {text!r} is not a finite number")
    if entry.is_integer:
        low, high = INTEGER_RANGES[entry.param_type]
        if not value.is_integer():
            raise ValueError(f"{entry.name} is {entry.type_name}: {text} is not an integer")
        if not low <= value <= high:
            raise ValueError(f"{entry.name} is {entry.type_name}: {value:g} outside {low}..{high}")
    if info is not None and not info.low <= value <= info.high:
        unit = f" {info.units}" if info.units else ""
        raise ValueError(f"{entry.name} {value:g} outside {info.low:g}..{info.high:g}{unit}")
    return value


class ParamTransfer:
    """PARAM_REQUEST_LIST with gap filling, PARAM_SET with read-back.

    Each vehicle's table is kept apart, so after the connection selects another
    vehicle :attr:`table` is that vehicle's (empty until downloaded), never the
    one downloaded from the vehicle flown before.
    """

    def __init__(self, connection) -> None:
        self.connection = connection
        self._tables: dict[int | None, dict[str, ParamEntry]] = {}

    @property
    def table(self) -> dict[str, ParamEntry]:
        """The target vehicle's parameters by name, as last downloaded or read back."""
        return self._tables.setdefault(self.connection.target_system, {})

    @table.setter
    def table(self, entries: dict[str, ParamEntry]) -> None:
        self._tables[self.connection.target_system] = entries

    async def download(self, progress: Callable[[int, int], None] | None = None) -> dict[str, ParamEntry]:
        """Every parameter, by name; ``progress(received, count)`` as they come."""
        c = self.connection
        target = c.target_system
        by_index: dict[int, ParamEntry] = {}
        count = None
        with c.subscribe("PARAM_VALUE") as values:
            c.send(c.mav.param_request_list_encode(target, 1))
            for _ in range(DOWNLOAD_ROUNDS + 1):
                while count is None or len(by_index) < count:
                    try:
                        m = await values.get(STREAM_GAP_S)
                    except asyncio.TimeoutError:
                        break
                    count = m.param_count
                    if 0 <= m.param_index < count:
                        by_index[m.param_index] = _entry(m)
                        if progress is not None:
                            progress(len(by_index), count)
                if count is not None and len(by_index) >= count:
                    break
                if count is None:
                    c.send(c.mav.param_request_list_encode(target, 1))
                    continue
                for index in sorted(set(range(count)) - set(by_index))[:50]:
                    c.send(c.mav.param_request_read_encode(target, 1, b"", index))
        if count is None or len(by_index) < count:
            raise LinkError(f"parameter download: {len(by_index)} of {count if count is not None else '?'} received")
        # Filed under the vehicle asked, even if the pilot has picked another since.
        table = self._tables[target] = {e.name: e for e in by_index.values()}
        return table

    async def set(self, name: str, value: float) -> ParamEntry:
        """Set ``name`` and return the vehicle's read-back.

        Raises
        ------
        ParamRefused
            The read-back kept another value (the vehicle's STATUSTEXT as the reason).
        LinkError
            No read-back after every attempt, or ``name`` was never downloaded.
        """
        c = self.connection
        target, table = c.target_system, self.table
        entry = table.get(name)
        if entry is None:
            raise LinkError(f"{name}: not a parameter of this vehicle (download the parameters first)")
        reasons: list[str] = []  # fcd sends its reason before the old value, others after it

        def readback_of_name(m) -> bool:
            if m.get_type() == "STATUSTEXT":
                reasons.append(text_of(m))
                return False
            return _name(m) == name

        with c.subscribe("PARAM_VALUE", "STATUSTEXT") as answers:
            for _ in range(SET_ATTEMPTS):
                c.send(c.mav.param_set_encode(target, 1, name.encode(), value, entry.param_type))
                m = await answers.first(readback_of_name, SET_TIMEOUT_S)
                if m is None:
                    continue
                readback = table[name] = _entry(m)
                if readback.value == _float32(value):
                    return readback
                if not reasons:
                    later = await answers.first(lambda m: m.get_type() == "STATUSTEXT", REASON_WAIT_S)
                    reasons.extend([] if later is None else [text_of(later)])
                raise ParamRefused(name, value, readback.value, reasons[-1] if reasons else "")
        raise LinkError(f"{name}: no read-back after {SET_ATTEMPTS} attempts")


def _name(m) -> str:
    return char_field(m.param_id)


def _entry(m) -> ParamEntry:
    return ParamEntry(_name(m), float(m.param_value), int(m.param_type), int(m.param_index))
