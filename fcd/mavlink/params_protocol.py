"""The parameter table as MAVLink's parameter protocol shows it: names, indices, types, encodings.

Pure: no sockets, no pymavlink, no asyncio; the endpoint turns its answers into
PARAM_VALUE messages and sends them.  The wire table is built once from the
declared parameters (:mod:`fcd.parameter_table`), so indices are stable for the
life of the process and the same on every start of the same release:

* every declared parameter in the order of its name (declaration order would
  depend on which module a process imported first), under its own name, except
  where a ground tool expects ArduCopter's name and unit for the same quantity
  (``RTL_ALT`` in cm, ``FS_GCS_ENABLE`` with ArduCopter's action numbers): then
  the wire shows ArduCopter's view at the parameter's index;
* then the names the tools look for that we hold under another name or unit
  (``WPNAV_SPEED`` cm/s is ``WP_SPEED`` m/s, ``PILOT_TKOFF_ALT`` cm is
  ``TKOFF_ALT`` m, ``FRAME_TYPE`` is ``FRAME`` in ArduCopter's numbering);
* then constants that describe the vehicle and cannot be set over MAVLink
  (``FRAME_CLASS`` 1, a quadrotor, so QGroundControl shows a configured frame;
  ``SYSID_THISMAV``, set by the config's ``links.sysid``).

Encoding is ArduPilot's "C cast" (MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT): an
integer parameter travels as the float of its value with param_type INT8, INT16
or INT32 by its range, a float as REAL32.  Byte-wise encoding is never used.
"""

from __future__ import annotations

import math
import struct
from dataclasses import dataclass
from typing import Callable

from fcd.errors import ParameterError
from fcd.params.registry import Parameter

__all__ = ["ParamType", "ParamValue", "ParamRefusal", "WireParam", "ParamTable", "NAME_MAX_CHARS",
           "float32"]

#: param_id is 16 characters, NUL-padded (no terminator when all 16 are used).
NAME_MAX_CHARS = 16


class ParamType:
    """MAV_PARAM_TYPE numbers used on the wire."""

    INT8, INT16, INT32, REAL32 = 2, 4, 6, 9


def float32(value: float) -> float:
    """``value`` rounded to the nearest IEEE single, as the wire carries it."""
    return struct.unpack("<f", struct.pack("<f", value))[0]


def _shortest_decimal(value32: float) -> float:
    # The shortest decimal that rounds to the same single: a GCS that sends 1.1 stores 1.1, not 1.100000023841858.
    for digits in range(1, 10):
        candidate = float(f"{value32:.{digits}g}")
        if float32(candidate) == value32:
            return candidate
    return value32


@dataclass(frozen=True)
class ParamValue:
    """One PARAM_VALUE's content."""

    name: str
    value: float
    param_type: int
    count: int
    index: int


#: MAV_PARAM_TYPE -> (the packed format's type, its struct format).
_PACKED_TYPES = {ParamType.INT8: (1, "b"), ParamType.INT16: (2, "h"), ParamType.INT32: (3, "i"),
                 ParamType.REAL32: (4, "f")}


class ParamRefusal(ValueError):
    """A PARAM_SET that cannot be applied: the one-line reason for the STATUSTEXT."""


@dataclass(frozen=True)
class WireParam:
    """One entry of the wire table.

    Attributes
    ----------
    name : str
        The wire name (at most 16 characters).
    internal : str or None
        The declared parameter behind it; None for a constant.
    param_type : int
        :class:`ParamType`.
    to_wire : callable
        Internal value -> wire value.
    from_wire : callable
        Wire value -> internal value; raises :class:`ParamRefusal`.
    read_only : str
        Empty, or why a set is refused.
    constant : float
        The value of a constant entry.
    unit : str
        The wire value's unit.
    """

    name: str
    internal: str | None
    param_type: int
    to_wire: Callable[[float], float]
    from_wire: Callable[[float], float]
    read_only: str = ""
    constant: float = 0.0
    unit: str = ""


def _int_type(lo: float, hi: float) -> int:
    if -128 <= lo and hi <= 127:
        return ParamType.INT8
    if -32768 <= lo and hi <= 32767:
        return ParamType.INT16
    return ParamType.INT32


def _identity(value):
    return value


def _scaled(factor: float) -> tuple[Callable, Callable]:
    return (lambda v: v * factor), (lambda w: w / factor)


