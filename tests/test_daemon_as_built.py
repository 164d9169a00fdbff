"""The daemon on vehicles built unlike the configured one (issue 15): a weak motor, lagging motors."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from daemon_helpers import fly, ready_vehicle, truth_position
from fcd.daemon.design_params import CONTROLLER_KINDS
from fcd.models.vehicle import VehicleParameters
from fcd.modes.base import PilotInput
from fcd.params.registry import ParameterSet

#: One motor (the third) gives 85 % of the thrust its curve says; every motor lags by 30 ms.  Numbered as
#: the thesis numbers them (the third is the rear-right, counter-clockwise), as the figures here were measured:
#: with ArduCopter's numbering the third is the front-left, clockwise, and the H-infinity on gnss-module flies it.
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


GROUND_WINDUP = pytest.mark.xfail(strict=True, reason=(
    "measured: never leaves the ground: standing, the H-infinity GNSS loop's states wind up within a second on "
    "the estimate's errors (motors 28, 36, 255, 250: the torque takes what the thrust needed), thrust 1.07 of "
    "hover; holding its states on the ground stops the windup but then its thrust stays at 1.00 of hover, since "
    "its answer to the altitude error is in those states. A take-off that spools up the thrust open-loop with "
    "the states held (as ArduCopter's) is not done yet"))


@pytest.mark.parametrize("controller, noise", [("lqi", "ideal"), ("hinf", "ideal"), ("lqi", "gnss-module"),
                                               pytest.param("hinf", "gnss-module", marks=GROUND_WINDUP)])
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
