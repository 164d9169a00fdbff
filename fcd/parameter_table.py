"""The vehicle's whole parameter table, collected above the modules that declare it.

Each module declares its parameters beside its code (:func:`fcd.params.registry.declare`),
and the registry only keeps what is declared: it imports none of them, so nothing low
imports what is above it.  The programs that need the whole table, the composition
roots, take it from here: ``fcd run`` (:mod:`fcd.daemon.cli`) for the flight core, the
MAVLink parameter protocol and the store, ``fcd params-metadata`` for ground stations,
the benches and the tests.  The imports below are the one list of the modules that
declare parameters (as ArduPilot's vehicle lists its parameter groups); a test checks
that it misses none.
"""

from __future__ import annotations

# The declaring modules: importing them fills the registry's table.
from fcd.flight import (arming, core, design_parameters, failsafe, fence, hover_thrust, land_detector,  # noqa: F401
                        sensor_front_end)
from fcd.mission import executor  # noqa: F401
from fcd.modes import althold, circle, guided, land, loiter, rtl, stabilize  # noqa: F401
from fcd.params.registry import Parameter, ParameterSet, declared
from fcd.sensors import calibration  # noqa: F401
from fcd.sensors.gnss import stream  # noqa: F401

__all__ = ["vehicle_table", "vehicle_parameters"]


def vehicle_table() -> dict[str, Parameter]:
    """Every parameter of the vehicle by name.

    Examples
    --------
    >>> table = vehicle_table()
    >>> table["RTL_ALT"].unit, "GNSS_LOSS_S" in table
    ('m', True)
    """
    return declared()


def vehicle_parameters(values: dict | None = None) -> ParameterSet:
    """A :class:`~fcd.params.registry.ParameterSet` of the whole :func:`vehicle_table`.

    Parameters
    ----------
    values : mapping, optional
        Initial values by name (each checked); the rest take their defaults.

    Examples
    --------
    >>> vehicle_parameters({"RTL_ALT": 30.0})["RTL_ALT"]
    30.0
    """
    return ParameterSet(values, vehicle_table())
