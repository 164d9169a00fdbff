"""Calibration fits, the AHRS alone, the [sensors] config's refusals, and MAV_CMD_PREFLIGHT_CALIBRATION
sent by a pymavlink ground station to a running daemon."""

from __future__ import annotations

import json
import math
import re
import subprocess
import sys

import numpy as np
import pytest

from fcd.daemon.config import ConfigError, load_config
from fcd.errors import ParameterError
from fcd.estimation.ahrs import AhrsConfig, AttitudeEstimator, quaternion_from_accel_mag
from fcd.frames import quaternion_from_thesis_euler, thesis_euler_from_quaternion
from fcd.messages import AccelSample, GyroSample, MagSample
from daemon_helpers import fly, ready_vehicle
from fcd.flight.commands import CommandResult
from fcd.sensors.calibration import (ACCEL_POSITIONS, POSITION_UP_FLU, CalibrationError, Corrections, fit_accel_six,
                                     fit_ellipsoid, gyro_bias)
from mavlink_helpers import VehicleProcess, mavutil
from sitl.bench_user import BenchUser
from sitl.sensors.suite import earth_field_enu_ut

pytestmark = pytest.mark.unit


def _sphere(n, radius_ut, rng):
    d = rng.normal(size=(n, 3))
    return radius_ut * d / np.linalg.norm(d, axis=1)[:, None]


def test_the_ellipsoid_fit_recovers_hard_and_soft_iron():
    rng = np.random.default_rng(1)
    field = _sphere(2000, 30.0, rng)
    soft = np.array([[1.10, 0.05, 0.00], [0.05, 0.95, 0.02], [0.00, 0.02, 1.02]])
    hard = np.array([12.0, -5.0, 3.0])
    raw = field @ soft.T + hard + rng.normal(scale=0.3, size=field.shape)
    offset, w, residual = fit_ellipsoid(raw)
    assert np.allclose(offset, hard, atol=0.1) and residual < 0.02
    corrected = (raw - offset) @ w.T
    assert np.std(np.linalg.norm(corrected, axis=1)) < 0.5  # a sphere again
    product = w @ soft
    assert np.allclose(product / product[0, 0], np.eye(3), atol=0.01)  # the soft iron undone (up to scale)
    corrections = Corrections((0, 0, 0), (0, 0, 0), tuple(offset), tuple(map(tuple, w)))
    assert np.allclose(corrections.apply(MagSample(0.0, tuple(raw[0]))).field_flu_ut, corrected[0])


def test_the_ellipsoid_fit_refuses_a_rotation_that_did_not_cover_the_sphere():
    rng = np.random.default_rng(2)
    field = _sphere(2000, 30.0, rng)
    half = field[field[:, 2] > 5.0]  # never turned upside down
    with pytest.raises(CalibrationError, match="octants"):
        fit_ellipsoid(half + 10.0)
    with pytest.raises(CalibrationError, match="at least 200"):
        fit_ellipsoid(field[:50])
    with pytest.raises(CalibrationError, match="moved during gyro calibration"):
        gyro_bias(rng.normal(scale=0.2, size=(100, 3)))


def _rotation(roll_deg, pitch_deg):
    r, p = math.radians(roll_deg), math.radians(pitch_deg)
    rx = np.array([[1, 0, 0], [0, math.cos(r), -math.sin(r)], [0, math.sin(r), math.cos(r)]])
    ry = np.array([[math.cos(p), 0, math.sin(p)], [0, 1, 0], [-math.sin(p), 0, math.cos(p)]])
    return ry @ rx


def test_the_six_position_fit_recovers_offsets_and_scales_from_positions_a_little_off():
    g = 9.807
    rng = np.random.default_rng(4)
    offset, scale = np.array([0.12, -0.31, 0.27]), np.array([1.03, 0.97, 1.01])
    ups = [_rotation(*rng.uniform(-6.0, 6.0, 2)) @ np.array(up) for up in POSITION_UP_FLU]  # a hand is not a jig
    means = np.array([g * up / scale + offset for up in ups])
    found_offset, found_scale, residual = fit_accel_six(means, g)
    assert np.allclose(found_offset, offset, atol=1e-6) and np.allclose(found_scale, scale, atol=1e-6)
    assert residual < 1e-6
    with pytest.raises(CalibrationError, match="scales"):
        fit_accel_six(np.array([g * np.array(up) / 1.5 for up in POSITION_UP_FLU]), g)


