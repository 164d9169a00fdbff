"""The centre-of-gravity offset: r x F in the plant, bit for bit the old plant at zero, trimmed in closed loop.

``tests/data/plant_reference.npz`` holds trajectories flown by the plant as it was
before it had a CG offset (regenerate with ``python tests/test_plant_cg_offset.py``
only when a change to the plant is meant to change its trajectories).
"""

import math
from pathlib import Path

import numpy as np
import pytest

from fcd.errors import ParameterError
from fcd.models.vehicle import VehicleParameters, load_vehicle
from sitl.plant.disturbances import Disturbances, Gusts, Push
from sitl.plant.dynamics import Plant, PlantConfig

pytestmark = pytest.mark.unit

REFERENCE = Path(__file__).resolve().parent / "data" / "plant_reference.npz"
CASES = (("newton-euler", "X", 0.0), ("newton-euler", "+", 0.02), ("euler-lagrange", "X", 0.02),
         ("euler-lagrange", "+", 0.0))


def _hover_command(vehicle: VehicleParameters) -> float:
    return vehicle.thrust.command_exact(vehicle.hover_thrust_n / 4)


def reference_trajectory(model: str, frame: str, motor_time_constant_s: float, vehicle=None) -> np.ndarray:
    """Two seconds of open-loop flight that exercises every input, gusts and a push.

    Returns the eq. 2.30 state and the four motor forces every 50 ms, shape (40, 16).  The commands go
    to the outputs the thesis numbers, as the stored reference was flown (``motor_order = "thesis"``).
    """
    vehicle = (vehicle or VehicleParameters(frame=frame)).with_overrides(
        {"motor_order": "thesis"}).with_overrides(
        {"motor_time_constant_s": motor_time_constant_s})
    gusts = Gusts(peak_force_enu_n=(0.8, -0.4, 0.3), period_s=0.7, duration_s=0.3, start_s=0.1)
    push = Push(1.2, 0.2, force_enu_n=(0.0, 0.5, 0.0), torque_thesis_nm=(0.01, -0.02, 0.015))
    config = PlantConfig(model=model,
                         disturbances=Disturbances(steady_wind_force_enu_n=(0.2, 0.1, 0.0), gusts=gusts,
                                                   pushes=(push,)))
    x0 = np.zeros(12)
    x0[4], x0[7], x0[9], x0[11] = 10.0, 0.05, -0.03, 0.02
    plant = Plant(vehicle, config, x0)
    hover = _hover_command(vehicle)
    rows = []
    for k in range(40):
        wobble = 0.4 * math.sin(0.9 * k)
        plant.set_motor_commands([hover + wobble, hover - 0.5 * wobble, hover + 0.1 * (k % 3), hover - wobble])
        plant.step(50)
        truth = plant.truth()
        rows.append(np.concatenate([plant.thesis_state(), truth.motor_force_n]))
    return np.array(rows)


#: How far a trajectory may be from the stored one [m, m/s, rad, rad/s, N].  The file was
#: written on one machine; numba compiles the plant for the CPU it runs on (fused
#: multiply-adds where the CPU has them, its libm's sin and cos), so another machine may
#: differ in the last bits: the mass changed by 1e-15 (about one unit in the last place)
#: moves the trajectory by 4e-14, while 1e-9 of the mass moves it by 4e-9 and 1e-9 of
#: J_xx by 9e-10, so any change to the plant's physics still shows.
STORED_TOLERANCE = 1e-10


@pytest.mark.parametrize("model, frame, tau_s", CASES)
def test_with_zero_offset_the_plant_flies_bit_for_bit_as_before_it_had_one(model, frame, tau_s):
    with np.load(REFERENCE) as stored:
        expected = stored[f"{model}-{frame}-{tau_s}"]
    explicit_zero = VehicleParameters(frame=frame, cg_offset_x_m=0.0, cg_offset_y_m=-0.0, cg_offset_z_m=0.0)
    default = reference_trajectory(model, frame, tau_s)
    # Bit for bit on this machine: a zero offset takes the same arithmetic as no offset.
    assert np.array_equal(reference_trajectory(model, frame, tau_s, explicit_zero), default)
    np.testing.assert_allclose(default, expected, rtol=0.0, atol=STORED_TOLERANCE)


