"""The hardware boundary: where sensor samples come from and where motor commands go.

SITL (:mod:`sitl.hardware`) and the real drivers implement the same interface,
so the flight core cannot tell them apart (ArduPilot's SITL takes the PWM the
hardware would).  Commands are the thesis's 0..255 motor units; the gateway
driver turns them into pulse widths: :class:`fcd.gateway.driver.GatewayHardware`
sends the motors through the ESC gateway and takes the sensors from a source
(the SITL plant fed by a simulated gateway, in ``fcd run --sitl``).

What only some hardware can do is a typed capability, not an attribute to probe
for: :class:`ReportsSensorFaults` (sensor sources that know their devices' health)
and :class:`KnowsPlantTruth` (SITL's plant, for the flight log).  The loop asks
:func:`has_capability` once per period; the answer is decided once per class.
"""

from __future__ import annotations

import functools
from typing import Protocol, runtime_checkable

import numpy as np

from fcd.messages import PlantTruth, SensorSample

__all__ = ["Hardware", "ReportsSensorFaults", "KnowsPlantTruth", "has_capability"]


class Hardware(Protocol):
    """Sensors in, motors out, one call each per control period."""

    def read(self) -> list[SensorSample]:
        """The samples that arrived since the last call (sensor and battery samples)."""

    def write(self, motor_commands: np.ndarray, armed: bool) -> None:
        """Four commands 0..255; ``armed`` False means every motor stopped, whatever the commands."""

    def now_s(self) -> float:
        """The hardware's clock [s]: simulated time in SITL, the monotonic clock otherwise."""

    def gateway_heard_s(self) -> float:
        """When the ESC gateway last answered [s] (same clock as :meth:`now_s`)."""

    def close(self) -> None:
        """Stop every motor and release the hardware."""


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
