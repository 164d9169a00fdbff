"""Telemetry messages built from a period's output and the vehicle's status: no I/O, one function each.

Every builder takes the period output (:class:`fcd.flight.core.CoreOutput`),
the last :class:`fcd.flight.core.VehicleStatus` and the projection of the
estimate's frame, and returns a pymavlink message.  Conventions: the estimate
is ENU in the thesis's state order (eq. 2.30); MAVLink wants NED and
FRD, heading clockwise from North; altitudes in mm, speeds in cm/s where the
message says so.  GPS_RAW_INT reports the receiver's last fix as it came (its
position, altitude, accuracy, ground speed, course and satellites; a fix older than
:data:`GNSS_FIX_FRESH_S` is reported as no fix), not the filter's estimate.
"""

from __future__ import annotations

import math
import os
import time
from pathlib import Path

from fcd.frames import mavlink_attitude
from fcd.gateway.codec import pulse_us_of_command
from fcd.mavlink.dialect import NED_FROM_ENU, mavlink

__all__ = ["BUILDERS", "autopilot_version", "home_position", "host_battery", "CAPABILITIES", "SENSORS", "SENSOR_BITS",
           "landed_state", "flight_sw_version", "fence_status"]

#: What the vehicle implements (MAV_PROTOCOL_CAPABILITY): never bytewise parameters; FTP read-only.
CAPABILITIES = (mavlink.MAV_PROTOCOL_CAPABILITY_MISSION_FLOAT | mavlink.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT
                | mavlink.MAV_PROTOCOL_CAPABILITY_FTP
                | mavlink.MAV_PROTOCOL_CAPABILITY_MISSION_FENCE | mavlink.MAV_PROTOCOL_CAPABILITY_MISSION_RALLY
                | mavlink.MAV_PROTOCOL_CAPABILITY_MISSION_INT | mavlink.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
                | mavlink.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED
                | mavlink.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_GLOBAL_INT
                | mavlink.MAV_PROTOCOL_CAPABILITY_MAVLINK2 | mavlink.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_C_CAST)

_S = mavlink
#: SYS_STATUS sensors this vehicle has (present and enabled).
SENSORS = (_S.MAV_SYS_STATUS_SENSOR_3D_GYRO | _S.MAV_SYS_STATUS_SENSOR_3D_ACCEL | _S.MAV_SYS_STATUS_SENSOR_3D_MAG
           | _S.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE | _S.MAV_SYS_STATUS_SENSOR_GPS | _S.MAV_SYS_STATUS_SENSOR_ANGULAR_RATE_CONTROL
           | _S.MAV_SYS_STATUS_SENSOR_ATTITUDE_STABILIZATION | _S.MAV_SYS_STATUS_SENSOR_YAW_POSITION
           | _S.MAV_SYS_STATUS_SENSOR_Z_ALTITUDE_CONTROL | _S.MAV_SYS_STATUS_SENSOR_XY_POSITION_CONTROL
           | _S.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS | _S.MAV_SYS_STATUS_AHRS | _S.MAV_SYS_STATUS_SENSOR_BATTERY
           | _S.MAV_SYS_STATUS_PREARM_CHECK | _S.MAV_SYS_STATUS_LOGGING | _S.MAV_SYS_STATUS_GEOFENCE)
#: The SYS_STATUS bit of each sensor kind the health names (fcd.sensors.plausibility.KINDS); a fused
#: attitude from the hardware (a phone's rotation vector) is the AHRS bit.
SENSOR_BITS = {"gyro": _S.MAV_SYS_STATUS_SENSOR_3D_GYRO, "accel": _S.MAV_SYS_STATUS_SENSOR_3D_ACCEL,
               "mag": _S.MAV_SYS_STATUS_SENSOR_3D_MAG, "baro": _S.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE,
               "gnss": _S.MAV_SYS_STATUS_SENSOR_GPS, "attitude": _S.MAV_SYS_STATUS_AHRS}
