"""The flight log: one MAVLink telemetry log (.tlog) per arming, as ground tools record them.

A .tlog is a sequence of records, each an 8-byte big-endian timestamp in
microseconds since the Unix epoch followed by one MAVLink packet: the format
QGroundControl and MAVProxy write and pymavlink's tools (``mavlogdump.py``,
``mavtogpx.py``, ``mavflighttime.py``, ``mavparms.py``, ``mavflightmodes.py``) read.

Per control period it holds the estimate (ATTITUDE, LOCAL_POSITION_NED), the mode's
reference (POSITION_TARGET_LOCAL_NED), the control signals u = [T, tau_psi,
tau_theta, tau_phi] [N, N m] (ACTUATOR_CONTROL_TARGET, controls 0..3) and the four
motor commands (SERVO_OUTPUT_RAW as the gateway's pulse widths, 1000 + 1000 c / 255 us for the
0..255 command c, and ACTUATOR_CONTROL_TARGET controls 4..7 as c itself), so the
thesis's Appendix C plots can be redrawn from it; in SITL, the plant's truth as
SIM_STATE after each ATTITUDE.  Beside them, what a ground station's log holds,
built as the links build it (:data:`fcd.mavlink.telemetry.BUILDERS`): a HEARTBEAT
each second and at every change of mode or arming, GPS_RAW_INT at every fix, and
:data:`LOG_RATES_HZ` of the rest (GLOBAL_POSITION_INT, VFR_HUD, SYS_STATUS,
BATTERY_STATUS, the estimator's ESTIMATOR_STATUS ...); every STATUSTEXT; and what the
MAVLink endpoint hands it (:meth:`FlightLog.packet`): every PARAM_VALUE at arming and
every change after, the mission items in force at arming, and the commands, pilot
input and acknowledgements that cross the links (``fcd.mavlink.endpoint``).

Timestamps are the vehicle's clock: the wall clock at arming (to the second below, so
that whole seconds of the periods' time fall on whole seconds of the log: the tools
read whole seconds) plus the periods' time since, so a SITL flight faster or slower
than real time still reads as flown.
Logs rotate by size (``max_bytes``) and the newest ``max_files`` are kept.

Logging never stops a flight.  While disarmed the log directory is checked every
:data:`CHECK_INTERVAL_S` (it can be made, written and has :data:`MIN_FREE_BYTES` free);
what is wrong is :attr:`FlightLog.fault`, which the daemon hands to the flight core as a
pre-arm failure ("Logging failed: ...").  A write that fails in flight (a full card, a
vanished device) closes the log, sets the fault and calls ``on_fault``; the flight goes
on unlogged until the next check after disarming finds the directory usable again.
"""

from __future__ import annotations

import contextlib
import logging
import math
import os
import struct
import time
from pathlib import Path
from typing import Callable

from fcd.flight.core import CoreOutput, VehicleStatus
from fcd.frames import mavlink_attitude
from fcd.gateway.codec import pulse_us_of_command
from fcd.mavlink.dialect import NED_FROM_ENU, encoder, mavlink
from fcd.mavlink.streams import StreamSchedule
from fcd.mavlink.telemetry import BUILDERS
from fcd.modes import MODE_NUMBERS

__all__ = ["FlightLog", "CHECK_INTERVAL_S", "MIN_FREE_BYTES", "LOG_RATES_HZ", "TAIL_S"]

log = logging.getLogger(__name__)

