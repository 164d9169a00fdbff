"""The mixer: inverse of eq. 2.7 / 2.12, thrust compensation (eq. 2.49) and saturation priorities."""

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from fcd.mixing import Mixer, compensate_thrust, input_matrix
from fcd.models.motors import motor_for_test, motor_table
from fcd.models.vehicle import VehicleParameters

pytestmark = pytest.mark.unit

FRAMES = ("+", "X")
ORDERS = ("ardupilot", "thesis")
force = st.floats(min_value=0.05, max_value=7.5)

#: ArduCopter's AP_MotorsMatrix::setup_quad_matrix, motor number -> (add_motor angle clockwise from
#: the nose [deg], yaw factor: +1 CCW / -1 CW, testing order), and its connect-ESCs page.
ARDUCOPTER = {
    "X": {1: (45, 1, 1), 2: (-135, 1, 3), 3: (-45, -1, 4), 4: (135, -1, 2)},
    "+": {1: (90, 1, 2), 2: (-90, 1, 4), 3: (0, -1, 1), 4: (180, -1, 3)},
}
ARDUCOPTER_POSITIONS = {"X": ["front-right", "rear-left", "front-left", "rear-right"],
                        "+": ["right", "left", "front", "rear"]}


def test_thesis_numbering_gives_the_thesis_matrices_exactly():
    km, arm = 0.021, 0.244
    lx = arm * math.cos(math.pi / 4)
    np.testing.assert_array_equal(input_matrix("+", arm, km, motor_order="thesis"), [
        [1, 1, 1, 1], [-km, km, -km, km], [0, -arm, 0, arm], [-arm, 0, arm, 0]])
    np.testing.assert_array_equal(input_matrix("X", arm, km, motor_order="thesis"), [
        [1, 1, 1, 1], [-km, km, -km, km], [-lx, -lx, lx, lx], [-lx, lx, lx, -lx]])
    for frame in FRAMES:
        for order in ORDERS:
            matrix = input_matrix(frame, arm, km, motor_order=order)
            assert not np.signbit(matrix[matrix == 0.0]).any()  # no -0.0: a CG offset of 0 changes no bit
    with pytest.raises(ValueError):
        input_matrix("H", arm, km)
    with pytest.raises(ValueError):
        input_matrix("X", arm, km, motor_order="betaflight")


@pytest.mark.parametrize("frame", FRAMES)
def test_default_numbering_is_arducopters(frame):
    """Each column is ArduCopter's motor: roll factor cos(angle + 90), pitch factor cos(angle), yaw factor."""
    km, arm = 0.021, 0.244
    matrix = input_matrix(frame, arm, km)
    table = motor_table(frame)
    assert [m.position for m in table] == ARDUCOPTER_POSITIONS[frame]
    for motor in table:
        angle, yaw_factor, test_order = ARDUCOPTER[frame][motor.number]
        column = matrix[:, motor.number - 1]
        assert motor.bearing_deg == pytest.approx(angle)
        assert motor.test_sequence == test_order
        assert motor.spin == ("CCW" if yaw_factor > 0 else "CW")
        # tau_phi is positive towards +y (a left roll, thesis 2.1.1), tau_theta nose down, tau_psi
        # counter-clockwise from above: each the negative of ArduCopter's positive command.
        assert column[3] == pytest.approx(-math.cos(math.radians(angle + 90)) * arm, abs=1e-15)
        assert column[2] == pytest.approx(-math.cos(math.radians(angle)) * arm, abs=1e-15)
        assert column[1] == -yaw_factor * km


@pytest.mark.parametrize("frame", FRAMES)
def test_test_letters_go_clockwise_from_the_front_in_either_numbering(frame):
    for order in ORDERS:
        by_letter = sorted(motor_table(frame, order), key=lambda m: m.test_letter)
        bearings = [m.bearing_deg % 360 for m in by_letter]
        assert bearings == sorted(bearings) and bearings[0] == (0 if frame == "+" else 45)
    assert [motor_for_test("X", "ardupilot", s).number for s in (1, 2, 3, 4)] == [1, 4, 2, 3]
    with pytest.raises(ValueError):
        motor_for_test("X", "ardupilot", 5)


@pytest.mark.parametrize("frame", FRAMES)
@given(u=st.tuples(st.floats(10, 20), st.floats(-0.1, 0.1), st.floats(-0.5, 0.5), st.floats(-0.5, 0.5)))
def test_the_numbering_moves_columns_and_mirrors_the_spins_not_the_inputs(frame, u):
    """Either numbering achieves the same u, saturated or not, once the yaw torque is mirrored.

    The thesis's motors turn the other way round from ArduPilot's at the same places
    (fcd.models.motors), so its vehicle is ArduPilot's with the yaw torque reversed: equal
    achieved inputs unsaturated, and under saturation exactly when tau_psi is mirrored.
    """
    mirror = np.diag([1.0, -1.0, 1.0, 1.0])
    ardupilot = Mixer(VehicleParameters(frame=frame, motor_order="ardupilot")).mix(mirror @ np.array(u))
    thesis = Mixer(VehicleParameters(frame=frame, motor_order="thesis")).mix(np.array(u))
    np.testing.assert_allclose(mirror @ ardupilot.achieved_u, thesis.achieved_u, atol=1e-12)
    assert ardupilot.saturated == thesis.saturated
    unsaturated = [Mixer(VehicleParameters(frame=frame, motor_order=o)).mix(np.array(u) * [1, 0.1, 0.1, 0.1])
                   for o in ORDERS]
    assert not any(r.saturated for r in unsaturated)
    np.testing.assert_allclose(unsaturated[0].achieved_u, unsaturated[1].achieved_u, atol=1e-12)