_SENSORS_OWN = (_S.MAV_SYS_STATUS_SENSOR_3D_GYRO | _S.MAV_SYS_STATUS_SENSOR_3D_ACCEL
                | _S.MAV_SYS_STATUS_SENSOR_3D_MAG | _S.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE)
_CONTROL = (_S.MAV_SYS_STATUS_SENSOR_ANGULAR_RATE_CONTROL | _S.MAV_SYS_STATUS_SENSOR_ATTITUDE_STABILIZATION
            | _S.MAV_SYS_STATUS_SENSOR_YAW_POSITION | _S.MAV_SYS_STATUS_SENSOR_Z_ALTITUDE_CONTROL
            | _S.MAV_SYS_STATUS_SENSOR_XY_POSITION_CONTROL | _S.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS)
#: A 3-D fix older than this no longer counts [s].
GNSS_FIX_FRESH_S = 2.0
_UNUSED_U16 = 0xFFFF


def flight_sw_version(version: str) -> int:
    """AUTOPILOT_VERSION's flight_sw_version of "major.minor.patch": major<<24 | minor<<16 | patch<<8 | 255 (release).

    Examples
    --------
    >>> hex(flight_sw_version("0.1.0"))
    '0x100ff'
    """
    parts = [int(p) for p in (version.split(".") + ["0", "0"])[:3]]
    return parts[0] << 24 | parts[1] << 16 | parts[2] << 8 | 255


def _boot_ms(out) -> int:
    return int(out.t_s * 1000) & 0xFFFFFFFF


def _amsl_m(out, status) -> float:
    return status.ground_alt_amsl_m + float(out.estimate[4]) if status else float(out.estimate[4])


def _geodetic(out, projection):
    x = out.estimate
    return projection.to_geodetic(float(x[0]), float(x[2]), float(x[4]))


def _heading_deg(out) -> float:
    return math.degrees(mavlink_attitude(out.estimate[6], 0.0, 0.0)[2]) % 360.0


def landed_state(out) -> int:
    """MAV_LANDED_STATE: on the ground, taking off, in the air, landing."""
    if out.landed:
        return mavlink.MAV_LANDED_STATE_ON_GROUND
    if out.mode in ("land",) or (out.mode == "rtl" and out.estimate[5] < -0.2):
        return mavlink.MAV_LANDED_STATE_LANDING
    if out.estimate[5] > 0.2 and out.reference[4] - out.estimate[4] > 0.5:
        return mavlink.MAV_LANDED_STATE_TAKEOFF
    return mavlink.MAV_LANDED_STATE_IN_AIR


def sys_status(out, status, projection):
    """SYS_STATUS with ArduPilot's conventions (``GCS::update_sensor_status_flags``).

    Present: what fcd has (:data:`SENSORS`, the geofence included; no RC receiver:
    the pilot's input comes over MAVLink).  Enabled: all of it, but the pre-arm
    check only while ``ARMING_CHECK`` runs it and the geofence only while
    ``FENCE_ENABLE`` is 1.  Health: set for every subsystem that has not failed,
    the fence's whenever it is not breached, as ArduCopter's (MAVProxy announces
    "fence breach" when it goes from set to clear); the pre-arm check is healthy
    while armed or when the checks pass.
    """
    health = out.health
    failed = 0
    # A sensor's bit is its own health (fcd.sensors.plausibility); the AHRS bit is the estimate's.
    if not health.estimate_aligned or health.estimator_failed:
        failed |= _S.MAV_SYS_STATUS_AHRS
    if health.gnss_fix_age_s > GNSS_FIX_FRESH_S:
        failed |= _S.MAV_SYS_STATUS_SENSOR_GPS
    if health.battery_v is None:
        failed |= _S.MAV_SYS_STATUS_SENSOR_BATTERY
    if health.logging_fault:
        failed |= _S.MAV_SYS_STATUS_LOGGING
    for kind, _ in health.sensor_faults:  # stale, stuck, implausible or vanished: present, enabled, unhealthy
        failed |= SENSOR_BITS.get(kind, 0)
    if status is None or (status.prearm_failures and not out.armed):
        failed |= _S.MAV_SYS_STATUS_PREARM_CHECK
    if out.fence.breaches:
        failed |= _S.MAV_SYS_STATUS_GEOFENCE
    enabled = SENSORS if status is None or status.arming_checks else SENSORS & ~_S.MAV_SYS_STATUS_PREARM_CHECK
    if not out.fence.enabled:
        enabled &= ~_S.MAV_SYS_STATUS_GEOFENCE
    healthy = SENSORS & ~failed
    volts = health.battery_v
    return mavlink.MAVLink_sys_status_message(SENSORS, enabled, healthy, 0, int(volts * 1000) if volts else _UNUSED_U16,
                                              -1, -1, 0, 0, 0, 0, 0, 0)


