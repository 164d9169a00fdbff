"""The parameter table: every tunable value, declared beside the code that uses it.

A module declares its parameters at import with :func:`declare` (name of at most
16 characters, as MAVLink's PARAM_VALUE carries, type, default, unit, range and a
description, as PX4's module YAML and ArduPilot's ``AP_Param`` tables do).  One
table then serves the MAVLink parameter protocol, the ground station, the config
file and the docs.  The registry imports none of the declaring modules: the
composition roots collect the whole table (:mod:`fcd.parameter_table`).  :class:`ParameterSet` holds the values of one vehicle and
refuses an unknown name, a wrong type or a value out of range with
:class:`fcd.errors.ParameterError`, naming the parameter and what it allows.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable, Iterator

from fcd.errors import ParameterError

__all__ = ["Parameter", "declare", "declared", "ParameterSet", "NAME_MAX_CHARS"]

#: MAVLink's param_id is 16 characters.
NAME_MAX_CHARS = 16


@dataclass(frozen=True)
class Parameter:
    """One declared parameter.

    Attributes
    ----------
    name : str
        Upper-case, at most 16 characters, unique.
    kind : {float, int}
        Integers travel as MAVLink INT32, floats as REAL32.
    default : float or int
    unit : str
        SI unit, '' for a plain number.
    minimum, maximum : float
        Inclusive range.
    description : str
    group : str
        What a change affects: 'design' re-designs the controllers (physical
        parameters and weights), 'runtime' takes effect at once, 'restart' at the
        next start of the daemon.
    display_name : str
        A short title for ground stations ('' : :attr:`title` makes one of the description).
    values : tuple of (int, str)
        An integer parameter's allowed values and what each means (empty: any in range).
    bitmask : tuple of (int, str)
        An integer bitmask's bits (bit number, meaning); a value may set only these.
    user : {'Standard', 'Advanced'}
        ArduPilot's user level: who should change it.
    increment : float or None
        A ground station's step for the value.
    """

    name: str
    kind: type
    default: float | int
    unit: str
    minimum: float
    maximum: float
    description: str
    group: str = "runtime"
    display_name: str = ""
    values: tuple[tuple[int, str], ...] = ()
    bitmask: tuple[tuple[int, str], ...] = ()
    user: str = "Standard"
    increment: float | None = None

    def check(self, value) -> float | int:
        """``value`` converted to this parameter's type, or :class:`ParameterError`."""
        if isinstance(value, bool):
            raise ParameterError(self.name, value, self.allowed)
        if self.kind is int:
            if isinstance(value, float) and value.is_integer():
                value = int(value)
            if not isinstance(value, int):
                raise ParameterError(self.name, value, self.allowed)
        else:
            if not isinstance(value, (int, float)) or not math.isfinite(value):
                raise ParameterError(self.name, value, self.allowed)
            value = float(value)
        if not self.minimum <= value <= self.maximum:
            raise ParameterError(self.name, value, self.allowed)
        if self.values and value not in dict(self.values):
            raise ParameterError(self.name, value, self.allowed)
        if self.bitmask and value & ~sum(1 << bit for bit, _ in self.bitmask):
            raise ParameterError(self.name, value, self.allowed)
        return value

    @property
    def allowed(self) -> str:
        if self.values:
            return "one of " + ", ".join(f"{v} ({meaning})" for v, meaning in self.values)
        if self.bitmask:
            return "a sum of the bits " + ", ".join(f"{1 << bit} ({meaning})" for bit, meaning in self.bitmask)
        kind = "an integer" if self.kind is int else "a number"
        unit = f" {self.unit}" if self.unit else ""
        return f"{kind} in {self.minimum:g}..{self.maximum:g}{unit}"

    @property
    def title(self) -> str:
        """:attr:`display_name`, or the description's first phrase (up to ':', ';', ' (' or the first full stop).

        Examples
        --------
        >>> Parameter("FS_X", int, 0, "", 0, 2, "Link loss: 0 off, 1 RTL, 2 Land.").title
        'Link loss'
        """
        if self.display_name:
            return self.display_name
        text = self.description
        ends = [i for i in (text.find(": "), text.find("; "), text.find(" ("), text.find(". "), len(text)) if i > 0]
        return text[:min(ends)].rstrip(".")


_TABLE: dict[str, Parameter] = {}


