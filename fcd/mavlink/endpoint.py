"""The vehicle's MAVLink endpoint: identity, the first telemetry streams and the basic commands.

It runs on the daemon's I/O loop and reaches the flight core only through
:meth:`fcd.daemon.runtime.Daemon.call`, so nothing it receives can delay a
control period.  As an ArduCopter-compatible quadrotor it sends HEARTBEAT at 1 Hz
and at once after every mode or arming change, STATUSTEXT for the core's events,
and ATTITUDE, GLOBAL_POSITION_INT and SYS_STATUS; it answers COMMAND_LONG and
COMMAND_INT with COMMAND_ACK (ARM_DISARM with the force form, DO_SET_MODE,
NAV_TAKEOFF, NAV_LAND, NAV_RETURN_TO_LAUNCH; anything else UNSUPPORTED), SET_MODE,
and takes MANUAL_CONTROL as pilot input.  The parameter protocol (and FTP's NAK)
is :mod:`fcd.mavlink.params_server`, the mission protocol
:mod:`fcd.mavlink.mission_server`.  Messages for another system id are not
acted on.  A ground station counts as heard when its HEARTBEAT arrives (the GCS
failsafe's clock).
"""

from __future__ import annotations

import asyncio
import logging
import math
import time

from fcd.daemon.commands import CommandResult, Outcome
from fcd.daemon.core import CoreOutput
from fcd.frames import mavlink_attitude
from fcd.mavlink.dialect import COPTER_MODE_NUMBERS, NED_FROM_ENU, encoder, mavlink
from fcd.mavlink.links import Link, open_link
from fcd.mavlink.mission_server import MissionServer
from fcd.mavlink.params_server import ParamServer
from fcd.modes.base import PilotInput

__all__ = ["VehicleEndpoint", "FORCE_MAGIC"]

log = logging.getLogger(__name__)

#: param2 of MAV_CMD_COMPONENT_ARM_DISARM that forces the action (ArduPilot's and PX4's magic).
FORCE_MAGIC = 21196
_MODE_OF_NUMBER = {number: name for name, number in COPTER_MODE_NUMBERS.items()}
#: A STATUSTEXT is cut after this many 50-byte chunks.
STATUSTEXT_MAX_CHUNKS = 4
#: Stream rates [Hz].
STREAM_RATES_HZ = {"ATTITUDE": 10.0, "GLOBAL_POSITION_INT": 5.0, "SYS_STATUS": 1.0, "HEARTBEAT": 1.0}


