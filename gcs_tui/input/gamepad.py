"""A game controller through Linux evdev (optional: ``pip install evdev``).

The thesis's GCS drove the vehicle from a game controller: button sequences to
connect, arm and change mode, the joysticks for the references.  The pure part,
:class:`ButtonSequences`, turns button presses into actions: a sequence is a
chord of a guard button (SELECT, so no single press arms a vehicle) followed by
an action button within :data:`SEQUENCE_WINDOW_S`.  :func:`axis_value` maps raw
axis readings to -1..1 with a dead band.  :class:`EvdevGamepad` is the thin shell
that reads ``/dev/input/event*`` on its own thread; it is only built when evdev is
installed and a controller is present.
"""

from __future__ import annotations

import threading
from typing import Callable

__all__ = ["ButtonSequences", "SEQUENCES", "axis_value", "EvdevGamepad", "find_gamepad", "SEQUENCE_WINDOW_S"]

#: Time from the guard button to the action button [s].
SEQUENCE_WINDOW_S = 1.5
#: Dead band around a stick's centre (fraction of full travel).
DEAD_BAND = 0.05
#: (guard, action) -> what it does.  Button names as evdev's (BTN_SOUTH is A on an Xbox pad).
SEQUENCES: dict[tuple[str, str], str] = {
    ("BTN_SELECT", "BTN_START"): "connect",
    ("BTN_SELECT", "BTN_SOUTH"): "arm",
    ("BTN_SELECT", "BTN_EAST"): "disarm",
    ("BTN_SELECT", "BTN_NORTH"): "mode:LOITER",
    ("BTN_SELECT", "BTN_WEST"): "mode:ALT_HOLD",
    ("BTN_SELECT", "BTN_TL"): "mode:STABILIZE",
    ("BTN_SELECT", "BTN_TR"): "mode:RTL",
    ("BTN_SELECT", "BTN_THUMBR"): "mode:LAND",
}


class ButtonSequences:
    """Button presses in, actions out (see :data:`SEQUENCES`).

    Examples
    --------
    >>> b = ButtonSequences()
    >>> b.press("BTN_SOUTH", 0.0) is None   # A alone does nothing
    True
    >>> b.press("BTN_SELECT", 1.0), b.press("BTN_SOUTH", 1.4)
    (None, 'arm')
    >>> b.press("BTN_SELECT", 2.0), b.press("BTN_SOUTH", 4.0)  # too late
    (None, None)
    """

    def __init__(self, sequences: dict[tuple[str, str], str] | None = None,
                 window_s: float = SEQUENCE_WINDOW_S) -> None:
        self.sequences = dict(SEQUENCES if sequences is None else sequences)
        self.guards = {guard for guard, _ in self.sequences}
        self.window_s = window_s
        self._guard: tuple[str, float] | None = None

    def press(self, button: str, t_s: float) -> str | None:
        """The action completed by pressing ``button`` at ``t_s``, or None."""
        if button in self.guards:
            self._guard = (button, t_s)
            return None
        guard, self._guard = self._guard, None
        if guard is None or t_s - guard[1] > self.window_s:
            return None
        return self.sequences.get((guard[0], button))


def axis_value(raw: int, low: int, high: int, dead_band: float = DEAD_BAND) -> float:
    """A raw axis reading in -1..1, zero within the dead band.

    >>> axis_value(0, -32768, 32767), axis_value(32767, -32768, 32767), axis_value(-32768, -32768, 32767)
    (0.0, 1.0, -1.0)
    """
    centre, half = (low + high) / 2.0, (high - low) / 2.0
    value = max(-1.0, min(1.0, (raw - centre) / half)) if half > 0 else 0.0
    return 0.0 if abs(value) < dead_band else round(value, 4)


def find_gamepad():
    """The first evdev device with a gamepad's buttons, or None (also when evdev is not installed)."""
    try:
        import evdev
        paths = evdev.list_devices()
    except (ImportError, AttributeError, OSError):  # not installed, or no /dev/input
        return None
    for path in paths:
        try:
            device = evdev.InputDevice(path)
        except OSError:
            continue
        keys = device.capabilities().get(evdev.ecodes.EV_KEY, [])
        if evdev.ecodes.BTN_SOUTH in keys or evdev.ecodes.BTN_GAMEPAD in keys:
            return device
        device.close()
    return None


class EvdevGamepad:
    """Reads a controller on its own thread.

    Parameters
    ----------
    device : evdev.InputDevice
    on_action : callable
        ``on_action(action)`` for each completed button sequence (called on the reader thread).
    on_sticks : callable
        ``on_sticks(pitch, roll, throttle, yaw)`` when an axis moves: left stick
        throttle / yaw, right stick pitch / roll (Mode 2).
    """

    _AXES = {"ABS_Y": "throttle", "ABS_X": "yaw", "ABS_RY": "pitch", "ABS_RX": "roll"}

    def __init__(self, device, on_action: Callable[[str], None],
                 on_sticks: Callable[[float, float, float, float], None]) -> None:
        import evdev

        self._evdev, self.device = evdev, device
        self.on_action, self.on_sticks = on_action, on_sticks
        self.sequences = ButtonSequences()
        self.sticks = {"pitch": 0.0, "roll": 0.0, "throttle": 0.5, "yaw": 0.0}
        self._ranges = {code: (info.min, info.max) for code, info in device.capabilities(absinfo=True).get(
            evdev.ecodes.EV_ABS, []) if hasattr(info, "min")}
        self._thread = threading.Thread(target=self._read, name="gamepad", daemon=True)
        self._thread.start()

    def _read(self) -> None:
        ecodes = self._evdev.ecodes
        try:
            for event in self.device.read_loop():
                if event.type == ecodes.EV_KEY and event.value == 1:
                    names = ecodes.BTN.get(event.code) or ecodes.KEY.get(event.code)
                    for name in ([names] if isinstance(names, str) else names or []):
                        action = self.sequences.press(name, event.timestamp())
                        if action:
                            self.on_action(action)
                elif event.type == ecodes.EV_ABS:
                    name = ecodes.ABS.get(event.code)
                    stick = self._AXES.get(name)
                    if stick is None or event.code not in self._ranges:
                        continue
                    value = axis_value(event.value, *self._ranges[event.code])
                    # Up on a stick reads low: pitch forward and more throttle are up.
                    if stick == "throttle":
                        value = (1.0 - value) / 2.0
                    elif stick == "pitch":
                        value = -value
                    self.sticks[stick] = value
                    s = self.sticks
                    self.on_sticks(s["pitch"], s["roll"], s["throttle"], s["yaw"])
        except OSError:  # unplugged: the keyboard sticks remain
            return

    def close(self) -> None:
        self.device.close()
