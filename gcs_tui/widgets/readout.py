"""A fixed-size text readout that redraws without a layout pass.

Textual's ``Static.update`` asks for a new layout of the whole screen, because the
new text might need another size.  The panels' readouts have fixed heights (in
``gcs.tcss``) and change ten times a second, so they only repaint themselves, and
only when the text changed: this is most of the ground station's CPU budget.
"""

from __future__ import annotations

from rich.text import Text
from textual.widget import Widget

__all__ = ["Readout"]


class Readout(Widget):
    """Text set by :meth:`show`; its size comes from the style sheet, never from the text."""

    DEFAULT_CSS = "Readout { height: 1; }"

    def __init__(self, text: str | Text = "", **kwargs) -> None:
        super().__init__(**kwargs)
        self._text = text

    def show(self, text: str | Text) -> None:
        if text != self._text:
            self._text = text
            self.refresh()

    def render(self) -> str | Text:
        return self._text
