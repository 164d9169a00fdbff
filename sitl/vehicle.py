"""A simulated vehicle for the daemon: plant, sensors and battery behind the hardware interface.

:func:`make_sitl_vehicle` builds what ``fcd run --sitl`` flies and what the
daemon's tests fly in simulated time; :func:`fly` runs the daemon's own period
(:func:`fcd.daemon.period.run_period`) in lockstep until a condition holds.
"""

from __future__ import annotations

from typing import Callable

from fcd.daemon.core import CoreOutput, FlightCore
from fcd.daemon.period import run_period
from fcd.geodesy.projection import HomeLocation, THESIS_HOME
from fcd.models.vehicle import VehicleParameters
from sitl.disturbances import Disturbances
from sitl.hardware import SitlHardware
from sitl.plant import Plant, PlantConfig
from sitl.sensors import SensorSuite
from sitl.simulation import Simulation

__all__ = ["make_sitl_vehicle", "fly"]


def make_sitl_vehicle(vehicle: VehicleParameters, period_s: float, noise: str = "ideal", seed: int = 0,
                      home: HomeLocation = THESIS_HOME, disturbances: Disturbances | None = None,
                      initial_state=None) -> SitlHardware:
    """The simulated hardware for ``vehicle``, on the ground at ``home`` unless ``initial_state`` says otherwise."""
    plant = Plant(vehicle, PlantConfig(disturbances=disturbances or Disturbances()), initial_state)
    return SitlHardware(Simulation(plant, SensorSuite(noise, home=home, seed=seed)), period_s)


def fly(core: FlightCore, hardware: SitlHardware, seconds: float,
        until: Callable[[CoreOutput], bool] | None = None) -> CoreOutput:
    """Run the daemon's periods for up to ``seconds`` of simulated time, or until ``until(output)``."""
    n = max(1, int(round(seconds / core.period_s)))
    out = None
    for _ in range(n):
        out = run_period(core, hardware)
        if until is not None and until(out):
            break
    return out
