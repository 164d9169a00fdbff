"""Commands and pilot input from ground stations: COMMAND_LONG / COMMAND_INT, SET_MODE, position targets, sticks.

Every COMMAND_LONG and COMMAND_INT is answered by one COMMAND_ACK addressed to
its sender, on the link it came in on: ACCEPTED, DENIED or FAILED with a
STATUSTEXT giving the reason, UNSUPPORTED for a command this vehicle does not
implement (quickly, so that QGroundControl's connect sequence moves on).  The
flight core is reached only through :meth:`Daemon.call`.  Conventions, as
ArduCopter's: NAV_LOITER_UNLIM switches to Loiter and MISSION_START to Auto
(pymavlink's set_mode_loiter / set_mode_auto send them); DO_ORBIT flies Circle round
its centre (as PX4 answers it: NaN or, in COMMAND_INT, INT32_MAX picks the default); DO_REPOSITION and the
SET_POSITION_TARGET messages fly to a position in Guided only; DO_MOTOR_TEST
spins motors by ArduCopter's test sequence (param1 = 1 for A, param5 motors in
turn, param6 not read), disarmed on the ground, each for at most ``MOT_TEST_MAX_S``,
and is FAILED with "Motor Test: ..." while armed or in the air;
RC_CHANNELS_OVERRIDE reads channels 1..4 as roll, pitch, throttle, yaw
(1000..2000 us, 0 or 65535: no value), pitch stick forward (low) is forward.
PREFLIGHT_CALIBRATION starts one calibration, with ArduPilot's encoding: param1
= 1 gyro, param2 = 1 compass, param3 = 1 ground pressure, param5 = 2 (level)
or 4 (simple) accelerometer level, param5 = 1 the six-position accelerometer
calibration (the radio, compass-motor and ESC calibrations are UNSUPPORTED);
it is ACCEPTED when it starts, its result comes as STATUSTEXT, and while armed
it is TEMPORARILY_REJECTED with "Disarm before calibration".  The six-position
one talks as ArduPilot's AP_AccelCal: each second, while it waits for a
position, a COMMAND_LONG MAV_CMD_ACCELCAL_VEHICLE_POS (param1 = the position,
1 level .. 6 back, to system and component 0) and, with its first prompt, the
STATUSTEXT "Place vehicle ... and press any key."; the ground station confirms
with MAV_CMD_ACCELCAL_VEHICLE_POS naming the position (ACCEPTED, or FAILED when
it is not the one asked) or, as older MAVProxy's ``accelcal`` does, with a
COMMAND_ACK whose command is the position's number; at the end, "Calibration
successful" or "Calibration FAILED: ..." and ``ACCELCAL_RESULT_SENDS`` times,
once a second, MAV_CMD_ACCELCAL_VEHICLE_POS with ACCELCAL_VEHICLE_POS_SUCCESS
or _FAILED.  The compass calibration QGroundControl and MAVProxy's ``magcal`` start,
MAV_CMD_DO_START_MAG_CAL (param1 compass mask, 0 or 1: fcd has compass 0; param3
autosave), sends MAG_CAL_PROGRESS once a second while it runs and, at its end,
MAG_CAL_REPORT (offsets and fitness in milligauss, as ArduPilot's) up to
``ACCELCAL_RESULT_SENDS`` times, until MAV_CMD_DO_ACCEPT_MAG_CAL stores a result
not saved yet, or MAV_CMD_DO_CANCEL_MAG_CAL drops it.  DO_FENCE_ENABLE sets
``FENCE_ENABLE`` (param1 0 or 1, stored and announced as a PARAM_VALUE; anything else
FAILED, as ArduPilot answers it).
"""

from __future__ import annotations

import asyncio
import logging
import math

import numpy as np

from fcd import __version__
from fcd.flight.commands import CommandResult, Outcome
from fcd.mavlink.dialect import mavlink
from fcd.mavlink.streams import StreamSchedule
from fcd.mavlink.telemetry import autopilot_version
from fcd.modes import MODE_NUMBERS
from fcd.modes.base import PilotInput

__all__ = ["CommandServer", "FORCE_MAGIC", "MAVPROXY_FORCE_MAGIC", "COMMAND_TIMEOUT_S", "ACCELCAL_RESULT_SENDS"]

log = logging.getLogger(__name__)