def attitude(out, status, projection):
    x = out.estimate
    roll, pitch, yaw = mavlink_attitude(x[6], x[8], x[10])
    return mavlink.MAVLink_attitude_message(_boot_ms(out), roll, pitch, yaw, -x[11], -x[9], -x[7])


def global_position_int(out, status, projection):
    x = out.estimate
    lat, lon, _ = _geodetic(out, projection)
    north, east, down = NED_FROM_ENU(x[1], x[3], x[5])
    home_z = status.home_enu_m[2] if status else 0.0
    return mavlink.MAVLink_global_position_int_message(
        _boot_ms(out), int(round(lat * 1e7)), int(round(lon * 1e7)), int(_amsl_m(out, status) * 1000),
        int((x[4] - home_z) * 1000), int(north * 100), int(east * 100), int(down * 100),
        int(_heading_deg(out) * 100))


def local_position_ned(out, status, projection):
    x = out.estimate
    north, east, down = NED_FROM_ENU(x[0], x[2], x[4])
    vn, ve, vd = NED_FROM_ENU(x[1], x[3], x[5])
    return mavlink.MAVLink_local_position_ned_message(_boot_ms(out), north, east, down, vn, ve, vd)


def gps_raw_int(out, status, projection):
    fix = out.gnss
    if fix is None or not all(math.isfinite(v) for v in (fix.lat_deg, fix.lon_deg, fix.alt_amsl_m)):
        return mavlink.MAVLink_gps_raw_int_message(int(time.time() * 1e6), mavlink.GPS_FIX_TYPE_NO_FIX, 0, 0, 0,
                                                   _UNUSED_U16, _UNUSED_U16, _UNUSED_U16, _UNUSED_U16, 255)
    fresh = out.t_s - fix.t_s <= GNSS_FIX_FRESH_S
    h_acc_cm = min(int(fix.h_acc_m * 100), 65534) if math.isfinite(fix.h_acc_m) else _UNUSED_U16
    speed_cms = min(int(round(fix.ground_speed_mps * 100)), 65534) if fix.ground_speed_mps >= 0.0 else _UNUSED_U16
    course_cdeg = int(round(fix.course_deg * 100)) % 36000 if math.isfinite(fix.course_deg) else _UNUSED_U16
    return mavlink.MAVLink_gps_raw_int_message(
        int(time.time() * 1e6), fix.fix_type if fresh else mavlink.GPS_FIX_TYPE_NO_FIX,
        int(round(fix.lat_deg * 1e7)), int(round(fix.lon_deg * 1e7)), int(round(fix.alt_amsl_m * 1000)),
        h_acc_cm, _UNUSED_U16, speed_cms, course_cdeg, min(max(fix.satellites, 0), 254))


def vfr_hud(out, status, projection):
    x = out.estimate
    speed = math.hypot(x[1], x[3])
    throttle = int(min(max(float(sum(out.motor_commands)) / (4 * 255.0) * 100.0, 0.0), 100.0))
    return mavlink.MAVLink_vfr_hud_message(speed, speed, int(_heading_deg(out)), throttle, _amsl_m(out, status), x[5])


