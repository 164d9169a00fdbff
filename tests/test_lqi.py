"""LQI design (eq. 4.20-4.24), the design checks, the cache and the runtime controller."""


import numpy as np
import pytest

from fcd.control.cache import cache_dir, cached_design, design_key
from fcd.control.design import DesignError, check_design, closed_loop_poles
from fcd.control.designer import design_controller, weights_for
from fcd.control.lqi import design_lqi
from fcd.control.runtime import LinearController
from fcd.control.step_metrics import step_metrics
from fcd.control.weights import THESIS_LQI, THESIS_LQI_AS_PRINTED, LqiWeights
from fcd.errors import ParameterError
from fcd.models.reduced import MODES, reduced_model
from fcd.models.vehicle import VehicleParameters

pytestmark = pytest.mark.unit


@pytest.fixture(autouse=True)
def private_cache(tmp_path, monkeypatch):
    monkeypatch.setenv("FCD_CACHE_DIR", str(tmp_path / "cache"))


def linear_step(mode: str, output: str, design, seconds: float = 30.0):
    """Step response of the discrete mode model under the controller: reference 1 on ``output``."""
    model = reduced_model(mode)
    a, b, c = (np.asarray(m) for m in (model.discrete.A, model.discrete.B, model.discrete.C))
    ctl = LinearController(design)
    x = np.zeros(a.shape[0])
    r = np.zeros(a.shape[0])
    r[model.state_names.index(output)] = 1.0
    j = model.output_names.index(output)
    ys = []
    for _ in range(int(seconds / model.sample_time_s)):
        x = a @ x + b @ ctl.step(r, x)
        ys.append((c @ x)[j])
    t = np.arange(1, len(ys) + 1) * model.sample_time_s
    return step_metrics(t, np.array(ys), 0.0, seconds, 0.0, 1.0)


@pytest.mark.parametrize("mode", list(MODES))
def test_thesis_lqi_designs_are_stable_and_track_without_error(mode):
    design = design_lqi(mode)
    model = reduced_model(mode)
    poles = check_design(design, model)
    assert np.abs(poles).max() < 1
    assert design.report["closed_loop_pole_max_abs"] == pytest.approx(np.abs(poles).max())
    for output in design.report["integrated_outputs"]:
        m = linear_step(mode, output, design)
        assert m.settling_s is not None and abs(m.final_error) < 1e-3


def test_the_thesis_stabilize_lqi_meets_its_linear_figures():
    """Eq. 4.32 on the linear model: settling < 1.5 s, overshoot < 5 % (Fig. 4.4)."""
    design = design_lqi("stabilize")
    for output in ("psi", "theta", "phi"):
        m = linear_step("stabilize", output, design)
        assert m.settling_s < 1.5 and m.overshoot_pct < 5.0


def test_the_printed_gnss_weights_are_refused_with_the_reason():
    with pytest.raises(DesignError) as err:
        design_lqi("gnss", weights=THESIS_LQI_AS_PRINTED["gnss"])
    message = str(err.value)
    assert "gnss" in message and "lqi" in message and "not stabilizable" in message
    assert THESIS_LQI["gnss"].integrate == ("x", "y", "z", "psi")


@pytest.mark.parametrize("weights, words", [
    (LqiWeights((1.0,) * 5, (3, 3, 3, 3)), "Q needs 9"),
    (LqiWeights((1.0,) * 7, (3, 3, 3, 3), integrate=("z",)), "cannot integrate z"),
    (LqiWeights((1.0,) * 9, (3, 3, 3, 3), integration_band=(0.1, 0.1)), "integration_band needs 3 entries, got 2"),
    # The integrals unweighted: nothing in the cost sees them, so no gain can hold them.
    (LqiWeights((1.0,) * 6 + (0.0,) * 3, (3, 3, 3, 3)),
     r"Q leaves a mode of the augmented system unweighted \(PBH rank 6 < 9 at z = 1\)"),
])
def test_malformed_weights_name_the_mode_and_problem(weights, words):
    with pytest.raises(DesignError, match=words) as err:
        design_lqi("stabilize", weights=weights)
    assert err.value.mode == "stabilize" and err.value.controller == "lqi"


def test_weights_validate_their_values():
    with pytest.raises(ParameterError, match=r"lqi.r_diag\[1\]"):
        LqiWeights((1.0,) * 9, (3, 0, 3, 3))
    with pytest.raises(ParameterError, match=r"lqi.q_diag\[0\]"):
        LqiWeights((-1.0,) + (1.0,) * 8, (3, 3, 3, 3))


def test_an_unstable_design_is_refused():
    design = design_lqi("stabilize")
    flipped = type(design)(**{**design.__dict__, "d_c": -design.d_c})
    with pytest.raises(DesignError, match="unstable"):
        check_design(flipped, reduced_model("stabilize"))
    assert np.abs(closed_loop_poles(flipped, reduced_model("stabilize"))).max() > 1


