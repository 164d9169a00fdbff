"""Plant and sensors stepped together in lockstep: the SITL's hardware side.

:meth:`Simulation.advance` integrates the plant and collects every sensor sample
due on the way, sampling the truth at the integration step where each is due.
The plant runs in chunks up to the next due sample, so the compiled kernel is
called a few hundred times per simulated second rather than once per step.
"""

from __future__ import annotations

from fcd.messages import SensorSample
from sitl.plant import Plant
from sitl.sensors import SensorSuite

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
        # The schedules depend on time only, so the instants where samples are due (and the
        # chunks of steps between them) are known before the plant moves: plan them, let
        # the plant fly every chunk in one compiled call that records the truth at each
        # chunk's start, then measure.  Per instant this is what stepping to it, taking
        # plant.truth() and calling sensors.sample() did, bit for bit, at a fraction of the cost.
        chunks, instants = sensors.take_due_on_grid(plant.step_count, dt, remaining)
        rows = plant.step_recording(chunks)
        samples: list[SensorSample] = []
        for j, t_s, due in instants:
            samples.extend(sensors.measure(t_s, due, rows[j]))
        return samples
