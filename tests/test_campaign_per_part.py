"""Campaign keys for vehicles built as people build them: per-motor thrust and lag, the IMU's mount, biases."""

import numpy as np
import pytest

from sitl.campaign.runner import run_job
from sitl.campaign.sampling import PER_PART_INPUTS, draw_samples, jobs
from sitl.campaign.spec import SpecError, parse_spec
from sitl.scenarios.flights import ScenarioResult

pytestmark = pytest.mark.unit

BASE = {"scenarios": ["althold-step"], "controllers": ["lqi", "hinf"], "designs": ["tuned"], "samples": 5,
        "seed": 3}
BUILT = {"motor_thrust_spread": 0.1, "motor_time_constant_each_s": {"low": 0.02, "high": 0.05},
         "imu_offset_m": 0.04, "imu_misalignment_deg": 1.5}


def spec_of(uncertainty=None, **campaign):
    return parse_spec({"campaign": {**BASE, **campaign}, "uncertainty": uncertainty or {}})


def parts(sample: dict, field: str) -> np.ndarray:
    return np.array([sample[k] for k in PER_PART_INPUTS[field]])


def test_each_motor_and_axis_is_drawn_on_its_own_range():
    samples = draw_samples(spec_of(BUILT, samples=200))
    scale = np.array([parts(s, "motor_thrust_scale") for s in samples])
    lag = np.array([parts(s, "motor_time_constant_s") for s in samples])
    offset = np.array([parts(s, "imu_offset_m") for s in samples])
    angle = np.array([parts(s, "imu_misalignment_deg") for s in samples])
    for values, low, high in ((scale, 0.9, 1.1), (lag, 0.02, 0.05), (offset, -0.04, 0.04), (angle, -1.5, 1.5)):
        assert values.min() >= low and values.max() <= high
        # uniform: 200 draws reach within 5 % of the range of both ends, on every part
        assert np.all(values.min(axis=0) < low + 0.05 * (high - low))
        assert np.all(values.max(axis=0) > high - 0.05 * (high - low))
        # each part on its own, not one draw for all four motors or three axes
        assert np.all(np.ptp(values, axis=1) > 0.0)
        assert abs(np.corrcoef(values[:, 0], values[:, 1])[0, 1]) < 0.25


def test_the_parts_come_from_the_sample_seed_and_are_paired_across_controllers():
    spec = spec_of(BUILT)
    assert draw_samples(spec) == draw_samples(spec)
    first, second = draw_samples(spec)[:2]
    assert parts(first, "motor_thrust_scale").tolist() != parts(second, "motor_thrust_scale").tolist()
    other_seed = draw_samples(spec_of(BUILT, seed=4))[0]
    assert parts(first, "imu_offset_m").tolist() != parts(other_seed, "imu_offset_m").tolist()
    lqi, hinf = [j for j in jobs(spec) if j.sample == 0]
    assert lqi.inputs == hinf.inputs and lqi.noise_seed == hinf.noise_seed
    # one key does not move another's draws
    alone = draw_samples(spec_of({"imu_misalignment_deg": 1.5}))[0]
    assert parts(alone, "imu_misalignment_deg").tolist() == parts(first, "imu_misalignment_deg").tolist()


def test_a_spec_without_the_new_keys_draws_and_hashes_as_before():
    """The token and samples of a spec written before the keys existed (values from the code before them)."""
    spec = spec_of({"mass_kg": {"relative": 0.3}, "motor_time_constant_s": {"low": 0.0, "high": 0.05},
                    "noise": ["ideal", "thesis-phone"]})
    assert spec.token == "00aa3b47f375"
    assert draw_samples(spec)[1] == {"mass_kg": 1.5459516918703826, "motor_time_constant_s": 0.02760637965161454,
                                     "noise": "thesis-phone"}
    assert spec_of({**BUILT}).token != spec_of({}).token
    assert spec_of({"sensor_biases": False}).token != spec_of({}).token


