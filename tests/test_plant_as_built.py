"""A plant built as people build vehicles: unequal motors, each with its own lag, an IMU off the centre of mass.

Each test fails without its feature: a degraded motor turns the vehicle open loop
as the input matrix says, a lag delays each motor's thrust by its own time
constant, the lever arm adds omega' x r + omega x (omega x r) to the accelerometer,
a misalignment turns what the gyro and accelerometer see, and the nominal values
leave the plant bit for bit as it was.
"""

import math

import numpy as np
import pytest

from fcd.errors import ParameterError
from fcd.messages import AccelSample, GyroSample
from fcd.mixing import input_matrix
from fcd.models.vehicle import VehicleParameters, load_vehicle
from sitl.plant.disturbances import Disturbances, Push
from sitl.plant.dynamics import Plant, PlantConfig
from sitl.sensors.suite import SensorSuite
from sitl.simulation import Simulation

pytestmark = pytest.mark.unit

MODELS = ("newton-euler", "euler-lagrange")
G = 9.807


def airborne(z_m: float = 50.0, yaw_rate_rads: float = 0.0) -> np.ndarray:
    x = np.zeros(12)
    x[4], x[7] = z_m, yaw_rate_rads
    return x


def hover_command(vehicle: VehicleParameters) -> float:
    return vehicle.thrust.command_exact(vehicle.hover_thrust_n / 4)


# -- motors ------------------------------------------------------------------------------

@pytest.mark.parametrize("frame", ["X", "+"])
@pytest.mark.parametrize("weak", range(4))
def test_a_weaker_motor_turns_the_vehicle_open_loop_as_the_input_matrix_says(frame, weak):
    scale = [1.0] * 4
    scale[weak] = 0.85
    vehicle = VehicleParameters(frame=frame, motor_thrust_scale=scale)
    plant = Plant(vehicle, PlantConfig(), airborne())
    command = hover_command(vehicle)
    plant.set_motor_commands([command] * 4)
    plant.advance(0.01)
    forces = np.array(plant.truth().motor_force_n)
    assert forces == pytest.approx(np.multiply(scale, vehicle.thrust.force_n(command)), rel=1e-12)
    u = input_matrix(frame, vehicle.arm_length_m, vehicle.yaw_torque_constant_m) @ forces
    x = plant.thesis_state()
    j = {7: vehicle.jzz_kgm2, 9: vehicle.jyy_kgm2, 11: vehicle.jxx_kgm2}
    for index, u_index in ((7, 1), (9, 2), (11, 3)):
        # the rates the torques of the unbalanced thrust give in 10 ms (gyroscopic terms: a few 1e-5)
        assert x[index] == pytest.approx(u[u_index] / j[index] * 0.01, rel=0.02, abs=2e-5)
    # The missing thrust: the vehicle sinks, and it really turns (yaw in both frames).
    assert x[5] == pytest.approx((u[0] - vehicle.hover_thrust_n) / vehicle.mass_kg * 0.01, rel=0.02)
    assert abs(x[7]) > 1e-3


def test_equal_motors_hover_without_turning():
    vehicle = VehicleParameters(motor_thrust_scale=(0.9, 0.9, 0.9, 0.9))
    plant = Plant(vehicle, PlantConfig(), airborne())
    plant.set_motor_commands([vehicle.thrust.command_exact(vehicle.hover_thrust_n / 4 / 0.9)] * 4)
    plant.advance(2.0)
    x = plant.thesis_state()
    assert np.abs(x[6:]).max() < 1e-9
    assert abs(x[4] - 50.0) < 1e-3


@pytest.mark.parametrize("model", MODELS)
def test_each_motor_lags_with_its_own_time_constant(model):
    taus = (0.0, 0.02, 0.05, 0.1)
    vehicle = VehicleParameters(motor_time_constant_s=taus)
    plant = Plant(vehicle, PlantConfig(model=model), airborne())
    plant.set_motor_commands([200.0] * 4)
    target = vehicle.thrust.force_n(200.0)
    plant.advance(0.05)
    forces = plant.truth().motor_force_n
    assert forces[0] == target   # no lag: the thrust at the first step
    for force, tau in zip(forces[1:], taus[1:]):
        assert force == pytest.approx(target * (1.0 - math.exp(-0.05 / tau)), rel=1e-9)
    assert forces[1] > forces[2] > forces[3]


def test_a_scalar_lag_is_every_motors():
    assert VehicleParameters(motor_time_constant_s=0.03).motor_time_constant_s == (0.03,) * 4
    assert VehicleParameters(motor_time_constant_s=[0, 0.01, 0.02, 0.03]).motor_time_constant_s \
        == (0.0, 0.01, 0.02, 0.03)


