"""The map panel: home, the vehicle with its heading, its trail, the waypoints and their path.

Click adds a waypoint where the click lands; ``+`` / ``-`` (or the wheel) zoom,
the arrow keys pan, ``c`` centres on the vehicle.  The drawing itself is
:mod:`gcs_tui.map.canvas`; this widget only turns it into Rich text.
"""

from __future__ import annotations

from rich.text import Text
from textual import events
from textual.binding import Binding
from textual.message import Message
from textual.widget import Widget

from gcs_tui.map.canvas import MapLayers, MapView

__all__ = ["MapWidget"]

#: Zoom step per key press or wheel notch.
ZOOM_STEP = 1.5
#: Cells moved per arrow key.
PAN_CELLS = 4


class MapWidget(Widget, can_focus=True):
    """The map; :attr:`map_layers` is set by the screen on each refresh."""

    BINDINGS = [
        Binding("plus,equals_sign", "zoom(0.6667)", "zoom in"),
        Binding("minus", "zoom(1.5)", "zoom out"),
        Binding("left", "pan(-1, 0)", "pan", show=False), Binding("right", "pan(1, 0)", "pan", show=False),
        Binding("up", "pan(0, -1)", "pan", show=False), Binding("down", "pan(0, 1)", "pan", show=False),
        Binding("c", "centre", "centre"),
    ]

    class Clicked(Message):
        """The pilot clicked the map at east-north metres ``en`` around home."""

        def __init__(self, en: tuple[float, float]) -> None:
            super().__init__()
            self.en = en

    def __init__(self, metres_per_cell: float = 2.0, **kwargs) -> None:
        super().__init__(**kwargs)
        self.view = MapView(metres_per_cell=metres_per_cell)
        self.map_layers = MapLayers()
        self.note = ""

    def set_layers(self, layers: MapLayers, note: str = "") -> None:
        self.map_layers, self.note = layers, note
        self.refresh()

    def render(self) -> Text:
        width, height = self.content_size.width, max(self.content_size.height - 1, 1)
        self.view.resize(width, height)
        text = Text(no_wrap=True, overflow="crop")
        for row in self.view.render(self.map_layers):
            run, run_style = [], None
            for char, style in row:  # one append per run of a style: a row is mostly blank
                if style != run_style and run:
                    text.append("".join(run), run_style or None)
                    run = []
                run_style = style
                run.append(char)
            text.append("".join(run) + "\n", run_style or None)
        footer = self.view.scale_bar()
        if self.note:
            footer += "   " + self.note
        text.append(footer[:width], "dim")
        return text

    def on_click(self, event: events.Click) -> None:
        offset = event.get_content_offset(self)
        if offset is None or offset.y >= self.view.height:
            return
        self.post_message(self.Clicked(self.view.en_of(offset.x, offset.y)))

    def on_mouse_scroll_up(self, event: events.MouseScrollUp) -> None:
        self.action_zoom(1.0 / ZOOM_STEP)

    def on_mouse_scroll_down(self, event: events.MouseScrollDown) -> None:
        self.action_zoom(ZOOM_STEP)

    def action_zoom(self, factor: float) -> None:
        self.view.zoom(float(factor))
        self.refresh()

    def action_pan(self, columns: int, rows: int) -> None:
        self.view.pan(columns * PAN_CELLS, rows * PAN_CELLS / 2)
        self.refresh()

    def action_centre(self) -> None:
        if self.map_layers.vehicle_en is not None:
            self.view.centre_on(self.map_layers.vehicle_en)
            self.refresh()
