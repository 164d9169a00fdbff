"""The map as text: a view (centre, zoom, pan) over east-north metres, drawn in Braille dots.

Pure: :meth:`MapView.render` takes what to draw in metres and returns rows of
``(character, style)``; the widget turns them into a Rich text.  A terminal cell
is about twice as tall as it is wide, so a cell spans ``metres_per_cell`` east and
twice that north; each cell holds 2 x 4 Braille dots for lines and the trail.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

__all__ = ["MapView", "MapLayers", "HEADING_ARROWS", "nice_scale_m"]

#: Arrows for the vehicle's heading, every 45 degrees from north, clockwise.
HEADING_ARROWS = "↑↗→↘↓↙←↖"
_DOT_BITS = ((0x01, 0x08), (0x02, 0x10), (0x04, 0x20), (0x40, 0x80))  # [row][column] of a cell's dots
#: Zoom limits [m per cell east].
ZOOM_RANGE_M = (0.05, 500.0)
_STYLES = {"path": "cyan", "trail": "yellow", "waypoint": "bold magenta", "current": "bold black on magenta",
           "home": "bold green", "vehicle": "bold red"}


def nice_scale_m(target_m: float) -> float:
    """The 1-2-5 number of metres nearest below ``target_m`` (for the scale bar).

    >>> nice_scale_m(37.0), nice_scale_m(0.7)
    (20.0, 0.5)
    """
    exponent = math.floor(math.log10(target_m))
    for step in (5.0, 2.0, 1.0):
        if step * 10**exponent <= target_m:
            return step * 10**exponent
    return 10**exponent


@dataclass
class MapLayers:
    """What the map shows, in east-north metres around home."""

    home_en: tuple[float, float] | None = None
    vehicle_en: tuple[float, float] | None = None
    heading_deg: float = math.nan
    trail_en: list[tuple[float, float]] = field(default_factory=list)
    waypoints_en: list[tuple[float, float]] = field(default_factory=list)
    current_waypoint: int | None = None  # index into waypoints_en


class MapView:
    """Centre and zoom of the map over ``width`` x ``height`` cells.

    Parameters
    ----------
    width, height : int
        Cells.
    metres_per_cell : float
        East extent of one cell [m]; the north extent is twice that.
    """

    def __init__(self, width: int = 60, height: int = 20, metres_per_cell: float = 2.0) -> None:
        self.width, self.height = width, height
        self.metres_per_cell = metres_per_cell
        self.centre_en = (0.0, 0.0)

    @property
    def metres_per_row(self) -> float:
        return 2.0 * self.metres_per_cell

    def resize(self, width: int, height: int) -> None:
        self.width, self.height = max(width, 1), max(height, 1)

    def zoom(self, factor: float) -> None:
        """Multiply the metres per cell by ``factor`` (< 1 zooms in), within the limits."""
        self.metres_per_cell = min(max(self.metres_per_cell * factor, ZOOM_RANGE_M[0]), ZOOM_RANGE_M[1])

    def pan(self, columns: float, rows: float) -> None:
        """Move the centre by cells (columns east, rows south, as the screen goes)."""
        e, n = self.centre_en
        self.centre_en = (e + columns * self.metres_per_cell, n - rows * self.metres_per_row)

    def centre_on(self, en: tuple[float, float]) -> None:
        self.centre_en = (float(en[0]), float(en[1]))

    def cell_of(self, en: tuple[float, float]) -> tuple[float, float]:
        """(column, row) of a point, fractional; the centre is the middle of the view."""
        e, n = en
        return (self.width / 2.0 + (e - self.centre_en[0]) / self.metres_per_cell,
                self.height / 2.0 - (n - self.centre_en[1]) / self.metres_per_row)

    def en_of(self, column: float, row: float) -> tuple[float, float]:
        """East-north metres at the middle of cell (column, row): where a click lands."""
        return (self.centre_en[0] + (column + 0.5 - self.width / 2.0) * self.metres_per_cell,
                self.centre_en[1] - (row + 0.5 - self.height / 2.0) * self.metres_per_row)

    def scale_bar(self) -> str:
        """A bar of a round number of metres about a quarter of the view wide."""
        metres = nice_scale_m(max(self.width / 4.0, 2.0) * self.metres_per_cell)
        cells = max(int(round(metres / self.metres_per_cell)), 2)
        label = f"{metres:g} m"
        return "├" + "─" * (cells - 2) + "┤ " + label

    def render(self, layers: MapLayers) -> list[list[tuple[str, str]]]:
        """Rows of (character, style) for ``layers``."""
        dots = [[0] * self.width for _ in range(self.height)]
        dot_style = [[""] * self.width for _ in range(self.height)]

        def plot(en, style):
            column, row = self.cell_of(en)
            x, y = int(math.floor(column * 2.0)), int(math.floor(row * 4.0))
            c, r = x // 2, y // 4
            if 0 <= c < self.width and 0 <= r < self.height:
                dots[r][c] |= _DOT_BITS[y % 4][x % 2]
                dot_style[r][c] = style  # the later layer (the trail over the path) shows

        def line(a, b, style):
            (ca, ra), (cb, rb) = self.cell_of(a), self.cell_of(b)
            steps = int(max(abs(cb - ca) * 2.0, abs(rb - ra) * 4.0, 1.0))
            if steps > 4 * (self.width + self.height) * 8:  # far outside: not worth drawing dot by dot
                return
            for i in range(steps + 1):
                t = i / steps
                plot((a[0] + (b[0] - a[0]) * t, a[1] + (b[1] - a[1]) * t), style)

        path = ([layers.home_en] if layers.home_en is not None else []) + list(layers.waypoints_en)
        for a, b in zip(path, path[1:]):
            line(a, b, _STYLES["path"])
        for point in layers.trail_en:
            plot(point, _STYLES["trail"])
        rows = [[(chr(0x2800 + bits) if bits else " ", dot_style[r][c] if bits else "")
                 for c, bits in enumerate(dots[r])] for r in range(self.height)]

        def glyph(en, char, style):
            column, row = self.cell_of(en)
            c, r = int(math.floor(column)), int(math.floor(row))
            if 0 <= c < self.width and 0 <= r < self.height:
                rows[r][c] = (char, style)

        for i, en in enumerate(layers.waypoints_en):
            label = str(i + 1) if i < 9 else "+"
            glyph(en, label, _STYLES["current" if i == layers.current_waypoint else "waypoint"])
        if layers.home_en is not None:
            glyph(layers.home_en, "H", _STYLES["home"])
        if layers.vehicle_en is not None:
            arrow = "●" if not math.isfinite(layers.heading_deg) else \
                HEADING_ARROWS[int(((layers.heading_deg % 360.0) + 22.5) // 45.0) % 8]
            glyph(layers.vehicle_en, arrow, _STYLES["vehicle"])
        return rows
