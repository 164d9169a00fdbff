"""Flight modes: one class per mode (:mod:`fcd.modes.base`), one manager (:mod:`fcd.modes.manager`)."""

from fcd.modes.althold import AltHold
from fcd.modes.auto import Auto
from fcd.modes.brake import Brake
from fcd.modes.circle import Circle
from fcd.modes.guided import Guided
from fcd.modes.land import Land
from fcd.modes.loiter import Loiter
from fcd.modes.rtl import ReturnToLaunch
from fcd.modes.stabilize import Stabilize

__all__ = ["Stabilize", "AltHold", "Loiter", "Auto", "Guided", "ReturnToLaunch", "Land", "Brake", "Circle",
           "MODE_NUMBERS"]

#: ArduCopter's custom mode number of each mode, by name, as each mode class states it.
MODE_NUMBERS = {mode.name: mode.number for mode in (Stabilize, AltHold, Auto, Guided, Loiter, ReturnToLaunch, Circle,
                                                     Land, Brake)}
