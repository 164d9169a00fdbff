"""The Plots screen: attitude, altitude and position against their references over the last 30 s.

The thesis's response figures, live: each plot draws the measured value and the
controller's reference from :class:`~gcs_tui.history.TelemetryHistory`, redrawn
at :data:`REDRAW_HZ` (drawing costs more than the data).
"""

from __future__ import annotations

import math

from textual.app import ComposeResult
from textual.screen import Screen
from textual.widgets import Footer, Static
from textual_plotext import PlotextPlot

__all__ = ["PlotsScreen", "REDRAW_HZ", "PLOTS"]

#: How often the plots are redrawn [Hz].
REDRAW_HZ = 2.0
#: plot id -> (title, unit, [(series, label)]).
PLOTS = {
    "plot-attitude": ("Attitude", "deg", [("roll_deg", "roll"), ("roll_ref_deg", "roll ref"),
                                          ("pitch_deg", "pitch"), ("pitch_ref_deg", "pitch ref")]),
    "plot-altitude": ("Altitude above home", "m", [("alt_m", "altitude"), ("alt_ref_m", "reference")]),
    "plot-position": ("Position from home", "m", [("north_m", "north"), ("north_ref_m", "north ref"),
                                                  ("east_m", "east"), ("east_ref_m", "east ref")]),
}


class PlotsScreen(Screen):
    """Three plots of :data:`PLOTS`."""

    def __init__(self, **kwargs) -> None:
        super().__init__(**kwargs)
        self._last_draw_s = -math.inf

    def compose(self) -> ComposeResult:
        yield Static("Plots: the last 30 s against the references", id="title")
        for plot_id in PLOTS:
            yield PlotextPlot(id=plot_id, classes="plot")
        yield Footer()

    def on_mount(self) -> None:
        self.draw(self.app.clock())

    def refresh_from_vehicle(self, now_s: float) -> None:
        if now_s - self._last_draw_s >= 1.0 / REDRAW_HZ:
            self.draw(now_s)

    def draw(self, now_s: float) -> None:
        self._last_draw_s = now_s
        history = self.app.history
        t = history.seconds_ago(now_s)
        for plot_id, (title, unit, series) in PLOTS.items():
            widget = self.query_one(f"#{plot_id}", PlotextPlot)
            plt = widget.plt
            plt.clear_data()
            plt.title(f"{title} [{unit}]")
            plt.xlim(-history.window_s, 0.0)
            for name, label in series:
                points = [(x, y) for x, y in zip(t, history.series[name]) if math.isfinite(y)]
                if points:
                    xs, ys = zip(*points)
                    plt.plot(list(xs), list(ys), label=label, marker="braille")
            plt.xlabel("s")
            widget.refresh()
