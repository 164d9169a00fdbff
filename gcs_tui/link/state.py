"""What the ground station knows about one vehicle, folded from its messages.

Pure: :meth:`VehicleState.update` takes a decoded pymavlink message and the
receiver's clock and changes fields; no sockets, no asyncio, no Textual.  The
panels read these fields; the tests feed the same messages to get a fixed screen.
Units follow the names (MAVLink's integer units are converted on the way in).
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field

from gcs_tui.link.modes import mode_name

__all__ = ["VehicleState", "StatusLine", "text_of", "char_field", "StatusTextAssembler", "LinkQuality", "SEVERITY_NAMES", "BATTERY_VEHICLE", "BATTERY_COMPANION"]

#: MAV_SEVERITY names, 0..7.
SEVERITY_NAMES = ("EMERGENCY", "ALERT", "CRITICAL", "ERROR", "WARNING", "NOTICE", "INFO", "DEBUG")
#: BATTERY_STATUS.id of the vehicle's battery and of the phone's or SBC's own battery.
BATTERY_VEHICLE, BATTERY_COMPANION = 0, 1
#: MAV_MODE_FLAG_SAFETY_ARMED.
_ARMED_FLAG = 128
#: How many STATUSTEXT lines the console keeps.
CONSOLE_LINES = 200


@dataclass(frozen=True, slots=True)
class StatusLine:
    """One STATUSTEXT: when it arrived [s, receiver clock], its MAV_SEVERITY and text."""

    t_s: float
    severity: int
    text: str

    @property
    def severity_name(self) -> str:
        return SEVERITY_NAMES[self.severity] if 0 <= self.severity < len(SEVERITY_NAMES) else str(self.severity)


class LinkQuality:
    """Share of the vehicle's packets received, from MAVLink's sequence numbers, over a window.

    Parameters
    ----------
    window_s : float
        How far back the share is taken [s].

    Examples
    --------
    >>> q = LinkQuality()
    >>> for i, seq in enumerate([0, 1, 2, 5, 6]):  # 3 and 4 lost
    ...     q.packet(seq, t_s=i * 0.1)
    >>> round(q.percent(0.5), 1)
    71.4
    """

    def __init__(self, window_s: float = 5.0) -> None:
        self.window_s = window_s
        self._last_seq: int | None = None
        self._events: deque[tuple[float, int, int]] = deque()  # (t, received, lost)

    def packet(self, seq: int, t_s: float) -> None:
        lost = 0 if self._last_seq is None else (seq - self._last_seq - 1) % 256
        if lost > 128:  # a restart or a reordered packet, not 200 losses
            lost = 0
        self._last_seq = seq
        self._events.append((t_s, 1, lost))
        while self._events and self._events[0][0] < t_s - self.window_s:
            self._events.popleft()

    def reset(self) -> None:
        self._last_seq = None
        self._events.clear()

    def percent(self, now_s: float) -> float | None:
        """Received / (received + lost) over the window [%]; None before any packet or after silence."""
        events = [e for e in self._events if e[0] >= now_s - self.window_s]
        received = sum(e[1] for e in events)
        lost = sum(e[2] for e in events)
        return None if received == 0 else 100.0 * received / (received + lost)


@dataclass
class VehicleState:
    """The latest of everything one vehicle reports.  ``None`` / NaN: not reported yet."""

    system_id: int | None = None
    heartbeat_s: float | None = None
    autopilot: int | None = None
    vehicle_type: int | None = None
    armed: bool = False
    custom_mode: int | None = None
    system_status: int | None = None
    # GNSS (GPS_RAW_INT)
    fix_type: int = 0
    satellites: int | None = None
    hdop: float = math.nan
    # position (GLOBAL_POSITION_INT), speeds and heading
    lat_deg: float = math.nan
    lon_deg: float = math.nan
    alt_amsl_m: float = math.nan
    alt_rel_m: float = math.nan
    velocity_ned_mps: tuple[float, float, float] = (math.nan, math.nan, math.nan)
    heading_deg: float = math.nan
    groundspeed_mps: float = math.nan
    climb_mps: float = math.nan
    local_ned_m: tuple[float, float, float] = (math.nan, math.nan, math.nan)
    # attitude (ATTITUDE) [rad, rad/s]
    roll_rad: float = math.nan
    pitch_rad: float = math.nan
    yaw_rad: float = math.nan
    rates_rads: tuple[float, float, float] = (math.nan, math.nan, math.nan)
    # references (NAV_CONTROLLER_OUTPUT)
    nav_roll_deg: float = math.nan
    nav_pitch_deg: float = math.nan
    target_bearing_deg: float = math.nan
    wp_dist_m: float = math.nan
    alt_error_m: float = math.nan
    # home (HOME_POSITION)
    home_lat_deg: float = math.nan
    home_lon_deg: float = math.nan
    home_alt_amsl_m: float = math.nan
    # batteries: id -> (voltage V, remaining %)
    batteries: dict[int, tuple[float, float]] = field(default_factory=dict)
    # mission (MISSION_CURRENT) and landed state (EXTENDED_SYS_STATE)
    mission_seq: int | None = None
    mission_total: int | None = None
    landed_state: int | None = None
    console: deque[StatusLine] = field(default_factory=lambda: deque(maxlen=CONSOLE_LINES))
    link: LinkQuality = field(default_factory=LinkQuality)
    messages_received: int = 0

    @property
    def mode(self) -> str:
        return mode_name(self.custom_mode)

    @property
    def has_home(self) -> bool:
        return math.isfinite(self.home_lat_deg)

    @property
    def has_position(self) -> bool:
        return math.isfinite(self.lat_deg)

    def heartbeat_age_s(self, now_s: float) -> float:
        """Time since the last HEARTBEAT [s] (inf before the first)."""
        return math.inf if self.heartbeat_s is None else now_s - self.heartbeat_s

    def battery(self, battery_id: int) -> tuple[float, float]:
        """(voltage V, remaining %) of BATTERY_STATUS ``battery_id``; NaN where not reported."""
        return self.batteries.get(battery_id, (math.nan, math.nan))

    def update(self, m, now_s: float) -> None:
        """Fold one message from this vehicle into the state."""
        kind = m.get_type()
        self.messages_received += 1
        header = getattr(m, "get_seq", None)
        if header is not None:
            self.link.packet(m.get_seq(), now_s)
        handler = _HANDLERS.get(kind)
        if handler is not None:
            handler(self, m, now_s)


def _heartbeat(s: VehicleState, m, now_s: float) -> None:
    s.heartbeat_s = now_s
    s.autopilot, s.vehicle_type = m.autopilot, m.type
    s.armed = bool(m.base_mode & _ARMED_FLAG)
    s.custom_mode, s.system_status = m.custom_mode, m.system_status


def _gps_raw_int(s: VehicleState, m, now_s: float) -> None:
    s.fix_type = m.fix_type
    s.satellites = None if m.satellites_visible == 255 else m.satellites_visible
    s.hdop = math.nan if m.eph == 65535 else m.eph / 100.0


def _global_position_int(s: VehicleState, m, now_s: float) -> None:
    s.lat_deg, s.lon_deg = m.lat * 1e-7, m.lon * 1e-7
    s.alt_amsl_m, s.alt_rel_m = m.alt * 1e-3, m.relative_alt * 1e-3
    s.velocity_ned_mps = (m.vx / 100.0, m.vy / 100.0, m.vz / 100.0)
    if m.hdg != 65535:
        s.heading_deg = m.hdg / 100.0


def _vfr_hud(s: VehicleState, m, now_s: float) -> None:
    s.groundspeed_mps, s.climb_mps = m.groundspeed, m.climb
    s.heading_deg = float(m.heading)


def _attitude(s: VehicleState, m, now_s: float) -> None:
    s.roll_rad, s.pitch_rad, s.yaw_rad = m.roll, m.pitch, m.yaw
    s.rates_rads = (m.rollspeed, m.pitchspeed, m.yawspeed)


def _local_position_ned(s: VehicleState, m, now_s: float) -> None:
    s.local_ned_m = (m.x, m.y, m.z)


def _nav_controller_output(s: VehicleState, m, now_s: float) -> None:
    s.nav_roll_deg, s.nav_pitch_deg = m.nav_roll, m.nav_pitch
    s.target_bearing_deg, s.wp_dist_m, s.alt_error_m = m.target_bearing, float(m.wp_dist), m.alt_error


def _home_position(s: VehicleState, m, now_s: float) -> None:
    s.home_lat_deg, s.home_lon_deg, s.home_alt_amsl_m = m.latitude * 1e-7, m.longitude * 1e-7, m.altitude * 1e-3


def _battery_status(s: VehicleState, m, now_s: float) -> None:
    cells = [v for v in m.voltages if v not in (0, 65535)]
    voltage = sum(cells) / 1000.0 if cells else math.nan
    remaining = math.nan if m.battery_remaining < 0 else float(m.battery_remaining)
    s.batteries[m.id] = (voltage, remaining)


def _sys_status(s: VehicleState, m, now_s: float) -> None:
    if BATTERY_VEHICLE not in s.batteries or not math.isfinite(s.batteries[BATTERY_VEHICLE][0]):
        voltage = math.nan if m.voltage_battery == 65535 else m.voltage_battery / 1000.0
        remaining = math.nan if m.battery_remaining < 0 else float(m.battery_remaining)
        s.batteries[BATTERY_VEHICLE] = (voltage, remaining)


def _mission_current(s: VehicleState, m, now_s: float) -> None:
    s.mission_seq = m.seq
    total = getattr(m, "total", 0)
    s.mission_total = total if total not in (0, 65535) else s.mission_total


def _extended_sys_state(s: VehicleState, m, now_s: float) -> None:
    s.landed_state = m.landed_state


def char_field(value) -> str:
    """A MAVLink char[] field as a string, NUL padding removed (pymavlink gives bytes or str by version)."""
    text = value.decode(errors="replace") if isinstance(value, bytes) else value
    return text.rstrip("\0")


def text_of(m) -> str:
    """A STATUSTEXT's text as a string."""
    return char_field(m.text)


