"""The must-show flight: ``fcd run --sitl`` reading its sensors through IIO and gpsd, the AHRS in the loop.

The plant flies with ``gnss-module`` noise (MPU-9250, AK8963, BMP280, u-blox M8
figures); the daemon does not see its samples: they reach it as raw counts in
an IIO tree (scans through the buffered character device, the barometer
through sysfs) and as NMEA read by a real gpsd on a pty
(:mod:`sitl.sensors.real_paths`).  A pymavlink ground station calibrates the level and
the ground pressure with MAV_CMD_PREFLIGHT_CALIBRATION, takes off in Guided,
switches to Loiter and holds.  The compass calibration was done beforehand, as
on a vehicle: the same simulated AK8963 turned through every attitude, fitted by
:func:`sitl.compass_calibration.turned_compass_calibration`, stored as parameters.  The flight
log's SIM_STATE (the plant's truth) beside each ATTITUDE (the estimate the
controllers use) gives the attitude error.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from fcd.frames import quaternion_from_thesis_euler
from fcd.geodesy.projection import HomeLocation, make_projection
from mavlink_helpers import VehicleProcess, free_tcp_port, mavutil
from sitl.compass_calibration import turned_compass_calibration
from sitl.sensors.suite import EARTH_FIELD_DECLINATION_DEG

pytestmark = pytest.mark.e2e

SEED = 3
#: Targets (issue 8): attitude RMS error over the flight (from lift-off to the end of the hold window; the
#: landing at SIGTERM is the test's teardown), and the Loiter's hold.
ATTITUDE_RMS_MAX_DEG = 1.0
#: Horizontal distance of the true position from where it was at the start of the hold window, at most, over
#: LOITER_S of Loiter: the profile's GNSS error wanders 1.2 m per axis (1-sigma, 80 s correlation) and Loiter
#: follows it; the same seed flown on the built-in sensor models (no IIO, no gpsd, the rotation vector) drifts
#: 1.57 m, seeds 4 and 5 1.30 and 1.19 m.  Twice the per-axis sigma.
LOITER_DRIFT_MAX_M = 2.5
LOITER_S = 30.0
#: Lockstep: each period waits until the daemon's IIO readers and gpsd have read back what the plant wrote
#: (sitl.sensors.real_paths, the hand-over), so what the daemon reads, and when in simulated time, does not depend
#: on this machine's speed; every failsafe and bound below is judged in simulated time.
PACING = ("--lockstep",)
#: Longest wall-clock wait for a calibration's report [s]: only a hang reaches it.
TEXT_TIMEOUT_S = 60.0
#: Simulated time since boot before arming [s]: the AHRS's attitude settles over its first 20 s or so (0.7 deg
#: falling to 0.15 deg), so the flight starts at the same point of that whatever this machine's speed made of
#: the calibrations' wall-clock round trips.
ARM_AFTER_S = 20.0
#: Where the hold window starts, in simulated time since boot [s].  The GNSS error Loiter follows is a function
#: of simulated time, and how much it wanders depends on which 30 s are taken (1.3 to 2.7 m over the windows
#: starting 36 to 61 s into this seed's flight), so the window is fixed, not where Loiter happened to begin:
#: that instant is the test's command, late by its wall-clock latency times the lockstep's speed.  Loiter
#: begins 30 to 37 s in; the time between is the margin for that latency.
HOLD_FROM_S = 60.0


def _quat(roll, pitch, yaw):
    """The body -> ENU quaternion of MAVLink's aviation angles (fcd.frames: psi = pi/2 - yaw, theta = -pitch,
    phi = -roll)."""
    return np.array(quaternion_from_thesis_euler(math.pi / 2 - yaw, -pitch, -roll))


def flight_log_errors(path):
    """(t_s, attitude error deg, true east, north, up [m], mode) per period of the flight log."""
    log = mavutil.mavlink_connection(str(path))
    projection = make_projection("local", HomeLocation())
    rows, attitude, mode = [], None, None
    while (m := log.recv_match()) is not None:
        kind = m.get_type()
        if kind == "HEARTBEAT":
            mode = m.custom_mode
        elif kind == "ATTITUDE":
            attitude = m
        elif kind == "SIM_STATE" and attitude is not None:
            dot = abs(float(_quat(attitude.roll, attitude.pitch, attitude.yaw) @ _quat(m.roll, m.pitch, m.yaw)))
            east, north, up = projection.to_local(m.lat_int * 1e-7, m.lon_int * 1e-7, m.alt)
            rows.append((attitude.time_boot_ms / 1000.0, 2.0 * math.degrees(math.acos(min(1.0, dot))), east, north,
                         up, mode))
            attitude = None
    return np.array(rows)


def _wait_text(v, start: str) -> str:
    """The next STATUSTEXT beginning with ``start``, however long the simulated seconds before it take."""
    m = v.recv("STATUSTEXT", lambda m: m.text.startswith(start), timeout=TEXT_TIMEOUT_S)
    assert m is not None, f"no {start!r} in {TEXT_TIMEOUT_S} s:\n" + v.log_tail()
    return m.text


def test_a_loiter_flown_on_iio_and_gpsd_with_the_ahrs_in_the_loop(tmp_path):
    gpsd_port = free_tcp_port()
    config = f"""[sitl]
