"""The vehicle as the ground station uses it: commands as awaitables, with timeouts and retries.

Each method sends, waits for the vehicle's answer and either returns or raises one
of :mod:`gcs_tui.link.errors` with a line the pilot can read (the vehicle's own
reason when it sends one in a STATUSTEXT beside its COMMAND_ACK, as ArduPilot
and fcd do).  A mode change returns only when the vehicle's HEARTBEAT shows the
new mode: an ACK says the vehicle took the request, the heartbeat says it flies it.
"""

from __future__ import annotations

from pymavlink import mavutil

from gcs_tui.link.connection import MavlinkConnection, Subscription
from gcs_tui.link.errors import CommandRefused, CommandTimeout, LinkError
from gcs_tui.link.mission import MissionTransfer, Waypoint
from gcs_tui.link.modes import MODE_NUMBERS
from gcs_tui.link.params import ParamTransfer
from gcs_tui.link.state import text_of

__all__ = ["Vehicle", "COMMAND_TIMEOUT_S", "COMMAND_ATTEMPTS"]

M = mavutil.mavlink
#: How long one attempt waits for COMMAND_ACK [s], and how many attempts (MAVSDK: 0.5 s x 3; QGC: 3 s x 3).
COMMAND_TIMEOUT_S, COMMAND_ATTEMPTS = 1.5, 3
#: How long after a refusing ACK the vehicle's reason (STATUSTEXT) is waited for [s].
REASON_WAIT_S = 0.3
#: How long a mode change waits for the HEARTBEAT that shows it [s].
MODE_CONFIRM_S = 3.0
_RESULT_NAMES = {k: v.name.replace("MAV_RESULT_", "") for k, v in M.enums["MAV_RESULT"].items()}


def _command_name(command: int) -> str:
    entry = M.enums["MAV_CMD"].get(command)
    return entry.name.replace("MAV_CMD_", "") if entry is not None else f"command {command}"


