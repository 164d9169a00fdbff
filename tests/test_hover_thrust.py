"""The hover thrust is learned in flight, persisted as MOT_THST_HOVER, and centres Stabilize's throttle."""

from __future__ import annotations

import dataclasses
import math

import pytest

from daemon_helpers import fly, ready_vehicle, truth_position
from fcd.flight.hover_thrust import (LEARN_BOUNDS, LEARN_MAX_DESCENT_MPS, LEARN_MAX_TILT_RAD,
                                     LEARN_TIME_CONSTANT_S, HoverThrustLearner)
from fcd.errors import ParameterError
from fcd.models.vehicle import VehicleParameters
from fcd.modes.base import PilotInput
from fcd.params.registry import ParameterSet

pytestmark = pytest.mark.unit

DT_S = 0.01


def _hold(learner, params, thrust_n, seconds, theta_rad=0.0, phi_rad=0.0, climb_mps=0.0, climb_reference_mps=0.0,
          learning=True):
    for _ in range(int(round(seconds / DT_S))):
        learner.update(DT_S, thrust_n, theta_rad, phi_rad, climb_mps, climb_reference_mps, learning=learning)
    return learner.thrust_n


def test_it_converges_on_the_vertical_thrust_with_its_time_constant():
    params = ParameterSet()
    learner = HoverThrustLearner(10.0, 40.0)
    learner.start_from(params)
    after_one_tau = _hold(learner, params, 12.0, LEARN_TIME_CONSTANT_S)
    assert after_one_tau == pytest.approx(10.0 + 2.0 * (1.0 - math.exp(-1.0)), abs=0.02)
    assert _hold(learner, params, 12.0, 10.0 * LEARN_TIME_CONSTANT_S) == pytest.approx(12.0, abs=1e-3)
    # tilted by 4 deg, it needs 1 / cos(4 deg) of the hover thrust: the vertical part is what it learns
    tilt = math.radians(4.0)
    assert _hold(learner, params, 12.0 / math.cos(tilt), 30.0, theta_rad=tilt) == pytest.approx(12.0, abs=1e-3)
    # climbing or sinking at a steady rate needs the hover thrust as well
    assert _hold(learner, params, 12.0, 30.0, climb_mps=1.5) == pytest.approx(12.0, abs=1e-3)


def test_a_vehicle_that_accelerates_is_learned_from_the_force_balance():
    """14 N on a vehicle that hovers at 12 N accelerates it upwards by (14 / 12 - 1) g: still 12 N learned."""
    params = ParameterSet()
    learner = HoverThrustLearner(10.0, 40.0, gravity_mps2=9.807)
    learner.start_from(params)
    accel_mps2 = (14.0 / 12.0 - 1.0) * 9.807
    climb_mps = 0.0
    for _ in range(int(round(20.0 / DT_S))):
        climb_mps += accel_mps2 * DT_S
        learner.update(DT_S, 14.0, 0.0, 0.0, climb_mps, 1.0, learning=True)
    assert learner.thrust_n == pytest.approx(12.0, rel=1e-3)


@pytest.mark.parametrize("condition", [
    {"climb_reference_mps": -LEARN_MAX_DESCENT_MPS - 0.05},
    {"theta_rad": LEARN_MAX_TILT_RAD + 0.01}, {"phi_rad": -LEARN_MAX_TILT_RAD - 0.01}, {"learning": False}])
def test_it_does_not_learn_in_a_descent_tilted_or_when_told_not_to(condition):
    params = ParameterSet()
    learner = HoverThrustLearner(10.0, 40.0)
    learner.start_from(params)
    assert _hold(learner, params, 14.0, 10.0, **condition) == 10.0
    assert not learner.save(params) and params["MOT_THST_HOVER"] == 0.0


def test_learning_off_uses_the_stored_value_and_never_saves():
    params = ParameterSet({"MOT_HOVER_LEARN": 0, "MOT_THST_HOVER": 0.3})
    learner = HoverThrustLearner(10.0, 40.0)
    learner.start_from(params)
    assert learner.thrust_n == pytest.approx(12.0)
    assert _hold(learner, params, 14.0, 10.0) == pytest.approx(12.0)
    assert not learner.save(params) and params["MOT_THST_HOVER"] == 0.3


def test_learn_for_the_flight_only_does_not_save():
    params = ParameterSet({"MOT_HOVER_LEARN": 1})
    learner = HoverThrustLearner(10.0, 40.0)
    learner.start_from(params)
    assert _hold(learner, params, 12.0, 30.0) == pytest.approx(12.0, abs=1e-3)
    assert not learner.save(params) and params["MOT_THST_HOVER"] == 0.0


