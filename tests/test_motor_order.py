"""ArduCopter's motor numbering, end to end: the plant's motors sit where ArduPilot's docs put them,
the motor test spins the motor its test letter names, and the thesis's numbering stays selectable.

The positions and spins below are ArduPilot's "Connect ESCs and motors" page (Quad X: M1
front-right CCW, M2 rear-left CCW, M3 front-left CW, M4 rear-right CW; Quad +: M1 right CCW,
M2 left CCW, M3 front CW, M4 rear CW; test letters A, B, C, D clockwise from the front or the
front-right), written out here rather than read from fcd's table.
"""

import numpy as np
import pytest

from daemon_helpers import airborne, fly, ready_vehicle
from fcd.flight.commands import CommandResult
from fcd.mixing import input_matrix
from fcd.models.vehicle import VehicleParameters
from fcd.params.registry import ParameterSet
from sitl.plant.dynamics import Plant, PlantConfig

pytestmark = pytest.mark.scenario

#: motor number -> (position, spin seen from above), as ArduPilot's documentation shows them.
ARDUPILOT_DOCS = {
    "X": {1: ("front-right", "CCW"), 2: ("rear-left", "CCW"), 3: ("front-left", "CW"), 4: ("rear-right", "CW")},
    "+": {1: ("right", "CCW"), 2: ("left", "CCW"), 3: ("front", "CW"), 4: ("rear", "CW")},
}
#: test letter -> position: clockwise from the front ('+') or the front-right (X).
TEST_LETTERS = {"X": ("front-right", "rear-right", "rear-left", "front-left"), "+": ("front", "right", "rear", "left")}
THESIS = {"X": ("front-left", "front-right", "rear-right", "rear-left"), "+": ("left", "front", "right", "rear")}


def drops_and_turns(vehicle: VehicleParameters, weak: int) -> tuple[str, str]:
    """Where the vehicle dips and which prop turns motor ``weak`` (1..4) has, from the plant's motion alone.

    In hover with that motor 10 % short, the frame's corner over it sinks (theta > 0 is nose down,
    phi > 0 the thrust towards +y, :mod:`fcd.frames`), and the frame turns the way the motor's
    propeller does: less of its reaction torque, which turns against the propeller.
    """
    state = np.zeros(12)
    state[4] = 50.0
    plant = Plant(vehicle, PlantConfig(), state)
    hover = vehicle.thrust.command_exact(vehicle.hover_thrust_n / 4)
    commands = [hover] * 4
    commands[weak - 1] = vehicle.thrust.command_exact(0.9 * vehicle.hover_thrust_n / 4)
    plant.set_motor_commands(commands)
    plant.advance(0.2)
    truth = plant.truth()
    _, theta, phi = truth.euler_rad
    yaw_rate = truth.rate_flu_rads[2]  # about z up: the Euler psi's rate also carries the tilt's coupling
    along = ("front" if theta > 1e-4 else "rear" if theta < -1e-4 else "")
    across = ("left" if phi > 1e-4 else "right" if phi < -1e-4 else "")  # thrust towards +y: the left side down
    return "-".join(p for p in (along, across) if p), ("CCW" if yaw_rate > 0 else "CW")


@pytest.mark.unit
@pytest.mark.parametrize("frame", ["X", "+"])
def test_the_plants_motors_sit_and_turn_where_arducopters_docs_show_them(frame):
    vehicle = VehicleParameters(frame=frame)
    for number, (position, spin) in ARDUPILOT_DOCS[frame].items():
        assert drops_and_turns(vehicle, number) == (position, spin), f"M{number}"


@pytest.mark.parametrize("frame", ["X", "+"])
def test_the_thesis_numbering_is_a_parameter_away(frame):
    vehicle = VehicleParameters(frame=frame, motor_order="thesis")
    assert [drops_and_turns(vehicle, n)[0] for n in (1, 2, 3, 4)] == list(THESIS[frame])
    # M2 and M4 give +tau_psi (eq. 2.4): clockwise propellers
    assert [drops_and_turns(vehicle, n)[1] for n in (1, 2, 3, 4)] == ["CCW", "CW", "CCW", "CW"]
    params = ParameterSet()
    params.set("MOT_ORDER", 1)
    params.set("FRAME", 0 if frame == "X" else 1)
    core, _ = ready_vehicle(params=params, settle_s=0.5)
    assert core.vehicle.motor_order == "thesis"
    np.testing.assert_array_equal(core.mixer.matrix, input_matrix(frame, vehicle.arm_length_m,
                                                                  vehicle.yaw_torque_constant_m, motor_order="thesis"))


def spinning(core, hw) -> tuple[int, ...]:
    """The outputs the plant's truth has thrust on (1-based)."""
    return tuple(i + 1 for i, f in enumerate(hw.truth().motor_force_n) if f > 0.05)


@pytest.mark.parametrize("order", ["ardupilot", "thesis"])
@pytest.mark.parametrize("frame", ["X", "+"])
def test_each_test_letter_spins_the_motor_at_its_place(frame, order):
    params = ParameterSet()
    params.set("FRAME", 0 if frame == "X" else 1)
    params.set("MOT_ORDER", ["ardupilot", "thesis"].index(order))
    core, hw = ready_vehicle(params=params, settle_s=1.0)
    for sequence, position in enumerate(TEST_LETTERS[frame], 1):
        assert core.motor_test(sequence, 80.0, 0.5).ok
        fly(core, hw, 0.3)
        (output,) = spinning(core, hw)
        assert drops_and_turns(core.vehicle, output)[0] == position, f"test {'ABCD'[sequence - 1]}"
        if order == "ardupilot":
            assert ARDUPILOT_DOCS[frame][output][0] == position
        fly(core, hw, 0.3)
        assert spinning(core, hw) == ()


def test_a_count_tests_the_motors_in_turn_with_a_pause_between_as_arducopter_does():
    core, hw = ready_vehicle(settle_s=1.0)
    assert core.motor_test(2, 80.0, 0.4, count=3).ok  # B, C, D: M4, M2, M3
    seen = [()]  # the test's first command reaches the plant a period later
    for _ in range(200):
        fly(core, hw, 0.01)
        on = spinning(core, hw)
        if not seen or seen[-1] != on:
            seen.append(on)
    assert seen == [(), (4,), (), (2,), (), (3,), ()]
    assert not core.motor_test_active


def test_the_motor_test_is_refused_armed_in_flight_and_out_of_range():
    core, hw = ready_vehicle(settle_s=1.0)
    for sequence, count in ((0, 1), (5, 1), (3, 3)):
        outcome = core.motor_test(sequence, 60.0, 1.0, count)
        assert outcome.result == CommandResult.DENIED and "1..4" in outcome.reason
    assert core.arm(force=True).ok
    outcome = core.motor_test(1, 60.0, 1.0)
    assert outcome.result == CommandResult.FAILED and outcome.reason == "Motor Test: disarm first"
    core, hw = airborne(5.0)
    core.disarm(force=True)
    outcome = core.motor_test(1, 60.0, 1.0)
    assert outcome.result == CommandResult.FAILED and outcome.reason == "Motor Test: vehicle not landed"
