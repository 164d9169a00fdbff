"""Our tuned H-infinity designs (fcd.control.hinf, "Our tuned design"): synthesis, loop, procedure, flights.

The flights close the loop on the plant's true state (``estimator='truth'``): the
targets are the controller's, not the estimator's.
"""

import dataclasses
import functools
import json

import numpy as np
import pytest

from fcd.control.design import DesignError, check_design
from fcd.control.hinf import RELATIVE_OUTPUTS, design_hinf, hinf_from_model, input_loop_margins, two_dof_plant
from fcd.control.runtime import LinearController
from fcd.control.lqi import design_lqi
from fcd.control.tuning import (MAX_TILT_PER_HALF_MPS_RAD, MAX_TILT_PER_METRE_RAD, MIN_MODULUS_MARGIN,
                                MOTOR_TIME_CONSTANTS_S, LinearLoop, _tilt_per_position_jump, lagged_loop_radius,
                                tilt_per_velocity_jump, tune_hinf)
from fcd.control.weights import THESIS_HINF, TUNED_HINF, TUNED_LQI, TwoDofHinfWeights
from fcd.errors import ParameterError
from fcd.models.reduced import MODES, reduced_model
from sitl.scenarios.flights import run_scenario

pytestmark = pytest.mark.unit


@pytest.fixture(scope="module")
def designs():
    """Each mode designed once (about 0.5 s each)."""
    return {mode: design_hinf(mode, weights=TUNED_HINF[mode]) for mode in MODES}


@functools.lru_cache(maxsize=None)
def flown(name):
    return run_scenario(name, "hinf", "tuned", estimator="truth")


def linear_run(design, model, seconds, disturbance=np.zeros(4), reference=None, start=None):
    """States of the discrete loop; the controller sees the true state; du_d added at the input."""
    a, b = np.asarray(model.discrete.A), np.asarray(model.discrete.B)
    controller = LinearController(design)
    x = np.zeros(model.n_states) if start is None else start.copy()
    r = np.zeros(model.n_states) if reference is None else reference
    states, inputs = [], []
    for _ in range(int(round(seconds / model.sample_time_s))):
        du = controller.step(r, x)
        x = a @ x + b @ (du + disturbance)
        states.append(x.copy())
        inputs.append(du)
    return np.array(states), np.array(inputs)


# --- the synthesis and the loop ----------------------------------------------------------------

@pytest.mark.parametrize("mode", list(MODES))
def test_tuned_design_is_an_hinf_synthesis_below_gamma_one_with_a_stable_loop(designs, mode):
    d = designs[mode]
    r = d.report
    json.dumps(r)
    assert d.controller == "hinf" and "two-degree-of-freedom" in r["formulation"]
    assert 0 < r["gamma_initial"] and r["gamma_normalized"] < 1.0
    assert r["regularization_eps"] == 0.0
    assert r["unstable_controller_modes"] == 0
    assert d.order == r["reduced_order"] == r["synthesis_reduced_order"] + r["rate_integrator_states"]
    assert r["synthesis_reduced_order"] <= r["full_order"]
    poles = check_design(d, reduced_model(mode))
    assert np.abs(poles).max() == pytest.approx(r["closed_loop_pole_max_abs"])
    assert np.abs(np.linalg.eigvals(d.a_c)).max() < 1.0  # the controller itself is stable


@pytest.mark.parametrize("mode", list(MODES))
def test_margins_at_every_input_are_at_least_the_tuning_limit(designs, mode):
    margins = input_loop_margins(designs[mode], reduced_model(mode))
    assert margins["modulus_margin"] == pytest.approx(designs[mode].report["input_modulus_margin"])
    assert min(margins["modulus_margin"]) >= MIN_MODULUS_MARGIN
    assert min(margins["phase_margin_deg"]) >= 29.0 and min(margins["gain_margin_db"]) >= 6.0


@pytest.mark.parametrize("mode", list(MODES))
def test_constant_input_disturbances_leave_no_steady_state_error(designs, mode):
    """The thesis's design leaves theta 4 rad off under 0.01 N m; ours returns to the reference.

    What is left after 30 s (about 1e-4 m or rad, 1 % of the peak) is W_s's pole at
    1e-3 rad/s: the integral action is that of a pole, not of a pure integrator.
    """
    d, model = designs[mode], reduced_model(mode)
    b = np.asarray(model.discrete.B)
    outputs = [model.state_names.index(name) for name in model.output_names]
    for j, size in enumerate((0.2, 0.01, 0.01, 0.01)):
        if not np.any(b[:, j]):
            continue
        disturbance = np.zeros(4)
        disturbance[j] = size
        states, _ = linear_run(d, model, 30.0, disturbance)
        peak = np.abs(states[:, outputs]).max()
        final = np.abs(states[-1, outputs]).max()
        assert final < 2e-4 and final < 0.02 * peak, model.continuous.input_labels[j]


