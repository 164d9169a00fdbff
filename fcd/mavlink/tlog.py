"""The flight log: one MAVLink telemetry log (.tlog) per arming, as ground tools record them.

A .tlog is a sequence of records, each an 8-byte big-endian timestamp in
microseconds since the Unix epoch followed by one MAVLink packet: the format
QGroundControl and MAVProxy write and pymavlink's ``mavlogdump.py`` reads.  Per
control period it holds the estimate (ATTITUDE, LOCAL_POSITION_NED), the mode's
reference (POSITION_TARGET_LOCAL_NED), the control signals u = [T, tau_psi,
tau_theta, tau_phi] [N, N m] (ACTUATOR_CONTROL_TARGET, controls 0..3) and the four
motor commands (SERVO_OUTPUT_RAW as pulse widths, 1000 + 1000 c / 255 us for the
0..255 command c, and ACTUATOR_CONTROL_TARGET controls 4..7 as c itself), so the
thesis's Appendix C plots can be redrawn from it; a HEARTBEAT each second and
every STATUSTEXT; in SITL, the plant's truth as SIM_STATE after each ATTITUDE.  Logs rotate by size (``max_bytes``) and the newest
``max_files`` are kept.
"""

from __future__ import annotations

import math
import struct
import time
from pathlib import Path

from fcd.daemon.core import CoreOutput
from fcd.frames import mavlink_attitude
from fcd.mavlink.dialect import COPTER_MODE_NUMBERS, NED_FROM_ENU, encoder, mavlink

__all__ = ["FlightLog", "pulse_us"]


def pulse_us(command: float) -> int:
    """The pulse width [us] of a 0..255 motor command (0 -> 1000, 255 -> 2000)."""
    return int(round(1000.0 + 1000.0 * min(max(command, 0.0), 255.0) / 255.0))


