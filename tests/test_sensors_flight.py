"""The must-show flight: ``fcd run --sitl`` reading its sensors through IIO and gpsd, the AHRS in the loop.

The plant flies with ``gnss-module`` noise (MPU-9250, AK8963, BMP280, u-blox M8
figures); the daemon does not see its samples: they reach it as raw counts in
an IIO tree (scans through the buffered character device, the barometer
through sysfs) and as NMEA read by a real gpsd on a pty
(:mod:`sitl.real_paths`).  A pymavlink ground station calibrates the level and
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

from fcd.frames import quaternion_from_thesis_euler
from fcd.geodesy.projection import HomeLocation, make_projection
from mavlink_helpers import VehicleProcess, free_tcp_port, mavutil
from sitl.compass_calibration import turned_compass_calibration
from sitl.sensors import EARTH_FIELD_DECLINATION_DEG

SEED = 3
#: Targets (issue 8): attitude RMS error over the flight, and the Loiter's hold.
ATTITUDE_RMS_MAX_DEG = 1.0
#: Horizontal distance of the true position from where Loiter began, at most, over LOITER_S: the
#: profile's GNSS error wanders 1.2 m per axis (1-sigma, 80 s correlation) and Loiter follows it; the
#: same seed flown on the built-in sensor models (no IIO, no gpsd, the rotation vector) drifts 1.57 m,
#: seeds 4 and 5 1.30 and 1.19 m.  Twice the per-axis sigma.
LOITER_DRIFT_MAX_M = 2.5
LOITER_S = 30.0
#: Simulated time three times faster than real time, not lockstep: gpsd and the reader threads run on the
#: wall clock, and a fix stamped on arrival is late by its wall-clock latency times the speed-up.
PACING = ("--speedup", "3")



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
        texts = " | ".join(v.statustexts(2.0))
        assert v.command(mavutil.mavlink.MAV_CMD_PREFLIGHT_CALIBRATION, 0, 0, 0, 0, 2) == 0  # level
        texts += " | ".join(v.statustexts(3.0))
        assert v.command(mavutil.mavlink.MAV_CMD_PREFLIGHT_CALIBRATION, 0, 0, 1) == 0  # ground pressure
        texts += " | ".join(v.statustexts(3.0))
        assert "gyro calibrated" in texts and "accelerometer level calibrated" in texts \
            and "barometer ground pressure" in texts, texts
        v.mav.set_mode_send(1, mavutil.mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 4)  # Guided
        v.arm_when_ready(90)
        assert v.command(mavutil.mavlink.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 5.0) == 0
        climbed = v.recv("GLOBAL_POSITION_INT", lambda m: m.relative_alt > 4800, timeout=60)
        assert climbed is not None, v.log_tail()
        v.mav.set_mode_send(1, mavutil.mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 5)  # Loiter
        assert v.recv("HEARTBEAT", lambda m: m.custom_mode == 5, timeout=10) is not None
        start = v.recv("SYSTEM_TIME", timeout=5).time_boot_ms / 1000.0
        v.recv("SYSTEM_TIME", lambda m: m.time_boot_ms / 1000.0 > start + LOITER_S + 2.0, timeout=120)
        status = v.recv("SYS_STATUS", timeout=5)
        sensors = (mavutil.mavlink.MAV_SYS_STATUS_SENSOR_3D_GYRO | mavutil.mavlink.MAV_SYS_STATUS_SENSOR_3D_ACCEL
                   | mavutil.mavlink.MAV_SYS_STATUS_SENSOR_3D_MAG | mavutil.mavlink.MAV_SYS_STATUS_SENSOR_GPS
                   | mavutil.mavlink.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE)
        assert status.onboard_control_sensors_health & sensors == sensors, v.log_tail()
    logs = sorted((tmp_path / "logs").glob("*.tlog"))
    rows = flight_log_errors(logs[0])
    assert "WARNING fcd.daemon.core: failsafe" not in (tmp_path / "stderr.log").read_text()
    rms_deg = float(np.sqrt(np.mean(rows[:, 1] ** 2)))
    loiter = rows[rows[:, 5] == 5]
    loiter = loiter[loiter[:, 0] <= loiter[0, 0] + LOITER_S]
    drift_m = float(np.max(np.hypot(loiter[:, 2] - loiter[0, 2], loiter[:, 3] - loiter[0, 3])))
    print(f"attitude RMS {rms_deg:.2f} deg over {rows[-1, 0] - rows[0, 0]:.0f} s; Loiter drift {drift_m:.2f} m "
          f"over {loiter[-1, 0] - loiter[0, 0]:.0f} s, height {loiter[:, 4].min():.2f}..{loiter[:, 4].max():.2f} m")
    assert loiter[-1, 0] - loiter[0, 0] >= LOITER_S - 0.5
    assert rms_deg <= ATTITUDE_RMS_MAX_DEG
    assert drift_m <= LOITER_DRIFT_MAX_M
    assert np.all(np.abs(loiter[:, 4] - loiter[0, 4]) < 1.0)
