"""H-infinity design (thesis 4.2.2, 4.3): gamma, orders, the loop's stability, tracking, failures."""

import json

import control
import numpy as np
import pytest

from fcd.control.design import DesignError, check_design
from fcd.control.hinf import (GAMMA_RTOL, REGULARIZATION_EPS_RADS, THESIS_GAMMAS, THESIS_ORDERS, WEIGHTED_OUTPUTS,
                              check_weighting_bound, design_hinf, hinf_norm)
from fcd.control.weights import THESIS_HINF
from fcd.models.reduced import MODES, reduced_model

pytestmark = pytest.mark.unit

REPORT_KEYS = (
    "gamma_initial", "gamma_normalized", "regularization_eps", "full_order", "reduced_order",
    "thesis_full_order", "thesis_reduced_order", "hsv", "discretization", "design_time_s",
)
MAIN_OUTPUT = {"stabilize": "psi", "althold": "z", "gnss": "x"}


@pytest.fixture(scope="module")
def designs():
    """Each mode designed once (about 0.2 s each)."""
    return {mode: design_hinf(mode) for mode in MODES}


def linear_step(design, model, output: str, seconds: float = 10.0):
    """Discrete mode model in the loop with the controller, reference 1 on ``output``.

    Returns the times, the outputs (one column per model output) and du.
    """
    a, b, c = (np.asarray(m) for m in (model.discrete.A, model.discrete.B, model.discrete.C))
    r = np.zeros(c.shape[0])
    r[model.output_names.index(output)] = 1.0
    x = np.zeros(a.shape[0])
    x_c = np.zeros(design.order)
    steps = int(round(seconds / model.sample_time_s))
    ys, dus = np.zeros((steps + 1, c.shape[0])), np.zeros((steps, b.shape[1]))
    for k in range(steps):
        v = np.concatenate([r - c @ x, x])
        dus[k] = design.c_c @ x_c + design.d_c @ v
        x_c = design.a_c @ x_c + design.b_c @ v
        x = a @ x + b @ dus[k]
        ys[k + 1] = c @ x
    return np.arange(steps + 1) * model.sample_time_s, ys, dus


@pytest.mark.parametrize("mode", list(MODES))
def test_design_meets_gamma_below_one_and_reports_everything(designs, mode):
    d = designs[mode]
    r = d.report
    assert d.mode == mode and d.controller == "hinf"
    for key in REPORT_KEYS:
        assert key in r, key
    json.dumps(r)  # JSON-serialisable
    assert 0 < r["gamma_initial"] and 0 < r["gamma_normalized"] < 1
    assert 1 <= r["reduced_order"] <= r["full_order"] == len(r["hsv"])
    assert d.order == r["reduced_order"]
    assert r["regularization_eps"] == REGULARIZATION_EPS_RADS[mode]
    assert r["discretization"] == "tustin"
    assert (r["thesis_full_order"], r["thesis_reduced_order"]) == THESIS_ORDERS[mode]
    assert r["hsv"] == sorted(r["hsv"], reverse=True)


@pytest.mark.parametrize("mode", list(MODES))
def test_loop_is_stable_on_the_unshifted_discrete_model(designs, mode):
    d = designs[mode]
    poles = check_design(d, reduced_model(mode))
    assert np.abs(poles).max() < 1
    assert d.report["closed_loop_pole_max_abs"] == pytest.approx(np.abs(poles).max())


@pytest.mark.parametrize("mode", list(MODES))
def test_controller_sees_only_the_error(designs, mode):
    d = designs[mode]
    n_y = len(d.output_names)
    assert np.all(d.b_c[:, n_y:] == 0) and np.all(d.d_c[:, n_y:] == 0)
    if mode == "stabilize":  # T cannot act in stabilize: the pilot's thrust alone
        assert np.all(d.c_c[0] == 0) and np.all(d.d_c[0] == 0)
        assert d.report["synthesis_inputs"] == ["tau_psi", "tau_theta", "tau_phi"]


def test_full_orders_are_the_thesis_n_x_plus_n_y_plus_n_u(designs):
    """althold 8 + 4 + 4 and GNSS 12 + 4 + 4 (four weighted outputs) as in the thesis;
    stabilize 6 + 3 + 3, the thesis's 13 less the W_k state of the dead thrust input."""
    assert designs["althold"].report["full_order"] == 16
    assert designs["gnss"].report["full_order"] == 20
    assert designs["stabilize"].report["full_order"] == THESIS_ORDERS["stabilize"][0] - 1


@pytest.mark.parametrize("mode", list(MODES))
def test_optimal_gamma_is_near_the_thesis_optimum(designs, mode):
    """The thesis's gamma pair multiplies to its optimum (normalization only rescales)."""
    first, normalized = THESIS_GAMMAS[mode]
    assert designs[mode].report["gamma_initial"] == pytest.approx(first * normalized, rel=0.02)


@pytest.mark.parametrize("mode", list(MODES))
def test_weighted_steps_are_tracked_without_steady_state_error(designs, mode):
    """Behaviour, not a thesis figure: each weighted output follows a unit step,
    inside 2 % by 5 s and within 3 % at 10 s, and the other outputs return to zero."""
    d, model = designs[mode], reduced_model(mode)
    for output in WEIGHTED_OUTPUTS[mode]:
        t, ys, dus = linear_step(d, model, output)
        j = model.output_names.index(output)
        assert abs(ys[-1, j] - 1.0) < 0.03, output
        assert np.all(np.abs(ys[t >= 5.0, j] - 1.0) < 0.02), output
        assert np.abs(np.delete(ys[-1], j)).max() < 0.03, output
        if output == MAIN_OUTPUT[mode]:
            # du = K_H e with e = r - y: the first push is towards the reference.
            driving = {"psi": 1, "z": 0, "x": 2}[output]
            assert dus[0, driving] > 0


