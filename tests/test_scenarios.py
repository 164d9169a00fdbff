"""Closed-loop scenarios on the non-linear plant with the Kalman filter in the loop (ideal noise unless stated).

The thesis's figures (chapter 4, ../THESIS-NOTES) are thresholds here.  Where the
thesis's printed weights do not give its number, the test is a strict expected
failure whose reason gives the figure we measure; the threshold is never moved.
"""

import dataclasses
import functools

import numpy as np
import pytest

from fcd.models.vehicle import VehicleParameters
from sitl.plant.disturbances import Push
from sitl.scenarios.library import SCENARIO_SPECS
from sitl.scenarios.flights import run_scenario

pytestmark = pytest.mark.scenario


@functools.lru_cache(maxsize=None)
def flown(name, controller, design, noise="ideal"):
    return run_scenario(name, controller, design, noise=noise)


def settle(result, variable):
    return result.steps[variable].settling_s


def overshoot(result, variable):
    return result.steps[variable].overshoot_pct


# --- reproduce the thesis's simulations with its weights ------------------------------------

@pytest.mark.parametrize("variable", ["psi", "theta", "phi"])
def test_thesis_lqi_stabilize_settles_within_1_5_s_with_under_5_percent(variable):
    result = flown("stabilize-steps", "lqi", "thesis")
    assert settle(result, variable) <= 1.5
    assert overshoot(result, variable) <= 5.0


def test_thesis_lqi_althold_settles_within_11_5_s():
    assert settle(flown("althold-step", "lqi", "thesis"), "z") <= 11.5


@pytest.mark.xfail(strict=True, reason="measured 6.07 % (settling 6.43 s): eq. 4.37's weights give 7.1 % "
                                       "even on the linear model; the thesis reports 6 %")
def test_thesis_lqi_althold_overshoot_at_most_6_percent():
    assert overshoot(flown("althold-step", "lqi", "thesis"), "z") <= 6.0


@pytest.mark.xfail(strict=True, reason="measured 4.69 s with the thesis's filter (2.46 s on the true state): "
                                       "the model-driven prediction does not see the gust and GNSS corrects it "
                                       "at 1 Hz")
def test_thesis_lqi_gnss_square_recovers_within_3_5_s():
    recovery = flown("gnss-square", "lqi", "thesis").recovery_s
    assert recovery is not None and recovery <= 3.5


THESIS_HINF_MISSES = ("the thesis's S/KS problem (eq. 4.26-4.28, w = r only) inverts the plant and does not "
                      "reject constant input disturbances such as the eq. 3.6 thrust error")


@pytest.mark.xfail(strict=True, reason="measured psi 2.08 s / 3.9 %, theta never settles (6.3 %), phi never "
                                       "settles: " + THESIS_HINF_MISSES)
def test_thesis_hinf_stabilize_settles_within_1_1_s_with_under_3_percent():
    result = flown("stabilize-steps", "hinf", "thesis")
    for variable in ("psi", "theta", "phi"):
        assert settle(result, variable) is not None and settle(result, variable) <= 1.1
        assert overshoot(result, variable) <= 3.0


@pytest.mark.xfail(strict=True, reason="measured: z never settles, the vehicle drifts away (4213 % of the step "
                                       "within the window): " + THESIS_HINF_MISSES)
def test_thesis_hinf_althold_settles_within_10_7_s_with_at_most_4_5_percent():
    result = flown("althold-step", "hinf", "thesis")
    assert settle(result, "z") is not None and settle(result, "z") <= 10.7
    assert overshoot(result, "z") <= 4.5


@pytest.mark.xfail(strict=True, reason="measured: the vehicle loses control (tilt 8.0 rad, mean error 89 m), "
                                       "no recovery: " + THESIS_HINF_MISSES)
def test_thesis_hinf_gnss_square_recovers_within_2_8_s():
    recovery = flown("gnss-square", "hinf", "thesis").recovery_s
    assert recovery is not None and recovery <= 2.8


# --- beat the thesis's flight tests with our tuned designs --------------------------------

@pytest.mark.parametrize("controller", ["lqi", "hinf"])
def test_tuned_althold_settles_within_4_s_with_at_most_5_percent(controller):
    result = flown("althold-step", controller, "tuned")
    assert settle(result, "z") <= 4.0
    assert overshoot(result, "z") <= 5.0