# -- the IMU's mount ---------------------------------------------------------------------

@pytest.mark.parametrize("model", MODELS)
def test_the_lever_arm_adds_the_centripetal_acceleration(model):
    """Spinning about z in free fall: the CM feels nothing, an IMU at r feels -omega^2 r (towards the axis)."""
    omega, r = 3.0, (0.1, -0.05, 0.02)
    vehicle = VehicleParameters(imu_offset_m=r)
    plant = Plant(vehicle, PlantConfig(model=model), airborne(yaw_rate_rads=omega))
    plant.advance(0.2)
    truth = plant.truth()
    assert truth.specific_force_flu_mps2 == pytest.approx((0.0, 0.0, 0.0), abs=1e-12)
    assert truth.imu_specific_force_mps2 == pytest.approx((-omega ** 2 * r[0], -omega ** 2 * r[1], 0.0),
                                                          rel=1e-9, abs=1e-12)
    assert truth.imu_rate_rads == truth.rate_flu_rads  # aligned


def test_the_lever_arm_adds_the_tangential_acceleration():
    """A torque spins the vehicle up: an IMU ahead of the CM feels omega' x r."""
    tau_nm, r = (0.05, 0.0, 0.0), (0.1, 0.0, 0.0)   # thesis (tau_psi, tau_theta, tau_phi): a yaw torque
    vehicle = VehicleParameters(imu_offset_m=r)
    push = Push(0.0, 1.0, force_enu_n=(0.0, 0.0, 0.0), torque_thesis_nm=tau_nm)
    plant = Plant(vehicle, PlantConfig(disturbances=Disturbances(pushes=(push,))), airborne())
    truth = plant.truth()   # at rest, motors off, in free fall: only the tangential term
    yaw_acceleration = tau_nm[0] / vehicle.jzz_kgm2
    assert truth.imu_specific_force_mps2 == pytest.approx((0.0, yaw_acceleration * r[0], 0.0), abs=1e-12)


def test_the_accelerometer_samples_what_its_mount_feels():
    omega, r = 2.0, (0.0, 0.08, 0.0)
    plant = Plant(VehicleParameters(imu_offset_m=r), PlantConfig(), airborne(yaw_rate_rads=omega))
    samples = Simulation(plant, SensorSuite("ideal")).advance(0.1)
    accel = [s.accel_flu_mps2 for s in samples if isinstance(s, AccelSample)]
    assert len(accel) == 40
    assert accel[-1] == pytest.approx((0.0, -omega ** 2 * r[1], 0.0), abs=1e-9)


@pytest.mark.parametrize("angles_deg", [(0.0, 1.5, 0.0), (-2.0, 0.0, 0.0), (1.0, -1.0, 2.0)])
def test_a_misalignment_turns_the_gravity_reading_by_its_angle(angles_deg):
    plant = Plant(VehicleParameters(imu_misalignment_deg=angles_deg))   # on the ground, level
    truth = plant.truth()
    f = np.array(truth.imu_specific_force_mps2)
    assert truth.specific_force_flu_mps2 == pytest.approx((0.0, 0.0, G), abs=1e-12)
    assert np.linalg.norm(f) == pytest.approx(G, rel=1e-12)
    roll, pitch, _ = np.radians(angles_deg)
    # The IMU's z axis is tilted from the vertical by the roll and pitch (the yaw turns about it).
    tilt = math.acos(math.cos(roll) * math.cos(pitch))
    assert math.acos(f[2] / G) == pytest.approx(tilt, rel=1e-9, abs=1e-12)
    if angles_deg == (0.0, 1.5, 0.0):
        # Pitched nose up on the vehicle: gravity's reaction leans back in the IMU's axes.
        assert f == pytest.approx((-G * math.sin(pitch), 0.0, G * math.cos(pitch)), rel=1e-12)


def test_a_misalignment_turns_the_gyro_reading():
    omega, roll_deg = 1.0, 2.0
    plant = Plant(VehicleParameters(imu_misalignment_deg=(roll_deg, 0.0, 0.0)), PlantConfig(),
                  airborne(yaw_rate_rads=omega))
    samples = Simulation(plant, SensorSuite("ideal")).advance(0.02)
    gyro = [s.rate_flu_rads for s in samples if isinstance(s, GyroSample)][-1]
    a = math.radians(roll_deg)
    assert gyro == pytest.approx((0.0, omega * math.sin(a), omega * math.cos(a)), rel=1e-12, abs=1e-15)


# -- the nominal plant is the plant without these fields ------------------------------------

