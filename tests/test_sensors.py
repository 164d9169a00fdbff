"""Behaviour of the SITL sensor models (sitl.sensors.suite) and their noise profiles (sitl.sensors.noise)."""

from __future__ import annotations

import math
import statistics
from collections import Counter

import numpy as np
import pytest

from fcd.errors import ParameterError
from fcd.frames import quaternion_from_thesis_euler, thesis_euler_from_quaternion
from fcd.geodesy import THESIS_HOME, altitude_from_pressure_m, make_projection
from fcd.messages import (
    AccelSample,
    AttitudeSample,
    BaroSample,
    GnssSample,
    GyroSample,
    MagSample,
    PlantTruth,
)
from fcd.models.vehicle import VehicleParameters
from sitl.sensors.noise import GNSS_MODULE, PROFILE_NAMES, THESIS_PHONE, get_profile
from sitl.plant.dynamics import Plant
from sitl.sensors.suite import EARTH_FIELD_ENU_UT, SensorRates, SensorSuite

pytestmark = pytest.mark.unit

LOCAL = make_projection("local", THESIS_HOME)  # shared: saves building PROJ pipelines per suite


def static_truth(t_s: float, position=(0.0, 0.0, 0.0), euler=(0.0, 0.0, 0.0),
                 rate=(0.0, 0.0, 0.0), force=(0.0, 0.0, 9.807)) -> PlantTruth:
    return PlantTruth(t_s=t_s, position_enu_m=position, velocity_enu_mps=(0.0, 0.0, 0.0), euler_rad=euler,
                      euler_rate_rads=(0.0, 0.0, 0.0), rate_flu_rads=rate, specific_force_flu_mps2=force,
                      motor_force_n=(0.0, 0.0, 0.0, 0.0), landed=True)


def run(suite: SensorSuite, times, **truth_kwargs) -> list:
    out = []
    for t in times:
        out.extend(suite.sample(static_truth(t, **truth_kwargs)))
    return out


def of(samples, kind):
    return [s for s in samples if isinstance(s, kind)]


def baro_error_m(sample: BaroSample, z_m: float = 0.0) -> float:
    return altitude_from_pressure_m(sample.pressure_hpa) - (THESIS_HOME.alt_amsl_m + z_m)


def gnss_error_enu_m(sample: GnssSample, position=(0.0, 0.0, 0.0)) -> np.ndarray:
    return np.subtract(LOCAL.to_local(sample.lat_deg, sample.lon_deg, sample.alt_amsl_m), position)


def euler_error_rad(sample: AttitudeSample, euler=(0.0, 0.0, 0.0)) -> np.ndarray:
    return np.subtract(thesis_euler_from_quaternion(sample.quat_xyzw), euler)


# -- profiles and parameters --------------------------------------------------------------

def test_unknown_profile_lists_the_valid_names():
    with pytest.raises(ParameterError) as err:
        get_profile("nope")
    assert err.value.name == "noise_profile"
    for name in PROFILE_NAMES:
        assert name in str(err.value)
    with pytest.raises(ParameterError):
        SensorSuite("nope")


def test_profiles_by_name():
    assert PROFILE_NAMES == ("ideal", "thesis-phone", "gnss-module")
    for name in PROFILE_NAMES:
        assert get_profile(name).name == name


@pytest.mark.parametrize("kwargs, name", [
    ({"projection_name": "nope"}, "projection"),
    ({"seed": -1}, "seed"),
    ({"rates": None, "sea_level_pressure_hpa": 0.0}, "sea_level_pressure_hpa"),
])
def test_invalid_suite_settings_name_the_parameter(kwargs, name):
    with pytest.raises(ParameterError) as err:
        SensorSuite("ideal", **kwargs)
    assert err.value.name == name


def test_invalid_rate_names_the_parameter():
    with pytest.raises(ParameterError) as err:
        SensorRates(gyro_hz=0.0)
    assert err.value.name == "rates.gyro_hz"


# -- scheduling ---------------------------------------------------------------------------

def test_rates_over_10_s_on_a_1_khz_plant_grid():
    plant = Plant(VehicleParameters())
    suite = SensorSuite("thesis-phone", seed=3, projection=LOCAL)
    counts = Counter()
    gaps_ms = set()
    last_accel_s = None
    for _ in range(10_000):
        truth = plant.truth()
        for s in suite.sample(truth):
            assert s.t_s == truth.t_s
            counts[type(s)] += 1
            if isinstance(s, AccelSample):
                if last_accel_s is not None:
                    gaps_ms.add(round((s.t_s - last_accel_s) * 1e3))
                last_accel_s = s.t_s
        plant.step(1)
    expected = {AccelSample: 4000, GyroSample: 2000, MagSample: 500, BaroSample: 100,
                GnssSample: 10, AttitudeSample: 1000}
    for kind, n in expected.items():
        assert abs(counts[kind] - n) <= 1, kind
    assert gaps_ms == {2, 3}  # 400 Hz on a 1 ms grid: the schedule, not the call, sets the time
    assert suite.missed_samples == 0