def test_x_frame_has_41_percent_more_tilt_torque():
    """Eq. 2.14: the largest roll torque of 'X' is 2 cos(pi/4) times that of '+'."""
    f_max = 6.6
    plus = input_matrix("+", 0.244, 0.021, motor_order="thesis") @ np.array([0, 0, 0, f_max])
    x = input_matrix("X", 0.244, 0.021, motor_order="thesis") @ np.array([0, 0, f_max, f_max])
    assert x[2] / plus[2] == pytest.approx(2 * math.cos(math.pi / 4))


@pytest.mark.parametrize("order", ORDERS)
@pytest.mark.parametrize("frame", FRAMES)
@given(f=st.tuples(force, force, force, force))
def test_round_trip_forces_to_inputs_and_back(frame, order, f):
    mixer = Mixer(VehicleParameters(frame=frame, motor_order=order))
    forces = np.array(f)
    u = mixer.matrix @ forces
    out, saturated = mixer.forces(u)
    assert not saturated
    np.testing.assert_allclose(out, forces, atol=1e-9)
    result = mixer.mix(u)
    np.testing.assert_allclose(result.achieved_u, u, atol=1e-9)


@pytest.mark.parametrize("frame", FRAMES)
@given(u=st.tuples(st.floats(-20, 80), st.floats(-2, 2), st.floats(-5, 5), st.floats(-5, 5)))
def test_saturated_forces_stay_within_the_motors(frame, u):
    mixer = Mixer(VehicleParameters(frame=frame))
    result = mixer.mix(np.array(u))
    assert np.all(result.motor_force_n >= mixer.force_min_n - 1e-9)
    assert np.all(result.motor_force_n <= mixer.force_max_n + 1e-9)
    assert np.all((0 <= result.motor_command) & (result.motor_command <= 255))


@pytest.mark.parametrize("frame", FRAMES)
def test_yaw_gives_way_before_roll_and_pitch(frame):
    mixer = Mixer(VehicleParameters(frame=frame))
    u = np.array([15.38, 3.0, 0.3, -0.2])  # far more yaw than the motors can give
    result = mixer.mix(u)
    assert result.saturated
    np.testing.assert_allclose(result.achieved_u[2:], u[2:], atol=1e-9)  # tilt torques intact
    assert result.achieved_u[0] == pytest.approx(u[0])                   # thrust intact
    assert 0 < result.achieved_u[1] < u[1]                                # yaw reduced, same sign


@pytest.mark.parametrize("frame", FRAMES)
def test_tilt_authority_is_kept_before_total_thrust(frame):
    mixer = Mixer(VehicleParameters(frame=frame))
    full = 4 * mixer.force_max_n
    u = np.array([full, 0.0, 0.4, 0.0])  # full throttle and a pitch correction
    result = mixer.mix(u)
    assert result.saturated
    assert result.achieved_u[2] == pytest.approx(0.4)
    assert result.achieved_u[0] < full
    u = np.array([0.5, 0.0, 0.0, -0.3])  # nearly idle with a roll correction
    result = mixer.mix(u)
    assert result.achieved_u[3] == pytest.approx(-0.3)
    assert result.achieved_u[0] > 0.5


def test_tilt_beyond_the_motors_is_scaled_not_inverted():
    mixer = Mixer(VehicleParameters(frame="X"))
    result = mixer.mix(np.array([15.0, 0.0, 10.0, 5.0]))
    ratio = result.achieved_u[2] / result.achieved_u[3]
    assert ratio == pytest.approx(2.0)  # the direction of the tilt torque is kept
    assert result.achieved_u[2] > 0


def test_thrust_compensation_eq_2_49():
    assert compensate_thrust(10.0, 0.0, 0.0) == 10.0
    assert compensate_thrust(10.0, 0.2, -0.1) == pytest.approx(10.0 / (math.cos(0.2) * math.cos(0.1)))
    # beyond 60 degrees of tilt the factor is held at 2
    assert compensate_thrust(10.0, math.radians(80), 0.0) == pytest.approx(20.0)
    assert compensate_thrust(10.0, math.pi / 2, 0.0) == pytest.approx(20.0)


def test_exact_and_fitted_inverse_differ_as_the_fits_do():
    vehicle = VehicleParameters()
    hover = np.array([vehicle.hover_thrust_n, 0, 0, 0])
    fit = Mixer(vehicle, inverse="fit").mix(hover).motor_command
    exact = Mixer(vehicle, inverse="exact").mix(hover).motor_command
    assert np.all(np.abs(fit - exact) < 2.0)  # 1.5 counts at hover
    assert vehicle.thrust.force_n(exact[0]) == pytest.approx(vehicle.hover_thrust_n / 4)
    with pytest.raises(ValueError):
        Mixer(vehicle, inverse="guess")
