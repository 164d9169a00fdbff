"""The Parameters screen: download with progress, filter, checked edits, differences from defaults.

Values are checked before anything is sent (:func:`gcs_tui.link.params.check_param_value`:
the type's rules, and the metadata's range when metadata is loaded); the table
shows the vehicle's read-back, so a value the vehicle refused never appears.
"""

from __future__ import annotations

from textual.app import ComposeResult
from textual.containers import Horizontal
from textual.screen import Screen
from textual.widgets import Button, Checkbox, DataTable, Footer, Input, ProgressBar, Static

from gcs_tui.link.params import ParamEntry, check_param_value

__all__ = ["ParamsScreen"]


def _shown(value: float, entry: ParamEntry) -> str:
    return f"{int(value)}" if entry.is_integer else f"{value:.6g}"


class ParamsScreen(Screen):
    """Every parameter of the vehicle; select one, type a value, *Set*.

    The table is the vehicle flown's: when the pilot picked another since it was
    drawn, it is drawn again on the way in, from that vehicle's own download.
    """

    def __init__(self, **kwargs) -> None:
        super().__init__(**kwargs)
        self._shown_system: int | None = None

    def compose(self) -> ComposeResult:
        yield Static("Parameters", id="title")
        with Horizontal(id="params-toolbar"):
            yield Button("Download", id="params-download", variant="primary", compact=True)
            yield ProgressBar(total=1, show_eta=False, id="params-progress")
            yield Input(placeholder="filter names", id="params-filter", compact=True)
            yield Checkbox("differs from default", id="params-changed", compact=True)
        yield DataTable(id="params-table", cursor_type="row", zebra_stripes=True)
        with Horizontal(id="params-editor"):
            yield Static("select a parameter", id="params-selected")
            yield Input(placeholder="new value", id="params-value", compact=True)
            yield Button("Set", id="params-set", variant="warning", compact=True)
        yield Static("", id="params-result")
        yield Footer()

    def on_mount(self) -> None:
        self.query_one(DataTable).add_columns("name", "value", "type", "default", "units", "range")
        self.show_table()

    def refresh_from_vehicle(self, now_s: float) -> None:
        """Nothing streams here: the table changes on download and on set."""

    def on_screen_resume(self) -> None:
        if self.app.connection.target_system != self._shown_system:
            self.query_one("#params-value", Input).value = ""
            self.result("")
            self.show_table()

    @property
    def selected(self) -> str | None:
        table = self.query_one(DataTable)
        if table.row_count == 0:
            return None
        return str(table.coordinate_to_cell_key(table.cursor_coordinate).row_key.value)

    def show_table(self) -> None:
        app = self.app
        self._shown_system = app.connection.target_system
        table = self.query_one(DataTable)
        needle = self.query_one("#params-filter", Input).value.strip().upper()
        changed_only = self.query_one("#params-changed", Checkbox).value
        selected = self.selected
        table.clear()
        for name, entry in sorted(app.vehicle.params.table.items()):
            info = app.metadata.get(name)
            default = info.default if info is not None else None
            if needle and needle not in name:
                continue
            if changed_only and (default is None or default == entry.value):
                continue
            span = "" if info is None or info.low == float("-inf") else f"{info.low:g}..{info.high:g}"
            mark = "*" if default is not None and default != entry.value else ""
            table.add_row(name, _shown(entry.value, entry) + mark, entry.type_name,
                          "" if default is None else _shown(default, entry), info.units if info else "", span,
                          key=name)
        if selected is not None and selected in table.rows:
            table.move_cursor(row=table.get_row_index(selected))
        self.query_one("#params-selected", Static).update(
            f"{len(app.vehicle.params.table)} parameters" + ("" if app.metadata else ", no metadata loaded"))

    def progress(self, done: int, total: int) -> None:
        self.query_one("#params-progress", ProgressBar).update(total=max(total, 1), progress=done)

    def result(self, message: str) -> None:
        self.query_one("#params-result", Static).update(message)

    def on_input_changed(self, event: Input.Changed) -> None:
        if event.input.id == "params-filter":
            self.show_table()

    def on_checkbox_changed(self, event: Checkbox.Changed) -> None:
        self.show_table()

    def on_data_table_row_highlighted(self, event: DataTable.RowHighlighted) -> None:
        name = self.selected
        entry = self.app.vehicle.params.table.get(name) if name else None
        if entry is not None:
            info = self.app.metadata.get(name)
            self.query_one("#params-selected", Static).update(
                f"{name} ({entry.type_name})" + (f": {info.description}" if info and info.description else ""))
            self.query_one("#params-value", Input).value = _shown(entry.value, entry)

    def on_button_pressed(self, event: Button.Pressed) -> None:
        event.stop()
        if event.button.id == "params-download":
            self.app.download_params(self)
        elif event.button.id == "params-set":
            name = self.selected
            entry = self.app.vehicle.params.table.get(name) if name else None
            if entry is None:
                self.result("download the parameters and select one first")
                return
            text = self.query_one("#params-value", Input).value.strip()
            try:
                value = check_param_value(entry, text, self.app.metadata.get(name))
            except ValueError as e:
                self.result(f"not sent: {e}")
                return
            self.app.set_param(name, value, self)