@pytest.mark.parametrize("change, words", [
    (lambda d: {"b_c": d.b_c[:, :-1]}, r"b_c has shape \(3, 8\), expected \(3, 9\)"),
    (lambda d: {"d_c": np.where(np.arange(d.d_c.size).reshape(d.d_c.shape) == 5, np.nan, d.d_c)}, "d_c is not finite"),
])
def test_a_malformed_design_is_refused_naming_the_matrix(change, words):
    design = design_lqi("stabilize")
    with pytest.raises(DesignError, match=words):
        check_design(type(design)(**{**design.__dict__, **change(design)}), reduced_model("stabilize"))


def test_designs_are_cached_by_their_inputs():
    first = design_controller("althold", "lqi", design="thesis")
    again = design_controller("althold", "lqi", design="thesis")
    assert not first.report["cached"] and again.report["cached"]
    np.testing.assert_array_equal(first.d_c, again.d_c)
    heavier = design_controller("althold", "lqi", VehicleParameters(mass_kg=1.7), design="thesis")
    assert not heavier.report["cached"]
    assert not np.allclose(heavier.d_c, first.d_c)
    assert len(list(cache_dir().glob("*.npz"))) == 2


def test_a_failed_design_writes_nothing_and_a_corrupt_entry_is_replaced():
    def fail():
        raise DesignError("gnss", "lqi", "test failure")

    with pytest.raises(DesignError):
        cached_design("k" * 64, fail)
    assert not cache_dir().exists() or not list(cache_dir().iterdir())
    design = design_controller("stabilize", "lqi", design="thesis")
    (entry,) = cache_dir().glob("*.npz")
    entry.write_bytes(b"torn")
    again = design_controller("stabilize", "lqi", design="thesis")
    assert not again.report["cached"]
    np.testing.assert_array_equal(again.c_c, design.c_c)
    assert design_controller("stabilize", "lqi", design="thesis").report["cached"]
    assert not [p for p in cache_dir().iterdir() if p.name.endswith(".tmp")]


def test_the_key_covers_every_input():
    base = dict(mode="gnss", controller="lqi", vehicle=VehicleParameters(), weights=THESIS_LQI["gnss"],
                sample_time_s=0.01)
    key = design_key(**base)
    assert key == design_key(**base)
    for change in ({"sample_time_s": 0.005}, {"vehicle": VehicleParameters(jxx_kgm2=0.0136)},
                   {"weights": THESIS_LQI["althold"]}, {"mode": "althold"}):
        assert design_key(**{**base, **change}) != key


def test_unknown_names_are_refused():
    for args, name in ((("hover", "lqi", "thesis"), "mode"), (("gnss", "pid", "thesis"), "controller"),
                       (("gnss", "lqi", "best"), "design")):
        with pytest.raises(ParameterError) as err:
            weights_for(*args)
        assert err.value.name == name


def test_anti_windup_holds_the_integrators_while_saturated():
    ctl = LinearController(design_lqi("althold"))
    r = np.zeros(8)
    r[0] = 1.0
    x = np.zeros(8)
    ctl.step(r, x)
    held = ctl.state.copy()
    for _ in range(100):
        ctl.step(r, x, saturated=True)
    np.testing.assert_array_equal(ctl.state, held)
    assert ctl.saturated_periods == 100
    ctl.step(r, x)
    assert not np.array_equal(ctl.state, held)


def test_bumpless_transfer_continues_the_previous_output():
    lqi = LinearController(design_lqi("gnss"))
    r = np.zeros(12)
    r[[0, 2, 4, 6]] = (1.0, -0.5, 2.0, 0.3)
    x = np.zeros(12)
    x[[0, 2, 4]] = (0.2, 0.1, 1.5)
    for _ in range(50):
        previous = lqi.step(r, x)
    fresh = LinearController(design_lqi("gnss", weights=LqiWeights(
        THESIS_LQI["gnss"].q_diag, (1, 1, 1, 1), integrate=("x", "y", "z", "psi"))))
    fresh.transfer(previous, r, x)
    np.testing.assert_allclose(fresh.output(r, x), previous, atol=1e-9)


def test_yaw_error_takes_the_short_way_round():
    ctl = LinearController(design_lqi("stabilize"))
    x = np.zeros(6)
    x[0] = np.pi - 0.05
    ctl.step(np.array([-np.pi + 0.05, 0, 0, 0, 0, 0]), x)
    assert ctl.state[0] == pytest.approx(0.01 * 0.1)  # integrates +0.1 rad, not -2 pi + 0.1


def test_bumpless_transfer_between_lqi_and_hinf_and_between_modes():
    from fcd.control.hinf import design_hinf

    r = np.zeros(8)
    r[0] = 2.5
    x = np.zeros(8)
    x[0] = 2.0
    althold = LinearController(design_lqi("althold"))
    for _ in range(30):
        previous = althold.step(r, x)
    hinf = LinearController(design_hinf("althold"))
    hinf.transfer(previous, r, x)
    np.testing.assert_allclose(hinf.output(r, x), previous, atol=1e-9)
    # althold -> gnss: the new mode's reference and estimate are the full state
    gnss = LinearController(design_lqi("gnss"))
    r12, x12 = np.zeros(12), np.zeros(12)
    r12[4:], x12[4:] = r, x
    gnss.transfer(previous, r12, x12)
    np.testing.assert_allclose(gnss.output(r12, x12), previous, atol=1e-9)