#: How often the log directory is checked while disarmed [s of wall clock].
CHECK_INTERVAL_S = 1.0
#: Free space the log directory needs for an arming [bytes] (a few seconds of log at 100 Hz).
MIN_FREE_BYTES = 64 * 1024
#: The telemetry that needs the estimate's projection (a log without one leaves it out).
_GEODETIC = frozenset({"GLOBAL_POSITION_INT"})
#: How long a log goes on after disarming [s of the vehicle's clock].
TAIL_S = 3.0
#: Telemetry the log records at a rate of its own [Hz of the vehicle's clock] (GPS_RAW_INT: every fix).
LOG_RATES_HZ = {"GLOBAL_POSITION_INT": 10.0, "VFR_HUD": 10.0, "ESTIMATOR_STATUS": 10.0, "NAV_CONTROLLER_OUTPUT": 2.0,
                "SYS_STATUS": 1.0, "BATTERY_STATUS": 1.0, "EXTENDED_SYS_STATE": 1.0, "HOME_POSITION": 0.2}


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
    on_fault : callable, optional
        Called with :attr:`fault` whenever it changes (a new fault, or ``""`` once it is gone).
    """

    def __init__(self, directory: Path | str, max_files: int = 20, max_bytes: int = 64_000_000,
                 system_id: int = 1, on_fault: Callable[[str], None] | None = None) -> None:
        self.directory = Path(directory)
        self.on_fault = on_fault
        #: Why nothing is logged ('' while logging works): a pre-arm failure, SYS_STATUS's logging bit.
        self.fault = ""
        #: Writes that failed, and records dropped because they could not be encoded.
        self.write_failures = 0
        self.dropped_records = 0
        self._armed = False
        self._next_check_s = -math.inf
        self.max_files, self.max_bytes = max_files, max_bytes
        self.mav = encoder(system_id)
        self._file = None
        self._bytes = 0
        self._last_heartbeat_s = -1e9
        self.path: Path | None = None
        self._part = 0
        #: The estimate's projection: with it, a SITL period's plant truth is logged as SIM_STATE.
        self.projection = None
        #: The latest vehicle status (the endpoint's), for the telemetry that needs it (home, pre-arm).
        self.status: VehicleStatus | None = None
        self._streams = StreamSchedule(LOG_RATES_HZ)
        self._state: tuple | None = None  # (mode, armed) of the last HEARTBEAT
        self._fix_s: float | None = None  # the last fix logged
        self._clock_offset_s = 0.0  # the vehicle's clock: wall clock at arming - the period's t_s
        self._t_s = 0.0
        self._close_at_s: float | None = None  # when the log of a disarmed vehicle ends [s of the periods' clock]

    @property
    def open(self) -> bool:
        return self._file is not None

    def _set_fault(self, fault: str) -> None:
        if fault != self.fault:
            self.fault = fault
            if fault:
                log.error("logging failed: %s", fault)
            else:
                log.info("logging ok: %s", self.directory)
            if self.on_fault is not None:
                self.on_fault(fault)

    def check(self) -> str:
        """Check the directory (made if missing, writable, :data:`MIN_FREE_BYTES` free); returns :attr:`fault`."""
        try:
            self.directory.mkdir(parents=True, exist_ok=True)
            if not os.access(self.directory, os.W_OK | os.X_OK):
                raise PermissionError(13, "Permission denied", str(self.directory))
            stat = os.statvfs(self.directory)
            free = stat.f_bavail * stat.f_frsize
            fault = "" if free >= MIN_FREE_BYTES else f"{self.directory}: {free // 1024} KiB free"
        except OSError as error:
            fault = f"{self.directory}: {error.strerror or error}"
        self._set_fault(fault)
        return fault

    def period(self, out: CoreOutput, now_s: float | None = None) -> None:
        """One period's output: a log begins at arming and ends :data:`TAIL_S` after disarming (so that it holds
        what the disarm changed: the learned hover thrust, the landed state); the directory is checked while
        disarmed and no log is open.

        ``now_s``: wall clock of the checks [s] (default ``time.monotonic()``).
        """
        now_s = time.monotonic() if now_s is None else now_s
        if out.armed and not self._armed:
            if (path := self.start(out.t_s)) is not None:
                log.info("flight log %s", path)
        elif not out.armed and self._armed:
            self._close_at_s = out.t_s + TAIL_S
        self._armed = out.armed
        if self._close_at_s is not None and not out.armed and out.t_s >= self._close_at_s:
            self.close()
            self._next_check_s = -math.inf
        if not out.armed and self._file is None and now_s >= self._next_check_s:
            self._next_check_s = now_s + CHECK_INTERVAL_S
            self.check()
        self.record(out)

    def start(self, t_s: float = 0.0) -> Path | None:
        """Begin a new log (at arming, period time ``t_s``); None when it cannot be opened (:attr:`fault` says why)."""
        self.close()
        self._clock_offset_s, self._t_s = float(math.floor(time.time() - t_s)), t_s
        self._streams, self._state, self._fix_s = StreamSchedule(LOG_RATES_HZ), None, None
        self._close_at_s = None
        self._part, self.path = 0, None
        self._stamp = time.strftime("%Y%m%d-%H%M%S", time.gmtime())
        try:
            return self._open_part()
        except OSError as error:
            self._failed(error)
            return None

    def _failed(self, error: OSError) -> None:
        """Stop logging after a failed write: close what is open, say why."""
        self.write_failures += 1
        if self._file is not None:
            with contextlib.suppress(OSError):  # the buffer's flush fails again
                self._file.close()
            self._file = None
        where = self.path.name if self.path is not None else self.directory
        self._set_fault(f"{where}: {error.strerror or error}; logging stopped")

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

    def logs(self) -> list[Path]:
        """The logs in the directory, the oldest first (by the time each was last written); [] if unreadable."""
        stamped = []
        try:
            for path in self.directory.glob("flight-*.tlog"):
                with contextlib.suppress(FileNotFoundError):  # removed meanwhile
                    stamped.append((path.stat().st_mtime, path.name, path))
        except OSError as error:
            log.warning("flight logs not listed: %s", error)
        return [path for _, _, path in sorted(stamped)]

    def erase(self) -> int:
        """Delete every log but the one being written; returns how many went (LOG_ERASE)."""
        removed = 0
        for path in self.logs():
            if self._file is not None and path == self.path:
                continue
            try:
                path.unlink()
                removed += 1
            except FileNotFoundError:
                pass
            except OSError as error:
                log.warning("flight log %s not erased: %s", path.name, error)
        return removed

    def _prune(self) -> None:
        try:
            for old in self.logs()[:-self.max_files]:
                old.unlink(missing_ok=True)
        except OSError as error:  # a read-only entry: the new log goes on
            log.warning("old flight logs not pruned: %s", error)

    def close(self) -> None:
        """End the log (at disarming); a failure to flush its end is reported, not raised."""
        if self._file is not None:
            file, self._file = self._file, None
            try:
                file.close()
            except OSError as error:
                self._failed(error)

    def _write(self, message, wall_s: float) -> None:
        self._write_packet(message.pack(self.mav), wall_s)

    def _write_packet(self, packet: bytes, wall_s: float) -> None:
        self._file.write(struct.pack(">Q", int(wall_s * 1e6)) + packet)
        self._bytes += 8 + len(packet)

    def packet(self, packet: bytes) -> None:
        """One MAVLink packet as it crossed a link (or would have), stamped with the latest period's time."""
        if self._file is not None:
            try:
                self._write_packet(bytes(packet), self._clock_offset_s + self._t_s)
            except OSError as error:
                self._failed(error)

    def message(self, message) -> None:
        """One MAVLink message of the vehicle's (a snapshot for the log: parameters, mission), packed here."""
        if self._file is not None:
            try:
                self._write(message, self._clock_offset_s + self._t_s)
            except OSError as error:
                self._failed(error)
            except (ValueError, OverflowError, struct.error):
                self.dropped_records += 1

    def record(self, out: CoreOutput, wall_s: float | None = None) -> None:
        """One control period; a failed write stops logging (:meth:`_failed`), a record that does not encode
        is dropped and counted."""
        if self._file is None:
            return
        try:
            self._record(out, wall_s)
        except OSError as error:
            self._failed(error)
        except Exception as error:  # a non-finite value where an integer goes, a builder's bug: never the flight's
            self.dropped_records += 1
            if self.dropped_records == 1:
                log.error("flight log: a period's record dropped (%s); counting the others", error)

    def _record(self, out: CoreOutput, wall_s: float | None) -> None:
        self._t_s = out.t_s
        wall_s = self._clock_offset_s + out.t_s if wall_s is None else wall_s
        boot_ms = int(out.t_s * 1000) & 0xFFFFFFFF
        usec = int(out.t_s * 1e6)
        m = mavlink
        state = (out.mode, out.armed)
        if out.t_s - self._last_heartbeat_s >= 1.0 or state != self._state:
            self._last_heartbeat_s, self._state = out.t_s, state
            base = m.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | (m.MAV_MODE_FLAG_SAFETY_ARMED if out.armed else 0)
            self._write(m.MAVLink_heartbeat_message(m.MAV_TYPE_QUADROTOR, m.MAV_AUTOPILOT_ARDUPILOTMEGA, base,
                                                    MODE_NUMBERS[out.mode],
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
        pulses = [pulse_us_of_command(c) if out.armed else 0 for c in out.motor_commands] + [0] * 4
        self._write(m.MAVLink_servo_output_raw_message(usec & 0xFFFFFFFF, 0, *pulses), wall_s)
        truth = out.sim_truth
        if truth is not None and self.projection is not None:  # SITL: the truth beside the estimate (SIM_STATE)
            self._write(_sim_state(truth, self.projection), wall_s)
        if out.gnss is not None and out.gnss.t_s != self._fix_s:
            self._fix_s = out.gnss.t_s
            self._write(BUILDERS["GPS_RAW_INT"](out, self.status, self.projection), wall_s)
        for name in LOG_RATES_HZ:
            if name in _GEODETIC and self.projection is None:
                continue
            if self._streams.due(name, out.t_s) and (message := BUILDERS[name](out, self.status, self.projection)):
                self._write(message, wall_s)
        if self._bytes >= self.max_bytes:
            self.close()
            self._part += 1
            self._open_part()

    def statustext(self, severity: int, text: str, wall_s: float | None = None) -> None:
        """A STATUSTEXT into the open log (none: nothing)."""
        if self._file is not None:
            try:
                self._write(mavlink.MAVLink_statustext_message(severity, text.encode()[:50]),
                            self._clock_offset_s + self._t_s if wall_s is None else wall_s)
            except OSError as error:
                self._failed(error)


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
