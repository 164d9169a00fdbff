"""The tuning procedure is reproducible: it still picks the weights stored as ``tuned``, which trim a CG offset."""

import pytest

from fcd.control.designer import design_controller
from fcd.control.tuning import CG_TRIM_S, MAX_TILT_UNDER_CG_TORQUE_RAD, cg_torque_response, tune_lqi
from fcd.control.weights import TUNED_LQI
from fcd.models.reduced import reduced_model
from fcd.models.vehicle import VehicleParameters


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