@pytest.mark.parametrize("mode", list(MODES))
def test_the_controller_never_sees_where_the_vehicle_is(designs, mode):
    """Entered anywhere at rest with the reference at the vehicle, the controller asks for nothing."""
    d, model = designs[mode], reduced_model(mode)
    here = np.zeros(model.n_states)
    for name, value in (("x", 5.0), ("y", -3.0), ("z", 2.0), ("psi", 1.0)):
        if name in model.state_names:
            here[model.state_names.index(name)] = value
    controller = LinearController(d)
    for _ in range(50):
        assert np.abs(controller.step(here, here)).max() < 1e-12
    assert set(d.report["relative_outputs"]) == set(RELATIVE_OUTPUTS) & set(model.output_names)


def test_thesis_design_is_untouched_by_the_tuned_problem():
    """design='thesis' keeps the thesis's problem: regularized, 1-DOF, gamma near the thesis's."""
    d = design_hinf("althold")
    assert "formulation" not in d.report and d.report["regularization_eps"] == 1e-4
    assert THESIS_HINF["althold"] != TUNED_HINF["althold"] and isinstance(TUNED_HINF["althold"], TwoDofHinfWeights)


def test_weights_are_checked():
    with pytest.raises(ParameterError):
        TwoDofHinfWeights(THESIS_HINF["althold"], (3.0,), (3, 3), (0.0,), 1.0, (1.0, 1.0, 1.0, 1.0), 0.0, (0.1,))
    with pytest.raises(ParameterError):
        TwoDofHinfWeights(THESIS_HINF["althold"], (3.0,), (3,), (2.0,), 1.0, (1.0, 1.0, 1.0, 1.0), 0.0, (0.1,))
    with pytest.raises(ParameterError):
        dataclasses.replace(TUNED_HINF["gnss"], rate_noise_scale=(1.0, 1.0))
    with pytest.raises(ParameterError):
        dataclasses.replace(TUNED_HINF["gnss"], input_sensitivity_weight=(0.0, -0.3, 0.3, 0.3))
    for lag in (-0.01, 0.5, True, "25 ms"):
        with pytest.raises(ParameterError, match="hinf.motor_time_constant_s"):
            dataclasses.replace(TUNED_HINF["gnss"], motor_time_constant_s=lag)


def _renamed_rates(mode):
    """The mode's model with its rate states renamed: the outputs' rates cannot be found."""
    model = reduced_model(mode)
    return dataclasses.replace(model, state_names=tuple(n.replace("d", "rate_", 1) if n.startswith("d") else n
                                                        for n in model.state_names))


@pytest.mark.parametrize("case, design, reason", [
    ("unknown output", lambda: design_hinf("stabilize", weights=TUNED_HINF["stabilize"], weighted_outputs=("x",)),
     "cannot weight x: the outputs are psi, theta, phi"),
    ("another mode's weights", lambda: design_hinf("stabilize", weights=TUNED_HINF["althold"]),
     "the weights give 4 reference models and 4 noise levels; stabilize weights 3 outputs of 3"),
    ("wind without x and y", lambda: design_hinf("althold", weights=dataclasses.replace(TUNED_HINF["althold"],
                                                                                        wind_force_n=1.0)),
     "a horizontal force channel needs the x and y states"),
    ("rates not among the states", lambda: hinf_from_model(
        _renamed_rates("gnss"), dataclasses.replace(TUNED_HINF["gnss"], wind_force_n=0.0)),
     "measured rates need the rates of x, y, z, psi, theta, phi among the mode's states"),
    ("a lead without the rate", lambda: hinf_from_model(
        _renamed_rates("gnss"), dataclasses.replace(TUNED_HINF["gnss"], wind_force_n=0.0, rate_noise_scale=None)),
     "a rate lead needs the output's rate among the mode's states"),
    ("GNSS without the horizontal force channel", lambda: design_hinf(
        "gnss", weights=dataclasses.replace(TUNED_HINF["gnss"], wind_force_n=0.0)),
     "SB10AD cannot pose the two-degree-of-freedom problem: [A B1; C2 D21] at omega = 0 has not full row rank"),
])
def test_a_problem_that_does_not_fit_is_refused_naming_why(case, design, reason):
    """Every refusal the docstring promises, by our own check (module docstring, T1)."""
    with pytest.raises(DesignError) as info:
        design()
    assert info.value.controller == "hinf" and info.value.reason.startswith(reason), info.value.reason


