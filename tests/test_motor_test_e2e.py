"""MAV_CMD_DO_MOTOR_TEST from pymavlink against ``fcd run --sitl``: each test letter moves the output
ArduPilot's "Connect ESCs and motors" page wires to the motor at that place.

Letters A..D go clockwise from the front-right (X) or the front ('+'); the outputs are written out
from ArduPilot's documentation, not read from fcd's table.  QGroundControl sends param6 =
MOTOR_TEST_ORDER_BOARD with its sliders labelled A..D and ArduCopter reads param1 as the letter
whatever param6 says; so does fcd.  (The plant's own truth of which motor spins is checked
in-process by tests/test_motor_order.py.)
"""

import pytest

from fcd.mavlink.dialect import mavlink as M
from mavlink_helpers import VehicleProcess

pytestmark = pytest.mark.e2e

ANSWER_S = 30.0
#: test letter -> the output (servoN) that drives the motor at that place.
OUTPUT_OF_LETTER = {
    ("X", "ardupilot"): (1, 4, 2, 3),  # front-right M1, rear-right M4, rear-left M2, front-left M3
    ("+", "ardupilot"): (3, 1, 4, 2),  # front M3, right M1, rear M4, left M2
    ("X", "thesis"): (2, 3, 4, 1),     # front-right M2, rear-right M3, rear-left M4, front-left M1
}


def _ack(vehicle, command, *params):
    params = list(params) + [0.0] * (7 - len(params))
    vehicle.mav.command_long_send(1, 1, command, 0, *params)
    ack = vehicle.recv("COMMAND_ACK", lambda m: m.command == command, ANSWER_S)
    assert ack is not None, f"no COMMAND_ACK for {command}"
    return ack.result


def _moving(m) -> tuple[int, ...]:
    return tuple(n for n in range(1, 5) if getattr(m, f"servo{n}_raw") > 1050)


@pytest.mark.parametrize("frame, order", list(OUTPUT_OF_LETTER))
def test_each_letter_moves_the_output_arducopters_docs_wire_there(tmp_path, frame, order):
    params = {"MOT_TEST_MAX_S": 30.0, "MOT_ORDER": ["ardupilot", "thesis"].index(order)}
    with VehicleProcess(tmp_path, params=params, extra_config=f'[vehicle]\nframe = "{frame}"\n') as vehicle:
        assert _ack(vehicle, M.MAV_CMD_SET_MESSAGE_INTERVAL, 36, 20_000) == M.MAV_RESULT_ACCEPTED
        for letter, output in enumerate(OUTPUT_OF_LETTER[(frame, order)], 1):
            test_order = M.MOTOR_TEST_ORDER_BOARD if letter % 2 else M.MOTOR_TEST_ORDER_DEFAULT
            # 1300 us for 30 s; the next letter's test replaces this one, as in ArduCopter
            assert _ack(vehicle, M.MAV_CMD_DO_MOTOR_TEST, letter, M.MOTOR_TEST_THROTTLE_PWM, 1300, 30, 0,
                        test_order) == M.MAV_RESULT_ACCEPTED
            seen = vehicle.recv("SERVO_OUTPUT_RAW", lambda m: _moving(m), ANSWER_S)
            assert seen is not None and _moving(seen) == (output,), f"letter {'ABCD'[letter - 1]}"
            assert getattr(seen, f"servo{output}_raw") == pytest.approx(1300, abs=5)


def test_a_motor_test_while_armed_fails_with_arducopters_reason(tmp_path):
    with VehicleProcess(tmp_path, params={"DISARM_DELAY": 127.0}) as vehicle:
        vehicle.arm_when_ready()
        assert _ack(vehicle, M.MAV_CMD_DO_MOTOR_TEST, 1, M.MOTOR_TEST_THROTTLE_PERCENT, 10, 2) == M.MAV_RESULT_FAILED
        assert vehicle.recv("STATUSTEXT", lambda m: m.text == "Motor Test: disarm first", ANSWER_S) is not None
