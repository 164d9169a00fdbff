"""The Kalman filter (thesis 4.4) against the SITL plant and sensors, and its guards.

The closed-loop-free scenarios hover the plant at its exact equilibrium input
(see test_plant.py) or fly a gentle open-loop manoeuvre of torque doublets, with
the sensor suite sampled on the plant's 1 kHz grid and the filter stepped every
10 ms with every sample received since the last step.
"""

import dataclasses
import math

import numpy as np
import pytest

from fcd.errors import ParameterError
from fcd.estimation import EstimateFlag, KalmanConfig, KalmanFilter, ResetReason
from fcd.frames import quaternion_from_thesis_euler
from fcd.geodesy.projection import THESIS_HOME, HomeLocation, LocalTangentProjection, pressure_from_altitude_hpa
from fcd.messages import AccelSample, AttitudeSample, BaroSample, GnssSample, GyroSample
from fcd.mixing import input_matrix
from fcd.models.vehicle import VehicleParameters
from sitl.plant.disturbances import Disturbances, Gusts
from sitl.sensors.noise import get_profile
from sitl.plant.dynamics import Plant, PlantConfig
from sitl.sensors.suite import SensorSuite

pytestmark = pytest.mark.unit

VEHICLE = VehicleParameters()
PERIOD_S = 0.01
GROUND_HPA = pressure_from_altitude_hpa(THESIS_HOME.alt_amsl_m)
_MIX_INV = np.linalg.inv(input_matrix(VEHICLE.frame, VEHICLE.arm_length_m, VEHICLE.yaw_torque_constant_m))
_U_BAR = np.array([VEHICLE.hover_thrust_n, 0.0, 0.0, 0.0])


def motor_commands(du: np.ndarray) -> list[float]:
    """Commands whose thrusts produce u = u_bar + du exactly (eq. 2.12 inverted, eq. 3.5 inverted)."""
    return [VEHICLE.thrust.command_exact(f) for f in _MIX_INV @ (_U_BAR + du)]


def hover(_t_s: float) -> np.ndarray:
    return np.zeros(4)


def _doublet(t_s: float, start_s: float, amplitude: float) -> float:
    """+a, -a (tilt up, stop), hold 1 s, -a, +a (tilt back, stop), 0.25 s each."""
    for begin, sign in ((0.0, 1.0), (0.25, -1.0), (1.5, -1.0), (1.75, 1.0)):
        if start_s + begin <= t_s < start_s + begin + 0.25:
            return sign * amplitude
    return 0.0


def gentle_manoeuvre(t_s: float) -> np.ndarray:
    """Tilt doublets in theta (~0.025 rad) and phi, a yaw doublet and a thrust bump; ~0.4 m/s."""
    du = np.zeros(4)
    du[0] = 0.3 if 3.0 <= t_s < 3.5 else (-0.3 if 3.5 <= t_s < 4.0 else 0.0)
    du[1] = _doublet(t_s, 6.0, 0.01)
    du[2] = _doublet(t_s, 2.0, 0.005)
    du[3] = _doublet(t_s, 4.0, -0.005)
    return du


def fly(profile: str, config: KalmanConfig, duration_s: float, inputs=hover, *, seed: int = 0,
        initial_state=None, disturbances=None, tamper=None, ground_reference=True, kf=None):
    """Run plant + sensors + filter; return (filter, estimates, true states (n, 12)).

    ``tamper(t_s, samples, du) -> (samples, du)`` may change what the filter gets.
    """
    x0 = np.zeros(12)
    x0[4] = 10.0
    if initial_state is not None:
        x0 = np.asarray(initial_state, dtype=float)
    plant = Plant(VEHICLE, PlantConfig(disturbances=disturbances or Disturbances()), x0)
    # Sensors start at the first filter period, so a 10 s run sees exactly 10 GNSS fixes.
    period_s = config.period_s
    suite = SensorSuite(profile, seed=seed, start_s=period_s)
    kf = kf or KalmanFilter(VEHICLE, config)
    if ground_reference:
        kf.set_ground_reference(GROUND_HPA)
    du = inputs(0.0)
    plant.set_motor_commands(motor_commands(du))
    samples, estimates, truths = [], [], []
    per_period = int(round(period_s * plant.config.rate_hz))
    for k in range(1, int(round(duration_s * plant.config.rate_hz)) + 1):
        plant.step(1)
        if plant.time_s + 1e-9 >= suite.next_due_s:
            samples.extend(suite.sample(plant.truth()))
        if k % per_period == 0:
            t_s = plant.time_s
            if tamper is not None:
                samples, du_in = tamper(t_s, samples, du)
            else:
                du_in = du
            estimates.append(kf.step(t_s, du_in, samples))
            truths.append(plant.thesis_state())
            samples = []
            du = inputs(t_s)
            plant.set_motor_commands(motor_commands(du))
    return kf, estimates, np.array(truths)