def test_the_generalized_plant_has_the_documented_channels():
    m = reduced_model("stabilize")
    g = m.continuous
    b = np.asarray(g.B)[:, 1:]
    outputs_only = dataclasses.replace(TUNED_HINF["stabilize"], rate_noise_scale=None, input_sensitivity_weight=None)
    p = two_dof_plant(g.A, b, g.C, outputs_only, [0, 1, 2], b)
    # w = [r (3); d (3); n (3)], u (3); z = [z_s (3); z_m (3); z_k (3)], measured [r (3); y (3)]
    assert (p.ninputs, p.noutputs) == (12, 15)
    # 6 plant states, 3 models of order 3, 3 W_s, 3 W_k, 3 W_n
    assert p.nstates == 6 + 9 + 3 + 3 + 3


def test_the_generalized_plant_with_measured_rates_and_input_sensitivity_has_their_channels():
    m = reduced_model("gnss")
    g = m.continuous
    w = TUNED_HINF["gnss"]
    b = np.asarray(g.B)
    c_rate = np.eye(12)[[m.state_names.index("d" + name) for name in m.output_names]]
    plain = two_dof_plant(g.A, b, g.C, dataclasses.replace(w, rate_noise_scale=None, input_sensitivity_weight=None),
                          [0, 1, 2, 3], b)
    p = two_dof_plant(g.A, b, g.C, w, [0, 1, 2, 3], b, c_rate=c_rate, input_scale=w.disturbance_scale,
                      input_weight=w.input_sensitivity_weight)
    # six more noise inputs n', six more measurements y', three z_i (the thrust's weight is 0); no more states
    assert (p.ninputs, p.noutputs, p.nstates) == (plain.ninputs + 6, plain.noutputs + 9, plain.nstates)
    # outputs [z_s (4); z_m (4); z_k (4); z_i (3); ...], inputs [r (4); d_u (4); ...]:
    # the torques' d_u -> z_i is w_i at infinite frequency (S_i -> I there)
    assert np.allclose(np.asarray(p.D)[12:15, 5:8], 0.3 * np.eye(3))
    with pytest.raises(ValueError):
        two_dof_plant(g.A, b, g.C, w, [0, 1, 2, 3], b)


# --- the procedure -----------------------------------------------------------------------------

@pytest.mark.slow
@pytest.mark.parametrize("mode", list(MODES))
def test_the_procedure_picks_the_stored_tuned_weights(mode):
    result = tune_hinf(mode)
    assert result.weights == TUNED_HINF[mode]
    assert 0 < result.candidates_feasible <= result.candidates_tried
    assert result.figures["modulus_margin_min"] >= MIN_MODULUS_MARGIN


# --- the linear loop ---------------------------------------------------------------------------

def test_linear_althold_step_has_no_overshoot_to_speak_of_and_a_gentle_thrust(designs):
    d, model = designs["althold"], reduced_model("althold")
    reference = np.zeros(8)
    reference[0] = 1.0
    states, inputs = linear_run(d, model, 20.0, reference=reference)
    assert states[:, 0].max() < 1.03
    assert np.all(np.abs(states[int(3.0 / 0.01):, 0] - 1.0) < 0.02)
    assert np.abs(inputs[:, 0]).max() < 5.0


def test_tuned_gnss_hinf_meets_the_position_jump_limit_of_the_tuned_lqi(designs):
    """0.13 rad for a 1 m jump: x and y lead by the reference's rate, not by a lead in their models."""
    model = reduced_model("gnss")
    assert _tilt_per_position_jump(LinearLoop(designs["gnss"], model), model) <= MAX_TILT_PER_METRE_RAD