def extended_sys_state(out, status, projection):
    return mavlink.MAVLink_extended_sys_state_message(mavlink.MAV_VTOL_STATE_UNDEFINED, landed_state(out))


def nav_controller_output(out, status, projection):
    x, r = out.estimate, out.reference
    d_east, d_north = r[0] - x[0], r[2] - x[2]
    bearing = int(math.degrees(math.atan2(d_east, d_north)) % 360)
    roll, pitch, _ = mavlink_attitude(r[6], r[8], r[10])
    return mavlink.MAVLink_nav_controller_output_message(math.degrees(roll), math.degrees(pitch), bearing, bearing,
                                                         min(int(math.hypot(d_east, d_north)), 65535), r[4] - x[4],
                                                         0.0, 0.0)


def servo_output_raw(out, status, projection):
    pwm = [pulse_us_of_command(float(c)) for c in out.motor_commands]
    return mavlink.MAVLink_servo_output_raw_message(int(out.t_s * 1e6) & 0xFFFFFFFF, 0, *pwm, 0, 0, 0, 0)


def rc_channels(out, status, projection):
    # No radio receiver is attached: no channels, RSSI unknown.
    return mavlink.MAVLink_rc_channels_message(_boot_ms(out), 0, *([_UNUSED_U16] * 18), 255)


def system_time(out, status, projection):
    return mavlink.MAVLink_system_time_message(int(time.time() * 1e6), _boot_ms(out))


def battery_status(out, status, projection):
    volts = out.health.battery_v
    cells = [int(volts * 1000) if volts else _UNUSED_U16] + [_UNUSED_U16] * 9
    return mavlink.MAVLink_battery_status_message(0, mavlink.MAV_BATTERY_FUNCTION_ALL, mavlink.MAV_BATTERY_TYPE_LIPO,
                                                  32767, cells, -1, -1, -1, -1)


#: ESTIMATOR_STATUS flags of an aligned estimate: attitude, velocity and position, relative and vertical.
_ESTIMATE_ALIGNED = (_S.ESTIMATOR_ATTITUDE | _S.ESTIMATOR_VELOCITY_HORIZ | _S.ESTIMATOR_VELOCITY_VERT
                     | _S.ESTIMATOR_POS_HORIZ_REL | _S.ESTIMATOR_POS_VERT_ABS)


def estimator_status(out, status, projection):
    """ESTIMATOR_STATUS: the filter's solution flags, innovation test ratios and horizontal accuracy.

    The ratios are :meth:`fcd.estimation.kalman.KalmanFilter.test_ratios` (below 1: the gate
    accepted the last sample): GNSS as ``pos_horiz_ratio``, barometer as ``pos_vert_ratio``, the
    attitude sensor (which carries the magnetometer's heading) as ``mag_ratio``; fcd measures no
    velocity, height above ground or airspeed, so those ratios and the vertical accuracy are 0.
    """
    health = out.health
    flags = 0
    if health.estimate_aligned and not health.estimator_failed:
        flags = _ESTIMATE_ALIGNED
        if status is not None and status.position_ok:
            flags |= _S.ESTIMATOR_POS_HORIZ_ABS
    gnss, baro, attitude_ratio = out.estimator_test_ratios
    if gnss > 1.0:
        flags |= _S.ESTIMATOR_GPS_GLITCH
    return mavlink.MAVLink_estimator_status_message(int(out.t_s * 1e6), flags, 0.0, gnss, baro, attitude_ratio, 0.0,
                                                    0.0, health.position_sigma_m, 0.0)