def errors(estimates, truths: np.ndarray) -> np.ndarray:
    """Estimate minus truth, (n, 12), psi wrapped."""
    e = np.array([est.state for est in estimates]) - truths
    e[:, 6] = (e[:, 6] + math.pi) % (2.0 * math.pi) - math.pi
    return e


def rms(e: np.ndarray, cols) -> float:
    return float(np.sqrt((e[:, cols] ** 2).sum(axis=1).mean()))


POSITION = [0, 2, 4]
ATTITUDE = [6, 8, 10]
PREDICTIONS = ("thesis", "imu")


# ---------------------------------------------------------------------------------------
# Convergence with ideal sensors
# ---------------------------------------------------------------------------------------


@pytest.mark.parametrize("prediction", PREDICTIONS)
@pytest.mark.parametrize("inputs", [hover, gentle_manoeuvre], ids=["hover", "manoeuvre"])
def test_ideal_sensors_converge_to_the_truth(prediction, inputs):
    kf, estimates, truths = fly("ideal", KalmanConfig(prediction=prediction), 10.0, inputs)
    if inputs is gentle_manoeuvre:
        assert np.ptp(truths[:, 0]) > 1.0 and np.ptp(truths[:, 2]) > 1.0  # it did move
    e = errors(estimates, truths)[100:]  # from 1 s, after the first GNSS fix
    assert np.abs(e[:, POSITION]).max() < 0.05
    assert np.abs(e[:, ATTITUDE]).max() < 1e-3
    assert estimates[-1].aligned
    status = kf.status()
    assert status.resets == 0
    assert status.gnss.rejected_gate == status.baro.rejected_gate == status.attitude.rejected_gate == 0


# ---------------------------------------------------------------------------------------
# The thesis's phone
# ---------------------------------------------------------------------------------------


@pytest.mark.parametrize("prediction", PREDICTIONS)
def test_thesis_phone_noise_stays_finite_and_bounded_by_the_noise(prediction):
    profile = get_profile("thesis-phone")
    kf, estimates, truths = fly("thesis-phone", KalmanConfig(prediction=prediction), 30.0, gentle_manoeuvre)
    states = np.array([est.state for est in estimates])
    assert np.all(np.isfinite(states))
    assert np.all(np.isfinite([est.variance_diag for est in estimates]))
    e = errors(estimates, truths)[200:]
    gnss_sigma_m = profile.gnss.horizontal_sigma_m
    assert np.abs(e[:, [0, 2]]).max() < 4.0 * gnss_sigma_m
    assert rms(e, [0, 2]) < 2.0 * math.sqrt(2.0) * gnss_sigma_m
    assert np.abs(e[:, 4]).max() < profile.baro.error_limit_m + 1.0
    drift = max(abs(d) for d in profile.attitude.drift_final_rad)
    assert np.abs(e[:, ATTITUDE]).max() < drift + 5.0 * max(profile.attitude.white_sigma_rad)
    assert kf.status().resets == 0