@pytest.mark.parametrize("controller", ["lqi", "hinf"])
def test_tuned_gnss_square_mean_error_at_most_0_15_m(controller):
    result = flown("gnss-square", controller, "tuned")
    assert result.passed
    assert result.position_error_mean_m <= 0.15
    assert result.recovery_s is not None


def test_tuned_hinf_stabilize_beats_the_thesis_simulation():
    result = flown("stabilize-steps", "hinf", "tuned")
    for variable in ("psi", "theta", "phi"):
        assert settle(result, variable) <= 1.1 and overshoot(result, variable) <= 3.0


#: The simulated pilot's PD habit leaves a vehicle whose hover stick is off-centre off its height: 30 % of
#: mass moves the hover stick by 0.15, 1.9 m at 0.08 travel per metre (sitl.scenarios.pilot); 2.5 m leaves room
#: for the first correction's overshoot.
PILOT_ALTITUDE_BAND_M = 2.5


@pytest.mark.parametrize("controller", ["lqi", "hinf"])
@pytest.mark.parametrize("mass_scale", [0.7, 1.3])
def test_the_stabilize_pilot_holds_a_lighter_or_heavier_vehicle_near_its_height(controller, mass_scale):
    # With the nominal hover stick held, the lighter vehicle climbs past 1 km ("diverged") and the
    # heavier one sinks to the ground, where no attitude step settles: the scenario, not the loop.
    nominal = VehicleParameters()
    plant = dataclasses.replace(nominal, mass_kg=nominal.mass_kg * mass_scale)
    result = run_scenario("stabilize-steps", controller, "tuned", plant_vehicle=plant)
    assert result.passed, result.failure
    assert np.abs(result.state[:, 4] - 10.0).max() <= PILOT_ALTITUDE_BAND_M
    for variable in ("psi", "theta", "phi"):
        assert settle(result, variable) <= 1.0 and overshoot(result, variable) <= 3.0


@pytest.mark.parametrize("controller", ["lqi", "hinf"])
def test_althold_is_judged_on_altitude_and_attitude_not_on_horizontal_drift(controller):
    # A sideways shove at 1 s leaves the vehicle coasting (Alt Hold holds no position, the plant has
    # no drag) past 1 km from home by the end; the height and the attitude are held throughout.
    shove = Push(1.0, 1.0, force_enu_n=(30.0, 0.0, 0.0))
    spec = SCENARIO_SPECS["althold-step"]
    disturbances = dataclasses.replace(spec.disturbances, pushes=(shove, *spec.disturbances.pushes))
    result = run_scenario("althold-step", controller, "tuned", disturbances=disturbances)
    assert np.abs(result.state[:, 0]).max() > 1e3
    assert result.passed, result.failure
    assert result.horizontal_drift_m > 1e3
    assert settle(result, "z") <= 4.0
    assert np.abs(result.state[:, [8, 10]]).max() < 0.05


def test_horizontal_drift_is_reported_where_the_mode_holds_no_position():
    assert flown("gnss-square", "lqi", "tuned").horizontal_drift_m is None
    assert flown("stabilize-steps", "lqi", "tuned").horizontal_drift_m > 0.0


PHONE_SCENARIOS = ["stabilize-steps", "althold-step", "gnss-square"]


@pytest.mark.parametrize("controller, name", [(c, n) for c in ("lqi", "hinf") for n in PHONE_SCENARIOS])
def test_tuned_designs_stay_stable_with_the_phone_noise(controller, name):
    result = flown(name, controller, "tuned", "thesis-phone")
    tilt = np.abs(result.state[:, [8, 10]]).max()
    assert result.passed and tilt < 0.5
    assert np.all(np.isfinite(result.estimate))
    if name == "gnss-square":
        # The report shows both errors: against the truth (GNSS wander) and against the estimate.
        assert result.position_error_mean_m is not None and result.estimate_error_mean_m is not None
        assert result.estimate_error_mean_m < result.position_error_mean_m < 10.0


def test_summary_has_the_documented_keys():
    summary = flown("gnss-square", "lqi", "tuned").summary()
    for key in ("scenario", "controller", "noise", "seed", "variables", "position_error_mean_m",
                "position_error_max_m", "estimate_error_mean_m", "recovery_s", "saturation_s"):
        assert key in summary
    assert flown("althold-step", "lqi", "tuned").summary()["position_error_mean_m"] is None