class VehicleEndpoint:
    """Serve ``links`` for ``daemon``.

    Parameters
    ----------
    daemon : Daemon
    links : list of str
        Link strings (:mod:`fcd.daemon.config`).
    system_id : int
    mission_path : Path, optional
        The mission store an accepted upload is written to.
    """

    def __init__(self, daemon, links: list[str], system_id: int = 1, mission_path=None) -> None:
        self.daemon = daemon
        self.link_specs = links
        self.system_id = system_id
        self.mav = encoder(system_id, 1)
        self.links: list[Link] = []
        self._gcs_heard = False
        self._last_sent: dict[str, float] = {}
        self._last_state: tuple | None = None
        self.commands_received = 0
        self.params = ParamServer(self)
        self.mission = MissionServer(self, mission_path)
        self._statustext_id = 0

    # -- receiving --------------------------------------------------------------------------

    def _for_us(self, message) -> bool:
        target = getattr(message, "target_system", 0)
        return target in (0, self.system_id)

    def on_message(self, link: Link, message) -> None:
        kind = message.get_type()
        if kind == "HEARTBEAT":
            if message.type == mavlink.MAV_TYPE_GCS:
                self._gcs_heard = True
            return
        if not self._for_us(message):
            return
        if kind in ParamServer.MESSAGES:
            self.params.on_message(link, message)
        elif kind in MissionServer.MESSAGES:
            self.mission.on_message(link, message)
        elif kind in ("COMMAND_LONG", "COMMAND_INT"):
            self.commands_received += 1
            asyncio.ensure_future(self._command(link, message))
        elif kind == "SET_MODE":
            name = _MODE_OF_NUMBER.get(int(message.custom_mode))
            if name is not None:
                self.daemon.call(self.daemon.core.set_mode, name, "SET_MODE")
        elif kind == "MANUAL_CONTROL":
            core = self.daemon.core
            pilot = PilotInput(0.0, roll=message.y / 1000.0, pitch=message.x / 1000.0, yaw=message.r / 1000.0,
                               throttle=message.z / 1000.0)

            def apply(pilot=pilot):
                core.pilot_input(PilotInput(self.daemon.hardware.now_s(), pilot.roll, pilot.pitch, pilot.yaw,
                                            pilot.throttle))

            self.daemon.call(apply)

    async def _command(self, link: Link, message) -> None:
        command = int(message.command)
        outcome = await self._dispatch(command, message)
        self.send(mavlink.MAVLink_command_ack_message(command, int(outcome.result), 0, 0,
                                                      message.get_srcSystem(), message.get_srcComponent()))
        if outcome.reason:
            self.statustext(mavlink.MAV_SEVERITY_WARNING, outcome.reason)

    async def _dispatch(self, command: int, m) -> Outcome:
        core = self.daemon.core
        p1, p2 = m.param1, m.param2
        p7 = m.param7 if m.get_type() == "COMMAND_LONG" else m.z
        if command == mavlink.MAV_CMD_COMPONENT_ARM_DISARM:
            force = int(round(p2)) == FORCE_MAGIC
            if p1 == 1.0:
                call = self.daemon.call(core.arm, force)
            elif p1 == 0.0:
                call = self.daemon.call(core.disarm, "ground station", force)
            else:
                return Outcome.denied("param1 must be 1 (arm) or 0 (disarm)")
        elif command == mavlink.MAV_CMD_DO_SET_MODE:
            name = _MODE_OF_NUMBER.get(int(p2)) if math.isfinite(p2) else None
            if name is None:
                return Outcome.denied(f"custom mode {p2:g} is not a mode of this vehicle")
            call = self.daemon.call(core.set_mode, name, "ground station")
        elif command == mavlink.MAV_CMD_NAV_TAKEOFF:
            call = self.daemon.call(core.takeoff, float(p7))
        elif command == mavlink.MAV_CMD_NAV_LAND:
            call = self.daemon.call(core.set_mode, "land", "ground station")
        elif command == mavlink.MAV_CMD_NAV_RETURN_TO_LAUNCH:
            call = self.daemon.call(core.set_mode, "rtl", "ground station")
        else:
            return Outcome(CommandResult.UNSUPPORTED)
        try:
            return await asyncio.wait_for(asyncio.wrap_future(call), 2.0)
        except asyncio.TimeoutError:
            return Outcome.failed("the control loop did not answer in time")

    # -- sending ----------------------------------------------------------------------------

    def send(self, message, link: Link | None = None) -> None:
        """Send ``message`` on ``link``, or on every link."""
        packet = message.pack(self.mav)
        for out in (link,) if link is not None else self.links:
            out.send(packet)

    def statustext(self, severity: int, text: str) -> None:
        """STATUSTEXT; a text longer than 50 bytes goes as MAVLink 2 chunks (one id, chunk_seq 0, 1, ...)."""
        data = text.encode()[:STATUSTEXT_MAX_CHUNKS * 50]
        if len(data) <= 50:
            self.send(mavlink.MAVLink_statustext_message(int(severity), data))
            return
        self._statustext_id = self._statustext_id % 0xFFFF + 1
        for seq, start in enumerate(range(0, len(data), 50)):
            self.send(mavlink.MAVLink_statustext_message(int(severity), data[start:start + 50], self._statustext_id,
                                                         seq))

    def _heartbeat(self, out: CoreOutput | None) -> None:
        armed = bool(out and out.armed)
        base = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | mavlink.MAV_MODE_FLAG_STABILIZE_ENABLED \
            | (mavlink.MAV_MODE_FLAG_SAFETY_ARMED if armed else 0)
        mode = COPTER_MODE_NUMBERS[out.mode] if out else 0
        state = mavlink.MAV_STATE_ACTIVE if armed else mavlink.MAV_STATE_STANDBY
        self.send(mavlink.MAVLink_heartbeat_message(mavlink.MAV_TYPE_QUADROTOR, mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA,
                                                    base, mode, state, 3))

    def _due(self, name: str, now: float) -> bool:
        if now - self._last_sent.get(name, -1e9) >= 1.0 / STREAM_RATES_HZ[name]:
            self._last_sent[name] = now
            return True
        return False

    def _telemetry(self, out: CoreOutput, now: float) -> None:
        x = out.estimate
        boot_ms = int(out.t_s * 1000) & 0xFFFFFFFF
        if self._due("ATTITUDE", now):
            roll, pitch, yaw = mavlink_attitude(x[6], x[8], x[10])
            self.send(mavlink.MAVLink_attitude_message(boot_ms, roll, pitch, yaw, -x[11], -x[9], -x[7]))
        if self._due("GLOBAL_POSITION_INT", now):
            core = self.daemon.core
            lat, lon, alt = core.projection.to_geodetic(float(x[0]), float(x[2]), float(x[4]))
            ground_alt = core.kalman.ground_altitude_amsl_m or core.kalman.config.home.alt_amsl_m
            north, east, down = NED_FROM_ENU(x[1], x[3], x[5])
            heading = int(math.degrees(mavlink_attitude(x[6], 0.0, 0.0)[2]) % 360 * 100)
            self.send(mavlink.MAVLink_global_position_int_message(
                boot_ms, int(lat * 1e7), int(lon * 1e7), int((ground_alt + x[4]) * 1000),
                int((x[4] - core.home_enu_m[2]) * 1000), int(north * 100), int(east * 100), int(down * 100),
                heading))
        if self._due("SYS_STATUS", now):
            volts = out.health.battery_v
            self.send(mavlink.MAVLink_sys_status_message(
                0, 0, 0, 0, int(volts * 1000) if volts else 0, -1, -1, 0, 0, 0, 0, 0, 0))

    async def run(self) -> None:
        """Open the links, then send and forward until cancelled."""
        for spec in self.link_specs:
            try:
                self.links.append(await open_link(spec, self.on_message))
            except OSError as error:
                log.error("link %s: %s", spec, error)
        try:
            while True:
                await asyncio.sleep(0.02)
                now = time.monotonic()
                if self._gcs_heard:
                    self._gcs_heard = False
                    core, hardware = self.daemon.core, self.daemon.hardware
                    self.daemon.call(lambda: core.gcs_heard(hardware.now_s()))
                out = self.daemon.latest
                state = (out.mode, out.armed) if out else None
                if state != self._last_state or self._due("HEARTBEAT", now):
                    self._last_state = state
                    self._last_sent["HEARTBEAT"] = now
                    self._heartbeat(out)
                self.mission.tick(now)
                if out is not None:
                    self._telemetry(out, now)
                    self.mission.telemetry(out, now)
        finally:
            self.params.close()
            self.mission.close()
            for link in self.links:
                link.close()

    def on_event(self, event: tuple) -> None:
        """A core event (t_s, severity, text) goes out as STATUSTEXT."""
        _, severity, text = event
        self.statustext(int(severity), text)
