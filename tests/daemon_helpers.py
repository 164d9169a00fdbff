"""Shared set-ups for the daemon's tests: a simulated vehicle on the ground, ready to arm."""

from __future__ import annotations

import numpy as np

from fcd.flight.core import FlightCore
from fcd.parameter_table import vehicle_parameters
from fcd.params.registry import ParameterSet
from sitl.vehicle import fly, make_sitl_vehicle

__all__ = ["ready_vehicle", "airborne", "truth_position", "fly"]


def ready_vehicle(noise: str = "ideal", params: ParameterSet | None = None, seed: int = 0, settle_s: float = 3.0,
                  failed_sensors=(), plant_vehicle=None, **sitl):
    """A core and its SITL hardware after ``settle_s`` on the ground (filter aligned).

    ``plant_vehicle``: the vehicle the plant flies, when it is not the one the core is configured for.
    """
    core = FlightCore(params or vehicle_parameters())  # the whole vehicle, as fcd run builds it
    hardware = make_sitl_vehicle(plant_vehicle or core.vehicle, core.period_s, noise=noise, seed=seed, **sitl)
    hardware.failed_sensors.update(failed_sensors)
    fly(core, hardware, settle_s)
    return core, hardware


def airborne(altitude_m: float = 10.0, **kwargs):
    """A core hovering at ``altitude_m`` above home in Guided."""
    core, hardware = ready_vehicle(**kwargs)
    assert core.set_mode("guided").ok
    assert core.arm().ok
    assert core.takeoff(altitude_m).ok
    fly(core, hardware, altitude_m / core.params["WP_SPEED_UP"] + 6.0)
    assert abs(truth_position(hardware)[2] - altitude_m) < 0.3
    return core, hardware


def truth_position(hardware) -> np.ndarray:
    """The plant's true ENU position [m]."""
    return hardware.simulation.plant.thesis_state()[[0, 2, 4]]