def home_position(out, status, projection):
    """HOME_POSITION from ``status`` (None before the first status)."""
    if status is None:
        return None
    north, east, down = NED_FROM_ENU(*status.home_enu_m)
    return mavlink.MAVLink_home_position_message(
        int(round(status.home_lat_deg * 1e7)), int(round(status.home_lon_deg * 1e7)),
        int(status.home_alt_amsl_m * 1000), north, east, down, [1.0, 0.0, 0.0, 0.0], 0.0, 0.0, 0.0,
        int(time.time() * 1e6))


def fence_status(out, status, projection):
    """FENCE_STATUS while the fence is enabled (None otherwise, as ArduPilot sends it only then).

    breach_type is the MAVLink kind of the limits breached now (minimum altitude, maximum
    altitude, boundary: the last of these that applies, as ArduPilot orders them; 0 inside);
    breach_time is when the last breach began [ms since boot]; the mitigation is not reported.
    """
    fence = out.fence
    if not fence.enabled:
        return None
    kind = mavlink.FENCE_BREACH_NONE
    for bits, breach in ((8, mavlink.FENCE_BREACH_MINALT), (1, mavlink.FENCE_BREACH_MAXALT),
                         (2 | 4, mavlink.FENCE_BREACH_BOUNDARY)):  # FENCE_TYPE's bits (fcd.flight.fence)
        if fence.breaches & bits:
            kind = breach
    return mavlink.MAVLink_fence_status_message(int(bool(fence.breaches)), fence.breach_count, kind,
                                                int(fence.breach_time_s * 1000) & 0xFFFFFFFF)


#: Message name -> builder: what the links stream (:mod:`fcd.mavlink.streams`) and the flight log records.
BUILDERS = {
    "SYS_STATUS": sys_status, "ATTITUDE": attitude, "GLOBAL_POSITION_INT": global_position_int,
    "LOCAL_POSITION_NED": local_position_ned, "GPS_RAW_INT": gps_raw_int, "VFR_HUD": vfr_hud,
    "EXTENDED_SYS_STATE": extended_sys_state, "NAV_CONTROLLER_OUTPUT": nav_controller_output,
    "SERVO_OUTPUT_RAW": servo_output_raw, "RC_CHANNELS": rc_channels, "SYSTEM_TIME": system_time,
    "BATTERY_STATUS": battery_status, "HOME_POSITION": home_position, "ESTIMATOR_STATUS": estimator_status,
    "FENCE_STATUS": fence_status,
}


def autopilot_version(system_id: int, version: str):
    """AUTOPILOT_VERSION with :data:`CAPABILITIES` and our release as flight_sw_version."""
    uid = int.from_bytes(f"fcd-{system_id}".encode().ljust(8, b"\0")[:8], "little")
    return mavlink.MAVLink_autopilot_version_message(CAPABILITIES, flight_sw_version(version), 0, 0, 0, [0] * 8,
                                                     [0] * 8, [0] * 8, 0, 0, uid)


#: Where Linux lists batteries (a phone's or an SBC's own).
POWER_SUPPLY = Path("/sys/class/power_supply")


def host_battery(root: Path = POWER_SUPPLY):
    """BATTERY_STATUS instance 1 for the host's own battery, or None when the host has none.

    Reads ``voltage_now`` [uV] and ``capacity`` [%] of the first ``type`` Battery supply.
    """
    try:
        supplies = sorted(os.listdir(root))
    except OSError:
        return None
    for name in supplies:
        base = root / name
        try:
            if (base / "type").read_text().strip() != "Battery":
                continue
            microvolts = int((base / "voltage_now").read_text())
            percent = int((base / "capacity").read_text())
        except (OSError, ValueError):
            continue
        cells = [min(microvolts // 1000, 65534)] + [_UNUSED_U16] * 9
        return mavlink.MAVLink_battery_status_message(1, mavlink.MAV_BATTERY_FUNCTION_AVIONICS,
                                                      mavlink.MAV_BATTERY_TYPE_LION, 32767, cells, -1, -1, -1,
                                                      min(max(percent, 0), 100))
    return None