def test_imu_prediction_against_the_thesis_prediction_with_the_thesis_phone():
    """'imu' sees gusts the model cannot, and gyro rates beat differentiated angles.

    Measured over seeds 0-4 (30 s, these gusts): velocity RMS imu / thesis 0.14-0.50,
    rate RMS 0.07-0.15.  Horizontal position is dominated by the GNSS error (4 m
    correlated over 30 s) and goes either way (0.74-1.24), so it is not asserted;
    neither is still air, where the two are within a few per cent.
    """
    gusts = Disturbances(gusts=Gusts(peak_force_enu_n=(3.0, 2.0, 1.0), period_s=10.0, duration_s=2.0,
                                     start_s=5.0))
    result = {}
    for prediction in PREDICTIONS:
        _, estimates, truths = fly("thesis-phone", KalmanConfig(prediction=prediction), 30.0,
                                   disturbances=gusts, seed=1)
        e = errors(estimates, truths)[500:]
        result[prediction] = (rms(e, [1, 3, 5]), rms(e, [7, 9, 11]))
    (vel_thesis, rate_thesis), (vel_imu, rate_imu) = result["thesis"], result["imu"]
    assert vel_imu < 0.6 * vel_thesis
    assert rate_imu < 0.3 * rate_thesis


# ---------------------------------------------------------------------------------------
# Multi-rate updates
# ---------------------------------------------------------------------------------------


def test_each_sensor_updates_at_its_own_rate():
    kf, estimates, truths = fly("ideal", KalmanConfig(), 10.0)
    status = kf.status()
    assert (status.gnss.used, status.baro.used, status.attitude.used) == (10, 100, 1000)
    assert sum(bool(e.flags & EstimateFlag.GNSS_UPDATED) for e in estimates) == 10
    assert sum(bool(e.flags & EstimateFlag.BARO_UPDATED) for e in estimates) == 100
    assert all(e.flags & EstimateFlag.ATTITUDE_UPDATED for e in estimates)
    # A period without a fix leaves the x, y rows out: their variance grows between fixes
    # and drops at each one.
    var_x = np.array([e.variance_diag[0] for e in estimates])
    fixes = [i for i, e in enumerate(estimates) if e.flags & EstimateFlag.GNSS_UPDATED]
    for i in fixes[1:]:
        assert var_x[i] < var_x[i - 1]
        assert np.all(np.diff(var_x[i - 99:i]) > 0.0)


@pytest.mark.parametrize("prediction", PREDICTIONS)
def test_imu_mode_uses_the_gyro_and_accelerometer(prediction):
    kf, estimates, _ = fly("ideal", KalmanConfig(prediction=prediction), 2.0)
    status = kf.status()
    if prediction == "imu":
        assert status.gyro.used == 200  # the latest gyro sample, once per period
        assert status.accel.used == status.accel.received > 700  # every sample, averaged per period
        assert all(e.flags & EstimateFlag.ACCEL_USED for e in estimates)
        assert estimates[-1].accel_bias_enu_mps2 is not None
    else:
        assert status.gyro.used == status.accel.used == 0
        assert estimates[-1].accel_bias_enu_mps2 is None


# ---------------------------------------------------------------------------------------
# Rejection of bad samples
# ---------------------------------------------------------------------------------------


def _bad_versions(sample):
    """Invalid and outlying replacements of one sample; the test cycles through them."""
    r = dataclasses.replace
    if isinstance(sample, AttitudeSample):
        return [r(sample, quat_xyzw=(math.nan, 0.0, 0.0, 1.0)), r(sample, quat_xyzw=(0.0, 0.0, math.inf, 1.0)),
                r(sample, quat_xyzw=(0.0, 0.0, 0.0, 0.0)),
                r(sample, quat_xyzw=quaternion_from_thesis_euler(0.6, 0.0, 0.0))]  # 0.6 rad off
    if isinstance(sample, BaroSample):
        return [r(sample, pressure_hpa=math.nan), r(sample, pressure_hpa=-5.0), r(sample, pressure_hpa=math.inf),
                r(sample, pressure_hpa=sample.pressure_hpa - 4.0)]  # ~35 m off
    if isinstance(sample, GnssSample):
        return [r(sample, lat_deg=math.nan), r(sample, fix_type=0), r(sample, lon_deg=math.inf),
                r(sample, lat_deg=sample.lat_deg + 0.003)]  # ~330 m off
    return []


# Spoil every n-th sample of each sensor (never long enough in a row to realign).
_SPOIL_EVERY = {AttitudeSample: 37, BaroSample: 7, GnssSample: 3}
_NAME = {AttitudeSample: "attitude", BaroSample: "baro", GnssSample: "gnss"}