def _pitch_roll_acceleration(vehicle: VehicleParameters, model: str) -> tuple[float, float, float]:
    """Right-handed body angular accelerations (p', q', r') [rad/s^2] over the first 1 ms at hover commands."""
    x0 = np.zeros(12)
    x0[4] = 10.0
    plant = Plant(vehicle, PlantConfig(model=model), x0)
    plant.set_motor_commands([_hover_command(vehicle)] * 4)
    plant.step(1)
    rates = plant.truth().rate_flu_rads
    return tuple(r / plant.dt_s for r in rates)


@pytest.mark.parametrize("model", ("newton-euler", "euler-lagrange"))
@pytest.mark.parametrize("frame", ("X", "+"))
@pytest.mark.parametrize("offset", ((0.02, 0.0, 0.0), (0.0, -0.015, 0.0), (0.01, 0.01, 0.03)))
def test_an_offset_cg_gives_the_moment_r_cross_f_of_the_thrust(model, frame, offset):
    """Equal motors at hover, controller off: the only moment is (p_i - c) x F_i summed, i.e. -c x T e_z."""
    vehicle = VehicleParameters(frame=frame, cg_offset_x_m=offset[0], cg_offset_y_m=offset[1],
                                cg_offset_z_m=offset[2])
    thrust_n = 4.0 * vehicle.thrust.force_n(_hover_command(vehicle))
    moment = np.cross(-np.asarray(offset), [0.0, 0.0, thrust_n])  # FLU, right-handed [N m]
    p_dot, q_dot, r_dot = _pitch_roll_acceleration(vehicle, model)
    assert p_dot == pytest.approx(moment[0] / vehicle.jxx_kgm2, rel=1e-3, abs=1e-9)
    assert q_dot == pytest.approx(moment[1] / vehicle.jyy_kgm2, rel=1e-3, abs=1e-9)
    # No yaw moment: only the gyroscopic product of the growing roll and pitch rates (~1e-4 rad/s^2).
    assert r_dot == pytest.approx(0.0, abs=1e-3)


def test_a_forward_cg_pitches_the_nose_down_and_the_vehicle_moves_forward():
    """CG ahead of the motors' centre: the thrust acts behind it, theta grows and the vehicle goes +x."""
    vehicle = VehicleParameters(cg_offset_x_m=0.02)
    x0 = np.zeros(12)
    x0[4] = 10.0
    plant = Plant(vehicle, PlantConfig(), x0)
    plant.set_motor_commands([_hover_command(vehicle)] * 4)
    plant.advance(0.5)
    x = plant.thesis_state()
    expected_theta = 0.5 * (0.02 * vehicle.hover_thrust_n / vehicle.jyy_kgm2) * 0.5 ** 2
    assert x[8] == pytest.approx(expected_theta, rel=0.02)
    assert x[1] > 0.0 and abs(x[10]) < 1e-12


def test_a_vertical_offset_alone_changes_nothing_for_pure_thrust():
    """The thrust is parallel to body z, so r_z contributes nothing to r x F: same flight as zero offset."""
    level = reference_trajectory("newton-euler", "X", 0.0)
    low_cg = reference_trajectory("newton-euler", "X", 0.0, VehicleParameters(frame="X", cg_offset_z_m=-0.05))
    assert np.array_equal(level, low_cg)


@pytest.mark.parametrize("key", ("cg_offset_x_m", "cg_offset_y_m", "cg_offset_z_m"))
def test_an_offset_beyond_half_the_arm_is_refused_naming_the_key(key):
    with pytest.raises(ParameterError) as err:
        VehicleParameters(**{key: 0.13})
    assert err.value.name == key
    assert "0.122" in str(err.value)
    assert VehicleParameters(**{key: -0.12}).cg_offset_flu_m == tuple(-0.12 if k == key else 0.0
                                                                      for k in ("cg_offset_x_m", "cg_offset_y_m",
                                                                                "cg_offset_z_m"))
    with pytest.raises(ParameterError) as err:
        VehicleParameters(**{key: math.nan})
    assert err.value.name == key


