"""Sensor health: stale, stuck, implausible and vanished sensors refuse arming, set SYS_STATUS, fire failsafes
in flight, and recover by themselves; all in simulated time on the in-process SITL vehicle."""

from __future__ import annotations

import math

import numpy as np
import pytest

from fcd.flight.commands import CommandResult
from fcd.flight.core import FlightCore
from fcd.flight.sensor_front_end import SensorFrontEnd
from fcd.estimation.ahrs import AhrsConfig
from fcd.frames import thesis_euler_from_quaternion
from fcd.mavlink.dialect import mavlink
from fcd.mavlink.telemetry import sys_status
from fcd.messages import AccelSample, AttitudeSample, BaroSample, GnssSample, GyroSample, MagSample
from fcd.params.registry import ParameterSet
from fcd.sensors.plausibility import SensorMonitor, implausible
from sitl.sensors.suite import EARTH_FIELD_DECLINATION_DEG
from sitl.vehicle import fly, make_sitl_vehicle

pytestmark = pytest.mark.scenario

ALL = ("gyro", "accel", "mag", "baro", "gnss")


def ahrs_vehicle(noise="gnss-module", settle_s=4.0, stuck=True):
    """A core whose attitude comes from its own AHRS, on the SITL plant, settled on the ground."""
    gains = AhrsConfig(declination_rad=math.radians(EARTH_FIELD_DECLINATION_DEG), accel_gain=0.05, mag_gain=0.5,
                       bias_gain=0.005)
    core = FlightCore(ParameterSet(), sensors=lambda params, event: SensorFrontEnd(
        params, "ahrs", ALL, stuck_check=stuck, ahrs_config=gains, gyro_cal_at_start=True, event=event))
    hardware = make_sitl_vehicle(core.vehicle, core.period_s, noise=noise, seed=1)
    fly(core, hardware, settle_s)
    return core, hardware


def airborne(core, hardware, altitude_m=5.0):
    assert core.set_mode("guided").ok and core.arm().ok and core.takeoff(altitude_m).ok
    fly(core, hardware, 9.0)
    assert not core.land_detector.landed


class Injecting:
    """The SITL hardware with one sensor's samples replaced by ``make(sample)``."""

    def __init__(self, hardware, kind, make):
        self.hardware, self.kind, self.make = hardware, kind, make

    def read(self):
        return [self.make(s) if type(s) is self.kind else s for s in self.hardware.read()]

    def __getattr__(self, name):
        return getattr(self.hardware, name)


@pytest.mark.unit
def test_implausible_samples_each_have_their_reason():
    nan = math.nan
    assert implausible(AccelSample(0.0, (0.0, 0.0, 200.0))).startswith("specific force 200")
    assert implausible(MagSample(0.0, (6000.0, 0.0, 0.0))).startswith("field 6000 uT")
    assert implausible(AttitudeSample(0.0, (0.0, 0.0, 0.0, 2.0))) == "quaternion norm 2.00 is not 1"
    assert implausible(GnssSample(0.0, 95.0, 0.0, 0.0, 1.0, 1.0, 3, 9)).startswith("position 95")
    assert implausible(GnssSample(0.0, nan, nan, nan, nan, nan, 1, 0)) is None  # no fix: says so
    assert implausible(GyroSample(nan, (0.0, 0.0, 0.0))) == "non-finite time stamp"


@pytest.mark.unit
def test_the_monitor_finds_stale_stuck_and_implausible_sensors_and_forgets_them_when_they_recover():
    monitor = SensorMonitor(expected=("baro",), stuck_after_s=1.0)
    assert monitor.faults(0.0) == {"baro": "no samples yet"}
    for k in range(30):
        monitor.observe(BaroSample(0.1 * k, 1000.0))
    assert monitor.faults(2.9) == {"baro": "stuck: identical values for 2.9 s"}
    monitor.observe(BaroSample(3.0, 1000.1))
    assert monitor.faults(3.0) == {}
    assert not monitor.observe(BaroSample(3.1, math.nan))
    assert monitor.faults(4.5) == {"baro": "implausible: non-finite value"}
    assert monitor.faults(3.2) == {}  # one dropped sample within the stale time is not yet a fault
    monitor.observe(BaroSample(4.6, 1000.2))
    assert monitor.faults(4.6) == {} and monitor.counts("baro") == (32, 1)


