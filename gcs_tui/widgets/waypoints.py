"""The waypoint panel: an editable table of latitude, longitude, altitude and hold time.

Select a row to load it into the editor; *Apply* checks every field
(:func:`gcs_tui.link.mission.validate_waypoint`) and refuses an invalid one inline,
naming the field, so nothing invalid reaches the table or the vehicle.  Upload,
download and clear go through the screen, with the progress bar below.
"""

from __future__ import annotations

from textual.app import ComposeResult
from textual.containers import Horizontal, Vertical
from textual.message import Message
from textual.validation import Number
from textual.widgets import Button, DataTable, Input, ProgressBar, Static

from gcs_tui.link.mission import ALTITUDE_RANGE_M, HOLD_RANGE_S, Waypoint, WaypointError, validate_waypoint

__all__ = ["WaypointPanel", "DEFAULT_ALTITUDE_M"]

#: Altitude of a waypoint added by a click on the map [m above home].
DEFAULT_ALTITUDE_M = 10.0


class WaypointPanel(Vertical):
    """The table, its editor and the mission buttons; :attr:`waypoints` is the list shown."""

    class MissionAction(Message):
        """``action`` is "upload", "download", "clear" or "start"."""

        def __init__(self, action: str) -> None:
            super().__init__()
            self.action = action

    class Changed(Message):
        """The list changed (the map redraws the path)."""

    def __init__(self, **kwargs) -> None:
        super().__init__(**kwargs)
        self.border_title = "Waypoints"
        self.waypoints: list[Waypoint] = []

    def compose(self) -> ComposeResult:
        yield DataTable(id="waypoint-table", cursor_type="row", zebra_stripes=True)
        with Horizontal(id="waypoint-editor"):
            yield Input(placeholder="lat deg", id="wp-lat", validators=[Number(-90, 90)], compact=True)
            yield Input(placeholder="lon deg", id="wp-lon", validators=[Number(-180, 180)], compact=True)
            yield Input(str(DEFAULT_ALTITUDE_M), placeholder="alt m", id="wp-alt",
                        validators=[Number(*ALTITUDE_RANGE_M)], compact=True)
            yield Input("0", placeholder="hold s", id="wp-hold", validators=[Number(*HOLD_RANGE_S)], compact=True)
            yield Button("Apply", id="wp-apply", compact=True)
            yield Button("Add", id="wp-add", compact=True)
            yield Button("Del", id="wp-delete", compact=True)
        yield Static("", id="wp-error")
        with Horizontal(id="mission-buttons"):
            yield Button("Upload", id="mission-upload", variant="primary", compact=True)
            yield Button("Download", id="mission-download", compact=True)
            yield Button("Clear", id="mission-clear", variant="error", compact=True)
            yield Button("Start mission", id="mission-start", variant="success", compact=True)
            yield ProgressBar(total=1, show_eta=False, id="mission-progress")

    def on_mount(self) -> None:
        table = self.query_one(DataTable)
        table.add_columns("#", "lat deg", "lon deg", "alt m", "hold s")

    @property
    def default_altitude_m(self) -> float:
        try:
            return validate_waypoint(0, 0, self.query_one("#wp-alt", Input).value).alt_m
        except WaypointError:
            return DEFAULT_ALTITUDE_M

    def set_waypoints(self, waypoints: list[Waypoint]) -> None:
        self.waypoints = list(waypoints)
        table = self.query_one(DataTable)
        row = table.cursor_row
        table.clear()
        for i, w in enumerate(self.waypoints):
            table.add_row(str(i + 1), f"{w.lat_deg:.7f}", f"{w.lon_deg:.7f}", f"{w.alt_m:g}", f"{w.hold_s:g}",
                          key=str(i))
        if self.waypoints:
            table.move_cursor(row=min(row, len(self.waypoints) - 1))
        self.post_message(self.Changed())

    def add(self, waypoint: Waypoint) -> None:
        self.set_waypoints(self.waypoints + [waypoint])

    def progress(self, done: int, total: int) -> None:
        bar = self.query_one("#mission-progress", ProgressBar)
        bar.update(total=max(total, 1), progress=done)

    def refuse(self, message: str) -> None:
        self.query_one("#wp-error", Static).update(message)

    def _editor_waypoint(self) -> Waypoint | None:
        fields = [self.query_one(f"#wp-{name}", Input) for name in ("lat", "lon", "alt", "hold")]
        try:
            waypoint = validate_waypoint(*(f.value for f in fields))
        except WaypointError as e:
            self.query_one(f"#wp-{e.field}", Input).add_class("-invalid")
            self.refuse(f"not applied: {e}")
            return None
        for f in fields:
            f.remove_class("-invalid")
        self.refuse("")
        return waypoint

    def on_data_table_row_highlighted(self, event: DataTable.RowHighlighted) -> None:
        i = event.cursor_row
        if 0 <= i < len(self.waypoints):
            w = self.waypoints[i]
            for name, value in (("lat", f"{w.lat_deg:.7f}"), ("lon", f"{w.lon_deg:.7f}"), ("alt", f"{w.alt_m:g}"),
                                ("hold", f"{w.hold_s:g}")):
                self.query_one(f"#wp-{name}", Input).value = value

    def on_button_pressed(self, event: Button.Pressed) -> None:
        button = event.button.id or ""
        if button.startswith("mission-"):
            event.stop()
            self.post_message(self.MissionAction(button.removeprefix("mission-")))
            return
        if not button.startswith("wp-"):
            return
        event.stop()
        row = self.query_one(DataTable).cursor_row
        if button == "wp-delete":
            if 0 <= row < len(self.waypoints):
                self.set_waypoints(self.waypoints[:row] + self.waypoints[row + 1:])
            return
        waypoint = self._editor_waypoint()
        if waypoint is None:
            return
        if button == "wp-add" or not 0 <= row < len(self.waypoints):
            self.add(waypoint)
        else:
            self.set_waypoints(self.waypoints[:row] + [waypoint] + self.waypoints[row + 1:])
