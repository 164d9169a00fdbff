"""A scenario's calm twin, copied from the disturbed flight where its disturbances start, is the calm
flight flown from the start, bit for bit (sitl.scenarios.flights.fly_with_calm_twin)."""

import numpy as np
import pytest

from fcd.control.designer import design_controller
from fcd.estimation.kalman import KalmanFilter
from fcd.models.vehicle import VehicleParameters
from sitl.scenarios.closed_loop import ClosedLoopLog, kalman_config_for
from sitl.plant.disturbances import Disturbances, Gusts, Push
from sitl.scenarios.library import SCENARIO_SPECS
from sitl.scenarios.flights import _flight, fly_with_calm_twin, run_scenario, shortened

pytestmark = pytest.mark.scenario

LOG_FIELDS = tuple(ClosedLoopLog.__dataclass_fields__)


def _flights(scenario: str, duration_s: float, disturbances: Disturbances, noise: str = "thesis-phone"):
    """A maker of fresh flights of ``scenario`` (its first ``duration_s``), all with the same seed."""
    spec = shortened(SCENARIO_SPECS[scenario], duration_s)
    vehicle = VehicleParameters()
    design = design_controller(spec.mode, "lqi", vehicle, "tuned")
    template = KalmanFilter(vehicle, kalman_config_for(noise, "ins"))
    return lambda d: _flight(spec, design, vehicle, noise, 5, template, d, "newton-euler", vehicle, True, True)


def _assert_same(a: ClosedLoopLog, b: ClosedLoopLog) -> None:
    for name in LOG_FIELDS:
        assert np.array_equal(getattr(a, name), getattr(b, name)), name


@pytest.mark.parametrize("scenario, duration_s, disturbances", [
    # gnss-square's own gusts (the first at 8 s), every sensor noisy, the filter's gates at work
    ("gnss-square", 12.0, SCENARIO_SPECS["gnss-square"].disturbances),
    # a push acts from its start (the integrator sees it at the step that ends there)
    ("althold-step", 4.0, Disturbances(pushes=(Push(2.0, 0.5, (0.0, 0.0, -3.0), (0.01, 0.0, 0.0)),))),
    # a steady wind pushes from the first sample on: the twin is flown from the start
    ("stabilize-steps", 3.0, Disturbances((0.4, -0.2, 0.0))),
    # a Stabilize flight with its simulated pilot on the throttle, gusts at 1 s
    ("stabilize-steps", 3.0, Disturbances(gusts=Gusts((0.5, 0.5, 0.0), period_s=1.0, duration_s=0.5, start_s=1.0))),
])
def test_twin_is_the_calm_flight_flown_from_the_start(scenario, duration_s, disturbances):
    flight = _flights(scenario, duration_s, disturbances)
    disturbed, twin = fly_with_calm_twin(flight, disturbances)
    _assert_same(twin, flight(Disturbances()).fly())
    _assert_same(disturbed, flight(disturbances).fly())
    # and the disturbances did act: the two flights part
    assert not np.array_equal(disturbed.state, twin.state)


def test_no_disturbances_fly_one_flight_twice_over():
    flight = _flights("althold-step", 2.0, Disturbances(), noise="gnss-module")
    disturbed, twin = fly_with_calm_twin(flight, Disturbances())
    _assert_same(disturbed, twin)
    _assert_same(twin, flight(Disturbances()).fly())


def test_recovery_is_measured_against_the_twin():
    # althold-step's downward pull at 40 s: the recovery the scenario reports is the one
    # measured against a calm flight flown separately
    result = run_scenario("althold-step", "lqi", noise="gnss-module", seed=2, duration_s=46.0)
    assert result.recovery_s is not None and 0.0 < result.recovery_s < 6.0


def test_a_flight_cut_before_its_tracking_starts_has_no_tracking_figures():
    result = run_scenario("gnss-square", "lqi", duration_s=3.0)
    assert result.position_error_mean_m is None and result.passed