def test_a_lost_gyro_refuses_arming_clears_its_health_bit_and_recovers():
    core, hw = ahrs_vehicle()
    assert core.prearm_failures() == []
    hw.failed_sensors.add(GyroSample)
    fly(core, hw, 0.5)
    outcome = core.arm()
    assert outcome.result == CommandResult.DENIED and outcome.reason.startswith("gyro: stale: no sample for")
    message = sys_status(core.last, core.status(), core.projection)
    gyro = mavlink.MAV_SYS_STATUS_SENSOR_3D_GYRO
    assert message.onboard_control_sensors_present & gyro and message.onboard_control_sensors_enabled & gyro
    assert not message.onboard_control_sensors_health & gyro
    assert message.onboard_control_sensors_health & mavlink.MAV_SYS_STATUS_SENSOR_3D_ACCEL
    hw.failed_sensors.discard(GyroSample)
    fly(core, hw, 0.5)
    assert core.prearm_failures() == [] and core.arm().ok


def test_sys_status_follows_ardupilot_fence_present_enabled_by_fence_enable_prearm_enabled_by_arming_check():
    core, hw = ahrs_vehicle()
    message = sys_status(core.last, core.status(), core.projection)
    fence, prearm = mavlink.MAV_SYS_STATUS_GEOFENCE, mavlink.MAV_SYS_STATUS_PREARM_CHECK
    assert message.onboard_control_sensors_present & fence and not message.onboard_control_sensors_enabled & fence
    assert message.onboard_control_sensors_health & fence  # never breached: MAVProxy says no "fence breach"
    core.params.set("FENCE_ENABLE", 1)
    fly(core, hw, 0.1)
    message = sys_status(core.last, core.status(), core.projection)
    assert message.onboard_control_sensors_enabled & fence and message.onboard_control_sensors_health & fence
    assert message.onboard_control_sensors_enabled & prearm and message.onboard_control_sensors_health & prearm
    core.params.set("ARMING_CHECK", 0)
    message = sys_status(core.last, core.status(), core.projection)
    assert message.onboard_control_sensors_present & prearm and not message.onboard_control_sensors_enabled & prearm


def test_inertial_loss_in_flight_lands_and_disarms_and_nothing_crashes():
    core, hw = ahrs_vehicle()
    airborne(core, hw)
    hw.failed_sensors.add(AccelSample)
    out = fly(core, hw, 0.5)
    assert out.mode == "land"
    assert any(action.failsafe == "inertial" for _, action in core.failsafes.fired)
    touchdown_s = None
    while core.armed and core._t_s < 60.0:
        fly(core, hw, 0.1)
        if touchdown_s is None and hw.simulation.plant.landed:
            touchdown_s = core._t_s
    # Down on the gyro and the model alone; the land detector, which cannot trust the vertical speed without
    # the accelerometer, judges from the barometer's altitude and disarms: within its 2 s window and its
    # 1 s hold (LAND_DETECT_S) of the touchdown, plus the 0.1 s of this loop's steps.
    assert touchdown_s is not None and not core.armed, "still armed a minute after the loss"
    assert core._t_s - touchdown_s <= 3.0 * ParameterSet()["LAND_DETECT_S"] + 0.1
    assert hw.simulation.plant.truth().position_enu_m[2] < 0.05
    # Disarmed, still without the accelerometer, the estimate stays on the ground (the ground, not a free fall).
    fly(core, hw, 10.0)
    assert abs(core._estimate[4]) < 1.5 and abs(core._estimate[5]) < 0.5 and not core.health().estimator_failed
    hw.failed_sensors.clear()
    fly(core, hw, 1.0)
    assert core.health().sensor_faults == ()


def test_a_nan_accelerometer_is_named_and_the_estimator_survives():
    core, hw = ahrs_vehicle()
    nan_accel = Injecting(hw, AccelSample, lambda s: AccelSample(s.t_s, (math.nan, 0.0, 9.8)))
    fly(core, nan_accel, 0.5)
    assert dict(core.health().sensor_faults)["accel"] == "implausible: non-finite value"
    assert np.all(np.isfinite(core.last.estimate)) and not core.health().estimator_failed
    fly(core, hw, 0.5)
    assert "accel" not in dict(core.health().sensor_faults)


def test_a_stuck_barometer_refuses_arming_and_in_flight_lands():
    core, hw = ahrs_vehicle()
    frozen = {}
    stuck = Injecting(hw, BaroSample, lambda s: BaroSample(s.t_s, frozen.setdefault("p", s.pressure_hpa)))
    fly(core, stuck, 1.5)
    assert core.arm().reason.startswith("baro: stuck: identical values for")
    fly(core, hw, 0.5)
    airborne(core, hw)
    hw.failed_sensors.add(BaroSample)
    assert fly(core, hw, 1.5).mode == "land"
    assert any(action.failsafe == "baro" for _, action in core.failsafes.fired)