def test_next_due_and_late_calls():
    suite = SensorSuite("ideal", projection=LOCAL)
    assert suite.next_due_s == 0.0
    assert suite.sample(static_truth(-0.5)) == []
    assert len(suite.sample(static_truth(0.0))) == 6
    assert suite.next_due_s == pytest.approx(0.0025)
    assert suite.sample(static_truth(0.002)) == []
    assert [type(s) for s in suite.sample(static_truth(0.0025 - 1e-12))] == [AccelSample]
    # A call 10 s late gives one sample per sensor, not a burst; the schedule stays on its grid.
    late = suite.sample(static_truth(10.0))
    assert Counter(type(s) for s in late) == Counter({k: 1 for k in (AccelSample, GyroSample, MagSample,
                                                                    BaroSample, GnssSample, AttitudeSample)})
    assert suite.missed_samples > 0
    assert suite.next_due_s == pytest.approx(10.0025)


# -- the ideal profile is exact -----------------------------------------------------------

def test_ideal_samples_equal_the_truth():
    position, euler = (120.0, -45.0, 17.5), (0.7, -0.3, 0.2)
    rate, force = (0.1, -0.2, 0.3), (0.5, -0.25, 9.5)
    suite = SensorSuite("ideal", seed=5, projection=LOCAL)
    samples = suite.sample(static_truth(0.0, position, euler, rate, force))
    accel, gyro, mag, baro, gnss, att = samples
    assert accel.accel_flu_mps2 == force
    assert gyro.rate_flu_rads == rate
    assert np.allclose(euler_error_rad(att, euler), 0.0, rtol=0.0, atol=1e-12)
    assert abs(baro_error_m(baro, position[2])) < 1e-6
    assert np.all(np.abs(gnss_error_enu_m(gnss, position)) < 1e-6)
    assert gnss.fix_type == 3 and gnss.satellites > 0

    # The magnetometer sees the world field rotated into the body: B_b = R^T B_w, with R
    # built independently from the quaternion.
    x, y, z, w = quaternion_from_thesis_euler(*euler)
    r = np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                  [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                  [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])
    assert np.allclose(mag.field_flu_ut, r.T @ EARTH_FIELD_ENU_UT, rtol=0.0, atol=1e-12)


def test_magnetometer_frames():
    east, north, up = EARTH_FIELD_ENU_UT
    assert 29.0 < math.dist((0, 0, 0), EARTH_FIELD_ENU_UT) < 33.0 and up < 0.0 and east < 0.0
    nose_east = of(SensorSuite("ideal", projection=LOCAL).sample(static_truth(0.0)), MagSample)[0]
    assert np.allclose(nose_east.field_flu_ut, (east, north, up), atol=1e-12)
    # psi = pi/2: nose North, body y (left) points West.
    nose_north = of(SensorSuite("ideal", projection=LOCAL).sample(static_truth(0.0, euler=(math.pi / 2, 0, 0))),
                    MagSample)[0]
    assert np.allclose(nose_north.field_flu_ut, (north, -east, up), atol=1e-12)


def test_ideal_with_a_plant_resting_on_the_ground():
    plant = Plant(VehicleParameters())
    plant.step(1)
    truth = plant.truth()
    suite = SensorSuite("ideal", start_s=truth.t_s, projection=LOCAL)
    accel, gyro, *_ = suite.sample(truth)
    assert accel.accel_flu_mps2 == truth.specific_force_flu_mps2
    assert gyro.rate_flu_rads == truth.rate_flu_rads


def test_magna_sirgas_fixes_map_back_to_the_truth():
    magna = make_projection("magna-sirgas", THESIS_HOME)
    suite = SensorSuite("ideal", projection_name="magna-sirgas")
    gnss = of(suite.sample(static_truth(0.0, position=(30.0, 40.0, 5.0))), GnssSample)[0]
    assert np.allclose(magna.to_local(gnss.lat_deg, gnss.lon_deg, gnss.alt_amsl_m), (30.0, 40.0, 5.0), atol=1e-6)


# -- determinism --------------------------------------------------------------------------

