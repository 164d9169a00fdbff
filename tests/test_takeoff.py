"""Standing and taking off: nothing winds up against the ground before lift-off (issue 15).

Standing, the ground holds the vehicle while, without a zero-velocity update, the estimate
drifted (half a metre per second of estimated velocity after 3 s on some seeds of
``gnss-module``); a controller shown that error wound up and saturated the motors in torque
before the vehicle had left the ground.  Now the filter measures the velocity as zero while
the vehicle stands landed, and until a take-off has climbed ``TKOFF_LIFT_M`` the core
relaxes the horizontal controller, as ArduCopter's take-off does.
"""

from __future__ import annotations

import copy

import numpy as np
import pytest

from daemon_helpers import fly, ready_vehicle, truth_position
from fcd.flight.design_parameters import CONTROLLER_KINDS
from fcd.flight.land_detector import LandDetector
from fcd.params.registry import ParameterSet

pytestmark = pytest.mark.scenario


@pytest.mark.unit
def test_a_take_off_is_on_the_skids_until_it_has_climbed_the_lift_off_height():
    params, detector = ParameterSet(), LandDetector()
    assert not detector.on_skids(0.0, params)  # landed, no take-off asked for
    detector.take_off(ground_z_m=1.0)
    lift = params["TKOFF_LIFT_M"]
    assert detector.on_skids(1.0, params) and detector.on_skids(1.0 + 0.9 * lift, params)
    assert not detector.on_skids(1.0 + lift, params)
    assert not detector.on_skids(1.0, params)  # lifted off: down again is flight, not the skids
    detector.take_off(ground_z_m=0.0)
    assert detector.on_skids(0.0, params)


@pytest.mark.parametrize("seed", range(10))
def test_standing_on_the_ground_the_velocity_estimate_stays_at_rest(seed):
    core, hw = ready_vehicle(noise="gnss-module", seed=seed, settle_s=10.0)
    assert np.abs(core.last.estimate[[1, 3, 5]]).max() < 0.1


def test_the_zero_velocity_update_is_what_holds_it():
    _, without = _standing_filter(at_rest=False)
    _, with_update = _standing_filter(at_rest=True)
    assert without > 0.3 > 0.1 > with_update  # seed 9 drifted 0.5 m/s in 3 s before the update


def _standing_filter(at_rest: bool, seed: int = 9, seconds: float = 3.0):
    """The daemon's filter fed a vehicle standing on the ground; the largest velocity it estimated [m/s]."""
    core, hw = ready_vehicle(noise="gnss-module", seed=seed, settle_s=0.0)
    kalman = copy.deepcopy(core.kalman)
    kalman.set_ground_reference()
    largest = 0.0
    for _ in range(int(round(seconds / core.period_s))):
        samples = hw.read()
        hw.write(np.zeros(4), False)
        state = kalman.step(hw.now_s(), np.zeros(4), samples, at_rest=at_rest).state
        largest = max(largest, float(np.abs(state[[1, 3, 5]]).max()))
    return kalman, largest


@pytest.mark.parametrize("controller", CONTROLLER_KINDS)
@pytest.mark.parametrize("seed", range(10))
def test_a_guided_take_off_with_gnss_noise_lifts_off_level_on_every_seed(controller, seed):
    params = ParameterSet({"CTL_TYPE": CONTROLLER_KINDS.index(controller)})
    core, hw = ready_vehicle(noise="gnss-module", params=params, seed=seed)
    assert core.set_mode("guided").ok and core.arm().ok and core.takeoff(3.0).ok
    tilts, saturated = [], 0
    for _ in range(int(round(6.0 / core.period_s))):
        out = fly(core, hw, core.period_s)
        state = hw.simulation.plant.thesis_state()
        tilts.append(max(abs(state[8]), abs(state[10])))
        saturated += bool(out.saturated)
    assert truth_position(hw)[2] > 2.0  # climbing at WP_SPEED_UP, not standing
    assert max(tilts) < 0.15
    assert saturated * core.period_s < 0.1