class Vehicle:
    """Commands, mode changes, missions and parameters over one :class:`MavlinkConnection`."""

    def __init__(self, connection: MavlinkConnection) -> None:
        self.connection = connection
        self.mission = MissionTransfer(connection)
        self.params = ParamTransfer(connection)
        self.manual_controls_sent = 0

    @property
    def state(self):
        return self.connection.state

    def select(self, system_id: int) -> bool:
        """Fly ``system_id`` (:meth:`MavlinkConnection.select`); True when the target changed.

        The new target is asked at once for its HEARTBEAT and HOME_POSITION, so its
        mode and the map's home do not wait for their next periodic message.

        Raises
        ------
        VehicleNotHeard
            No HEARTBEAT came from ``system_id``.
        """
        if not self.connection.select(system_id):
            return False
        for message_id in (M.MAVLINK_MSG_ID_HEARTBEAT, M.MAVLINK_MSG_ID_HOME_POSITION):
            try:
                self._send_command(M.MAV_CMD_REQUEST_MESSAGE, message_id)
            except LinkError:
                break  # the port is down: the periodic messages will do when it is back
        return True

    def _target(self) -> int:
        target = self.connection.target_system
        if target is None or not self.connection.connected():
            raise LinkError("no vehicle connected")
        return target

    async def command(self, command: int, *params: float, timeout_s: float = COMMAND_TIMEOUT_S,
                      attempts: int = COMMAND_ATTEMPTS) -> int:
        """COMMAND_LONG ``command`` with up to seven params; returns MAV_RESULT_ACCEPTED.

        Raises
        ------
        CommandRefused
            The ACK's result was not ACCEPTED (with the vehicle's reason if it sent one).
        CommandTimeout
            No ACK after ``attempts`` sends (the confirmation field counts them).
        """
        target = self._target()
        values = (list(params) + [0.0] * 7)[:7]
        name = _command_name(command)
        with self.connection.subscribe("COMMAND_ACK", "STATUSTEXT") as answers:
            for confirmation in range(attempts):
                self.connection.send(self.connection.mav.command_long_encode(target, 1, command, confirmation,
                                                                             *values))
                ack = await self._ack(answers, command, timeout_s)
                if ack is None:
                    continue
                if ack.result == M.MAV_RESULT_ACCEPTED:
                    return ack.result
                raise CommandRefused(name, ack.result, _RESULT_NAMES.get(ack.result, str(ack.result)),
                                     await _reason(answers))
        raise CommandTimeout(name, attempts)

    @staticmethod
    async def _ack(answers: Subscription, command: int, timeout_s: float):
        while True:
            m = await answers.first(lambda m: m.get_type() == "COMMAND_ACK" and m.command == command, timeout_s)
            if m is None or m.result != M.MAV_RESULT_IN_PROGRESS:
                return m  # IN_PROGRESS: a long command; wait again

    async def set_mode(self, mode: str, confirm_timeout_s: float = MODE_CONFIRM_S) -> None:
        """Ask for ``mode`` (ArduCopter's names) and return once a HEARTBEAT shows it.

        After the ACK the heartbeat is asked for at once (REQUEST_MESSAGE), so the
        confirmation does not wait for the vehicle's next 1 Hz heartbeat.
        """
        number = MODE_NUMBERS.get(mode)
        if number is None:
            raise LinkError(f"{mode}: not a flight mode")
        with self.connection.subscribe("HEARTBEAT") as heartbeats:
            await self.command(M.MAV_CMD_DO_SET_MODE, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, number)
            if self.state.custom_mode == number:
                return
            try:
                await self.command(M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_HEARTBEAT, attempts=1)
            except LinkError:
                pass  # the next regular heartbeat confirms it
            if await heartbeats.first(lambda m: m.custom_mode == number, confirm_timeout_s) is not None:
                return
        raise LinkError(f"{mode} accepted but the vehicle's heartbeat still shows {self.state.mode}")

    async def arm(self) -> None:
        await self.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1)

    async def disarm(self) -> None:
        await self.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 0)

    async def takeoff(self, altitude_m: float) -> None:
        await self.command(M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, float("nan"), 0, 0, altitude_m)

    async def start_mission(self) -> None:
        await self.command(M.MAV_CMD_MISSION_START, 0, 0)

    async def upload_mission(self, waypoints: list[Waypoint], progress=None) -> None:
        self._target()
        await self.mission.upload(waypoints, (self.state.home_lat_deg, self.state.home_lon_deg), progress)

    async def download_mission(self, progress=None) -> list[Waypoint]:
        self._target()
        return await self.mission.download(progress)

    async def clear_mission(self) -> None:
        self._target()
        await self.mission.clear()

    def manual_control(self, pitch: float, roll: float, throttle: float, yaw: float) -> None:
        """MANUAL_CONTROL: sticks -1..1 (throttle 0..1), as MAVLink scales them to -1000..1000 / 0..1000."""
        target = self.connection.target_system
        if target is None:
            return
        self.connection.send(self.connection.mav.manual_control_encode(
            target, int(round(pitch * 1000)), int(round(roll * 1000)), int(round(throttle * 1000)),
            int(round(yaw * 1000)), 0))
        self.manual_controls_sent += 1

    def request_streams(self, rates_hz: dict[int, float]) -> None:
        """SET_MESSAGE_INTERVAL for each message id (fire and forget; the vehicle ACKs)."""
        for message_id, rate_hz in rates_hz.items():
            self._send_command(M.MAV_CMD_SET_MESSAGE_INTERVAL, message_id, 1e6 / rate_hz)

    def _send_command(self, command: int, *params: float) -> None:
        """One COMMAND_LONG to the target, not waited for (its ACK is not needed)."""
        padded = (list(params) + [0.0] * 7)[:7]
        self.connection.send(self.connection.mav.command_long_encode(
            self.connection.target_system, 1, command, 0, *padded))


async def _reason(answers: Subscription) -> str:
    """The first warning-or-worse STATUSTEXT that arrives within :data:`REASON_WAIT_S`."""
    m = await answers.first(lambda m: m.get_type() == "STATUSTEXT" and m.severity <= M.MAV_SEVERITY_WARNING,
                            REASON_WAIT_S)
    return "" if m is None else text_of(m)