@pytest.mark.scenario
def test_the_bench_user_stands_the_plant_where_each_position_has_its_up():
    core, hw = ready_vehicle(settle_s=0.1)
    user = BenchUser(hw.simulation.plant)
    for position, up in enumerate(POSITION_UP_FLU, start=1):
        user.place(position)
        fly(core, hw, 0.05)
        force = np.array(hw.simulation.plant.truth().specific_force_flu_mps2)
        assert np.allclose(force / np.linalg.norm(force), up, atol=1e-9), ACCEL_POSITIONS[position - 1]
    user.place(0)
    assert np.allclose(hw.simulation.plant.truth().specific_force_flu_mps2, (0.0, 0.0, core.vehicle.gravity_mps2))


@pytest.mark.scenario
def test_the_six_position_calibration_finds_the_sitl_accelerometer_biases_and_applies_them():
    core, hw = ready_vehicle(noise="gnss-module", seed=7)
    core.sensors.on_position = BenchUser(hw.simulation.plant).place
    core.take_events()
    assert core.calibrate("accel6").ok
    assert core.calibrate("gyro").result == CommandResult.TEMPORARILY_REJECTED  # one at a time
    assert core.prearm_failures()[0] == "accel6 calibration running"
    prompts = []
    for position in range(1, 7):
        assert core.sensors.asked_position() == position
        prompts += [text for _, _, text in core.take_events() if text.startswith("Place vehicle")]
        assert core.confirm_accel_position(position % 6 + 1, by_command=False).result == CommandResult.FAILED
        assert core.confirm_accel_position(position, by_command=False).ok  # older MAVProxy's COMMAND_ACK
        assert core.sensors.asked_position() == 0  # recording
        fly(core, hw, core.params["CAL_ACC_S"] + 0.05)
    assert prompts == [f"Place vehicle {name} and press any key." for name in ACCEL_POSITIONS]
    texts = [text for _, _, text in core.take_events()]
    assert "Calibration successful" in texts, texts
    assert core.sensors.accel_six_result == "success" and core.sensors.accel_six_ended == 1
    offsets = np.array([core.params[f"INS_ACCOFFS_{a}"] for a in "XYZ"])
    scales = np.array([core.params[f"INS_ACCSCAL_{a}"] for a in "XYZ"])
    bias = np.array(hw.simulation.sensors.accel_bias_mps2)
    assert np.max(np.abs(bias)) > 0.03  # the profile's biases are there to be found
    assert np.allclose(offsets, bias, atol=0.01) and np.allclose(scales, 1.0, atol=0.002)
    # Back on its feet, the corrected accelerometer reads the truth.
    fly(core, hw, 0.05)
    truth = np.array(hw.simulation.plant.truth().specific_force_flu_mps2)
    assert np.allclose(truth, (0.0, 0.0, core.vehicle.gravity_mps2))
    raw = AccelSample(0.0, tuple(truth + bias))
    assert np.allclose(core.sensors.corrections.apply(raw).accel_flu_mps2, truth, atol=0.02)


@pytest.mark.scenario
def test_a_position_the_vehicle_is_not_in_fails_the_six_position_calibration_and_stores_nothing():
    core, hw = ready_vehicle(noise="gnss-module", seed=7)  # nobody turns it
    assert core.calibrate("accel6").ok
    core.take_events()
    assert core.confirm_accel_position(1).ok  # MAV_CMD_ACCELCAL_VEHICLE_POS: no more STATUSTEXT prompts
    fly(core, hw, core.params["CAL_ACC_S"] + 0.05)
    assert core.sensors.asked_position() == 2
    assert core.confirm_accel_position(2).ok
    fly(core, hw, core.params["CAL_ACC_S"] + 0.05)
    texts = [text for _, _, text in core.take_events()]
    assert not any(t.startswith("Place vehicle") for t in texts)
    assert any(re.fullmatch(r"Calibration FAILED: vehicle not on its LEFT side: (89|90|91) deg from it", t)
               for t in texts), texts  # level, biases aside
    assert core.sensors.accel_six_result == "failed" and core.sensors.calibration is None
    assert [core.params[f"INS_ACCOFFS_{a}"] for a in "XYZ"] == [0.0, 0.0, 0.0]
    assert not any("calibration" in reason for reason in core.prearm_failures())