def _flight(vehicle: VehicleParameters, model: str) -> np.ndarray:
    push = Push(0.3, 0.2, force_enu_n=(0.2, 0.0, 0.0), torque_thesis_nm=(0.01, -0.02, 0.015))
    x0 = airborne(yaw_rate_rads=0.3)
    x0[9] = 0.1
    plant = Plant(vehicle, PlantConfig(model=model, disturbances=Disturbances(pushes=(push,))), x0)
    hover = hover_command(vehicle)
    rows = []
    for k in range(20):
        plant.set_motor_commands([hover + k % 3, hover - 1.0, hover + 0.5, hover])
        rows.extend(plant.step_recording([7, 13, 30]))
    return np.array(rows)


@pytest.mark.scenario
@pytest.mark.parametrize("model", MODELS)
def test_nominal_motors_and_mount_fly_bit_for_bit_as_the_plant_without_them(model):
    explicit = VehicleParameters(motor_thrust_scale=[1, 1, 1, 1], motor_time_constant_s=0,
                                 imu_offset_m=[0.0, -0.0, 0.0], imu_misalignment_deg=(0, 0, 0))
    rows = _flight(VehicleParameters(), model)
    assert np.array_equal(_flight(explicit, model), rows)
    # With the IMU at the centre of mass, aligned, it measures exactly the body's values.
    assert np.array_equal(rows[:, 23:26], rows[:, 15:18]) and np.array_equal(rows[:, 26:29], rows[:, 12:15])


# -- validation and the vehicle file ------------------------------------------------------

@pytest.mark.parametrize("name, value, allowed", [
    ("motor_thrust_scale", (1.0, 1.0, 1.0, 1.6), "0.5 <= value <= 1.5"),
    ("motor_thrust_scale", (1.0, 1.0, 1.0), "4 numbers"),
    ("motor_thrust_scale", 1.0, "4 numbers"),
    ("motor_time_constant_s", 0.3, "0 <= value <= 0.2 s"),
    ("motor_time_constant_s", (0.0, 0.0, -0.01, 0.0), "0 <= value <= 0.2 s"),
    ("imu_offset_m", (0.3, 0.0, 0.0), "-0.244 <= value <= 0.244 m"),
    ("imu_offset_m", (0.0, math.nan, 0.0), "3 numbers"),
    ("imu_misalignment_deg", (0.0, 2.5, 0.0), "-2 <= value <= 2 deg"),
    ("imu_misalignment_deg", (0.0, True, 0.0), "3 numbers"),
])
def test_bad_motors_and_mounts_are_refused_naming_the_field_and_range(name, value, allowed):
    with pytest.raises(ParameterError) as err:
        VehicleParameters(**{name: value})
    assert err.value.name == name
    assert allowed in str(err.value)


def test_a_vehicle_file_builds_a_degraded_vehicle_and_names_a_bad_field(tmp_path):
    good = tmp_path / "good.toml"
    good.write_text("[vehicle]\nmotor_thrust_scale = [1.0, 1.0, 0.85, 1.0]\nmotor_time_constant_s = 0.03\n"
                    "imu_offset_m = [0.05, 0.0, 0.02]\nimu_misalignment_deg = [0.5, -1.0, 0]\n")
    vehicle = load_vehicle(str(good))
    assert vehicle.motor_thrust_scale == (1.0, 1.0, 0.85, 1.0)
    assert vehicle.motor_time_constant_s == (0.03,) * 4
    assert vehicle.imu_offset_m == (0.05, 0.0, 0.02)
    assert vehicle.imu_misalignment_deg == (0.5, -1.0, 0.0)
    for text, key in (("motor_thrust_scale = [1.0, 1.0, 0.3, 1.0]", "vehicle.motor_thrust_scale"),
                      ("motor_time_constant_s = [0.01, 0.02]", "vehicle.motor_time_constant_s"),
                      ('imu_offset_m = "ahead"', "vehicle.imu_offset_m"),
                      ("imu_misalignment_deg = [0, 0, 5]", "vehicle.imu_misalignment_deg")):
        bad = tmp_path / "bad.toml"
        bad.write_text(f"[vehicle]\n{text}\n")
        with pytest.raises(ParameterError) as err:
            load_vehicle(str(bad))
        assert err.value.name == key
        assert key in str(err.value)


def test_the_motors_and_mount_do_not_change_the_controller_design(tmp_path, monkeypatch):
    """The controllers are designed for four equal motors and an IMU at the CM: the cached design is reused."""
    from fcd.control import cache

    monkeypatch.setenv("FCD_CACHE_DIR", str(tmp_path))
    built = VehicleParameters(motor_thrust_scale=(1.0, 0.9, 1.0, 1.0), motor_time_constant_s=0.03,
                              imu_offset_m=(0.05, 0.0, 0.0), imu_misalignment_deg=(1.0, 0.0, 0.0))
    assert cache._plain(built) == cache._plain(VehicleParameters())