def declare(name: str, kind: type, default, unit: str, minimum: float, maximum: float, description: str,
            group: str = "runtime", *, display_name: str = "", values: dict[int, str] | None = None,
            bitmask: dict[int, str] | None = None, user: str | None = None,
            increment: float | None = None) -> Parameter:
    """Declare a parameter (once per name; declaring the same again returns it).

    ``display_name``, ``values``, ``bitmask``, ``user`` and ``increment`` document it for
    ground stations (:class:`Parameter`); ``values`` and ``bitmask`` also restrict it.  The
    user level defaults to 'Advanced' for the design group (the vehicle's physics and the
    weights), else 'Standard'.

    Examples
    --------
    >>> p = declare("DOC_EXAMPLE", float, 1.5, "m", 0.0, 10.0, "An example.")
    >>> p.check(2), p.allowed
    (2.0, 'a number in 0..10 m')
    >>> declare("DOC_EXAMPLE_ACT", int, 0, "", 0, 2, "An action.", values={0: "Off", 2: "Land"}).allowed
    'one of 0 (Off), 2 (Land)'
    """
    if not (0 < len(name) <= NAME_MAX_CHARS and name == name.upper() and name.replace("_", "").isalnum()):
        raise ValueError(f"parameter name {name!r}: 1..16 upper-case letters, digits and '_'")
    if kind not in (int, float):
        raise ValueError(f"parameter {name}: kind must be int or float")
    if group not in ("runtime", "design", "restart"):
        raise ValueError(f"parameter {name}: group must be runtime, design or restart")
    user = user or ("Advanced" if group == "design" else "Standard")
    if user not in ("Standard", "Advanced"):
        raise ValueError(f"parameter {name}: user must be Standard or Advanced")
    if (values or bitmask) and kind is not int:
        raise ValueError(f"parameter {name}: values and bitmask are for integer parameters")
    if values and not all(minimum <= v <= maximum for v in values):
        raise ValueError(f"parameter {name}: a documented value is outside {minimum:g}..{maximum:g}")
    if bitmask and not all(0 <= bit < 31 for bit in bitmask):
        raise ValueError(f"parameter {name}: bitmask bits are 0..30")
    if increment is not None and not (math.isfinite(increment) and increment > 0):
        raise ValueError(f"parameter {name}: increment must be a positive number")
    parameter = Parameter(name, kind, default, unit, float(minimum), float(maximum), description, group,
                          display_name, tuple(sorted((values or {}).items())),
                          tuple(sorted((bitmask or {}).items())), user, increment)
    parameter.check(default)
    existing = _TABLE.get(name)
    if existing is not None:
        if existing != parameter:
            raise ValueError(f"parameter {name} declared twice with different definitions")
        return existing
    _TABLE[name] = parameter
    return parameter


def declared() -> dict[str, Parameter]:
    """Every parameter declared so far in this process by name, in declaration order.

    The modules this process imported have declared theirs; the vehicle's whole table
    is :func:`fcd.parameter_table.vehicle_table`.
    """
    return dict(_TABLE)


class ParameterSet:
    """The values of every declared parameter for one vehicle.

    Parameters
    ----------
    values : mapping, optional
        Initial values by name (each checked); the rest take their defaults.
    table : dict of str to Parameter, optional
        The declarations it holds (default: :func:`declared`, what this process has
        declared so far; the vehicle's: :func:`fcd.parameter_table.vehicle_parameters`).

    Examples
    --------
    >>> params = ParameterSet(table={"RTL_ALT": Parameter("RTL_ALT", float, 15.0, "m", 0, 300, "RTL altitude.")})
    >>> params["RTL_ALT"]
    15.0
    >>> params.set("RTL_ALT", 2000.0)
    Traceback (most recent call last):
    ...
    fcd.errors.ParameterError: RTL_ALT = 2000.0 is invalid: allowed a number in 0..300 m
    """

    def __init__(self, values: dict | None = None, table: dict[str, Parameter] | None = None) -> None:
        self.table = declared() if table is None else dict(table)
        self._values = {name: p.default for name, p in self.table.items()}
        self._listeners: list[Callable[[str, float | int], None]] = []
        for name, value in (values or {}).items():
            self._values[name] = self.parameter(name).check(value)

    def parameter(self, name: str) -> Parameter:
        """The declaration of ``name``, or :class:`ParameterError` for an unknown name."""
        try:
            return self.table[name]
        except KeyError:
            raise ParameterError("parameter", name, "a declared parameter name") from None

    def __getitem__(self, name: str):
        return self._values[name]

    def __iter__(self) -> Iterator[str]:
        return iter(self._values)

    def __len__(self) -> int:
        return len(self._values)

    def values(self) -> dict[str, float | int]:
        """A copy of every value by name."""
        return dict(self._values)

    def copy(self) -> "ParameterSet":
        """An independent set with the same values and no listeners."""
        return ParameterSet(self.changed_from_defaults(), self.table)

    def changed_from_defaults(self) -> dict[str, float | int]:
        return {n: v for n, v in self._values.items() if v != self.table[n].default}

    def check(self, name: str, value) -> float | int:
        """``value`` as ``name`` would store it, without storing it."""
        return self.parameter(name).check(value)

    def set(self, name: str, value) -> float | int:
        """Check and store one value; listeners hear of it. Returns the stored value."""
        value = self.check(name, value)
        self._values[name] = value
        for listener in self._listeners:
            listener(name, value)
        return value

    def subscribe(self, listener: Callable[[str, float | int], None]) -> None:
        """Call ``listener(name, value)`` after every :meth:`set`."""
        self._listeners.append(listener)