@pytest.mark.parametrize("uncertainty, key, says", [
    ({"motor_thrust_spread": 0.6}, "uncertainty.motor_thrust_spread", "0 <= value <= 0.5"),
    ({"motor_thrust_spread": "wide"}, "uncertainty.motor_thrust_spread", "a number"),
    ({"motor_time_constant_each_s": {"low": 0.0, "high": 0.3}}, "uncertainty.motor_time_constant_each_s",
     "high <= 0.2 s"),
    ({"motor_time_constant_each_s": 0.03}, "uncertainty.motor_time_constant_each_s", "{ low = a, high = b }"),
    ({"motor_time_constant_s": 0.03, "motor_time_constant_each_s": {"low": 0.0, "high": 0.05}},
     "uncertainty.motor_time_constant_each_s", "either"),
    ({"motor_time_constant_s": {"low": 0.0, "high": 0.5}}, "uncertainty.motor_time_constant_s", "high <= 0.2 s"),
    ({"imu_misalignment_deg": 3.0}, "uncertainty.imu_misalignment_deg", "0 <= value <= 2 deg"),
    ({"imu_misalignment_deg": -1.0}, "uncertainty.imu_misalignment_deg", "0 <= value <= 2 deg"),
    ({"imu_offset_m": 0.3}, "uncertainty.imu_offset_m", "0 <= value <= 0.244 m"),
    ({"arm_length_m": {"low": 0.2, "high": 0.3}, "imu_offset_m": 0.21}, "uncertainty.imu_offset_m",
     "0 <= value <= 0.2 m"),
    ({"sensor_biases": "yes"}, "uncertainty.sensor_biases", "true or false"),
])
def test_bad_values_are_refused_naming_the_key_and_range(uncertainty, key, says):
    with pytest.raises(SpecError) as err:
        spec_of(uncertainty)
    assert err.value.key == key
    assert says in str(err.value)


@pytest.mark.scenario
def test_a_run_flies_the_drawn_motors_and_mount_and_the_bias_switch():
    (job, *_) = jobs(spec_of({**BUILT, "sensor_biases": False}, samples=1))
    inputs = dict(job.inputs)
    seen = {}

    def simulate(name, **kw):
        seen.update(kw)
        return ScenarioResult("althold-step", np.zeros(1), np.zeros((1, 12)), np.zeros((1, 12)), np.zeros((1, 4)),
                              {}, 0.0)

    row = run_job(job, simulate=simulate)
    assert row["status"] == "ok"
    plant = seen["plant_vehicle"]
    for field in PER_PART_INPUTS:
        assert getattr(plant, field) == tuple(parts(inputs, field))
        assert all(f"in_{k}" in row for k in PER_PART_INPUTS[field])
    assert seen["sensor_biases"] is False and row["in_sensor_biases"] is False
    assert "vehicle" not in seen   # the controller keeps the thesis's prototype: four equal motors


@pytest.mark.scenario
def test_biases_are_on_unless_switched_off():
    (job, *_) = jobs(spec_of({}, samples=1))
    seen = {}
    run_job(job, simulate=lambda name, **kw: seen.update(kw) or ScenarioResult(
        "althold-step", np.zeros(1), np.zeros((1, 12)), np.zeros((1, 12)), np.zeros((1, 4)), {}, 0.0))
    assert seen["sensor_biases"] is True
    assert seen["plant_vehicle"].motor_thrust_scale == (1.0,) * 4


@pytest.mark.scenario
def test_a_drawn_vehicle_really_flies():
    """A short closed-loop flight of a drawn vehicle, end to end through the runner and the real plant."""
    spec = spec_of({"motor_thrust_spread": 0.1, "imu_offset_m": 0.03, "imu_misalignment_deg": 1.0},
                   samples=1, controllers=["lqi"], duration_s=3.0)
    (job,) = jobs(spec)
    row = run_job(job)
    assert row["status"] == "ok", row["reason"]