#: param2 of MAV_CMD_COMPONENT_ARM_DISARM that forces the action (ArduPilot's and PX4's magic).
FORCE_MAGIC = 21196
#: MAVProxy's force value.
MAVPROXY_FORCE_MAGIC = 2989
#: How long a command may wait for the control loop [s].
COMMAND_TIMEOUT_S = 2.0
_MODE_OF_NUMBER = {number: name for name, number in MODE_NUMBERS.items()}
_INT32_MAX = 0x7FFFFFFF
_C = mavlink
#: Messages a REQUEST_MESSAGE may ask for that are not streams: answered UNSUPPORTED at once.
_NOT_PROVIDED = {435: "AVAILABLE_MODES", 395: "COMPONENT_INFORMATION"}
#: SET_POSITION_TARGET type_mask bits that ignore the position (x, y, z).
_IGNORE_POSITION = 0b111
#: How many times the end of a six-position or compass calibration is sent (once a second).
ACCELCAL_RESULT_SENDS = 5
_REPORT_PERIOD_S = 1.0
_ACCELCAL_RESULTS = {"success": _C.ACCELCAL_VEHICLE_POS_SUCCESS, "failed": _C.ACCELCAL_VEHICLE_POS_FAILED}


class CommandServer:
    """Commands for ``endpoint``'s daemon.

    Parameters
    ----------
    endpoint : VehicleEndpoint
    """

    MESSAGES = frozenset({"COMMAND_LONG", "COMMAND_INT", "SET_MODE", "MANUAL_CONTROL", "RC_CHANNELS_OVERRIDE",
                          "SET_POSITION_TARGET_LOCAL_NED", "SET_POSITION_TARGET_GLOBAL_INT", "REQUEST_DATA_STREAM",
                          "TIMESYNC", "COMMAND_ACK"})

    def __init__(self, endpoint) -> None:
        self.endpoint = endpoint
        self.daemon = endpoint.daemon
        self.commands_received = 0
        self._tasks: set[asyncio.Future] = set()
        self._rc = [1500, 1500, 1000, 1500]
        self._accelcal_due_s = 0.0
        self._accelcal_reported = 0  # six-position calibrations whose end has been sent
        self._accelcal_result_sends = 0
        self._magcal_due_s = 0.0
        self._magcal_reported = 0
        self._magcal_report_sends = 0

    def on_message(self, link, m) -> None:
        kind = m.get_type()
        if kind in ("COMMAND_LONG", "COMMAND_INT"):
            self.commands_received += 1
            self._spawn(self._command(link, m))
        elif kind == "SET_MODE":
            name = _MODE_OF_NUMBER.get(int(m.custom_mode))
            if name is None:
                self.endpoint.statustext(_C.MAV_SEVERITY_WARNING, f"mode {m.custom_mode} is not a mode of this vehicle")
            else:
                self._spawn(self._report(self.daemon.call(self.daemon.core.set_mode, name, "SET_MODE")))
        elif kind == "MANUAL_CONTROL":
            self._pilot(m.y / 1000.0, m.x / 1000.0, m.r / 1000.0, m.z / 1000.0)
        elif kind == "RC_CHANNELS_OVERRIDE":
            for i, value in enumerate((m.chan1_raw, m.chan2_raw, m.chan3_raw, m.chan4_raw)):
                if 800 <= value <= 2200:
                    self._rc[i] = value
            roll, pitch, throttle, yaw = self._rc
            self._pilot((roll - 1500) / 500.0, (1500 - pitch) / 500.0, (yaw - 1500) / 500.0, (throttle - 1000) / 1000.0)
        elif kind == "SET_POSITION_TARGET_LOCAL_NED":
            self._spawn(self._report(self._local_target(m)))
        elif kind == "SET_POSITION_TARGET_GLOBAL_INT":
            self._spawn(self._report(self._global_target(m)))
        elif kind == "REQUEST_DATA_STREAM":
            if not self.endpoint.schedule.set_group(int(m.req_stream_id), float(m.req_message_rate),
                                                    bool(m.start_stop)):
                self.endpoint.statustext(_C.MAV_SEVERITY_WARNING, f"no data stream {m.req_stream_id}")
        elif kind == "COMMAND_ACK":
            # Older MAVProxy confirms a six-position calibration's position with COMMAND_ACK(command = position).
            if 1 <= m.command <= 6:
                self.daemon.call(self.daemon.core.confirm_accel_position, int(m.command), False)
        elif kind == "TIMESYNC":
            if m.tc1 == 0:
                self.endpoint.send(_C.MAVLink_timesync_message(self.endpoint.clock_ns(), m.ts1), link)

    def _spawn(self, coroutine) -> None:
        future = asyncio.ensure_future(coroutine)
        self._tasks.add(future)
        future.add_done_callback(self._done)

    def _done(self, future) -> None:
        self._tasks.discard(future)
        if not future.cancelled() and future.exception() is not None:  # a bug: say so, keep serving
            log.error("command task failed", exc_info=future.exception())

    async def _await(self, call) -> Outcome:
        if isinstance(call, Outcome):
            return call
        try:
            return await asyncio.wait_for(asyncio.wrap_future(call), COMMAND_TIMEOUT_S)
        except asyncio.TimeoutError:
            return Outcome.failed("the control loop did not answer in time")

    async def _report(self, call) -> None:
        outcome = await self._await(await call if asyncio.iscoroutine(call) else call)
        if not outcome.ok and outcome.reason:
            self.endpoint.statustext(_C.MAV_SEVERITY_WARNING, outcome.reason)

    def _pilot(self, roll, pitch, yaw, throttle) -> None:
        core, hardware = self.daemon.core, self.daemon.hardware
        pilot = (roll, pitch, yaw, throttle)

        def apply():
            core.pilot_input(PilotInput(hardware.now_s(), *pilot))

        self.daemon.call(apply)

    # -- COMMAND_LONG / COMMAND_INT --------------------------------------------------------

    async def _command(self, link, m) -> None:
        command = int(m.command)
        try:
            outcome = await self._dispatch(command, m, link)
        except (ValueError, OverflowError) as error:  # a NaN where an integer is needed, and the like
            outcome = Outcome.denied(f"command {command}: {error}")
        self.endpoint.send(_C.MAVLink_command_ack_message(command, int(outcome.result), 0, 0, m.get_srcSystem(),
                                                          m.get_srcComponent()), link)
        if outcome.reason:
            self.endpoint.statustext(_C.MAV_SEVERITY_WARNING, outcome.reason)
        if outcome.ok and callable(getattr(outcome, "then", None)):
            outcome.then()

    async def _dispatch(self, command: int, m, link) -> Outcome:
        core, call = self.daemon.core, self.daemon.call
        is_int = m.get_type() == "COMMAND_INT"
        p1, p2, p3, p4 = m.param1, m.param2, m.param3, m.param4
        if is_int:  # INT32_MAX in x or y: the default, as NaN in COMMAND_LONG
            scale = 1e-7 if m.frame not in (_C.MAV_FRAME_MISSION,) else 1.0
            p5 = math.nan if m.x == _INT32_MAX else m.x * scale
            p6 = math.nan if m.y == _INT32_MAX else m.y * scale
            p7 = m.z
        else:
            p5, p6, p7 = m.param5, m.param6, m.param7
        if command == _C.MAV_CMD_COMPONENT_ARM_DISARM:
            force = math.isfinite(p2) and int(round(p2)) in (FORCE_MAGIC, MAVPROXY_FORCE_MAGIC)
            if p1 == 1.0:
                return await self._await(call(core.arm, force))
            if p1 == 0.0:
                return await self._await(call(core.disarm, "ground station", force))
            return Outcome.denied("param1 must be 1 (arm) or 0 (disarm)")
        if command == _C.MAV_CMD_DO_SET_MODE:
            name = _MODE_OF_NUMBER.get(int(p2)) if math.isfinite(p2) else None
            if name is None:
                return Outcome.denied(f"custom mode {p2:g} is not a mode of this vehicle")
            return await self._await(call(core.set_mode, name, "ground station"))
        if command == _C.MAV_CMD_NAV_TAKEOFF:
            return await self._await(call(core.takeoff, float(p7) if math.isfinite(p7) else 0.0))
        if command == _C.MAV_CMD_NAV_LAND:
            return await self._await(call(core.set_mode, "land", "ground station"))
        if command == _C.MAV_CMD_NAV_RETURN_TO_LAUNCH:
            return await self._await(call(core.set_mode, "rtl", "ground station"))
        if command == _C.MAV_CMD_NAV_LOITER_UNLIM:
            return await self._await(call(core.set_mode, "loiter", "ground station"))
        if command == _C.MAV_CMD_MISSION_START:
            first = int(p1) if math.isfinite(p1) and p1 >= 1 else 1
            return await self._await(call(core.start_mission, first))
        if command == _C.MAV_CMD_DO_SET_MISSION_CURRENT:
            if not math.isfinite(p1):
                return Outcome.denied("param1 must be the item number")
            return await self.endpoint.mission.set_current(int(p1))
        if command == _C.MAV_CMD_DO_SET_HOME:
            if p1 == 1.0:
                return await self._await(call(core.set_home))
            return await self._await(call(core.set_home, float(p5), float(p6)))
        if command == _C.MAV_CMD_DO_REPOSITION:
            return await self._reposition(p4, p5, p6, p7, m.frame if is_int else _C.MAV_FRAME_GLOBAL_RELATIVE_ALT)
        if command == _C.MAV_CMD_DO_ORBIT:
            return await self._await(call(core.orbit, float(p5), float(p6), float(p7), float(p1), float(p2),
                                          int(p3) if math.isfinite(p3) else 0))
        if command == _C.MAV_CMD_DO_FENCE_ENABLE:
            if p1 not in (0.0, 1.0):
                return Outcome.failed("DO_FENCE_ENABLE: param1 is 0 (off) or 1 (on)")
            return await self.endpoint.params.set_by_command("FENCE_ENABLE", int(p1))
        if command == _C.MAV_CMD_DO_CHANGE_SPEED:
            return await self._await(call(core.change_speed, float(p2)))
        if command == _C.MAV_CMD_CONDITION_YAW:
            return await self._await(call(core.set_heading, float(p1), p4 == 1.0, p3 != -1.0))
        if command == _C.MAV_CMD_DO_MOTOR_TEST:
            return await self._motor_test(p1, p2, p3, p4, m.x if is_int else p5)
        if command == _C.MAV_CMD_PREFLIGHT_CALIBRATION:
            # COMMAND_INT carries param5 and param6 as the integers x and y (ArduPilot dispatches on them)
            return await self._calibration(p1, p2, p3, p4, m.x if is_int else p5, m.y if is_int else p6)
        if command == _C.MAV_CMD_DO_START_MAG_CAL:
            if not (math.isfinite(p1) and int(p1) in (0, 1)):
                return Outcome.failed("compass mask: this vehicle has compass 0 only (param1 0 or 1)")
            return await self._await(call(core.calibrate, "mag", not (math.isfinite(p3) and p3 == 0.0)))
        if command in (_C.MAV_CMD_DO_ACCEPT_MAG_CAL, _C.MAV_CMD_DO_CANCEL_MAG_CAL):
            self._magcal_report_sends = 0
            return await self._await(call(core.accept_compass_calibration if command == _C.MAV_CMD_DO_ACCEPT_MAG_CAL
                                          else core.cancel_compass_calibration))
        if command == _C.MAV_CMD_ACCELCAL_VEHICLE_POS:
            if not (math.isfinite(p1) and 1 <= p1 <= 6):
                return Outcome.denied("param1 must be a vehicle position, 1 (level) .. 6 (back)")
            return await self._await(call(core.confirm_accel_position, int(p1)))
        if command == _C.MAV_CMD_REQUEST_MESSAGE:
            return await self._request_message(p1, p2, link)
        if command == _C.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES:
            return await self._request_message(148, 0, link)
        if command == _C.MAV_CMD_GET_HOME_POSITION:
            return await self._request_message(242, 0, link)
        if command == _C.MAV_CMD_SET_MESSAGE_INTERVAL:
            if not self.endpoint.schedule.set_interval(p1, p2):
                return Outcome(CommandResult.UNSUPPORTED, f"message {p1:g} is not streamed by this vehicle")
            return Outcome.accepted()
        if command == _C.MAV_CMD_GET_MESSAGE_INTERVAL:
            interval = self.endpoint.schedule.interval_us(p1) if math.isfinite(p1) else 0
            self.endpoint.send(_C.MAVLink_message_interval_message(int(p1) if math.isfinite(p1) else 0, interval), link)
            return Outcome.accepted()
        return Outcome(CommandResult.UNSUPPORTED)

    async def _request_message(self, message_id: float, p2: float, link) -> Outcome:
        if not math.isfinite(message_id):
            return Outcome.denied("param1 must be a message id")
        message_id = int(message_id)
        if message_id in _NOT_PROVIDED:
            return Outcome(CommandResult.UNSUPPORTED)
        if message_id == 148:
            message = autopilot_version(self.endpoint.system_id, __version__)
        elif message_id == 242:  # home may have just been set: take it now
            await self.endpoint.fresh_status()
            message = self.endpoint.build("HOME_POSITION")
        else:
            name = StreamSchedule.name_of(message_id)
            message = self.endpoint.build(name) if name is not None else None
            if message is None:
                return Outcome(CommandResult.UNSUPPORTED)
        # Send after the ACK: the outcome carries the action.
        return _Then(CommandResult.ACCEPTED, lambda: self.endpoint.send(message, link))

    async def _reposition(self, yaw_deg, lat, lon, alt, frame) -> Outcome:
        core, call = self.daemon.core, self.daemon.call
        if not (math.isfinite(lat) and math.isfinite(lon)):
            return Outcome.denied("reposition needs a latitude and a longitude")
        if frame in (_C.MAV_FRAME_GLOBAL, _C.MAV_FRAME_GLOBAL_INT):
            status = self.endpoint.status
            if status is None:
                return Outcome(CommandResult.TEMPORARILY_REJECTED, "home not known yet")
            alt = alt - status.home_alt_amsl_m
        elif frame not in (_C.MAV_FRAME_GLOBAL_RELATIVE_ALT, _C.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT):
            return Outcome(CommandResult.DENIED, f"frame {frame} is not supported for reposition")
        if not math.isfinite(alt):
            return Outcome.denied("reposition needs an altitude")
        mode = await self._await(call(core.set_mode, "guided", "reposition"))
        if not mode.ok:
            return mode
        return await self._await(call(core.go_to, float(lat), float(lon), float(alt)))

    async def _calibration(self, gyro, mag, pressure, radio, accel, other) -> Outcome:
        """MAV_CMD_PREFLIGHT_CALIBRATION as ArduPilot reads it: one calibration per command (module docstring)."""
        def on(value, *codes):
            return math.isfinite(value) and int(round(value)) in codes

        if on(gyro, 1):
            name = "gyro"
        elif on(mag, 1):
            name = "mag"
        elif on(pressure, 1):
            name = "baro"
        elif on(accel, 2, 4):
            name = "accel"
        elif on(accel, 1):
            name = "accel6"
        elif on(radio, 1) or on(other, 1, 2):
            return Outcome(CommandResult.UNSUPPORTED, "this calibration is not available on this vehicle")
        else:
            return Outcome.denied("no calibration requested (param1 gyro, 2 compass, 3 pressure, 5 accelerometer)")
        return await self._await(self.daemon.call(self.daemon.core.calibrate, name))

    def tick(self, now: float, status) -> None:
        """Each pass of the links' loop: what the calibrations under way tell the ground station, once a second."""
        if status is None:
            return
        if now >= self._accelcal_due_s and self._accelcal_tick(status):
            self._accelcal_due_s = now + _REPORT_PERIOD_S
        if now >= self._magcal_due_s and self._magcal_tick(status.compass_cal):
            self._magcal_due_s = now + _REPORT_PERIOD_S

    def _accelcal_tick(self, status) -> bool:
        """The six-position calibration's position request, or its end; False: nothing to send."""
        if status.accel_six_ended != self._accelcal_reported:
            self._accelcal_reported, self._accelcal_result_sends = status.accel_six_ended, ACCELCAL_RESULT_SENDS
        if status.accel_position:
            position = status.accel_position
        elif self._accelcal_result_sends and status.accel_six_result:
            self._accelcal_result_sends -= 1
            position = _ACCELCAL_RESULTS[status.accel_six_result]
        else:
            return False
        self.endpoint.send(_C.MAVLink_command_long_message(0, 0, _C.MAV_CMD_ACCELCAL_VEHICLE_POS, 0, float(position),
                                                           0, 0, 0, 0, 0, 0))
        return True

    def _magcal_tick(self, cal) -> bool:
        """MAG_CAL_PROGRESS while the compass calibration runs, MAG_CAL_REPORT after; False: nothing to send."""
        if cal.running:
            self.endpoint.send(_C.MAVLink_mag_cal_progress_message(0, 1, _C.MAG_CAL_RUNNING_STEP_ONE, 1,
                                                                   cal.completion_pct, [0] * 10, 0.0, 0.0, 0.0))
            return True
        if cal.ended != self._magcal_reported:
            self._magcal_reported, self._magcal_report_sends = cal.ended, ACCELCAL_RESULT_SENDS
        if not self._magcal_report_sends:
            return False
        self._magcal_report_sends -= 1
        ofs = [10.0 * v for v in cal.offset_ut]  # uT -> mGauss, ArduPilot's unit
        self.endpoint.send(_C.MAVLink_mag_cal_report_message(
            0, 1, _C.MAG_CAL_SUCCESS if cal.success else _C.MAG_CAL_FAILED, int(cal.saved), 10.0 * cal.fit_rms_ut,
            *ofs, *cal.diagonal, *cal.off_diagonal, 0.0, 0, 0, 1.0))
        return True

    async def _motor_test(self, sequence, throttle_type, value, duration_s, count) -> Outcome:
        # param1 is the test sequence (1 = A) whatever param6 says, as in ArduCopter, which never reads
        # param6: QGroundControl sends MOTOR_TEST_ORDER_BOARD with sliders labelled A, B, C, D.
        if not all(math.isfinite(v) for v in (sequence, throttle_type, value, duration_s, count)):
            return Outcome.denied("motor test parameters must be finite")
        if throttle_type == _C.MOTOR_TEST_THROTTLE_PERCENT:
            command = value / 100.0 * 255.0
        elif throttle_type == _C.MOTOR_TEST_THROTTLE_PWM:
            command = (value - 1000.0) / 1000.0 * 255.0
        else:
            return Outcome.denied("motor test throttle must be a percentage (0) or a pulse width (1)")
        return await self._await(self.daemon.call(self.daemon.core.motor_test, int(sequence), float(command),
                                                  float(duration_s), int(count)))

    # -- position targets --------------------------------------------------------------------

    async def _local_target(self, m) -> Outcome:
        if m.type_mask & _IGNORE_POSITION == _IGNORE_POSITION:
            return Outcome.denied("only position targets are supported (velocity and acceleration are not)")
        status = self.endpoint.status
        out = self.daemon.latest
        if status is None or out is None:
            return Outcome(CommandResult.TEMPORARILY_REJECTED, "no estimate yet")
        north, east, down = m.x, m.y, m.z
        if m.coordinate_frame == _C.MAV_FRAME_LOCAL_NED:
            target = np.array([east, north, -down])
        elif m.coordinate_frame == _C.MAV_FRAME_LOCAL_OFFSET_NED:
            target = out.estimate[[0, 2, 4]] + np.array([east, north, -down])
        elif m.coordinate_frame == _C.MAV_FRAME_BODY_OFFSET_NED:
            yaw = math.pi / 2.0 - float(out.estimate[6])  # heading clockwise from North
            c, s = math.cos(yaw), math.sin(yaw)
            target = out.estimate[[0, 2, 4]] + np.array([north * s + east * c, north * c - east * s, -down])
        else:
            return Outcome.denied(f"position target frame {m.coordinate_frame} is not supported")
        return await self._await(self.daemon.call(self.daemon.core.go_to_local, target))

    async def _global_target(self, m) -> Outcome:
        if m.type_mask & _IGNORE_POSITION == _IGNORE_POSITION:
            return Outcome.denied("only position targets are supported (velocity and acceleration are not)")
        alt = m.alt
        if m.coordinate_frame in (_C.MAV_FRAME_GLOBAL_INT, _C.MAV_FRAME_GLOBAL):
            status = self.endpoint.status
            if status is None:
                return Outcome(CommandResult.TEMPORARILY_REJECTED, "home not known yet")
            alt -= status.home_alt_amsl_m
        elif m.coordinate_frame not in (_C.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, _C.MAV_FRAME_GLOBAL_RELATIVE_ALT):
            return Outcome.denied(f"position target frame {m.coordinate_frame} is not supported")
        return await self._await(self.daemon.call(self.daemon.core.go_to, m.lat_int * 1e-7, m.lon_int * 1e-7,
                                                  float(alt)))

    def close(self) -> None:
        for task in list(self._tasks):
            task.cancel()


class _Then(Outcome):
    """An accepted outcome with an action to run once the ACK is out (REQUEST_MESSAGE's answer)."""

    def __init__(self, result, then) -> None:
        super().__init__(result)
        object.__setattr__(self, "then", then)