def test_identical_seeds_give_identical_streams_and_different_seeds_differ():
    times = [k * 0.001 for k in range(2000)]
    a = run(SensorSuite("thesis-phone", seed=7, projection=LOCAL), times)
    b = run(SensorSuite("thesis-phone", seed=7, projection=LOCAL), times)
    c = run(SensorSuite("thesis-phone", seed=8, projection=LOCAL), times)
    assert a == b
    assert len(a) == len(c)
    for kind in (AccelSample, GyroSample, MagSample, BaroSample, GnssSample, AttitudeSample):
        assert of(a, kind) != of(c, kind), kind


# -- thesis-phone: the static test of Fig. 4.18 -------------------------------------------

def test_thesis_phone_gnss_wanders_about_6_m_in_60_s_and_reports_over_9_m():
    wander_m, h_acc_m = [], []
    for seed in range(20):
        suite = SensorSuite("thesis-phone", seed=seed, projection=LOCAL)
        fixes = of(run(suite, [float(k) for k in range(121)]), GnssSample)
        e0, e60 = gnss_error_enu_m(fixes[0]), gnss_error_enu_m(fixes[60])
        wander_m.append(math.hypot(*(e60 - e0)[:2]))
        h_acc_m.extend(f.h_acc_m for f in fixes)
    assert 3.0 < statistics.median(wander_m) < 10.0
    assert min(h_acc_m) > 9.0
    assert max(h_acc_m) <= THESIS_PHONE.gnss.h_acc_max_m


def test_thesis_phone_baro_jumps_but_never_errs_over_2_5_m():
    errors = []
    for seed in range(3):
        suite = SensorSuite("thesis-phone", seed=seed, projection=LOCAL)
        errors.extend(baro_error_m(s) for s in of(run(suite, [k * 0.1 for k in range(6000)]), BaroSample))
    assert max(abs(e) for e in errors) <= 2.5 + 1e-6
    assert max(abs(e) for e in errors) > 1.5  # the jumps are there
    steps = np.abs(np.diff(errors))
    assert np.sum(steps > 0.8) > 10  # and they are sudden


def test_thesis_phone_attitude_drifts_to_the_measured_sizes():
    suite = SensorSuite("thesis-phone", seed=11, projection=LOCAL)
    early = of(run(suite, [k * 0.01 for k in range(50)]), AttitudeSample)
    assert np.all(np.abs(np.median([euler_error_rad(s) for s in early], axis=0)) < 0.01)
    late = of(run(suite, [600.0 + k * 0.01 for k in range(100)]), AttitudeSample)
    drift = np.median([euler_error_rad(s) for s in late], axis=0)
    assert drift == pytest.approx([0.04, -0.02, -0.01], abs=0.003)


# -- gnss-module: statistics match the documented sigmas --------------------------------

def test_gnss_module_gnss_statistics():
    g = GNSS_MODULE.gnss
    errors, h_acc = [], []
    for seed in range(150):
        suite = SensorSuite("gnss-module", seed=seed, projection=LOCAL)
        fix = of(suite.sample(static_truth(0.0)), GnssSample)[0]
        errors.append(gnss_error_enu_m(fix))
        h_acc.append(fix.h_acc_m)
        assert fix.v_acc_m == pytest.approx(fix.h_acc_m * g.v_acc_per_h_acc)
    std = np.std(errors, axis=0)
    assert std[:2] == pytest.approx([g.horizontal_sigma_m] * 2, rel=0.2)
    assert std[2] == pytest.approx(g.vertical_sigma_m, rel=0.2)
    assert g.h_acc_min_m <= min(h_acc) and max(h_acc) <= g.h_acc_max_m


def test_gnss_module_gnss_error_is_slowly_correlated():
    g = GNSS_MODULE.gnss
    changes = []
    for seed in range(100):
        suite = SensorSuite("gnss-module", seed=seed, projection=LOCAL)
        fixes = of(run(suite, [0.0, 10.0]), GnssSample)
        changes.append(gnss_error_enu_m(fixes[1])[:2] - gnss_error_enu_m(fixes[0])[:2])
    expected = g.horizontal_sigma_m * math.sqrt(2.0 * (1.0 - math.exp(-10.0 / g.error_time_constant_s)))
    assert np.std(changes) == pytest.approx(expected, rel=0.2)