@pytest.mark.scenario
def test_a_compass_calibration_the_bench_user_turns_for_waits_to_be_accepted_and_finds_the_hard_iron():
    core, hw = ready_vehicle(noise="gnss-module", seed=7)
    user = BenchUser(hw.simulation.plant)
    core.sensors.on_position, core.sensors.on_turn = user.place, user.turn
    assert core.calibrate("mag", autosave=False).ok  # MAV_CMD_DO_START_MAG_CAL, param3 = 0
    fly(core, hw, 5.0)
    state = core.sensors.compass_state(hw.now_s())
    assert state.running and 0 < state.completion_pct < 100
    fly(core, hw, core.params["CAL_MAG_S"], until=lambda out: not core.sensors.compass_state(out.t_s).running)
    state = core.sensors.compass_state(hw.now_s())
    assert state.ended == 1 and state.success and not state.saved, [t for _, _, t in core.take_events()]
    assert [core.params[f"COMPASS_OFS_{a}"] for a in "XYZ"] == [0.0, 0.0, 0.0]  # not stored before it is accepted
    bias = np.array(hw.simulation.sensors.mag_bias_ut)
    assert np.max(np.abs(bias)) > 1.0 and np.allclose(state.offset_ut, bias, atol=0.5), (state.offset_ut, bias)
    assert core.accept_compass_calibration().ok
    assert np.allclose([core.params[f"COMPASS_OFS_{a}"] for a in "XYZ"], state.offset_ut)
    assert core.sensors.compass_state(hw.now_s()).saved
    fly(core, hw, 0.05)
    assert np.allclose(hw.simulation.plant.truth().specific_force_flu_mps2, (0.0, 0.0, core.vehicle.gravity_mps2))


def test_the_ahrs_starts_at_the_triad_attitude_and_follows_a_rotation():
    declination = math.radians(-5.31)
    field_enu = np.array(earth_field_enu_ut(30.0, 26.7, -5.31))
    ahrs = AttitudeEstimator(AhrsConfig(declination_rad=declination))
    # A constant yaw rate of 0.5 rad/s for 4 s from a 0.2 rad roll, sampled at 200 Hz.
    psi, theta, phi = 0.3, 0.0, 0.2
    for k in range(800):
        t = 0.005 * k
        psi_t = psi + 0.5 * t
        q = quaternion_from_thesis_euler(psi_t, theta, phi)
        r = _matrix(q)
        accel = r.T @ np.array([0.0, 0.0, 9.807])
        mag = r.T @ field_enu
        # body rate of a yaw about the world's up: R^T (0, 0, 0.5)
        rate = r.T @ np.array([0.0, 0.0, 0.5])
        out = ahrs.update([AccelSample(t, tuple(accel)), MagSample(t, tuple(mag)), GyroSample(t, tuple(rate))])
        if k == 0:
            assert np.allclose(thesis_euler_from_quaternion(quaternion_from_accel_mag(accel, mag, declination)),
                               (psi, theta, phi), atol=1e-9)
    estimate = thesis_euler_from_quaternion(out[0].quat_xyzw)
    assert np.allclose(estimate, (psi + 0.5 * 0.005 * 799, theta, phi), atol=math.radians(0.5))
    assert ahrs.steps == 799


def _matrix(q):
    x, y, z, w = q
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
                     [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
                     [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)]])


# Each AhrsConfig field's allowed range (ends included), as its docstring states it.
_AHRS_RANGES = {"accel_gain": (0.0, 20.0), "mag_gain": (0.0, 20.0), "bias_gain": (0.0, 5.0),
                "accel_trust_band": (0.0, 1.0), "declination_rad": (-math.pi, math.pi),
                "gravity_mps2": (1e-3, 100.0), "max_dt_s": (1e-4, 1.0)}


@pytest.mark.parametrize("name, value", [
    ("accel_gain", -0.01), ("accel_gain", 20.5), ("mag_gain", -1.0), ("mag_gain", 21.0), ("bias_gain", -1e-6),
    ("bias_gain", 5.5), ("accel_trust_band", -0.1), ("accel_trust_band", 1.5), ("declination_rad", -3.2),
    ("declination_rad", 3.2), ("gravity_mps2", 0.0), ("gravity_mps2", 1e-4), ("gravity_mps2", 101.0),
    ("max_dt_s", 0.0), ("max_dt_s", 5e-5), ("max_dt_s", 2.0),
    ("accel_gain", math.nan), ("mag_gain", math.inf), ("bias_gain", True), ("max_dt_s", "0.05"),
])
def test_an_ahrs_gain_outside_its_range_is_refused_naming_it(name, value):
    low, high = _AHRS_RANGES[name]
    with pytest.raises(ParameterError, match=rf"^{name} = .* is invalid: allowed a number in "
                                             rf"{re.escape(f'{low:g}..{high:g}')}$") as err:
        AhrsConfig(**{name: value})
    assert err.value.name == name
    assert getattr(AhrsConfig(**{name: low}), name) == low and getattr(AhrsConfig(**{name: high}), name) == high


