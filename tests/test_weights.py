"""The refusals of the design weights, of design_controller's weights and of reduced_model's mode."""

import math

import pytest

from fcd.control.designer import design_controller
from fcd.control.weights import THESIS_HINF, THESIS_LQI, TUNED_HINF, HinfWeights, LqiWeights
from fcd.errors import ParameterError
from fcd.models.reduced import reduced_model

pytestmark = pytest.mark.unit

_HINF = {"ws_rads": 1e-4, "ms": 1e-4, "ck": 1e3, "mk": 20.0, "wk_rads": 20.0}  # eq. 4.38
_Q = (1, .1, 1, .1, 1, .1, 10, 40, 40)  # eq. 4.32


def _hinf(**changes):
    return HinfWeights(**{**_HINF, **changes})


@pytest.mark.parametrize("make, match", [
    *[pytest.param(lambda name=name, bad=bad: _hinf(**{name: bad}),
                   rf"^hinf\.{name} = .* is invalid: allowed a finite number > 0$", id=f"hinf.{name}={bad!r}")
      for name in _HINF for bad in (0.0, -1.0, math.nan, math.inf, True, "1.0")],
    pytest.param(lambda: LqiWeights(_Q, (3, 3, 3)),
                 r"^lqi\.r_diag = \(3, 3, 3\) .* four positive numbers \(one per input\)$", id="lqi.r_diag-3"),
    pytest.param(lambda: LqiWeights(_Q, (3, 3, 3, 3, 3)),
                 r"^lqi\.r_diag = \(3, 3, 3, 3, 3\) .* four positive numbers", id="lqi.r_diag-5"),
    pytest.param(lambda: LqiWeights(_Q, ()), r"^lqi\.r_diag = \(\) .* four positive numbers", id="lqi.r_diag-0"),
])
def test_weights_out_of_range_are_refused_naming_the_field(make, match):
    with pytest.raises(ParameterError, match=match):
        make()


@pytest.mark.parametrize("controller, design, weights, match", [
    ("lqi", "tuned", THESIS_HINF["althold"], r"^weights = 'HinfWeights' .* LqiWeights for the tuned design$"),
    ("hinf", "thesis", THESIS_LQI["althold"], r"^weights = 'LqiWeights' .* HinfWeights for the thesis design$"),
    ("hinf", "thesis", TUNED_HINF["althold"], r"^weights = 'TwoDofHinfWeights' .* HinfWeights for the thesis"),
    ("hinf", "tuned", THESIS_HINF["althold"], r"^weights = 'HinfWeights' .* TwoDofHinfWeights for the tuned"),
    ("lqi", "thesis", {"q_diag": _Q}, r"^weights = 'dict' .* LqiWeights for the thesis design$"),
])
def test_design_controller_refuses_weights_of_another_kind(controller, design, weights, match):
    # Refused before any design is computed or any cache read, so no FCD_CACHE_DIR is touched.
    with pytest.raises(ParameterError, match=match) as err:
        design_controller("althold", controller, design=design, weights=weights, use_cache=False)
    assert err.value.name == "weights"


@pytest.mark.parametrize("mode", ["hover", "Stabilize", ""])
def test_reduced_model_refuses_an_unknown_mode(mode):
    with pytest.raises(ValueError, match=rf"^unknown mode {mode!r}: one of stabilize, althold, gnss$"):
        reduced_model(mode)