def test_gnss_module_imu_mag_attitude_and_baro_white_noise():
    p = GNSS_MODULE
    rates = SensorRates()
    suite = SensorSuite("gnss-module", seed=21, projection=LOCAL)
    samples = run(suite, [k * 0.0025 for k in range(4000)])  # 10 s on the accelerometer's grid
    accel = np.array([s.accel_flu_mps2 for s in of(samples, AccelSample)])
    gyro = np.array([s.rate_flu_rads for s in of(samples, GyroSample)])
    mag = np.array([s.field_flu_ut for s in of(samples, MagSample)])
    att = np.array([euler_error_rad(s) for s in of(samples, AttitudeSample)])
    baro = np.array([baro_error_m(s) for s in of(samples, BaroSample)])
    assert np.std(accel, axis=0) == pytest.approx(
        [p.imu.accel_noise_density_mps2_per_rthz * math.sqrt(rates.accel_hz)] * 3, rel=0.2)
    assert np.std(gyro, axis=0) == pytest.approx(
        [p.imu.gyro_noise_density_rads_per_rthz * math.sqrt(rates.gyro_hz)] * 3, rel=0.2)
    assert np.std(mag, axis=0) == pytest.approx([p.mag.white_sigma_ut] * 3, rel=0.2)
    assert np.std(att, axis=0) == pytest.approx(p.attitude.white_sigma_rad, rel=0.2)
    # The drift moves by millimetres between 0.1 s samples: differences isolate the white part.
    assert np.std(np.diff(baro)) / math.sqrt(2.0) == pytest.approx(p.baro.white_sigma_m, rel=0.2)


def test_gnss_module_biases_and_baro_drift_across_seeds():
    p = GNSS_MODULE
    gyro_bias, baro_error = [], []
    for seed in range(120):
        suite = SensorSuite("gnss-module", seed=seed, projection=LOCAL)
        samples = run(suite, [k * 0.005 for k in range(100)])
        gyro_bias.append(np.mean([s.rate_flu_rads for s in of(samples, GyroSample)], axis=0))
        baro_error.append(baro_error_m(of(samples, BaroSample)[0]))
    assert np.std(gyro_bias) == pytest.approx(p.imu.gyro_bias_sigma_rads, rel=0.2)
    expected = math.hypot(p.baro.white_sigma_m, p.baro.drift_sigma_m)
    assert np.std(baro_error) == pytest.approx(expected, rel=0.2)


@pytest.mark.parametrize("profile", [THESIS_PHONE, GNSS_MODULE])
def test_each_seed_has_its_own_turn_on_biases_with_the_profiles_sigma(profile):
    """Averaging 0.25 s at rest leaves each run's constant gyro and accelerometer bias."""
    accel_bias, gyro_bias = [], []
    for seed in range(150):
        samples = run(SensorSuite(profile, seed=seed, projection=LOCAL), [k * 0.0025 for k in range(100)])
        accel_bias.append(np.mean([s.accel_flu_mps2 for s in of(samples, AccelSample)], axis=0) - (0, 0, 9.807))
        gyro_bias.append(np.mean([s.rate_flu_rads for s in of(samples, GyroSample)], axis=0))
    assert np.std(accel_bias) == pytest.approx(profile.imu.accel_bias_sigma_mps2, rel=0.2)
    assert np.std(gyro_bias) == pytest.approx(profile.imu.gyro_bias_sigma_rads, rel=0.2)
    assert len({tuple(np.round(b, 9)) for b in gyro_bias}) == 150   # every seed its own
    # The same seed, the same biases: a run is reproducible.
    again = run(SensorSuite(profile, seed=0, projection=LOCAL), [k * 0.0025 for k in range(100)])
    assert np.mean([s.rate_flu_rads for s in of(again, GyroSample)], axis=0) == pytest.approx(gyro_bias[0], abs=0)


def test_without_biases_only_the_white_noise_is_left_and_the_other_streams_stay():
    times = [k * 0.0025 for k in range(400)]
    with_bias = run(SensorSuite("thesis-phone", seed=4, projection=LOCAL), times)
    without = run(SensorSuite("thesis-phone", seed=4, projection=LOCAL, biases=False), times)
    for kind, field in ((GyroSample, "rate_flu_rads"), (AccelSample, "accel_flu_mps2")):
        difference = (np.array([getattr(s, field) for s in of(with_bias, kind)])
                      - np.array([getattr(s, field) for s in of(without, kind)]))
        # The same white noise in both: what differs is one constant per axis, the bias.
        np.testing.assert_allclose(difference, np.broadcast_to(difference[0], difference.shape), rtol=0, atol=1e-12)
        assert np.abs(difference[0]).max() > 1e-4
    assert [s for s in with_bias if isinstance(s, GnssSample)] == [s for s in without if isinstance(s, GnssSample)]
    with pytest.raises(ParameterError) as err:
        SensorSuite("ideal", biases=1)
    assert err.value.name == "biases"


def test_the_ideal_profile_has_no_biases():
    samples = run(SensorSuite("ideal", seed=9, projection=LOCAL), [k * 0.0025 for k in range(8)])
    assert all(s.rate_flu_rads == (0.0, 0.0, 0.0) for s in of(samples, GyroSample))
    assert all(s.accel_flu_mps2 == (0.0, 0.0, 9.807) for s in of(samples, AccelSample))