@pytest.mark.parametrize("text, key", [
    ('[sensors]\nsource = "phone"\n', "sensors.source: 'phone': one of sitl, hardware"),
    ('[sensors]\nattitude = "dmp"\n', "sensors.attitude: 'dmp'"),
    ('[sensors.iio]\nrotation = "sideways"\n', "sensors.iio.rotation: rotation 'sideways'"),
    ('[sensors.iio]\nrotation = "1, 0, 0; 0, 1, 0; 0, 0, -1"\n', "sensors.iio.rotation"),
    ('[sensors.iio]\nbuffered = "yes"\n', "sensors.iio.buffered"),
    ('[sensors.iio]\nroot = "sys/bus"\n', "sensors.iio.root: 'sys/bus' must be an absolute path"),
    ('[sensors.iio]\ndevicez = []\n', "sensors.iio.devicez: unknown key"),
    ('[sensors.gnss]\nkind = "glonass"\n', "sensors.gnss.kind: 'glonass': one of gpsd, nmea, ubx, none"),
    ('[sensors.gnss]\nport = 0\n', "sensors.gnss.port"),
    ('[sensors.gnss]\nbaud = 1234\n', "sensors.gnss.baud: 1234 is not a standard baud rate"),
    ('[sensors.ahrs]\naccel_gain = -1.0\n', "sensors.ahrs.accel_gain"),
    ('[sensors]\nsource = "hardware"\n', "sensors.iio.devices: a hardware source needs"),
    ('[sensors]\nsource = "hardware"\n[sensors.iio]\ndevices = ["mpu9250"]\n', "sensors.attitude: no hardware"),
    ('[sitl]\nsensor_path = "hil"\n', "sitl.sensor_path: 'hil': one of models, iio-gpsd"),
    ('[sensors]\ninjection = true\n', "sensors.injection: needs source = 'hardware'"),
    ('[sensors]\ninjection_position = "mocap"\n', "sensors.injection_position: 'mocap'"),
])
def test_a_bad_sensors_config_is_refused_naming_the_key(tmp_path, text, key):
    path = tmp_path / "fcd.toml"
    path.write_text(text)
    with pytest.raises(ConfigError) as refused:
        load_config(path)
    assert key in str(refused.value) and "\n" not in str(refused.value)


@pytest.mark.e2e
def test_fcd_run_exits_2_naming_a_bad_sensors_key(tmp_path):
    path = tmp_path / "fcd.toml"
    path.write_text('[sensors.gnss]\nkind = "glonass"\n')
    result = subprocess.run([sys.executable, "-m", "fcd", "run", "--sitl", "--config", str(path)],
                            capture_output=True, text=True, timeout=120)
    assert result.returncode == 2 and "sensors.gnss.kind" in result.stderr and len(result.stderr.splitlines()) == 1


def _statustext(v, condition, timeout_s: float = 30.0) -> str:
    """The text of the next STATUSTEXT satisfying ``condition``; only a hang exhausts ``timeout_s`` of wall time
    (the lockstep daemon's simulated seconds take whatever wall time this machine gives them)."""
    m = v.recv("STATUSTEXT", lambda m: condition(m.text), timeout=timeout_s)
    assert m is not None, f"no such STATUSTEXT in {timeout_s} s:\n" + v.log_tail()
    return m.text


@pytest.mark.e2e
def test_preflight_calibration_from_a_ground_station_is_stored_reported_and_refused_armed(tmp_path):
    calibration = mavutil.mavlink.MAV_CMD_PREFLIGHT_CALIBRATION
    with VehicleProcess(tmp_path, extra_config='[sitl]\nnoise = "gnss-module"\n', params={"FS_GCS_ENABLE": 0}) as v:
        assert v.command(calibration, 1) == mavutil.mavlink.MAV_RESULT_ACCEPTED  # gyro
        _statustext(v, lambda t: t.startswith("gyro calibrated: bias"))
        v.mav.param_request_read_send(1, 1, b"INS_GYROFFS_X", -1)
        value = v.recv("PARAM_VALUE", lambda m: m.param_id == "INS_GYROFFS_X")
        assert value is not None and value.param_value != 0.0
        assert v.command(calibration) == mavutil.mavlink.MAV_RESULT_DENIED  # nothing asked
        v.mav.set_mode_send(1, mavutil.mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 4)
        v.arm_when_ready(60)
        assert v.command(calibration, 1) == mavutil.mavlink.MAV_RESULT_TEMPORARILY_REJECTED
        _statustext(v, lambda t: t == "Disarm before calibration")
        assert v.command(calibration, 0, 0, 0, 0, 1) == mavutil.mavlink.MAV_RESULT_TEMPORARILY_REJECTED  # six positions
        _statustext(v, lambda t: t == "Disarm before calibration")
    stored = json.loads((tmp_path / "params.json").read_text())["values"]
    assert stored["INS_GYROFFS_X"] == pytest.approx(value.param_value, rel=1e-5)