def test_tuned_gnss_hinf_answers_a_velocity_estimate_jump_about_as_gently_as_the_tuned_lqi(designs):
    """0.18 rad for 0.5 m/s (the outputs-only design: 0.65 rad; the tuned LQI: 0.13 rad)."""
    model = reduced_model("gnss")
    lqi = tilt_per_velocity_jump(LinearLoop(design_lqi("gnss", weights=TUNED_LQI["gnss"]), model), model)
    hinf = tilt_per_velocity_jump(LinearLoop(designs["gnss"], model), model)
    assert hinf <= MAX_TILT_PER_HALF_MPS_RAD <= 1.6 * lqi


@pytest.mark.parametrize("mode", list(MODES))
def test_tuned_hinf_reads_the_kalman_filters_rates(designs, mode):
    """The rates' columns of x_hat reach the controller (fcd.control.hinf, "Measured rates")."""
    d, model = designs[mode], reduced_model(mode)
    n_y = len(model.output_names)
    rates = [n_y + model.state_names.index("d" + name) for name in model.output_names]
    assert d.report["measured_rates"] == ["d" + name for name in model.output_names]
    assert np.all(np.abs(d.d_c[2:, rates]).max(axis=1) > 0)  # the torques read them


# --- the flights (non-linear plant, true state) ------------------------------------------------

@pytest.mark.scenario
def test_tuned_hinf_althold_settles_within_4_s_with_at_most_5_percent_and_recovers_the_pull():
    result = flown("althold-step")
    z = result.steps["z"]
    assert z.settling_s is not None and z.settling_s <= 4.0
    assert z.overshoot_pct <= 5.0
    assert abs(z.final_error) < 0.02  # the eq. 3.6 fit error is rejected (the thesis's design: 2.8 m)
    assert result.recovery_s is not None and result.recovery_s <= 2.5
    assert result.saturation_s == 0.0


@pytest.mark.scenario
def test_tuned_hinf_gnss_square_mean_error_at_most_0_15_m_and_recovers_from_gusts_within_2_8_s():
    result = flown("gnss-square")
    assert result.position_error_mean_m <= 0.15
    assert result.recovery_s is not None and result.recovery_s <= 2.8
    assert np.abs(result.state[:, [8, 10]]).max() < 0.5
    assert result.saturation_s == 0.0


@pytest.mark.scenario
@pytest.mark.parametrize("variable", ["psi", "theta", "phi"])
def test_tuned_hinf_stabilize_beats_the_thesis_simulation(variable):
    """Thesis 4.3: H-infinity settles within 1.1 s with under 3 % overshoot."""
    step = flown("stabilize-steps").steps[variable]
    assert step.settling_s is not None and step.settling_s <= 1.1
    assert step.overshoot_pct <= 3.0


@pytest.mark.parametrize("mode", ["stabilize", "althold", "gnss"])
def test_designed_without_the_motor_lag_a_loop_is_lost_within_the_campaigns_lags(mode):
    """Why the tuned designs are synthesized for 25 ms of motor lag: designed for none, each loop
    is unstable somewhere in the realistic campaign's 0 to 50 ms, with the thesis's vehicle."""
    model = reduced_model(mode)
    unaware = hinf_from_model(model, dataclasses.replace(TUNED_HINF[mode], motor_time_constant_s=0.0))
    assert max(lagged_loop_radius(unaware, model, tau) for tau in MOTOR_TIME_CONSTANTS_S) > 1.0


def test_saturated_an_hinf_controller_goes_on_following_the_estimate_without_the_errors(designs):
    """Anti-windup (fcd.control.runtime): while saturated, the errors do not enter the state, the estimate does."""
    design = designs["althold"]
    n = len(design.state_names)
    reference = np.zeros(n)
    reference[design.state_names.index("z")] = 1.0  # a 1 m altitude error
    still = np.zeros(n)
    turning = np.zeros(n)
    turning[design.state_names.index("dtheta")] = 0.2
    runs = {}
    for name, estimate in (("still", still), ("turning", turning)):
        ctl = LinearController(design)
        ctl.state[:] = 0.01
        for _ in range(20):
            ctl.step(reference, estimate, saturated=True)
        runs[name] = ctl.state.copy()
    free = np.full(design.order, 0.01)
    for _ in range(20):
        free = design.a_c @ free
    np.testing.assert_allclose(runs["still"], free, rtol=1e-9, atol=1e-12)  # the altitude error is not integrated
    assert np.abs(runs["turning"] - free).max() > 1e-3  # the estimate's pitch rate still drives it
