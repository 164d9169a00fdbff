"""Optional capabilities of hardware and sensor sources, as typed protocols.

What only some hardware can do is a capability it implements, not an attribute the
loop probes for: :class:`ReportsSensorFaults` (hardware or sources that know their
devices' health) and :class:`KnowsPlantTruth` (SITL's plant, for the flight log).
SITL's hardware and sources (:mod:`sitl.hardware`, :mod:`sitl.gateway.plant`,
:mod:`sitl.sensors.real_paths`), the gateway hardware and the source hub name the ones they
implement.  The loop asks :func:`has_capability` in every period; the answer is
decided once per class.  Below the daemon, the gateway and the sensors alike, as
:mod:`fcd.messages` is.
"""

from __future__ import annotations

import functools
from typing import Protocol, runtime_checkable

from fcd.messages import PlantTruth

__all__ = ["ReportsSensorFaults", "KnowsPlantTruth", "has_capability"]


@runtime_checkable
class ReportsSensorFaults(Protocol):
    """A capability of hardware (or of its sensor source): the health of its sensors, read once per period."""

    def sensor_faults(self) -> dict[str, str]:
        """Unhealthy sensor kinds ('gyro', 'baro', ...) and why: a vanished device, a stuck register."""


@runtime_checkable
class KnowsPlantTruth(Protocol):
    """A capability of simulated hardware (or of its sensor source): the plant's true state."""

    def truth(self) -> PlantTruth | None:
        """The plant's truth now, for the flight log (None where there is no plant to ask)."""


def has_capability(hardware: object, capability: type) -> bool:
    """Whether ``hardware`` (or a sensor source) implements the capability protocol ``capability``.

    Decided from the class, once per class: a runtime-checkable protocol's ``isinstance``
    costs microseconds, too much to pay twice in every control period.

    Examples
    --------
    >>> class Plant:
    ...     def truth(self):
    ...         return None
    >>> has_capability(Plant(), KnowsPlantTruth), has_capability(Plant(), ReportsSensorFaults)
    (True, False)
    """
    return _implements(type(hardware), capability)


@functools.cache
def _implements(kind: type, capability: type) -> bool:
    return issubclass(kind, capability)