class StatusTextAssembler:
    """Joins the chunks of a long STATUSTEXT (MAVLink 2: the same ``id``, ``chunk_seq`` 0, 1, ...).

    A chunk shorter than the field's 50 characters ends its text; a text with ``id``
    0 is whole.  :meth:`feed` returns the whole text when it is complete, else None.

    Examples
    --------
    >>> from types import SimpleNamespace as Chunk
    >>> a = StatusTextAssembler()
    >>> a.feed(Chunk(text="x" * 50, id=7, chunk_seq=0)) is None
    True
    >>> len(a.feed(Chunk(text="tail", id=7, chunk_seq=1)))
    54
    """

    FIELD_CHARS = 50

    def __init__(self) -> None:
        self._pending: dict[int, list[str]] = {}

    def feed(self, m) -> str | None:
        text, key = text_of(m), getattr(m, "id", 0)
        if not key:
            return text
        chunks = self._pending.setdefault(key, [])
        chunks.append(text)
        if len(text) < self.FIELD_CHARS or len(chunks) > 20:
            del self._pending[key]
            return "".join(chunks)
        return None


def _statustext(s: VehicleState, m, now_s: float) -> None:
    s.console.append(StatusLine(now_s, m.severity, text_of(m)))


_HANDLERS = {
    "HEARTBEAT": _heartbeat, "GPS_RAW_INT": _gps_raw_int, "GLOBAL_POSITION_INT": _global_position_int,
    "VFR_HUD": _vfr_hud, "ATTITUDE": _attitude, "LOCAL_POSITION_NED": _local_position_ned,
    "NAV_CONTROLLER_OUTPUT": _nav_controller_output, "HOME_POSITION": _home_position,
    "BATTERY_STATUS": _battery_status, "SYS_STATUS": _sys_status, "MISSION_CURRENT": _mission_current,
    "EXTENDED_SYS_STATE": _extended_sys_state, "STATUSTEXT": _statustext,
}
