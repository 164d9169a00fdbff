"""Pre-arm checks and failsafes: each refuses with its reason, fires within its bound, ends in its state.

Bounds are in simulated time: a failsafe's timeout plus one period, plus the
sample interval of the sensor it watches where that is how it is seen.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from daemon_helpers import airborne, fly, ready_vehicle, truth_position
from fcd.flight.arming import prearm_failures
from fcd.flight.commands import CommandResult
from fcd.messages import GnssSample
from fcd.modes.base import PilotInput

pytestmark = pytest.mark.scenario


def _fired_at(core, name):
    times = [t for t, action in core.failsafes.fired if action.failsafe == name]
    return times[0] if times else None


def _until_disarmed(core, hw, seconds=200.0):
    return fly(core, hw, seconds, until=lambda o: not o.armed)


# -- pre-arm ----------------------------------------------------------------------------------------


def test_arming_succeeds_when_every_check_passes_and_sets_home():
    core, hw = ready_vehicle()
    assert core.prearm_failures() == []
    assert core.set_mode("loiter").ok and core.arm().ok
    assert np.allclose(core.home_enu_m, core.last.estimate[[0, 2, 4]])


@pytest.mark.parametrize("fault, reason", [
    ("no-gnss", "estimator not aligned"),
    ("battery", "battery 10.80 V below ARMING_VOLT_MIN 11 V"),
    ("gateway", "ESC gateway not answering"),
    ("throttle", "throttle not low (0.50) in stabilize"),
    ("mode", "mode rtl does not allow arming"),
])
def test_each_prearm_check_refuses_with_its_reason(fault, reason):
    failed = {GnssSample} if fault == "no-gnss" else set()
    core, hw = ready_vehicle(failed_sensors=failed)
    if fault == "battery":
        hw.battery.voltage_override_v = 10.8
        fly(core, hw, 0.5)
    if fault == "gateway":
        hw.gateway_alive = False
        fly(core, hw, 1.0)
    if fault == "throttle":
        core.pilot_input(PilotInput(hw.now_s(), throttle=0.5))
    if fault == "mode":
        core.modes.current = core.modes.modes["rtl"]
    outcome = core.arm()
    assert outcome.result == CommandResult.DENIED
    assert outcome.reason.startswith(reason)
    assert not core.armed and not np.any(hw.commands)
    assert any(text.startswith("PreArm: " + reason) for _, _, text in core.take_events())


def test_a_tilted_vehicle_may_not_arm():
    core, hw = ready_vehicle()
    tilted = dataclasses.replace(core.health(), tilt_rad=0.6)  # 34 deg, as on a slope the plant cannot rest on
    assert prearm_failures(tilted, core.modes.current, core.params, []) == [
        "attitude not level: tilt 34 deg > ARMING_TILT_MAX"]


def test_position_modes_need_a_fix_to_arm_and_forced_arming_skips_the_checks():
    core, hw = ready_vehicle()
    hw.failed_sensors.add(GnssSample)
    fly(core, hw, core.params["FS_GNSS_TIMEOUT"] + 1.1)
    core.modes.current = core.modes.modes["loiter"]
    assert "loiter needs a 3D GNSS fix" in core.prearm_failures()
    assert core.arm(force=True).ok


def test_motors_stay_stopped_while_disarmed_whatever_the_pilot_does():
    core, hw = ready_vehicle()
    for throttle in (0.0, 0.5, 1.0):
        core.pilot_input(PilotInput(hw.now_s(), throttle=throttle))
        fly(core, hw, 0.5)
        assert not np.any(hw.commands) and not np.any(core.last.motor_commands)


def test_disarm_in_the_air_needs_force_and_motor_tests_need_the_ground():
    core, hw = airborne(5.0)
    assert core.disarm().result == CommandResult.DENIED
    assert core.motor_test(1, 50.0, 1.0).result == CommandResult.FAILED
    assert core.armed


def test_motor_test_spins_one_motor_for_a_bounded_time_while_disarmed():
    core, hw = ready_vehicle()
    assert core.motor_test(2, 60.0, 1.0).ok  # B: ArduCopter's Quad X M4, rear-right
    fly(core, hw, 0.5)
    assert list(hw.commands) == [0.0, 0.0, 0.0, 60.0]
    fly(core, hw, 0.6)
    assert not np.any(hw.commands)
    assert core.motor_test(5, 60.0, 1.0).result == CommandResult.DENIED
    assert core.motor_test(1, 60.0, 60.0).result == CommandResult.DENIED  # beyond MOT_TEST_MAX_S


# -- failsafes --------------------------------------------------------------------------------------


def test_ground_station_loss_fires_rtl_after_its_timeout_and_ends_landed_at_home():
    core, hw = airborne(10.0)
    core.go_to_local((20.0, 0.0, 10.0))
    fly(core, hw, 20.0)
    core.gcs_heard(hw.now_s())
    lost_at = hw.now_s()
    fly(core, hw, core.params["FS_GCS_TIMEOUT"] + 0.5)
    fired = _fired_at(core, "gcs")
    assert fired is not None and fired - lost_at <= core.params["FS_GCS_TIMEOUT"] + 2 * core.period_s
    assert core.modes.name == "rtl"
    out = _until_disarmed(core, hw)
    assert not out.armed and hw.simulation.plant.landed and np.linalg.norm(truth_position(hw)[:2]) < 1.5


def test_ground_station_loss_can_land_instead():
    core, hw = airborne(8.0)
    core.params.set("FS_GCS_ENABLE", 2)
    core.gcs_heard(hw.now_s())
    fly(core, hw, core.params["FS_GCS_TIMEOUT"] + 0.5)
    assert core.modes.name == "land"


def test_ground_station_loss_on_the_ground_disarms():
    core, hw = ready_vehicle()
    core.set_mode("loiter")
    core.arm()
    core.gcs_heard(hw.now_s())
    fly(core, hw, core.params["FS_GCS_TIMEOUT"] + 0.5)
    assert not core.armed and _fired_at(core, "gcs") is not None


def test_pilot_input_loss_in_a_pilot_mode_fires_rtl_within_its_timeout():
    core, hw = airborne(10.0)
    core.set_mode("loiter")
    for _ in range(100):
        core.pilot_input(PilotInput(hw.now_s()))
        fly(core, hw, core.period_s)
    lost_at = core.links.pilot.t_s
    fly(core, hw, core.params["FS_RC_TIMEOUT"] + 0.5)
    fired = _fired_at(core, "rc")
    assert fired is not None and fired - lost_at <= core.params["FS_RC_TIMEOUT"] + 2 * core.period_s
    assert core.modes.name == "rtl"


def test_pilot_input_loss_in_auto_modes_does_not_interrupt_them():
    core, hw = airborne(10.0)
    core.pilot_input(PilotInput(hw.now_s()))
    fly(core, hw, core.params["FS_RC_TIMEOUT"] + 1.0)
    assert core.modes.name == "guided" and _fired_at(core, "rc") is None


def test_low_battery_fires_rtl_and_critical_battery_lands():
    core, hw = airborne(10.0)
    hw.battery.voltage_override_v = 10.4  # below FS_BATT_LOW_V 10.5
    low_at = hw.now_s()
    fly(core, hw, core.params["FS_BATT_S"] + 0.3)
    fired = _fired_at(core, "battery-low")
    assert fired is not None and fired - low_at <= core.params["FS_BATT_S"] + 0.1 + 2 * core.period_s
    assert core.modes.name == "rtl"
    hw.battery.voltage_override_v = 9.9  # below FS_BATT_CRT_V 10.0
    fly(core, hw, core.params["FS_BATT_S"] + 0.3)
    assert core.modes.name == "land"
    out = _until_disarmed(core, hw)
    assert not out.armed and hw.simulation.plant.landed


@pytest.mark.parametrize("mode", ["guided", "circle"])
def test_gnss_loss_in_a_position_mode_holds_altitude_then_lands(mode):
    """In every mode that needs a position: Circle was left out while the failsafe listed the modes by name."""
    core, hw = airborne(10.0)
    assert core.set_mode(mode).ok
    fly(core, hw, 1.0)
    hw.failed_sensors.add(GnssSample)
    last_fix = core.links.gnss_fix_s
    fly(core, hw, core.params["FS_GNSS_TIMEOUT"] + 1.5)
    fired = _fired_at(core, "gnss")
    assert fired is not None and fired - last_fix <= core.params["FS_GNSS_TIMEOUT"] + 2 * core.period_s
    assert core.modes.name == "althold"
    fly(core, hw, core.params["FS_GNSS_LAND_S"] + 0.5)
    assert core.modes.name == "land"
    out = _until_disarmed(core, hw, 60.0)
    assert not out.armed and hw.simulation.plant.landed


def test_gateway_loss_disarms_within_its_timeout():
    core, hw = airborne(3.0)
    hw.gateway_alive = False
    cut_at = hw.now_s()
    fly(core, hw, core.params["FS_GW_TIMEOUT"] + 0.2)
    fired = _fired_at(core, "gateway")
    assert fired is not None and fired - cut_at <= core.params["FS_GW_TIMEOUT"] + 2 * core.period_s
    assert not core.armed and not np.any(core.last.motor_commands)


def test_estimator_failure_lands():
    core, hw = airborne(8.0)
    core.kalman._p[0, 0] = np.nan  # a covariance that stops being finite: the filter resets
    fly(core, hw, 0.1)
    assert _fired_at(core, "estimator") is not None
    assert core.modes.name == "land"
    out = _until_disarmed(core, hw, 60.0)
    assert not out.armed and hw.simulation.plant.landed


def test_auto_disarm_after_landing_in_a_pilot_mode():
    core, hw = airborne(3.0)
    core.set_mode("althold")
    out = None
    for _ in range(int(20.0 / core.period_s)):  # throttle down: descend at PILOT_CLIMB_MAX and sit
        core.pilot_input(PilotInput(hw.now_s(), throttle=0.0))
        out = fly(core, hw, core.period_s)
        if out.landed:
            break
    assert out.landed and core.armed
    landed_at = out.t_s
    for _ in range(int((core.params["DISARM_DELAY"] + 0.5) / core.period_s)):
        core.pilot_input(PilotInput(hw.now_s(), throttle=0.0))
        out = fly(core, hw, core.period_s)
        if not out.armed:
            break
    assert not out.armed
    assert out.t_s - landed_at == pytest.approx(core.params["DISARM_DELAY"], abs=0.05)
    assert list(core.last.motor_commands) == [0.0] * 4
