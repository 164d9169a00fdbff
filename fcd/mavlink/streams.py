"""Which telemetry message goes out when: default rates, REQUEST_DATA_STREAM groups, SET_MESSAGE_INTERVAL.

Pure: a :class:`StreamSchedule` holds one interval per message and answers
:meth:`StreamSchedule.due` for a clock the caller passes in.  The groups of
REQUEST_DATA_STREAM are ArduPilot's (EXTENDED_STATUS, POSITION, RC_CHANNELS,
EXTRA1..3); SET_MESSAGE_INTERVAL sets one message (0: back to its default,
-1: stop).  The defaults are QGroundControl's requests for ArduPilot, so a
tool that asks for nothing still sees a live vehicle.
"""

from __future__ import annotations

import math

__all__ = ["MESSAGE_IDS", "DEFAULT_RATES_HZ", "STREAM_GROUPS", "StreamSchedule", "MAX_RATE_HZ"]

#: Message name -> MAVLink message id, for the messages the endpoint streams or sends on request.
MESSAGE_IDS = {
    "HEARTBEAT": 0, "SYS_STATUS": 1, "SYSTEM_TIME": 2, "GPS_RAW_INT": 24, "ATTITUDE": 30,
    "LOCAL_POSITION_NED": 32, "GLOBAL_POSITION_INT": 33, "SERVO_OUTPUT_RAW": 36, "MISSION_CURRENT": 42,
    "NAV_CONTROLLER_OUTPUT": 62, "RC_CHANNELS": 65, "VFR_HUD": 74, "BATTERY_STATUS": 147, "FENCE_STATUS": 162,
    "AUTOPILOT_VERSION": 148, "HOME_POSITION": 242, "EXTENDED_SYS_STATE": 245, "COMPONENT_METADATA": 397,
}
_NAMES = {number: name for name, number in MESSAGE_IDS.items()}

#: Messages that stream, with their rate when nobody asked [Hz].
DEFAULT_RATES_HZ = {
    "HEARTBEAT": 1.0, "SYS_STATUS": 2.0, "MISSION_CURRENT": 2.0, "GPS_RAW_INT": 2.0,
    "NAV_CONTROLLER_OUTPUT": 2.0, "EXTENDED_SYS_STATE": 2.0, "GLOBAL_POSITION_INT": 3.0,
    "LOCAL_POSITION_NED": 3.0, "SERVO_OUTPUT_RAW": 2.0, "RC_CHANNELS": 2.0, "ATTITUDE": 10.0, "VFR_HUD": 10.0,
    "SYSTEM_TIME": 1.0, "BATTERY_STATUS": 1.0, "HOME_POSITION": 0.5, "FENCE_STATUS": 2.0,
}

#: MAV_DATA_STREAM id -> its messages, as ArduPilot groups them (0: all).
STREAM_GROUPS = {
    2: ("SYS_STATUS", "MISSION_CURRENT", "GPS_RAW_INT", "NAV_CONTROLLER_OUTPUT", "EXTENDED_SYS_STATE", "FENCE_STATUS"),
    3: ("SERVO_OUTPUT_RAW", "RC_CHANNELS"),
    6: ("GLOBAL_POSITION_INT", "LOCAL_POSITION_NED"),
    10: ("ATTITUDE",),
    11: ("VFR_HUD",),
    12: ("SYSTEM_TIME", "BATTERY_STATUS"),
}
STREAM_GROUPS[0] = tuple(name for group in STREAM_GROUPS.values() for name in group)

#: The fastest rate a message may be asked for [Hz] (the endpoint's loop runs at 50 Hz).
MAX_RATE_HZ = 50.0


class StreamSchedule:
    """One interval per streamed message.

    Examples
    --------
    >>> s = StreamSchedule()
    >>> s.due("ATTITUDE", 0.0), s.due("ATTITUDE", 0.05), s.due("ATTITUDE", 0.1)
    (True, False, True)
    >>> s.set_interval(30, -1)
    True
    >>> s.due("ATTITUDE", 10.0)
    False
    """

    def __init__(self, rates_hz: dict[str, float] | None = None) -> None:
        """``rates_hz``: each message's rate when nobody asked [Hz] (default :data:`DEFAULT_RATES_HZ`)."""
        self.defaults_hz = dict(DEFAULT_RATES_HZ if rates_hz is None else rates_hz)
        self.interval_s = {name: 1.0 / rate for name, rate in self.defaults_hz.items()}
        self._last: dict[str, float] = {}

    def due(self, name: str, now_s: float) -> bool:
        """``name`` should go out at ``now_s`` (and is counted as sent)."""
        interval = self.interval_s.get(name, math.inf)
        if math.isinf(interval):
            return False
        last = self._last.get(name)
        # Allow a tenth of an interval early, so that a 50 Hz loop sends a 10 Hz stream at 10 Hz, not 8.3.
        if last is None or now_s - last >= 0.9 * interval:
            self._last[name] = now_s
            return True
        return False

    def sent(self, name: str, now_s: float) -> None:
        """``name`` went out out of schedule (on change or on request): restart its interval."""
        self._last[name] = now_s

    def set_rate(self, name: str, rate_hz: float) -> None:
        """Stream ``name`` at ``rate_hz`` (0: stop)."""
        self.interval_s[name] = math.inf if rate_hz <= 0 else 1.0 / min(rate_hz, MAX_RATE_HZ)

    def set_group(self, stream_id: int, rate_hz: float, start: bool) -> bool:
        """REQUEST_DATA_STREAM: every message of group ``stream_id``; False for an unknown group."""
        group = STREAM_GROUPS.get(stream_id)
        if group is None:
            return False
        for name in group:
            self.set_rate(name, rate_hz if start and math.isfinite(rate_hz) else 0.0)
        return True

    def set_interval(self, message_id: int, interval_us: float) -> bool:
        """SET_MESSAGE_INTERVAL: 0 default, -1 stop, else the interval [us]; False if not streamable."""
        name = _NAMES.get(int(message_id)) if math.isfinite(message_id) else None
        if name is None or name not in self.defaults_hz or not math.isfinite(interval_us):
            return False
        if interval_us == 0:
            self.interval_s[name] = 1.0 / self.defaults_hz[name]
        elif interval_us < 0:
            self.interval_s[name] = math.inf
        else:
            self.interval_s[name] = max(interval_us * 1e-6, 1.0 / MAX_RATE_HZ)
        return True

    def interval_us(self, message_id: int) -> int:
        """MESSAGE_INTERVAL's answer: the interval [us], -1 when stopped, 0 when not available."""
        name = _NAMES.get(int(message_id))
        if name is None or name not in self.interval_s:
            return 0
        interval = self.interval_s[name]
        return -1 if math.isinf(interval) else int(round(interval * 1e6))

    @staticmethod
    def name_of(message_id: int) -> str | None:
        """The message name of ``message_id`` among :data:`MESSAGE_IDS`, or None."""
        return _NAMES.get(int(message_id)) if math.isfinite(message_id) else None