def test_it_stays_within_its_bounds_of_the_configured_hover():
    params = ParameterSet()
    learner = HoverThrustLearner(10.0, 40.0)
    learner.start_from(params)
    assert _hold(learner, params, 35.0, 60.0) == pytest.approx(LEARN_BOUNDS[1] * 10.0)   # held down by hand
    assert _hold(learner, params, 0.0, 60.0) == pytest.approx(LEARN_BOUNDS[0] * 10.0)    # a bad thrust reading
    assert _hold(learner, params, math.nan, 1.0) == pytest.approx(LEARN_BOUNDS[0] * 10.0)  # not finite: skipped


def test_a_bad_configuration_and_a_bad_stored_value_are_refused():
    with pytest.raises(ValueError, match="below the full thrust"):
        HoverThrustLearner(10.0, 5.0)
    with pytest.raises(ParameterError, match="MOT_THST_HOVER"):
        ParameterSet({"MOT_THST_HOVER": 1.5})
    with pytest.raises(ParameterError, match="MOT_HOVER_LEARN"):
        ParameterSet({"MOT_HOVER_LEARN": 3})


HEAVY = dataclasses.replace(VehicleParameters(), mass_kg=VehicleParameters().mass_kg * 1.2)


def _stabilize_climb_mps(core, hw, seconds=4.0):
    """Switch to Stabilize with the throttle centred and return the mean climb rate over ``seconds``."""
    assert core.set_mode("stabilize").ok
    z0 = hw.simulation.plant.thesis_state()[4]
    for _ in range(int(seconds / core.period_s)):
        core.pilot_input(PilotInput(hw.now_s(), throttle=0.5))
        fly(core, hw, core.period_s)
    return (hw.simulation.plant.thesis_state()[4] - z0) / seconds


def _hovering_heavy(params=None, seconds=30.0):
    """The heavier vehicle taken off to 10 m in Guided, ``seconds`` after arming."""
    core, hw = ready_vehicle(plant_vehicle=HEAVY, params=params)
    assert core.set_mode("guided").ok and core.arm().ok and core.takeoff(10.0).ok
    fly(core, hw, seconds)
    return core, hw


@pytest.mark.scenario
def test_a_heavier_vehicle_is_learned_in_flight_centres_stabilize_and_is_saved_at_disarm():
    """20 % heavier than configured: Guided teaches the core the thrust the vehicle it flies hovers at.

    Learned is what the mixer must be asked for, which the thrust curve's fit (eq. 3.6) puts about
    2 % below the plant's true m g; it is what the vehicle holds its height with.
    """
    core, hw = _hovering_heavy()
    assert truth_position(hw)[2] == pytest.approx(10.0, abs=0.1)
    assert core.hover.thrust_n == pytest.approx(HEAVY.hover_thrust_n, rel=0.03)
    assert core.hover.thrust_n > 1.15 * VehicleParameters().hover_thrust_n
    # Stabilize with the stick centred now holds the height instead of sinking
    assert abs(_stabilize_climb_mps(core, hw)) < 0.25
    stored = []
    core.on_params_changed = lambda: stored.append(core.params["MOT_THST_HOVER"])
    assert core.set_mode("land").ok
    fly(core, hw, 40.0, until=lambda o: not o.armed)
    assert not core.armed
    assert core.params["MOT_THST_HOVER"] == pytest.approx(core.hover.fraction, rel=1e-6)
    assert stored == [core.params["MOT_THST_HOVER"]]
    assert any("hover thrust learned" in text for _, _, text in core.take_events())
    # the next flight starts from it
    assert core.set_mode("guided").ok and core.arm().ok
    assert core.hover.thrust_n == pytest.approx(core.params["MOT_THST_HOVER"] * core.hover.full_thrust_n)


@pytest.mark.scenario
def test_without_learning_the_heavier_vehicle_cannot_climb_to_its_altitude_in_guided():
    """MOT_HOVER_LEARN = 0: the configured m g, 20 % short, and the GNSS loop's z integrator, which runs only
    within 0.2 m of the reference (the z step's overshoot needs it), does not trim the sag: the vehicle
    sinks back when the take-off's climb-rate reference ends."""
    core, hw = _hovering_heavy(ParameterSet({"MOT_HOVER_LEARN": 0}))
    assert core.hover.thrust_n == VehicleParameters().hover_thrust_n
    assert truth_position(hw)[2] < 9.0
