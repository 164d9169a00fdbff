"""ArduCopter's flight-mode numbers (HEARTBEAT.custom_mode), which fcd uses too."""

from __future__ import annotations

__all__ = ["COPTER_MODES", "MODE_NUMBERS", "mode_name", "PANEL_MODES"]

#: custom_mode -> name, as ArduCopter numbers them.
COPTER_MODES: dict[int, str] = {
    0: "STABILIZE", 1: "ACRO", 2: "ALT_HOLD", 3: "AUTO", 4: "GUIDED", 5: "LOITER", 6: "RTL", 7: "CIRCLE",
    9: "LAND", 11: "DRIFT", 13: "SPORT", 14: "FLIP", 15: "AUTOTUNE", 16: "POSHOLD", 17: "BRAKE",
    18: "THROW", 19: "AVOID_ADSB", 20: "GUIDED_NOGPS", 21: "SMART_RTL", 22: "FLOWHOLD", 23: "FOLLOW",
    24: "ZIGZAG", 25: "SYSTEMID", 26: "AUTOROTATE", 27: "AUTO_RTL",
}
MODE_NUMBERS: dict[str, int] = {name: number for number, name in COPTER_MODES.items()}

#: The flight-mode panel's buttons: the thesis's five modes, then what the tools need.
PANEL_MODES = ("STABILIZE", "ALT_HOLD", "LOITER", "AUTO", "RTL", "GUIDED", "LAND", "BRAKE")


def mode_name(custom_mode: int | None) -> str:
    """The name of ``custom_mode`` ("MODE 42" when unknown, "-" when none yet)."""
    if custom_mode is None:
        return "-"
    return COPTER_MODES.get(int(custom_mode), f"MODE {int(custom_mode)}")