def test_a_lost_compass_keeps_the_heading_on_the_gyro_and_refuses_arming_only():
    core, hw = ahrs_vehicle()
    airborne(core, hw)
    hw.failed_sensors.add(MagSample)
    out = fly(core, hw, 5.0)
    assert out.mode == "guided" and out.armed  # no failsafe: the AHRS flies on
    assert any("heading on the gyro alone" in text for _, _, text in core.take_events())
    psi_true = hw.simulation.plant.truth().euler_rad[0]
    assert abs(out.estimate[6] - psi_true) < math.radians(2.0)
    assert core.prearm_failures()[0].startswith("mag: stale")
    hw.failed_sensors.clear()
    fly(core, hw, 1.0)
    assert any("compass back in use" in text for _, _, text in core.take_events())


def test_the_ahrs_attitude_tracks_the_truth_in_a_hover_with_gnss_module_noise():
    core, hw = ahrs_vehicle()
    airborne(core, hw)
    errors = []
    for _ in range(300):
        out = fly(core, hw, 0.05)
        truth = np.array(hw.simulation.plant.truth().euler_rad)
        errors.append(out.estimate[[6, 8, 10]] - truth)
    rms = np.degrees(np.sqrt(np.mean(np.square(errors), axis=0)))
    assert np.all(rms < 1.0), rms
    q = core.sensors.ahrs.quat_xyzw
    assert abs(thesis_euler_from_quaternion(q)[0] - hw.simulation.plant.truth().euler_rad[0]) < math.radians(1.0)


@pytest.mark.parametrize("calibration", ["gyro", "accel", "baro"])
def test_calibrations_at_rest_store_their_parameters_and_are_refused_while_armed(calibration):
    core, hw = ahrs_vehicle()
    core.take_events()
    assert core.calibrate(calibration).ok
    assert core.prearm_failures()[0] == f"{calibration} calibration running"
    fly(core, hw, 2.5)
    texts = [text for _, _, text in core.take_events()]
    assert any(t.startswith({"gyro": "gyro calibrated", "accel": "accelerometer level calibrated",
                             "baro": "barometer ground pressure"}[calibration]) for t in texts), texts
    stored = core.sensors.stored
    if calibration == "gyro":
        bias = np.array(hw.simulation.sensors._gyro_bias)
        assert np.allclose([stored[f"INS_GYROFFS_{a}"] for a in "XYZ"], bias, atol=2e-3)
    elif calibration == "accel":
        assert abs(stored["INS_ACCOFFS_X"] - hw.simulation.sensors._accel_bias[0]) < 0.02
    else:
        assert stored["BARO_GND_PRESS"] == core.params["BARO_GND_PRESS"]
        assert abs(hw.simulation.sensors.sea_level_pressure_hpa * (1 - 980.0 / 44330.0) ** 5.255
                   - stored["BARO_GND_PRESS"]) < 0.5  # the pressure at the home's 980 m
    assert core.arm().ok
    refused = core.calibrate(calibration)
    assert refused.result == CommandResult.TEMPORARILY_REJECTED and refused.reason == "Disarm before calibration"


def test_a_compass_calibration_without_turning_the_vehicle_fails_and_changes_nothing():
    core, hw = ahrs_vehicle()
    core.params.set("CAL_MAG_S", 10.0)
    before = core.params["COMPASS_OFS_X"]
    assert core.calibrate("mag").ok
    fly(core, hw, 10.5)
    texts = [text for _, _, text in core.take_events()]
    assert any(t.startswith("mag calibration failed: compass calibration:") for t in texts), texts
    assert core.params["COMPASS_OFS_X"] == before


def test_an_injected_position_becomes_a_fix_only_when_its_origin_is_home():
    from fcd.messages import PositionSample
    from fcd.sensors.injection import gnss_sample_from_position

    core, hw = ahrs_vehicle(settle_s=1.0)
    position = PositionSample(hw.now_s(), (3.0, 4.0, 0.0), None, (0.01, 0.01, 0.01), "mocap")
    assert core.sensors.process(hw.now_s(), [position]) == [position]  # as it came: the filter ignores it
    core.sensors.position_to_gnss = lambda sample: gnss_sample_from_position(sample, core.projection)
    [fix] = core.sensors.process(hw.now_s(), [position])
    east, north, _ = core.projection.to_local(fix.lat_deg, fix.lon_deg, fix.alt_amsl_m)
    assert type(fix) is GnssSample and fix.fix_type == 3 and abs(east - 3.0) < 1e-6 and abs(north - 4.0) < 1e-6
