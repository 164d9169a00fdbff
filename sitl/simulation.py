"""Plant and sensors stepped together in lockstep: the SITL's hardware side.

:meth:`Simulation.advance` integrates the plant and collects every sensor sample
due on the way, sampling the truth at the integration step where each is due.
The plant runs in chunks up to each due instant, all chunks of one call in one
compiled call (:meth:`sitl.plant.dynamics.Plant.step_recording`), planned by the sensors'
schedules (:meth:`sitl.sensors.suite.SensorSuite.sample_on_grid`): per control period
two compiled calls, and Python only to make the samples.
"""

from __future__ import annotations

from fcd.messages import SensorSample
from sitl.plant.dynamics import Plant
from sitl.sensors.suite import SensorSuite

__all__ = ["Simulation"]


class Simulation:
    """A plant and its sensor suite.

    Parameters
    ----------
    plant : Plant
    sensors : SensorSuite

    Examples
    --------
    >>> from fcd.models.vehicle import VehicleParameters
    >>> sim = Simulation(Plant(VehicleParameters()), SensorSuite("ideal"))
    >>> samples = sim.advance(1.0)
    >>> sum(type(s).__name__ == "GnssSample" for s in samples)
    1
    """

    def __init__(self, plant: Plant, sensors: SensorSuite) -> None:
        self.plant = plant
        self.sensors = sensors

    @property
    def time_s(self) -> float:
        return self.plant.time_s

    def advance(self, duration_s: float) -> list[SensorSample]:
        """Advance by ``duration_s`` (whole plant steps); return the samples due meanwhile.

        A sample due at the current time is taken before stepping and one due at
        the end is left for the next call, so calling ``advance(0.01)`` repeatedly
        samples every due instant exactly once; ``advance(0.0)`` returns what is
        due now.
        """
        plant, sensors = self.plant, self.sensors
        dt = plant.dt_s
        remaining = int(round(duration_s / dt))
        # The sensors plan the due instants (their schedules depend on time only), the plant
        # flies the chunks between them in one compiled call that records the truth at each
        # chunk's start, and the sensors measure from those rows: what stepping to each
        # instant, taking plant.truth() and calling sensors.sample() there did, bit for bit.
        return sensors.sample_on_grid(plant.step_count, dt, remaining, plant.step_recording)
