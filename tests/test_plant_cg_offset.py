"""The plant's trajectories stay bit-for-bit those recorded before it had a centre-of-gravity offset.

``tests/data/plant_reference.npz`` holds trajectories flown by the plant as it was
before it had a CG offset (regenerate with ``python tests/test_plant_cg_offset.py``
only when a change to the plant is meant to change its trajectories).
"""

import math
from pathlib import Path

import numpy as np
import pytest

from fcd.models.vehicle import VehicleParameters
from sitl.disturbances import Disturbances, Gusts, Push
from sitl.plant import Plant, PlantConfig

REFERENCE = Path(__file__).resolve().parent / "data" / "plant_reference.npz"
CASES = (("newton-euler", "X", 0.0), ("newton-euler", "+", 0.02), ("euler-lagrange", "X", 0.02),
         ("euler-lagrange", "+", 0.0))


def _hover_command(vehicle: VehicleParameters) -> float:
    return vehicle.thrust.command_exact(vehicle.hover_thrust_n / 4)


def reference_trajectory(model: str, frame: str, motor_time_constant_s: float, vehicle=None) -> np.ndarray:
    """Two seconds of open-loop flight that exercises every input, gusts and a push.

    Returns the eq. 2.30 state and the four motor forces every 50 ms, shape (40, 16).
    """
    vehicle = vehicle or VehicleParameters(frame=frame)
    gusts = Gusts(peak_force_enu_n=(0.8, -0.4, 0.3), period_s=0.7, duration_s=0.3, start_s=0.1)
    push = Push(1.2, 0.2, force_enu_n=(0.0, 0.5, 0.0), torque_thesis_nm=(0.01, -0.02, 0.015))
    config = PlantConfig(model=model, motor_time_constant_s=motor_time_constant_s,
                         disturbances=Disturbances(steady_wind_force_enu_n=(0.2, 0.1, 0.0), gusts=gusts,
                                                   pushes=(push,)))
    x0 = np.zeros(12)
    x0[4], x0[7], x0[9], x0[11] = 10.0, 0.05, -0.03, 0.02
    plant = Plant(vehicle, config, x0)
    hover = _hover_command(vehicle)
    rows = []
    for k in range(40):
        wobble = 0.4 * math.sin(0.9 * k)
        plant.set_motor_commands([hover + wobble, hover - 0.5 * wobble, hover + 0.1 * (k % 3), hover - wobble])
        plant.step(50)
        truth = plant.truth()
        rows.append(np.concatenate([plant.thesis_state(), truth.motor_force_n]))
    return np.array(rows)


@pytest.mark.parametrize("model, frame, tau_s", CASES)
def test_with_zero_offset_the_plant_flies_bit_for_bit_as_before_it_had_one(model, frame, tau_s):
    with np.load(REFERENCE) as stored:
        expected = stored[f"{model}-{frame}-{tau_s}"]
    trajectory = reference_trajectory(model, frame, tau_s)
    assert np.array_equal(trajectory, expected), np.abs(trajectory - expected).max()


if __name__ == "__main__":
    REFERENCE.parent.mkdir(exist_ok=True)
    np.savez_compressed(REFERENCE, **{f"{m}-{f}-{tau}": reference_trajectory(m, f, tau) for m, f, tau in CASES})
    print(f"wrote {REFERENCE.name}")