def _mapped(name: str, to_wire: dict[int, int]) -> tuple[Callable, Callable]:
    from_wire = {w: i for i, w in to_wire.items()}

    def decode(w):
        if w not in from_wire:
            allowed = ", ".join(str(k) for k in sorted(from_wire))
            raise ParamRefusal(f"{name} {w:g} is not supported: one of {allowed}")
        return from_wire[w]

    return (lambda v: to_wire[int(v)]), decode


#: Wire name -> (declared parameter, to_wire, from_wire, read-only reason, wire unit) for ArduCopter's names.
def _aliases() -> dict[str, tuple]:
    return {
        # ArduCopter's RTL_ALT is in cm; ours in m.
        "RTL_ALT": ("RTL_ALT", *_scaled(100.0), "", "cm"),
        # ArduCopter: 0 off, 1 RTL, 5 Land; ours: 0 off, 1 RTL, 2 Land.
        "FS_GCS_ENABLE": ("FS_GCS_ENABLE", *_mapped("FS_GCS_ENABLE", {0: 0, 1: 1, 2: 5}), "", ""),
        "WPNAV_SPEED": ("WP_SPEED", *_scaled(100.0), "", "cm/s"),
        "PILOT_TKOFF_ALT": ("TKOFF_ALT", *_scaled(100.0), "", "cm"),
        "CIRCLE_RADIUS": ("CIRCLE_RADIUS", *_scaled(100.0), "", "cm"),
        # ArduCopter's FRAME_TYPE: 0 plus, 1 X; our FRAME: 0 X, 1 plus.
        "FRAME_TYPE": ("FRAME", lambda v: 1 - int(v), lambda w: 1 - int(w),
                       "the frame is set by vehicle.frame in the config", ""),
    }


#: ArduCopter's FRAME_CLASS of a quadrotor.
FRAME_CLASS_QUAD = 1


