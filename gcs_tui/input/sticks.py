"""Sticks the keyboard moves: a terminal sends key presses, never releases, so each
press nudges a stick by a step and a centring key brings roll, pitch and yaw back.

The ground station sends the sticks as MANUAL_CONTROL at :data:`SEND_RATE_HZ` while
they are enabled (fcd and ArduCopter treat a silent pilot as no pilot).
"""

from __future__ import annotations

from dataclasses import dataclass

__all__ = ["Sticks", "STEP", "SEND_RATE_HZ", "KEYS"]

#: Stick travel per key press (full travel is 1; throttle 0..1).
STEP = 0.1
#: MANUAL_CONTROL rate while the sticks are enabled [Hz].
SEND_RATE_HZ = 20.0
#: Key -> (stick, direction): Mode 2 on the keyboard's left and right hands.
KEYS = {"w": ("pitch", +1), "s": ("pitch", -1), "a": ("roll", -1), "d": ("roll", +1),
        "i": ("throttle", +1), "k": ("throttle", -1), "j": ("yaw", -1), "l": ("yaw", +1)}


def _clamp(value: float, low: float, high: float) -> float:
    return min(max(value, low), high)


@dataclass
class Sticks:
    """Roll, pitch and yaw in -1..1 (pitch +1 forward), throttle 0..1 (0.5 holds altitude in Alt Hold).

    Examples
    --------
    >>> s = Sticks()
    >>> [s.press(key) for key in "wwi"]
    [True, True, True]
    >>> round(s.pitch, 2), round(s.throttle, 2)
    (0.2, 0.6)
    >>> s.centre(); s.pitch, s.throttle
    (0.0, 0.6)
    """

    roll: float = 0.0
    pitch: float = 0.0
    yaw: float = 0.0
    throttle: float = 0.5

    def press(self, key: str) -> bool:
        """Apply one key press; False if ``key`` moves no stick."""
        if key not in KEYS:
            return False
        stick, direction = KEYS[key]
        low = 0.0 if stick == "throttle" else -1.0
        setattr(self, stick, round(_clamp(getattr(self, stick) + direction * STEP, low, 1.0), 6))
        return True

    def centre(self) -> None:
        """Roll, pitch and yaw to zero; the throttle stays where it is, as a real stick does."""
        self.roll = self.pitch = self.yaw = 0.0

    def axes(self) -> tuple[float, float, float, float]:
        """(pitch, roll, throttle, yaw) in MANUAL_CONTROL's order."""
        return self.pitch, self.roll, self.throttle, self.yaw
