"""The SITL plant: equilibrium, free fall, ground contact, disturbances, motors, determinism."""

import math

import numpy as np
import pytest

from fcd.errors import ParameterError
from fcd.mixing import input_matrix
from fcd.models.vehicle import VehicleParameters
from sitl.plant.disturbances import Disturbances, Gusts, Push
from sitl.plant.dynamics import Plant, PlantConfig

pytestmark = pytest.mark.unit

MODELS = ("newton-euler", "euler-lagrange")
G = 9.807


def airborne(z_m: float = 10.0) -> np.ndarray:
    x = np.zeros(12)
    x[4] = z_m
    return x


def hover_command(vehicle: VehicleParameters) -> float:
    return vehicle.thrust.command_exact(vehicle.hover_thrust_n / 4)


@pytest.mark.parametrize("model", MODELS)
@pytest.mark.parametrize("frame", ["+", "X"])
def test_hover_at_the_equilibrium_input_stays_put(model, frame):
    vehicle = VehicleParameters(frame=frame)
    plant = Plant(vehicle, PlantConfig(model=model), airborne())
    plant.set_motor_commands([hover_command(vehicle)] * 4)
    plant.advance(10.0)
    x = plant.thesis_state()
    drift = np.linalg.norm(x[[0, 2, 4]] - [0, 0, 10])
    assert drift < 1e-3
    assert np.abs(x[6:]).max() < 1e-9
    assert not plant.landed


@pytest.mark.parametrize("model", MODELS)
def test_free_fall_at_zero_thrust(model):
    plant = Plant(VehicleParameters(), PlantConfig(model=model), airborne(100.0))
    plant.advance(2.0)
    x = plant.thesis_state()
    assert x[4] == pytest.approx(100.0 - 0.5 * G * 4.0, abs=1e-9)
    assert x[5] == pytest.approx(-G * 2.0, abs=1e-9)
    assert plant.truth().specific_force_flu_mps2 == pytest.approx((0, 0, 0), abs=1e-12)


@pytest.mark.parametrize("model", MODELS)
def test_ground_holds_a_resting_vehicle(model):
    vehicle = VehicleParameters()
    plant = Plant(vehicle, PlantConfig(model=model))
    assert plant.landed
    # 95 % of the weight in thrust, a yaw torque and a breeze: it stays put.
    light = vehicle.thrust.command_exact(0.95 * vehicle.hover_thrust_n / 4)
    plant.set_motor_commands([light, light * 1.02, light, light * 1.02])
    plant.advance(5.0)
    truth = plant.truth()
    assert truth.landed
    assert truth.position_enu_m == (0.0, 0.0, 0.0)
    assert truth.specific_force_flu_mps2 == pytest.approx((0, 0, G))
    # More thrust than weight: it leaves the ground and climbs.
    plant.set_motor_commands([vehicle.thrust.command_exact(1.2 * vehicle.hover_thrust_n / 4)] * 4)
    plant.advance(1.0)
    assert not plant.landed
    assert plant.thesis_state()[4] > 0.5


@pytest.mark.parametrize("model", MODELS)
def test_a_drop_ends_in_a_touchdown_at_rest(model):
    plant = Plant(VehicleParameters(), PlantConfig(model=model), airborne(1.0))
    plant.advance(1.0)
    x = plant.thesis_state()
    assert plant.landed and x[4] == 0.0 and np.all(x[[1, 3, 5]] == 0.0)
    assert plant.touchdown_speed_mps == pytest.approx(math.sqrt(2 * G * 1.0), rel=0.01)
    plant.advance(1.0)
    assert plant.thesis_state()[4] == 0.0  # never sinks through


def test_steady_wind_accelerates_by_f_over_m():
    vehicle = VehicleParameters()
    config = PlantConfig(disturbances=Disturbances(steady_wind_force_enu_n=(1.568, -3.136, 0.0)))
    plant = Plant(vehicle, config, airborne())
    plant.set_motor_commands([hover_command(vehicle)] * 4)
    plant.advance(1.0)
    x = plant.thesis_state()
    assert x[1] == pytest.approx(1.0, rel=1e-6) and x[3] == pytest.approx(-2.0, rel=1e-6)
    assert x[0] == pytest.approx(0.5, rel=1e-6)


@pytest.mark.parametrize("model", MODELS)
@pytest.mark.parametrize("axis, inertia, index", [(0, 0.0336, 7), (1, 0.0124, 9), (2, 0.0135, 11)])
def test_a_torque_push_gives_tau_over_j(model, axis, inertia, index):
    vehicle = VehicleParameters()
    torque = [0.0, 0.0, 0.0]
    torque[axis] = 0.01
    config = PlantConfig(model=model, disturbances=Disturbances(pushes=(Push(0.0, 0.1, torque_thesis_nm=tuple(torque)),)))
    plant = Plant(vehicle, config, airborne())
    plant.set_motor_commands([hover_command(vehicle)] * 4)
    plant.advance(0.1)
    rate = plant.thesis_state()[index]
    assert rate == pytest.approx(0.01 / inertia * 0.1, rel=1e-3)
    plant.advance(0.1)
    assert plant.thesis_state()[index] == pytest.approx(rate, rel=1e-3)  # the push is over


