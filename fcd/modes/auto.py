"""Auto (thesis 1.3.2): fly the uploaded mission with the GNSS controller; RTL at its end."""

from __future__ import annotations

from fcd.mission.executor import MissionEvent, MissionExecutor
from fcd.mission.items import MissionItem
from fcd.modes.base import FlightMode, ModeInputs, ModeRequest, Setpoint

__all__ = ["Auto"]


class Auto(FlightMode):
    """The mission is given by the runtime (:meth:`load`); entering starts it at ``start``."""

    name, number, requires_position = "auto", 3, True

    def __init__(self) -> None:
        super().__init__()
        self.items: list[MissionItem] = []
        self.start = 1
        self.executor: MissionExecutor | None = None

    def load(self, items: list[MissionItem], start: int = 1) -> None:
        self.items, self.start = list(items), start

    def enter(self, inputs: ModeInputs) -> str | None:
        if len(self.items) < 2:
            return "no mission loaded"
        self.executor = MissionExecutor(self.items, self.start)
        self.executor.begin(inputs)
        return None

    @property
    def current_item(self) -> int:
        return self.executor.current if self.executor else self.start

    def update(self, inputs: ModeInputs) -> Setpoint:
        setpoint = self.executor.update(inputs)
        if self.executor.event == MissionEvent.RTL and self.request is None:
            self.request = ModeRequest("rtl", "mission complete")
        elif self.executor.event == MissionEvent.LAND and self.request is None:
            self.request = ModeRequest("land", "mission land item")
        return setpoint
