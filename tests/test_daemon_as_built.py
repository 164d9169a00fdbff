"""The daemon on vehicles built unlike the configured one (issue 15): a weak motor, lagging motors."""

from __future__ import annotations

import dataclasses

import pytest

from daemon_helpers import fly, ready_vehicle, truth_position
from fcd.flight.design_parameters import CONTROLLER_KINDS
from fcd.models.vehicle import VehicleParameters
from fcd.modes.base import PilotInput
from fcd.params.registry import ParameterSet

pytestmark = pytest.mark.scenario

#: One motor (the third) gives 85 % of the thrust its curve says; every motor lags by 30 ms.  Numbered as
#: the thesis numbers them (the third is the rear-right, counter-clockwise), as the figures here were measured.
WEAK_MOTOR = dataclasses.replace(VehicleParameters(), motor_order="thesis", motor_thrust_scale=(1.0, 1.0, 0.85, 1.0),
                                 motor_time_constant_s=0.03)


def _centred(core, hw, seconds):
    """Fly ``seconds`` with the sticks centred (Alt Hold: hold the altitude), refreshed every period."""
    tilts = []
    for _ in range(int(round(seconds / core.period_s))):
        core.pilot_input(PilotInput(hw.now_s(), throttle=0.5))
        out = fly(core, hw, core.period_s)
        state = hw.simulation.plant.thesis_state()
        tilts.append(max(abs(state[8]), abs(state[10])))
    return out, max(tilts)


@pytest.mark.parametrize("controller, noise", [("lqi", "ideal"), ("hinf", "ideal"), ("lqi", "gnss-module"),
                                               ("hinf", "gnss-module")])
def test_a_vehicle_with_one_motor_at_85_percent_holds_alt_hold_and_lands(controller, noise):
    params = ParameterSet({"CTL_TYPE": CONTROLLER_KINDS.index(controller), "MOT_ORDER": 1})
    core, hw = ready_vehicle(noise=noise, plant_vehicle=WEAK_MOTOR, params=params)
    assert core.set_mode("guided").ok and core.arm().ok and core.takeoff(5.0).ok
    fly(core, hw, 15.0)
    start = truth_position(hw)
    assert start[2] == pytest.approx(5.0, abs=0.5)
    assert core.set_mode("althold").ok
    _, tilt = _centred(core, hw, 20.0)
    assert tilt < 0.2  # in control: the other motors trim the weak one's torque
    assert abs(truth_position(hw)[2] - start[2]) < 0.5
    assert core.set_mode("land").ok
    out, tilt = _centred(core, hw, 30.0)
    assert tilt < 0.2
    assert not out.armed and hw.simulation.plant.landed
    assert hw.simulation.plant.touchdown_speed_mps < 0.7
