"""The hardware boundary: where sensor samples come from and where motor commands go.

SITL (:mod:`sitl.hardware`) and the real drivers implement the same interface,
so the flight core cannot tell them apart (ArduPilot's SITL takes the PWM the
hardware would).  Commands are the thesis's 0..255 motor units; the gateway
driver turns them into pulse widths: :class:`fcd.gateway.driver.GatewayHardware`
sends the motors through the ESC gateway and takes the sensors from a source
(the SITL plant fed by a simulated gateway, in ``fcd run --sitl``).

What only some hardware can do is a typed capability, not an attribute to probe
for (:mod:`fcd.capabilities`): the health of its sensors, the plant's truth in SITL.
"""

from __future__ import annotations

from typing import Protocol

import numpy as np

from fcd.messages import SensorSample

__all__ = ["Hardware"]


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