def test_tilt_moves_the_vehicle_as_the_linear_model_says():
    """theta > 0 accelerates towards +x and phi > 0 towards +y (eq. 2.47)."""
    vehicle = VehicleParameters()
    for index, accel_index in ((8, 1), (10, 3)):
        x0 = airborne()
        x0[index] = 0.05
        plant = Plant(vehicle, PlantConfig(), x0)
        plant.set_motor_commands([hover_command(vehicle)] * 4)
        plant.advance(0.1)
        v = plant.thesis_state()[accel_index]
        assert v == pytest.approx(G * math.tan(0.05) * 0.1, rel=0.02)


@pytest.mark.parametrize("frame", ["+", "X"])
def test_differential_thrust_turns_as_the_input_matrix_says(frame):
    vehicle = VehicleParameters(frame=frame)
    plant = Plant(vehicle, PlantConfig(), airborne())
    c = hover_command(vehicle)
    commands = np.array([c + 5, c, c - 5, c])
    plant.set_motor_commands(commands)
    plant.advance(0.01)
    forces = [vehicle.thrust.force_n(v) for v in commands]
    u = input_matrix(frame, vehicle.arm_length_m, vehicle.yaw_torque_constant_m) @ forces
    x = plant.thesis_state()
    j = {7: vehicle.jzz_kgm2, 9: vehicle.jyy_kgm2, 11: vehicle.jxx_kgm2}
    for index, u_index in ((7, 1), (9, 2), (11, 3)):
        # gyroscopic coupling of the growing rates allows a few 1e-5 rad/s
        assert x[index] == pytest.approx(u[u_index] / j[index] * 0.01, rel=0.02, abs=2e-5)


def test_motor_lag_is_first_order():
    vehicle = VehicleParameters(motor_time_constant_s=0.05)
    plant = Plant(vehicle, PlantConfig(), airborne())
    plant.set_motor_commands([200.0] * 4)
    plant.advance(0.05)
    target = vehicle.thrust.force_n(200.0)
    assert plant.truth().motor_force_n[0] == pytest.approx(target * (1 - math.exp(-1)), rel=1e-3)


def test_commands_saturate_and_nan_stops_the_motor():
    vehicle = VehicleParameters()
    plant = Plant(vehicle, PlantConfig(), airborne())
    plant.set_motor_commands([1000.0, -50.0, math.nan, 255.0])
    plant.step(1)
    forces = plant.truth().motor_force_n
    assert forces == pytest.approx((vehicle.thrust.max_force_n, 0.0, 0.0, vehicle.thrust.max_force_n))


def test_identical_runs_give_identical_trajectories():
    def run():
        vehicle = VehicleParameters()
        gusts = Gusts(peak_force_enu_n=(1.0, 0.5, -0.2), period_s=2.0, duration_s=0.5)
        plant = Plant(vehicle, PlantConfig(disturbances=Disturbances(gusts=gusts)), airborne())
        plant.set_motor_commands([hover_command(vehicle) + 2, hover_command(vehicle), 150, 160])
        states = []
        for _ in range(300):
            plant.step(10)
            states.append(plant.thesis_state())
        return np.array(states)
    assert np.array_equal(run(), run())


def test_the_two_models_agree_in_gentle_flight():
    """Small tilts and a slow turn: Newton-Euler and Euler-Lagrange differ only in second-order terms."""
    vehicle = VehicleParameters()
    gusts = Gusts(peak_force_enu_n=(0.3, 0.2, 0.0), period_s=1.0, duration_s=0.5)
    x0 = airborne()
    x0[[7, 8, 10]] = (0.1, 0.02, -0.01)
    runs = []
    for model in MODELS:
        plant = Plant(vehicle, PlantConfig(model=model, disturbances=Disturbances(gusts=gusts)), x0)
        plant.set_motor_commands([hover_command(vehicle)] * 4)
        plant.advance(2.0)
        runs.append(plant.thesis_state())
    difference = np.abs(runs[0] - runs[1])
    assert difference.max() < 0.02
    assert np.abs(runs[0] - x0).max() > 0.2  # ...while both really moved


def test_the_plant_runs_at_1khz_by_default_and_validates_its_config():
    assert Plant(VehicleParameters()).dt_s == pytest.approx(1e-3)
    for kwargs, name in (({"model": "rk"}, "model"), ({"rate_hz": 100.0}, "rate_hz")):
        with pytest.raises(ParameterError) as err:
            PlantConfig(**kwargs)
        assert err.value.name == name
    with pytest.raises(ParameterError):
        Gusts(period_s=1.0, duration_s=2.0)
    with pytest.raises(ParameterError):
        Plant(VehicleParameters(), initial_state=[math.nan] * 12)


def test_gusts_are_half_sines_that_stop_at_their_end():
    from sitl.plant.dynamics import _external

    wind, pushes = Disturbances(gusts=Gusts((2.0, 0.0, 0.0), period_s=4.0, duration_s=1.0, start_s=1.0,
                                            end_s=6.0)).pack()
    force, torque = np.zeros(3), np.zeros(3)
    samples = {}
    for t in (0.5, 1.5, 2.5, 5.5, 9.5):
        _external(t, wind, pushes, force, torque)
        samples[t] = force[0]
    assert samples[0.5] == 0.0 and samples[2.5] == 0.0
    assert samples[1.5] == pytest.approx(2.0) and samples[5.5] == pytest.approx(2.0)
    assert samples[9.5] == 0.0  # the gust that would start at 9 s is past end_s
