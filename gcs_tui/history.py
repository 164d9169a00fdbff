"""The last seconds of telemetry against its references, for the Plots screen.

Pure: :meth:`TelemetryHistory.sample` takes a :class:`~gcs_tui.link.state.VehicleState`
at the receiver's clock and keeps what the thesis's response figures show:
attitude against the controller's reference (NAV_CONTROLLER_OUTPUT's nav_roll /
nav_pitch), altitude against its reference (altitude + alt_error) and position
north / east of home against the target (wp_dist along target_bearing).
"""

from __future__ import annotations

import math
from collections import deque

__all__ = ["TelemetryHistory", "SERIES", "WINDOW_S"]

#: How far back the plots reach [s].
WINDOW_S = 30.0
#: Every series kept: (name, unit).
SERIES = (("roll_deg", "deg"), ("roll_ref_deg", "deg"), ("pitch_deg", "deg"), ("pitch_ref_deg", "deg"),
          ("alt_m", "m"), ("alt_ref_m", "m"), ("north_m", "m"), ("north_ref_m", "m"), ("east_m", "m"),
          ("east_ref_m", "m"))


class TelemetryHistory:
    """Ring buffers of :data:`SERIES` over the last ``window_s``."""

    def __init__(self, window_s: float = WINDOW_S) -> None:
        self.window_s = window_s
        self.t_s: deque[float] = deque()
        self.series: dict[str, deque[float]] = {name: deque() for name, _ in SERIES}

    def sample(self, state, frame, now_s: float) -> None:
        """Append the values of ``state`` (``frame``: a LocalFrame at home, or None before home)."""
        north = east = north_ref = east_ref = math.nan
        if frame is not None and state.has_position:
            east, north = frame.to_en(state.lat_deg, state.lon_deg)
            if math.isfinite(state.wp_dist_m) and math.isfinite(state.target_bearing_deg):
                bearing = math.radians(state.target_bearing_deg)
                north_ref = north + state.wp_dist_m * math.cos(bearing)
                east_ref = east + state.wp_dist_m * math.sin(bearing)
        values = {
            "roll_deg": math.degrees(state.roll_rad), "roll_ref_deg": state.nav_roll_deg,
            "pitch_deg": math.degrees(state.pitch_rad), "pitch_ref_deg": state.nav_pitch_deg,
            "alt_m": state.alt_rel_m, "alt_ref_m": state.alt_rel_m + state.alt_error_m,
            "north_m": north, "north_ref_m": north_ref, "east_m": east, "east_ref_m": east_ref,
        }
        self.t_s.append(now_s)
        for name, value in values.items():
            self.series[name].append(float(value))
        while self.t_s and self.t_s[0] < now_s - self.window_s:
            self.t_s.popleft()
            for buffer in self.series.values():
                buffer.popleft()

    def clear(self) -> None:
        """Forget every sample (another vehicle is flown: its plots start afresh)."""
        self.t_s.clear()
        for buffer in self.series.values():
            buffer.clear()

    def __len__(self) -> int:
        return len(self.t_s)

    def seconds_ago(self, now_s: float) -> list[float]:
        """Each sample's time relative to ``now_s`` [s] (negative)."""
        return [t - now_s for t in self.t_s]