def test_invalid_and_outlying_samples_are_rejected_counted_and_change_nothing():
    """Filter B gets bad samples where filter A gets none: their estimates must be identical."""
    reference = KalmanFilter(VEHICLE, KalmanConfig())
    reference.set_ground_reference(GROUND_HPA)
    reference_estimates = []
    seen = {kind: 0 for kind in _SPOIL_EVERY}
    spoiled = {name: 0 for name in _NAME.values()}
    spoiled["input"] = 0

    def tamper(t_s, samples, du):
        kept, bad = [], []
        for s in samples:
            kind = type(s)
            if kind in seen and t_s > 1.5:
                seen[kind] += 1
                if seen[kind] % _SPOIL_EVERY[kind] == 0:
                    versions = _bad_versions(s)
                    bad.append(versions[(seen[kind] // _SPOIL_EVERY[kind]) % len(versions)])
                    spoiled[_NAME[kind]] += 1
                    continue
            kept.append(s)
        du_in = du
        if int(round(t_s / PERIOD_S)) % 50 == 0:
            du_in = np.array([math.nan, 0.0, 0.0, 0.0])
            spoiled["input"] += 1
        # A non-finite du counts as zeros: the reference gets exactly that.
        reference_estimates.append(reference.step(t_s, du if du_in is du else np.zeros(4), kept))
        return kept + bad, du_in

    kf, estimates, truths = fly("thesis-phone", KalmanConfig(), 30.0, gentle_manoeuvre, tamper=tamper)
    assert len(estimates) == len(reference_estimates) == 3000
    for mine, ref in zip(estimates, reference_estimates):
        np.testing.assert_array_equal(mine.state, ref.state)
        np.testing.assert_array_equal(mine.variance_diag, ref.variance_diag)
    status = kf.status()
    for name in ("attitude", "baro", "gnss"):
        counters = getattr(status, name)
        assert counters.rejected_invalid + counters.rejected_gate == spoiled[name]
        assert counters.rejected_gate > 0 and counters.rejected_invalid > 0
        assert counters.realignments == 0
    assert status.rejected_inputs == spoiled["input"] == 60
    assert status.resets == 0
    assert any(e.flags & EstimateFlag.REJECTED for e in estimates)


def test_imu_samples_that_are_not_finite_are_rejected_and_counted():
    kf = KalmanFilter(VEHICLE, KalmanConfig(prediction="imu"))
    q = quaternion_from_thesis_euler(0.0, 0.0, 0.0)
    good = [AccelSample(0.01, (0.0, 0.0, VEHICLE.gravity_mps2)), GyroSample(0.01, (0.0, 0.0, 0.0)),
            AttitudeSample(0.01, q)]
    kf.step(0.01, np.zeros(4), good)
    est = kf.step(0.02, np.zeros(4), [AccelSample(0.02, (math.nan, 0.0, 9.8)), GyroSample(0.02, (0.0, math.inf, 0.0)),
                                      AttitudeSample(0.02, q)])
    status = kf.status()
    assert status.accel.rejected_invalid == 1 and status.gyro.rejected_invalid == 1
    assert est.flags & EstimateFlag.REJECTED and not est.flags & EstimateFlag.ACCEL_USED
    assert np.all(np.isfinite(est.state)) and abs(est.state[5]) < 1e-9  # the model's input stood in


def test_a_persistent_jump_realigns_after_the_documented_time():
    """A GNSS fix that stays ~300 m away is rejected for realign_after_s, then believed."""
    config = KalmanConfig(realign_after_s=2.5)
    offset_deg = 0.0027  # ~299 m North at home's latitude

    def tamper(t_s, samples, du):
        if t_s < 5.0:
            return samples, du
        return [dataclasses.replace(s, lat_deg=s.lat_deg + offset_deg) if isinstance(s, GnssSample) else s
                for s in samples], du

    kf, estimates, truths = fly("ideal", config, 12.0, tamper=tamper)
    status = kf.status()
    # Fixes at 5.01, 6.01, 7.01 s are rejected; the last accepted was at 4.01 s, so the
    # third is more than 2.5 s later: realign, and the later fixes agree with it.
    assert (status.gnss.rejected_gate, status.gnss.realignments) == (3, 1)
    realigned = [round(e.t_s, 2) for e in estimates if e.flags & EstimateFlag.REALIGNED]
    assert realigned == [7.01]
    assert estimates[-1].position_enu_m[1] - truths[-1, 2] == pytest.approx(298.6, abs=2.0)



@pytest.mark.parametrize("inflation_after_s, first_use_by_s", [(0.5, 6.5), (100.0, 8.5)])
def test_a_gate_that_rejects_a_sensor_for_long_widens_until_it_is_accepted(inflation_after_s, first_use_by_s):
    """A barometer that steps 20 m (the estimate, not the sensor, could be wrong) is taken again within ~1 s.

    The gate rejects the step; after gate_inflation_after_s the covariance of z doubles at every
    rejection until the sample passes (at 6.0 s), long before realign_after_s.  With the inflation
    pushed past realign_after_s only the realignment, 3 s after the last accepted sample, takes the
    sensor back (at 8.0 s).
    """
    step_hpa = pressure_from_altitude_hpa(THESIS_HOME.alt_amsl_m + 30.0) - pressure_from_altitude_hpa(
        THESIS_HOME.alt_amsl_m + 10.0)

    def tamper(t_s, samples, du):
        if t_s < 5.0:
            return samples, du
        return [dataclasses.replace(s, pressure_hpa=s.pressure_hpa + step_hpa) if isinstance(s, BaroSample) else s
                for s in samples], du

    kf, estimates, truths = fly("ideal", KalmanConfig(gate_inflation_after_s=inflation_after_s), 10.0,
                                tamper=tamper)
    baro_used = [e.t_s for e in estimates if e.t_s > 5.0 and e.flags & EstimateFlag.BARO_UPDATED]
    status = kf.status().baro
    assert baro_used and first_use_by_s - 1.0 < baro_used[0] <= first_use_by_s
    if inflation_after_s < KalmanConfig().realign_after_s:
        assert status.realignments == 0 and status.gate_inflations > 0
        assert estimates[-1].state[4] - truths[-1, 4] == pytest.approx(20.0, abs=0.5)
    else:
        assert status.realignments == 1 and status.gate_inflations == 0

# ---------------------------------------------------------------------------------------
# Health and resets
# ---------------------------------------------------------------------------------------


# Fault injection into the filter's private arrays: nothing public can corrupt them.
def _nan_covariance(kf):
    kf._p[2, 2] = math.nan


def _indefinite_covariance(kf):
    kf._p[8, 8] = -1.0


def _infinite_state(kf):
    kf._x[0] = math.inf


@pytest.mark.parametrize("poison, reason", [
    (_nan_covariance, ResetReason.COVARIANCE_NOT_FINITE),
    (_indefinite_covariance, ResetReason.COVARIANCE_NOT_POSITIVE_DEFINITE),
    (_infinite_state, ResetReason.STATE_NOT_FINITE),
], ids=["nan-covariance", "indefinite-covariance", "infinite-state"])
def test_a_poisoned_filter_resets_reports_it_and_recovers(poison, reason):
    poisoned_at = 300  # period index: t = 3.00 s
    kf = KalmanFilter(VEHICLE, KalmanConfig())

    def tamper(t_s, samples, du):
        if int(round(t_s / PERIOD_S)) == poisoned_at:
            poison(kf)
        return samples, du

    kf, estimates, truths = fly("ideal", KalmanConfig(), 6.0, tamper=tamper, kf=kf)
    status = kf.status()
    assert status.resets == 1
    assert status.last_reset_reason is reason
    assert status.last_reset_t_s == pytest.approx(poisoned_at * PERIOD_S)
    flagged = [i for i, e in enumerate(estimates) if e.flags & EstimateFlag.RESET]
    assert flagged == [poisoned_at - 1]
    assert all(np.all(np.isfinite(e.state)) and np.all(np.isfinite(e.variance_diag)) for e in estimates)
    e = errors(estimates, truths)
    assert np.abs(e[poisoned_at - 1:, POSITION]).max() < 0.05  # restarted from the last good measurements
    assert np.abs(e[poisoned_at - 1:, ATTITUDE]).max() < 1e-3


def test_reset_on_request():
    kf = KalmanFilter(VEHICLE)
    kf.step(0.01, np.zeros(4), [AttitudeSample(0.01, quaternion_from_thesis_euler(0.3, 0.0, 0.0))])
    kf.reset()
    status = kf.status()
    assert status.resets == 1 and status.last_reset_reason is ResetReason.REQUESTED
    assert kf.state[6] == pytest.approx(0.3)  # psi from the last good measurement


# ---------------------------------------------------------------------------------------
# Yaw wrap-around
# ---------------------------------------------------------------------------------------


def test_yaw_innovation_across_pi_is_small():
    kf = KalmanFilter(VEHICLE)
    near_pi = math.pi - 0.01
    kf.step(0.01, np.zeros(4), [AttitudeSample(0.01, quaternion_from_thesis_euler(near_pi, 0.0, 0.0))])
    est = kf.step(0.02, np.zeros(4), [AttitudeSample(0.02, quaternion_from_thesis_euler(-math.pi + 0.01, 0.0, 0.0))])
    attitude = kf.status().attitude
    assert attitude.rejected_gate == 0 and attitude.used == 2
    # 0.02 rad of innovation, not 2 pi - 0.02: a NIS of about (0.02 / 0.0058)^2, not 10^6.
    assert attitude.last_nis < 20.0
    assert near_pi < est.euler_rad[0] < math.pi + 0.01  # psi stays continuous


@pytest.mark.parametrize("prediction", PREDICTIONS)
def test_a_vehicle_yawing_through_pi_is_tracked(prediction):
    x0 = np.zeros(12)
    x0[4], x0[6], x0[7] = 10.0, math.pi - 0.1, 0.1  # 0.1 rad/s of yaw, through pi at 1 s
    kf, estimates, truths = fly("ideal", KalmanConfig(prediction=prediction), 3.0, initial_state=x0)
    assert truths[-1, 6] > math.pi + 0.15
    e = errors(estimates, truths)[50:]
    assert np.abs(e[:, 6]).max() < 1e-3
    assert kf.status().attitude.rejected_gate == 0
    assert estimates[-1].euler_rad[0] > math.pi  # continuous, like the plant's psi


# ---------------------------------------------------------------------------------------
# Barometer reference, timing, configuration
# ---------------------------------------------------------------------------------------


def test_baro_ground_reference_is_calibrated_from_the_first_samples():
    # On the ground at the hover input (thrust = weight holds it there, du = 0).
    kf, estimates, truths = fly("ideal", KalmanConfig(), 3.0, initial_state=np.zeros(12),
                                ground_reference=False)
    assert np.abs(truths[:, 4]).max() < 1e-6
    status = kf.status()
    assert status.ground_altitude_amsl_m == pytest.approx(THESIS_HOME.alt_amsl_m, abs=1e-6)
    assert status.baro_calibration_remaining == 0
    calibrating = [bool(e.flags & EstimateFlag.BARO_CALIBRATING) for e in estimates]
    # Samples at 0.01, 0.11, ... 0.91 s make the reference: calibrating until period 91.
    assert calibrating[:90] == [True] * 90 and not any(calibrating[90:])
    assert status.baro.used == 30 - 10  # ten samples made the reference
    assert abs(estimates[-1].position_enu_m[2]) < 1e-6


@pytest.mark.parametrize("prediction", PREDICTIONS)
def test_the_filter_runs_at_400_hz(prediction):
    kf, estimates, truths = fly("ideal", KalmanConfig(prediction=prediction, period_s=0.0025), 3.0,
                                gentle_manoeuvre)
    e = errors(estimates, truths)[400:]
    assert np.abs(e[:, POSITION]).max() < 0.05 and np.abs(e[:, ATTITUDE]).max() < 1e-3
    status = kf.status()
    assert (status.gnss.used, status.baro.used, status.attitude.used) == (3, 30, 300)


def test_a_late_step_predicts_the_missed_periods():
    kf = KalmanFilter(VEHICLE, initial_state=[0, 1.0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0])
    kf.step(0.01, np.zeros(4))
    est = kf.step(0.06, np.zeros(4))
    assert kf.status().missed_periods == 4
    assert est.position_enu_m[0] == pytest.approx(0.06)  # 6 periods at 1 m/s


@pytest.mark.parametrize("overrides", [
    {"prediction": "ekf"}, {"period_s": 0.0}, {"gate_probability": 1.0}, {"baro_sigma_m": -1.0},
    {"attitude_sigma_rad": (0.1, 0.1)}, {"baro_calibration_samples": 0}, {"projection": "utm"},
    {"gnss_sigma_per_h_acc": math.nan}, {"home": (3.3752, -76.5335, 980.0)},
])
def test_bad_configuration_is_refused(overrides):
    (name,) = overrides
    with pytest.raises(ParameterError, match=f"^{name} = ") as err:
        KalmanConfig(**overrides)
    assert err.value.name == name


def test_an_estimate_is_read_only_and_outlives_the_next_step():
    kf = KalmanFilter(VEHICLE, initial_state=[0, 1.0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0])
    first = kf.step(0.01, np.zeros(4))
    kept_state, kept_var = first.state.copy(), first.variance_diag.copy()
    kf.step(0.02, np.zeros(4))
    np.testing.assert_array_equal(first.state, kept_state)
    np.testing.assert_array_equal(first.variance_diag, kept_var)
    assert first.state.shape == first.variance_diag.shape == (12,)
    for array in (first.state, first.variance_diag):
        with pytest.raises(ValueError):
            array[0] = 1.0


@pytest.mark.parametrize("du", [[0.2, 0.0, 0.01, 0], (0.2, 0.0, 0.01, 0), np.array([0.2, 0.0, 0.01, 0.0])[::1]])
def test_du_may_be_any_sequence_of_four_numbers(du):
    reference = KalmanFilter(VEHICLE).step(0.01, np.array([0.2, 0.0, 0.01, 0.0]))
    est = KalmanFilter(VEHICLE).step(0.01, du)
    np.testing.assert_array_equal(est.state, reference.state)


_OTHER_HOME = HomeLocation(lat_deg=4.0)


@pytest.mark.parametrize("call, error, match", [
    (lambda kf: KalmanFilter(VEHICLE, projection=LocalTangentProjection(_OTHER_HOME)), ParameterError,
     r"^projection = .* a projection around config\.home HomeLocation\(lat_deg=3\.3752, "),
    (lambda kf: KalmanFilter(VEHICLE, initial_state=np.zeros(11)), ParameterError,
     r"^initial_state = .* 12 finite numbers \(eq\. 2\.30\)$"),
    (lambda kf: KalmanFilter(VEHICLE, initial_state=[0.0] * 11 + [math.nan]), ParameterError,
     r"^initial_state = .* 12 finite numbers \(eq\. 2\.30\)$"),
    (lambda kf: kf.set_ground_reference(math.nan), ParameterError, r"^pressure_hpa = nan .* finite pressure > 0 hPa$"),
    (lambda kf: kf.set_ground_reference(0.0), ParameterError, r"^pressure_hpa = 0\.0 .* finite pressure > 0 hPa$"),
    (lambda kf: kf.set_ground_reference(-950.0), ParameterError, r"^pressure_hpa = -950\.0 .* > 0 hPa$"),
    (lambda kf: kf.step(math.nan, np.zeros(4)), ValueError, r"^t_s must be finite, not nan$"),
    (lambda kf: kf.step(math.inf, np.zeros(4)), ValueError, r"^t_s must be finite, not inf$"),
    (lambda kf: kf.step(0.02, np.zeros(3)), ValueError, r"^du must be 4 numbers, not an array of shape \(3,\)$"),
], ids=["projection-home", "initial-state-11", "initial-state-nan", "ground-nan", "ground-0", "ground-negative",
        "t-nan", "t-inf", "du-3"])
def test_bad_arguments_are_refused_naming_them_and_change_nothing(call, error, match):
    kf = KalmanFilter(VEHICLE)
    kf.set_ground_reference(GROUND_HPA)
    kf.step(0.01, np.zeros(4), [BaroSample(0.01, GROUND_HPA)])
    before = (kf.ground_altitude_amsl_m, kf.estimate.flags, kf.status().steps)
    with pytest.raises(error, match=match):
        call(kf)
    assert (kf.ground_altitude_amsl_m, kf.estimate.flags, kf.status().steps) == before
