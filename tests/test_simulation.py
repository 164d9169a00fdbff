"""Plant and sensors together: rates through the lockstep loop, and seeds that fix a whole run."""

from collections import Counter

import numpy as np
import pytest

from fcd.models.vehicle import VehicleParameters
from sitl.plant.disturbances import Disturbances, Gusts
from sitl.plant.dynamics import Plant, PlantConfig
from sitl.sensors.suite import SensorSuite
from sitl.simulation import Simulation

pytestmark = pytest.mark.unit


def gusty_hover(seed: int, profile: str = "thesis-phone") -> Simulation:
    vehicle = VehicleParameters()
    x0 = np.zeros(12)
    x0[4] = 5.0
    gusts = Gusts(peak_force_enu_n=(0.8, -0.4, 0.0), period_s=3.0, duration_s=1.0)
    plant = Plant(vehicle, PlantConfig(disturbances=Disturbances(gusts=gusts)), x0)
    plant.set_motor_commands([vehicle.thrust.command_exact(vehicle.hover_thrust_n / 4)] * 4)
    return Simulation(plant, SensorSuite(profile, seed=seed))


def record(sim: Simulation, seconds: float = 5.0):
    samples, states = [], []
    for _ in range(int(seconds * 100)):
        samples.extend(sim.advance(0.01))
        states.append(sim.plant.thesis_state())
    return samples, np.array(states)


def test_the_lockstep_loop_delivers_every_rate():
    samples, _ = record(gusty_hover(0), seconds=10.0)
    counts = Counter(type(s).__name__ for s in samples)
    assert counts == {"AccelSample": 4000, "GyroSample": 2000, "AttitudeSample": 1000,
                      "MagSample": 500, "BaroSample": 100, "GnssSample": 10}
    stamps = [s.t_s for s in samples if type(s).__name__ == "GnssSample"]
    np.testing.assert_allclose(stamps, np.arange(10.0), atol=1e-9)


def test_identical_seeds_give_identical_runs_and_different_seeds_differ():
    a_samples, a_states = record(gusty_hover(7))
    b_samples, b_states = record(gusty_hover(7))
    c_samples, _ = record(gusty_hover(8))
    assert a_samples == b_samples
    assert np.array_equal(a_states, b_states)
    assert a_samples != c_samples


def test_ideal_sensors_see_the_truth():
    sim = gusty_hover(0, "ideal")
    samples = sim.advance(1.0)
    truth = sim.plant.truth()
    gyros = [s for s in samples if type(s).__name__ == "GyroSample"]
    assert gyros[-1].t_s < truth.t_s
    accel = [s for s in samples if type(s).__name__ == "AccelSample"][-1]
    vehicle = sim.plant.vehicle
    assert accel.accel_flu_mps2[2] == pytest.approx(vehicle.hover_thrust_n / vehicle.mass_kg, rel=1e-3)