class ParamTable:
    """The wire table over a parameter table.

    Parameters
    ----------
    table : dict of str to Parameter
        The declared parameters (the vehicle's: :func:`fcd.parameter_table.vehicle_table`).
    system_id : int
        Shown as ``SYSID_THISMAV``.

    Examples
    --------
    >>> from fcd.parameter_table import vehicle_table
    >>> wire = ParamTable(vehicle_table(), system_id=1)
    >>> wire.value(wire.index_of("RTL_ALT"), {"RTL_ALT": 15.0}).value
    1500.0
    >>> wire.decode_set("WPNAV_SPEED", 250.0)
    ('WP_SPEED', 2.5)
    """

    def __init__(self, table: dict[str, Parameter], system_id: int = 1) -> None:
        aliases = _aliases()
        entries: list[WireParam] = []
        shadowed = {alias[0] for name, alias in aliases.items() if name == alias[0]}
        for name, p in sorted(table.items()):
            if name in shadowed:
                entries.append(self._entry(name, p, *aliases[name][1:]))
            else:
                entries.append(self._entry(name, p, _identity, _identity, "", p.unit))
        for name, (internal, *codec) in aliases.items():
            if name not in table and internal in table:
                entries.append(self._entry(name, table[internal], *codec))
        entries.append(WireParam("FRAME_CLASS", None, ParamType.INT8, _identity, _identity,
                                 "this vehicle is a quadrotor (FRAME_CLASS 1)", FRAME_CLASS_QUAD))
        entries.append(WireParam("SYSID_THISMAV", None, ParamType.INT16, _identity, _identity,
                                 "the system id is set by links.sysid in the config", system_id))
        self.entries = entries
        self.table = table
        self._index = {e.name: i for i, e in enumerate(entries)}
        if len(self._index) != len(entries) or any(len(e.name) > NAME_MAX_CHARS for e in entries):
            raise ValueError("wire parameter names must be unique and at most 16 characters")

    @staticmethod
    def _entry(name: str, p: Parameter, to_wire, from_wire, read_only: str, unit: str) -> WireParam:
        if p.kind is int:
            lo, hi = int(p.minimum), int(p.maximum)
            wire_values = [to_wire(v) for v in range(lo, hi + 1)] if hi - lo < 64 else [to_wire(lo), to_wire(hi)]
            kind = _int_type(min(wire_values), max(wire_values))
        else:
            kind = ParamType.REAL32
        return WireParam(name, p.name, kind, to_wire, from_wire, read_only, unit=unit)

    def __len__(self) -> int:
        return len(self.entries)

    def index_of(self, name: str) -> int | None:
        """The index of wire name ``name``, or None."""
        return self._index.get(name)

    def value(self, index: int, values: dict) -> ParamValue:
        """PARAM_VALUE for entry ``index`` given the declared parameters' ``values``."""
        entry = self.entries[index]
        if entry.internal is None:
            wire = float(entry.constant)
        else:
            wire = float(entry.to_wire(values[entry.internal]))
        return ParamValue(entry.name, float32(wire), entry.param_type, len(self.entries), index)

    def values(self, values: dict) -> list[ParamValue]:
        """Every PARAM_VALUE, in index order."""
        return [self.value(i, values) for i in range(len(self.entries))]

    def packed(self, values: dict, with_defaults: bool = False) -> bytes:
        """Every parameter in ArduPilot's packed format, the file ``@PARAM/param.pck`` it serves over FTP.

        A header (magic 0x671b, or 0x671c ``with_defaults``; the count twice), then per
        parameter: its type (1 int8, 2 int16, 3 int32, 4 float) with, in the upper
        nibble, flag 1 when a default follows; the length of its name's new part - 1 and
        the length it shares with the previous name, a nibble each; the new part; the
        value (little-endian); the default, where it differs from the value.

        Examples
        --------
        >>> from fcd.parameter_table import vehicle_parameters
        >>> params = vehicle_parameters()
        >>> wire = ParamTable(params.table)
        >>> data = wire.packed(params.values())
        >>> struct.unpack("<HHH", data[:6]) == (0x671b, len(wire), len(wire))
        True
        """
        entries = sorted(self.values(values), key=lambda v: v.name)
        defaults = self.defaults() if with_defaults else {}
        out = bytearray(struct.pack("<HHH", 0x671C if with_defaults else 0x671B, len(entries), len(entries)))
        previous = b""
        for entry in entries:
            name = entry.name.encode()
            common = 0
            while common < min(len(name) - 1, len(previous), 15) and name[common] == previous[common]:
                common += 1
            kind, fmt = _PACKED_TYPES[entry.param_type]
            value = int(entry.value) if fmt != "f" else entry.value
            default = defaults.get(entry.name)
            has_default = with_defaults and default is not None and default != entry.value
            out += bytes([kind | (0x10 if has_default else 0), (len(name) - common - 1) << 4 | common])
            out += name[common:] + struct.pack("<" + fmt, value)
            if has_default:
                out += struct.pack("<" + fmt, int(default) if fmt != "f" else default)
            previous = name
        return bytes(out)

    def defaults(self) -> dict[str, float]:
        """Each wire parameter's default, as the wire carries it."""
        return {e.name: float32(float(e.constant if e.internal is None else e.to_wire(self.table[e.internal].default)))
                for e in self.entries}

    def decode_set(self, name: str, wire_value: float) -> tuple[str, float | int]:
        """(declared name, value) a PARAM_SET of ``name`` to ``wire_value`` asks for.

        Raises
        ------
        ParamRefusal
            Unknown name, read-only entry, non-finite value, non-integer value of
            an integer parameter, a value the alias cannot map, or a value out of
            range (in the wire's unit).
        """
        index = self._index.get(name)
        if index is None:
            raise ParamRefusal(f"{name}: no such parameter")
        entry = self.entries[index]
        if not math.isfinite(wire_value):
            raise ParamRefusal(f"{name}: value must be a finite number")
        if entry.read_only:
            raise ParamRefusal(f"{name} is read-only: {entry.read_only}")
        if entry.param_type != ParamType.REAL32:
            if not float(wire_value).is_integer():
                raise ParamRefusal(f"{name} must be an integer, got {wire_value:g}")
            value = int(entry.from_wire(int(wire_value)))
        else:
            value = _shortest_decimal_double(entry.from_wire(_shortest_decimal(float32(wire_value))))
        p = self.table[entry.internal]
        if not p.minimum <= value <= p.maximum:
            low, high = self.wire_range(entry)
            unit = f" {entry.unit}" if entry.unit else ""
            raise ParamRefusal(f"{name} {wire_value:g} refused: allowed {low:g}..{high:g}{unit}")
        try:
            p.check(value)  # its documented values or bits
        except ParameterError:
            raise ParamRefusal(f"{name} {wire_value:g} refused: allowed {p.allowed}") from None
        return entry.internal, value

    def wire_range(self, entry: WireParam) -> tuple[float, float]:
        """The range of a declared parameter's wire entry, in the wire's unit (low, high)."""
        p = self.table[entry.internal]
        low, high = sorted((entry.to_wire(p.minimum), entry.to_wire(p.maximum)))
        return float(low), float(high)


def _shortest_decimal_double(value: float) -> float:
    # After a scale (cm -> m) keep a short decimal: 250 cm/s is 2.5 m/s, not 2.5000000000000004.
    return float(f"{value:.9g}")