noise = "gnss-module"
seed = {SEED}
sensor_path = "iio-gpsd"
[sensors]
attitude = "ahrs"
[sensors.ahrs]
declination_deg = {EARTH_FIELD_DECLINATION_DEG}
[sensors.iio]
devices = ["mpu9250", "bmp280"]
[sensors.gnss]
kind = "gpsd"
port = {gpsd_port}
"""
    params = {"FS_GCS_ENABLE": 0, **turned_compass_calibration("gnss-module", SEED)}
    with VehicleProcess(tmp_path, extra_config=config, params=params, pacing=PACING) as v:
        # Each report waited for before the next command, which drops what was queued before it.
        _wait_text(v, "gyro calibrated")  # at start, with the AHRS
        assert v.command(mavutil.mavlink.MAV_CMD_PREFLIGHT_CALIBRATION, 0, 0, 0, 0, 2) == 0  # level
        _wait_text(v, "accelerometer level calibrated")
        assert v.command(mavutil.mavlink.MAV_CMD_PREFLIGHT_CALIBRATION, 0, 0, 1) == 0  # ground pressure
        _wait_text(v, "barometer ground pressure")
        booted = v.recv("SYSTEM_TIME", lambda m: m.time_boot_ms >= ARM_AFTER_S * 1000.0, timeout=120)
        assert booted is not None, v.log_tail()
        v.mav.set_mode_send(1, mavutil.mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 4)  # Guided
        v.arm_when_ready(90)
        assert v.command(mavutil.mavlink.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 5.0) == 0
        climbed = v.recv("GLOBAL_POSITION_INT", lambda m: m.relative_alt > 4800, timeout=60)
        assert climbed is not None, v.log_tail()
        v.mav.set_mode_send(1, mavutil.mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 5)  # Loiter
        assert v.recv("HEARTBEAT", lambda m: m.custom_mode == 5, timeout=10) is not None
        end_ms = (HOLD_FROM_S + LOITER_S + 2.0) * 1000.0
        assert v.recv("SYSTEM_TIME", lambda m: m.time_boot_ms > end_ms, timeout=120) is not None, v.log_tail()
        status = v.recv("SYS_STATUS", timeout=5)
        sensors = (mavutil.mavlink.MAV_SYS_STATUS_SENSOR_3D_GYRO | mavutil.mavlink.MAV_SYS_STATUS_SENSOR_3D_ACCEL
                   | mavutil.mavlink.MAV_SYS_STATUS_SENSOR_3D_MAG | mavutil.mavlink.MAV_SYS_STATUS_SENSOR_GPS
                   | mavutil.mavlink.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE)
        assert status.onboard_control_sensors_health & sensors == sensors, v.log_tail()
    logs = sorted((tmp_path / "logs").glob("*.tlog"))
    rows = flight_log_errors(logs[0])
    assert "WARNING fcd.flight.core: failsafe" not in (tmp_path / "stderr.log").read_text()
    loiter_from_s = rows[rows[:, 5] == 5][0, 0]
    loiter = rows[(rows[:, 0] >= HOLD_FROM_S) & (rows[:, 0] <= HOLD_FROM_S + LOITER_S)]
    airborne = np.flatnonzero(rows[:, 4] > rows[0, 4] + 0.1)[0]
    flight = rows[(rows[:, 0] >= rows[airborne, 0]) & (rows[:, 0] <= loiter[-1, 0])]
    rms_deg = float(np.sqrt(np.mean(flight[:, 1] ** 2)))
    drift_m = float(np.max(np.hypot(loiter[:, 2] - loiter[0, 2], loiter[:, 3] - loiter[0, 3])))
    print(f"lift-off at {flight[0, 0]:.1f} s, Loiter from {loiter_from_s:.2f} s; "
          f"attitude RMS {rms_deg:.2f} deg over {flight[-1, 0] - flight[0, 0]:.0f} s; Loiter drift {drift_m:.2f} m "
          f"over {loiter[-1, 0] - loiter[0, 0]:.0f} s, height {loiter[:, 4].min():.2f}..{loiter[:, 4].max():.2f} m")
    assert loiter_from_s < HOLD_FROM_S and np.all(loiter[:, 5] == 5)
    assert loiter[-1, 0] - loiter[0, 0] >= LOITER_S - 0.5
    assert rms_deg <= ATTITUDE_RMS_MAX_DEG
    assert drift_m <= LOITER_DRIFT_MAX_M
    assert np.all(np.abs(loiter[:, 4] - loiter[0, 4]) < 1.0)
