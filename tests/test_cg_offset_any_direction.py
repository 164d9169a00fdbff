"""A 3 cm centre-of-gravity offset in any direction (issue 15): the default estimator flies it, the
accelerometer-only prediction does not (the comparison that chose ``kalman-ins``).

althold-step with ``thesis-phone`` noise, the nominal vehicle with its centre of mass 3 cm off the
motors' centre along each diagonal; docs/robustness.md has the 8-direction, 3-scenario table.
"""

from __future__ import annotations

import dataclasses
import math

import pytest

from fcd.models.vehicle import VehicleParameters
from sitl.scenarios.flights import DEFAULT_ESTIMATOR, run_scenario

pytestmark = pytest.mark.scenario

DIAGONALS_DEG = (45, 135, 225, 315)


def _offset(direction_deg: float) -> VehicleParameters:
    a = math.radians(direction_deg)
    return dataclasses.replace(VehicleParameters(), cg_offset_x_m=0.03 * math.cos(a), cg_offset_y_m=0.03 * math.sin(a))


@pytest.mark.parametrize("controller", ["lqi", "hinf"])
@pytest.mark.parametrize("direction_deg", DIAGONALS_DEG)
def test_the_default_estimator_flies_a_3_cm_offset_in_any_direction(direction_deg, controller):
    assert DEFAULT_ESTIMATOR["tuned"] == "kalman-ins"
    result = run_scenario("althold-step", controller, noise="thesis-phone", plant_vehicle=_offset(direction_deg))
    assert result.passed, result.failure


@pytest.mark.parametrize("direction_deg", DIAGONALS_DEG)
def test_the_accelerometer_only_prediction_loses_control_there(direction_deg):
    """Why the default changed: the torque-driven rotation of 'imu' is driven away by the offset's moment."""
    result = run_scenario("althold-step", "lqi", noise="thesis-phone", plant_vehicle=_offset(direction_deg),
                          estimator="kalman-imu")
    assert not result.passed and result.failure == "tilted beyond 1.0 rad (lost control)"