class FlightLog:
    """Writes .tlog files into ``directory``.

    Parameters
    ----------
    directory : Path
    max_files : int
        Logs kept; older ones are deleted when a new one starts.
    max_bytes : int
        A log reaching this size continues in a new file.
    system_id : int
    """

    def __init__(self, directory: Path | str, max_files: int = 20, max_bytes: int = 64_000_000,
                 system_id: int = 1) -> None:
        self.directory = Path(directory)
        self.max_files, self.max_bytes = max_files, max_bytes
        self.mav = encoder(system_id)
        self._file = None
        self._bytes = 0
        self._last_heartbeat_s = -1e9
        self.path: Path | None = None
        self._part = 0
        #: The estimate's projection: with it, a SITL period's plant truth is logged as SIM_STATE.
        self.projection = None

    @property
    def open(self) -> bool:
        return self._file is not None

    def start(self) -> Path:
        """Begin a new log (at arming)."""
        self.close()
        self._part = 0
        self._stamp = time.strftime("%Y%m%d-%H%M%S", time.gmtime())
        return self._open_part()

    def _open_part(self) -> Path:
        self.directory.mkdir(parents=True, exist_ok=True)
        suffix = f"-{self._part}" if self._part else ""
        self.path = self.directory / f"flight-{self._stamp}{suffix}.tlog"
        n = 1
        while self.path.exists():
            self.path = self.directory / f"flight-{self._stamp}{suffix}.{n}.tlog"
            n += 1
        self._file = open(self.path, "wb")
        self._bytes = 0
        self._prune()
        return self.path

    def _prune(self) -> None:
        logs = sorted(self.directory.glob("flight-*.tlog"), key=lambda p: p.stat().st_mtime)
        for old in logs[:-self.max_files]:
            old.unlink(missing_ok=True)

    def close(self) -> None:
        if self._file is not None:
            self._file.close()
            self._file = None

    def _write(self, message, wall_s: float) -> None:
        packet = message.pack(self.mav)
        self._file.write(struct.pack(">Q", int(wall_s * 1e6)) + packet)
        self._bytes += 8 + len(packet)

    def record(self, out: CoreOutput, wall_s: float | None = None) -> None:
        """One control period."""
        if self._file is None:
            return
        wall_s = time.time() if wall_s is None else wall_s
        boot_ms = int(out.t_s * 1000) & 0xFFFFFFFF
        usec = int(out.t_s * 1e6)
        m = mavlink
        if out.t_s - self._last_heartbeat_s >= 1.0:
            self._last_heartbeat_s = out.t_s
            base = m.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | (m.MAV_MODE_FLAG_SAFETY_ARMED if out.armed else 0)
            self._write(m.MAVLink_heartbeat_message(m.MAV_TYPE_QUADROTOR, m.MAV_AUTOPILOT_ARDUPILOTMEGA, base,
                                                    COPTER_MODE_NUMBERS[out.mode],
                                                    m.MAV_STATE_ACTIVE if out.armed else m.MAV_STATE_STANDBY, 3),
                        wall_s)
        x, r = out.estimate, out.reference
        roll, pitch, yaw = mavlink_attitude(x[6], x[8], x[10])
        rates = mavlink_attitude(x[7], x[9], x[11])
        self._write(m.MAVLink_attitude_message(boot_ms, roll, pitch, yaw, rates[0], rates[1], -x[7]), wall_s)
        self._write(m.MAVLink_local_position_ned_message(boot_ms, *NED_FROM_ENU(x[0], x[2], x[4]),
                                                         *NED_FROM_ENU(x[1], x[3], x[5])), wall_s)
        yaw_ref = mavlink_attitude(r[6], 0.0, 0.0)[2]
        self._write(m.MAVLink_position_target_local_ned_message(
            boot_ms, m.MAV_FRAME_LOCAL_NED, 0b0000_1001_1100_0000, *NED_FROM_ENU(r[0], r[2], r[4]),
            *NED_FROM_ENU(r[1], r[3], r[5]), 0.0, 0.0, 0.0, yaw_ref, 0.0), wall_s)
        controls = [float(v) for v in out.u] + [float(c) for c in out.motor_commands]
        self._write(m.MAVLink_actuator_control_target_message(usec, 0, controls), wall_s)
        pulses = [pulse_us(c) if out.armed else 0 for c in out.motor_commands] + [0] * 4
        self._write(m.MAVLink_servo_output_raw_message(usec & 0xFFFFFFFF, 0, *pulses), wall_s)
        truth = out.sim_truth
        if truth is not None and self.projection is not None:  # SITL: the truth beside the estimate (SIM_STATE)
            self._write(_sim_state(truth, self.projection), wall_s)
        if self._bytes >= self.max_bytes:
            self.close()
            self._part += 1
            self._open_part()

    def statustext(self, severity: int, text: str, wall_s: float | None = None) -> None:
        if self._file is not None:
            self._write(mavlink.MAVLink_statustext_message(severity, text.encode()[:50]),
                        time.time() if wall_s is None else wall_s)


def _sim_state(truth, projection):
    """SIM_STATE of the plant's truth: attitude (quaternion NED/FRD and aviation angles), specific force and rates
    (FRD), position (WGS84 through the estimate's projection; altitude AMSL) and velocity (NED)."""
    psi, theta, phi = truth.euler_rad
    roll, pitch, yaw = mavlink_attitude(psi, theta, phi)
    cr, sr, cp, sp, cy, sy = (math.cos(roll / 2), math.sin(roll / 2), math.cos(pitch / 2), math.sin(pitch / 2),
                              math.cos(yaw / 2), math.sin(yaw / 2))
    q = (cr * cp * cy + sr * sp * sy, sr * cp * cy - cr * sp * sy, cr * sp * cy + sr * cp * sy,
         cr * cp * sy - sr * sp * cy)
    f, w = truth.specific_force_flu_mps2, truth.rate_flu_rads
    lat, lon, alt = projection.to_geodetic(*(float(v) for v in truth.position_enu_m))
    vn, ve, vd = NED_FROM_ENU(*truth.velocity_enu_mps)
    return mavlink.MAVLink_sim_state_message(*q, roll, pitch, yaw, f[0], -f[1], -f[2], w[0], -w[1], -w[2],
                                             lat, lon, alt, 0.0, 0.0, vn, ve, vd, int(round(lat * 1e7)),
                                             int(round(lon * 1e7)))