def test_plain_problem_fails_as_documented(monkeypatch):
    """Without the shift the rank condition SB10AD tests at omega = 0 fails (module docstring);
    the test is ours, made before SB10AD is called."""
    def no_synthesis(*args, **kwargs):
        raise AssertionError("SB10AD was called")

    monkeypatch.setattr("fcd.control.hinf_synthesis.sb10ad", no_synthesis)
    with pytest.raises(DesignError) as info:
        design_hinf("stabilize", regularization=0.0)
    assert info.value.mode == "stabilize" and info.value.controller == "hinf"
    assert info.value.reason.startswith("SB10AD cannot pose the problem with eps = 0 rad/s: "
                                        "[A B1; C2 D21] at omega = 0 has not full row rank")


def test_bad_arguments_are_refused():
    with pytest.raises(DesignError, match="need regularization >= 0, backoff > 0"):
        design_hinf("althold", backoff=0.0)


@pytest.mark.parametrize("weighted", [("x", "y", "z", "psi", "theta", "phi"), ("x", "y", "z", "psi", "theta")])
def test_more_weighted_gnss_outputs_than_inputs_are_refused_before_any_synthesis(weighted, monkeypatch):
    """Four inputs cannot make S small on five or six outputs: ||W_s S|| >= 1 / M_s.

    Left to SLICOT, the six-output problem failed on one machine and was accepted on
    another; the refusal is ours, from the DC gain's rank, and SB10AD is never called."""
    def no_synthesis(*args, **kwargs):
        raise AssertionError("SB10AD was called")

    monkeypatch.setattr("fcd.control.hinf_synthesis.sb10ad", no_synthesis)
    with pytest.raises(DesignError) as info:
        design_hinf("gnss", weighted_outputs=weighted)
    assert (info.value.mode, info.value.controller) == ("gnss", "hinf")
    assert (f"W_s weights {len(weighted)} outputs" in info.value.reason
            and "only 4 independent combinations" in info.value.reason
            and "1 / M_s = 10000" in info.value.reason)


def test_a_first_gamma_at_or_above_what_no_controller_attains_is_refused_with_the_figure():
    """The do-nothing bound 1 / M_s (K = 0 on the shifted plant), within GAMMA_RTOL."""
    weights = THESIS_HINF["gnss"]
    check_weighting_bound("gnss", 0.5930, weights)  # the design's own optimum: accepted
    check_weighting_bound("gnss", (1.0 - 2 * GAMMA_RTOL) / weights.ms, weights)
    with pytest.raises(DesignError, match=r"gamma_initial = 9999\.9997 is at the bound 1 / M_s = 10000"):
        check_weighting_bound("gnss", 9999.9997, weights)  # what SLICOT returned for six outputs on one machine
    with pytest.raises(DesignError, match=r"gamma_initial = 164080 is above the bound 1 / M_s = 10000"):
        check_weighting_bound("gnss", 164080.0, weights)  # what SB10AD's job 1 returned for M_k = 1e-6


def test_unknown_weighted_output_is_refused():
    with pytest.raises(DesignError, match="cannot weight x"):
        design_hinf("stabilize", weighted_outputs=("x",))


def test_design_is_deterministic(designs):
    again = design_hinf("althold")
    first = designs["althold"]
    for name, matrix in first.arrays().items():
        assert np.array_equal(matrix, again.arrays()[name]), name
    strip = lambda r: {k: v for k, v in r.items() if k != "design_time_s"}  # noqa: E731
    assert strip(first.report) == strip(again.report)


def test_gamma_barely_depends_on_the_regularization(designs):
    """From eps to 10 eps the optimum moves by less than 1e-5, relative.  SB10AD's bisection
    stops at sqrt(machine eps) = 1.5e-8 absolute, 1.2e-6 of this gamma (0.0128): a bound
    tighter than a few of its steps would measure the solver's arithmetic, not the problem."""
    ten_times = design_hinf("stabilize", regularization=10 * REGULARIZATION_EPS_RADS["stabilize"])
    assert ten_times.report["gamma_initial"] == pytest.approx(designs["stabilize"].report["gamma_initial"],
                                                              rel=1e-5)


def test_full_order_controller_is_also_stable():
    d = design_hinf("althold", reduce=False)
    assert d.order == d.report["full_order"] == 16
    check_design(d, reduced_model("althold"))


def test_hinf_norm_of_a_resonance():
    """Peak of w0^2 / (s^2 + 2 zeta w0 s + w0^2) is 1 / (2 zeta sqrt(1 - zeta^2))."""
    zeta, w0 = 0.05, 30.0
    system = control.ss(control.tf([w0 ** 2], [1, 2 * zeta * w0, w0 ** 2]))
    assert hinf_norm(system) == pytest.approx(1 / (2 * zeta * np.sqrt(1 - zeta ** 2)), rel=1e-6)
    assert hinf_norm(control.ss(control.tf([1], [1, -1]))) == float("inf")


def test_the_designer_builds_hinf(monkeypatch, tmp_path):
    """The single entry point calls design_hinf(mode, vehicle, weights, sample_time_s)."""
    from fcd.control.designer import design_controller

    monkeypatch.setenv("FCD_CACHE_DIR", str(tmp_path / "cache"))
    d = design_controller("stabilize", "hinf", design="thesis", use_cache=False)
    assert d.controller == "hinf" and d.report["gamma_normalized"] < 1
