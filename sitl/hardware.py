"""SITL behind the hardware interface (:class:`fcd.flight.hardware.Hardware`).

Each :meth:`SitlHardware.read` advances the plant by one control period with the
commands last written, then returns the sensor samples due meanwhile and, at the
gateway's telemetry rate, a battery sample.  Writing while disarmed stops the
motors, as the gateway does.  ``gateway_alive`` lets a test cut the gateway link,
``failed_sensors`` (a set of sample types) silence sensors.
"""

from __future__ import annotations

import numpy as np

from fcd.capabilities import KnowsPlantTruth
from fcd.messages import BatterySample, SensorSample
from sitl.plant.battery import Battery
from sitl.simulation import Simulation

__all__ = ["SitlHardware", "GATEWAY_TELEMETRY_HZ"]

#: The gateway's telemetry rate (battery samples) [Hz].
GATEWAY_TELEMETRY_HZ = 10.0


class SitlHardware(KnowsPlantTruth):
    """The simulated vehicle (a :class:`~fcd.flight.hardware.Hardware` that knows the plant's truth).

    Parameters
    ----------
    simulation : Simulation
    period_s : float
        The control period: how far each :meth:`read` advances the plant [s].
    battery : Battery, optional
    """

    def __init__(self, simulation: Simulation, period_s: float, battery: Battery | None = None) -> None:
        self.simulation = simulation
        self.period_s = period_s
        self.battery = battery or Battery()
        self.gateway_alive = True
        self.failed_sensors: set[type] = set()
        self._heard_s = simulation.time_s
        self._next_battery_s = simulation.time_s
        self._started = False
        self.commands = np.zeros(4)

    def now_s(self) -> float:
        return self.simulation.time_s

    def truth(self):
        """The plant's truth now (:class:`fcd.messages.PlantTruth`)."""
        return self.simulation.plant.truth()

    def read(self) -> list[SensorSample]:
        sim = self.simulation
        samples = [s for s in sim.advance(self.period_s if self._started else 0.0)
                   if type(s) not in self.failed_sensors]
        self._started = True
        t = sim.time_s
        self.battery.drain(float(np.sum(sim.plant.truth().motor_force_n)), self.period_s)
        if self.gateway_alive:
            self._heard_s = t
            if t >= self._next_battery_s - 1e-9:
                self._next_battery_s = t + 1.0 / GATEWAY_TELEMETRY_HZ
                samples.append(BatterySample(t, self.battery.voltage_v, self.battery.current_a))
        return samples

    def write(self, motor_commands: np.ndarray, armed: bool) -> None:
        if not self.gateway_alive:
            # The gateway never receives it; its own failsafe (protocols/) drops the outputs to the minimum.
            self.simulation.plant.set_motor_commands(np.zeros(4))
            return
        self.commands = np.asarray(motor_commands, dtype=float).copy() if armed else np.zeros(4)
        self.simulation.plant.set_motor_commands(self.commands)

    def gateway_heard_s(self) -> float:
        return self._heard_s

    def close(self) -> None:
        self.commands = np.zeros(4)
        self.simulation.plant.set_motor_commands(self.commands)
