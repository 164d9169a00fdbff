"""The tuning procedure is reproducible: it still picks the weights stored as ``tuned``, which trim a CG
offset and fly every vehicle of the realistic campaign's box (mass, inertia, motor lag)."""

import pytest

from fcd.control.design import closed_loop_poles
from fcd.control.designer import design_controller
from fcd.control.tuning import (CG_TRIM_S, MAX_TILT_UNDER_CG_TORQUE_RAD, MOTOR_TIME_CONSTANTS_S, VEHICLE_INPUT_GAINS,
                                cg_torque_response, lagged_loop_radius, tune_lqi, vehicle_box_radius)
from fcd.control.weights import TUNED_LQI
from fcd.models.reduced import reduced_model
from fcd.models.vehicle import VehicleParameters

pytestmark = pytest.mark.unit


@pytest.mark.slow
@pytest.mark.parametrize("mode", ["stabilize", "althold", "gnss"])
def test_the_procedure_picks_the_stored_tuned_weights(mode):
    result = tune_lqi(mode)
    assert result.weights == TUNED_LQI[mode]
    assert result.candidates_feasible > 0


@pytest.mark.parametrize("controller", ["lqi", "hinf"])
@pytest.mark.parametrize("mode", ["stabilize", "althold", "gnss"])
def test_every_tuned_design_trims_a_3_cm_cg_offsets_torque(mode, controller):
    """The torque of CG_OFFSET_M (0.46 N m on the thesis's vehicle) stepped on tau_theta and tau_phi in
    the linear loop: tilt at most MAX_TILT_UNDER_CG_TORQUE_RAD, back within CG_TILT_BAND_RAD by CG_TRIM_S."""
    vehicle = VehicleParameters()
    design = design_controller(mode, controller, vehicle, design="tuned")
    peak, trimmed = cg_torque_response(design, reduced_model(mode, vehicle), vehicle)
    assert peak <= MAX_TILT_UNDER_CG_TORQUE_RAD and trimmed is not None and trimmed <= CG_TRIM_S, (peak, trimmed)


@pytest.mark.parametrize("controller", ["lqi", "hinf"])
@pytest.mark.parametrize("mode", ["stabilize", "althold", "gnss"])
def test_every_tuned_design_is_stable_on_every_vehicle_of_the_box(mode, controller):
    """Input gain 1/1.3 .. 1/0.7 (mass and inertia +-30 %) times motor lag 0 .. 50 ms, in the linear loop."""
    design = design_controller(mode, controller, design="tuned")
    assert vehicle_box_radius(design, reduced_model(mode)) < 1.0


def test_the_lagged_loop_is_the_plain_loop_without_lag_and_loses_stability_with_a_long_one():
    """No lag and unit gain: the closed loop's own poles; a lag of 0.3 s breaks the tuned Alt Hold LQI."""
    model = reduced_model("althold")
    design = design_controller("althold", "lqi", design="tuned")
    plain = lagged_loop_radius(design, model, 0.0)
    assert plain == pytest.approx(float(abs(closed_loop_poles(design, model)).max()), abs=1e-9)
    assert lagged_loop_radius(design, model, 0.3) > 1.0
    assert min(VEHICLE_INPUT_GAINS) < 1.0 < max(VEHICLE_INPUT_GAINS) and max(MOTOR_TIME_CONSTANTS_S) == 0.05