def test_a_vehicle_file_sets_the_offset_and_names_a_bad_one(tmp_path):
    good = tmp_path / "good.toml"
    good.write_text("[vehicle]\narm_length_m = 0.3\ncg_offset_x_m = 0.01\ncg_offset_y_m = -0.005\n")
    assert load_vehicle(str(good)).cg_offset_flu_m == (0.01, -0.005, 0.0)
    bad = tmp_path / "bad.toml"
    bad.write_text("[vehicle]\ncg_offset_y_m = 0.2\n")
    with pytest.raises(ParameterError) as err:
        load_vehicle(str(bad))
    assert err.value.name == "vehicle.cg_offset_y_m"


def test_a_cg_offset_does_not_change_the_controller_design(tmp_path, monkeypatch):
    """The designs are for the geometric centre: an offset vehicle reuses the cached design."""
    from fcd.control.designer import design_controller

    monkeypatch.setenv("FCD_CACHE_DIR", str(tmp_path))
    first = design_controller("stabilize", "lqi", VehicleParameters(), design="thesis")
    offset = design_controller("stabilize", "lqi", VehicleParameters(cg_offset_x_m=0.03, cg_offset_z_m=-0.02),
                               design="thesis")
    assert not first.report["cached"] and offset.report["cached"]
    assert np.array_equal(first.d_c, offset.d_c)


@pytest.mark.scenario
def test_althold_lqi_trims_a_forward_cg_out_with_the_moment_balance_r_x_f_asks_for():
    """The transient pitches the nose down; then the theta integrator holds it level, with the front
    motors carrying more: F_front (L_x - c) = F_rear (L_x + c), so the thrust's moment about the CG is zero."""
    from fcd.models.linearization import STATE_NAMES
    from sitl.scenarios.flights import run_scenario

    offset_m = 0.03
    vehicle = VehicleParameters(cg_offset_x_m=offset_m)
    result = run_scenario("althold-step", controller="lqi", estimator="truth", plant_vehicle=vehicle,
                          duration_s=9.0)
    assert result.passed
    theta = result.state[:, STATE_NAMES.index("theta")]
    settled = result.t_s >= 8.0
    assert theta.max() > 0.003                          # nose down first, as r x F says
    assert np.abs(theta[settled]).max() < 1e-4          # then level: the integrator absorbed it
    assert np.abs(result.state[settled, STATE_NAMES.index("z")] - 2.0).max() < 1e-3
    forces = np.array([[vehicle.thrust.force_n(c) for c in row] for row in result.motor_command[settled]])
    from fcd.models.motors import motor_table

    motors = motor_table(vehicle.frame, vehicle.motor_order)  # ArduCopter's 'X': M1, M3 front; M2, M4 rear
    front = sum(forces[:, m.number - 1] for m in motors if m.forward == 1)
    rear = sum(forces[:, m.number - 1] for m in motors if m.forward == -1)
    lx = vehicle.arm_length_m * math.cos(math.pi / 4)
    np.testing.assert_allclose(front / rear, (lx + offset_m) / (lx - offset_m), rtol=1e-3)
    np.testing.assert_allclose(front + rear, vehicle.hover_thrust_n, rtol=1e-3)
    # What the offset cannot be trimmed out of: the tilt of the transient left a forward speed
    # (althold holds no position).
    assert result.state[-1, STATE_NAMES.index("dx")] > 0.1


if __name__ == "__main__":
    REFERENCE.parent.mkdir(exist_ok=True)
    np.savez_compressed(REFERENCE, **{f"{m}-{f}-{tau}": reference_trajectory(m, f, tau) for m, f, tau in CASES})
    print(f"wrote {REFERENCE.name}")
