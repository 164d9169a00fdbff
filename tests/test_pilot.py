"""The simulated Stabilize pilot (sitl.scenarios.pilot): a pure class, judged on what limits a person."""

import numpy as np
import pytest

from fcd.errors import ParameterError
from sitl.scenarios.pilot import HOVER_STICK, ThrottlePilot

pytestmark = pytest.mark.unit


def test_the_stick_never_moves_faster_than_its_rate_bound():
    rng = np.random.default_rng(7)
    pilot = ThrottlePilot(target_alt_m=10.0, stick_rate_per_s=1.0)
    t, stick, moved = 0.0, pilot.stick, 0.0
    for _ in range(2000):
        dt = rng.uniform(0.001, 0.05)
        t += dt
        # Wild sights, flipping sign, so the habit keeps asking for the stick's ends.
        new = pilot.update(t, alt_m=10.0 + rng.normal(0.0, 20.0), climb_mps=rng.normal(0.0, 10.0))
        assert 0.0 <= new <= 1.0
        assert abs(new - stick) <= 1.0 * dt + 1e-12
        moved = max(moved, abs(new - stick) / dt)
        stick = new
    assert moved > 0.99  # the bound was reached, so the check above had teeth


def test_the_pilot_does_not_react_before_its_delay():
    pilot = ThrottlePilot(target_alt_m=10.0, reaction_delay_s=0.25)
    period = 0.01
    times = np.arange(0.0, 3.0, period)
    jump_s = 1.0  # the vehicle is seen 3 m high from here on
    sticks = [pilot.update(t, alt_m=13.0 if t >= jump_s else 10.0, climb_mps=0.0) for t in times]
    sticks = np.array(sticks)
    assert np.all(sticks[times < jump_s + 0.25 - 1e-9] == HOVER_STICK)
    assert np.all(sticks[times > jump_s + 0.25 + period] < HOVER_STICK)  # then down, as a person would


def test_the_habit_is_proportional_derivative_about_the_hover_centre():
    pilot = ThrottlePilot(target_alt_m=10.0, reaction_delay_s=0.0, stick_rate_per_s=10.0,
                          alt_gain_per_m=0.08, climb_gain_per_mps=0.10)
    pilot.update(0.0, alt_m=10.0, climb_mps=0.0)
    assert pilot.update(1.0, alt_m=11.0, climb_mps=0.0) == pytest.approx(HOVER_STICK - 0.08)
    assert pilot.update(2.0, alt_m=10.0, climb_mps=-1.0) == pytest.approx(HOVER_STICK + 0.10)
    assert pilot.update(3.0, alt_m=-100.0, climb_mps=0.0) == 1.0  # the stick's end, no further


@pytest.mark.parametrize("name, value", [("reaction_delay_s", -0.1), ("stick_rate_per_s", 0.0),
                                         ("alt_gain_per_m", float("nan")), ("stick", 1.5)])
def test_out_of_range_settings_are_refused(name, value):
    with pytest.raises(ParameterError, match=name):
        ThrottlePilot(target_alt_m=10.0, **{name: value})
