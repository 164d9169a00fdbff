"""The thesis's panels (5.2): connection, flight modes, status and console, vehicle state.

Attributes down, messages up: the screen calls each panel's ``show(...)`` with the
vehicle's state every 100 ms; a panel posts a message when the pilot asks for
something (connect, a mode, arm) and the screen does it, after a confirmation.
"""

from __future__ import annotations

import math

from rich.text import Text
from textual.app import ComposeResult
from textual.containers import Grid, Horizontal, Vertical
from textual.message import Message
from textual.widgets import Button, Input, OptionList
from textual.widgets.option_list import Option

from gcs_tui.link.modes import PANEL_MODES
from gcs_tui.link.state import BATTERY_COMPANION, BATTERY_VEHICLE
from gcs_tui.widgets.readout import Readout

__all__ = ["ConnectionPanel", "ModePanel", "StatusPanel", "StatePanel", "ConsolePanel", "LinkBanner",
           "FIX_NAMES", "SEVERITY_STYLES"]

#: GPS_FIX_TYPE names.
FIX_NAMES = {0: "no GPS", 1: "no fix", 2: "2D fix", 3: "3D fix", 4: "DGPS", 5: "RTK float", 6: "RTK fixed",
             7: "static", 8: "PPP"}
#: STATUSTEXT severity -> style (EMERGENCY .. DEBUG).
SEVERITY_STYLES = ("bold white on red", "bold red", "bold red", "red", "yellow", "cyan", "", "dim")
_MAV_TYPES = {1: "fixed wing", 2: "quadrotor", 13: "hexarotor", 14: "octorotor", 6: "GCS"}
_MODE_LABELS = {"ALT_HOLD": "Alt Hold", "RTL": "RTL"}
_AUTOPILOTS = {3: "ArduPilot", 12: "PX4", 0: "generic", 8: "none"}


def _number(value: float, fmt: str, unit: str = "") -> str:
    return f"{value:{fmt}}{unit}" if isinstance(value, (int, float)) and math.isfinite(value) else "-"


class _Panel(Vertical):
    """A bordered panel with a title."""

    def __init__(self, title: str, **kwargs) -> None:
        super().__init__(**kwargs)
        self.border_title = title


class LinkBanner(Readout):
    """Shown across the top while the link is lost: what is lost, since when, what happens now."""

    def show(self, message: str) -> None:
        if self.display != bool(message):
            self.display = bool(message)
        if message:
            super().show(message)


#: The vehicle list's placeholder while nothing is heard (not selectable).
_NONE_HEARD = "none"


class ConnectionPanel(_Panel):
    """Link string, connect / disconnect, the vehicles heard; choosing one flies it.

    The vehicles are an option list, so a click, or the arrow keys and Enter once
    it has the focus, picks one; the vehicle flown is marked ▶.
    """

    class ConnectRequested(Message):
        def __init__(self, address: str) -> None:
            super().__init__()
            self.address = address

    class DisconnectRequested(Message):
        pass

    class VehicleSelected(Message):
        """The pilot chose ``system_id`` to fly."""

        def __init__(self, system_id: int) -> None:
            super().__init__()
            self.system_id = system_id

    def __init__(self, address: str, **kwargs) -> None:
        super().__init__("Connection", **kwargs)
        self.address = address
        self._prompts: dict[str, str] = {}  # option id -> the prompt shown, to redraw only what changed

    def compose(self) -> ComposeResult:
        yield Input(self.address, placeholder="udpin:0.0.0.0:14550 | tcp:HOST:5760 | serial:DEV:BAUD",
                    id="link-address", compact=True)
        with Horizontal(classes="buttons"):
            yield Button("Connect", id="connect", variant="primary", compact=True)
            yield Button("Disconnect", id="disconnect", compact=True)
        yield Readout("", id="link-state")
        yield OptionList(id="vehicles-heard", compact=True)

    def on_button_pressed(self, event: Button.Pressed) -> None:
        if event.button.id == "connect":
            event.stop()
            self.post_message(self.ConnectRequested(self.query_one("#link-address", Input).value.strip()))
        elif event.button.id == "disconnect":
            event.stop()
            self.post_message(self.DisconnectRequested())

    def choose(self, target: int | None) -> None:
        """Give the vehicle list the focus, the cursor on ``target`` (the one flown), for the keyboard."""
        options = self.query_one("#vehicles-heard", OptionList)
        options.focus()
        if str(target) in self._prompts:
            options.highlighted = options.get_option_index(str(target))

    def on_option_list_option_selected(self, event: OptionList.OptionSelected) -> None:
        event.stop()
        if event.option_id is not None and event.option_id.isdigit():
            self.post_message(self.VehicleSelected(int(event.option_id)))

    def show(self, link_state: str, vehicles: dict, target: int | None, now_s: float) -> None:
        self.query_one("#link-state", Readout).show(link_state)
        prompts = {}
        for system_id, v in sorted(vehicles.items()):
            marker = "▶" if system_id == target else " "
            kind = _MAV_TYPES.get(v.vehicle_type, f"type {v.vehicle_type}")
            pilot = _AUTOPILOTS.get(v.autopilot, f"autopilot {v.autopilot}")
            prompts[str(system_id)] = f"{marker} {system_id} {kind} {pilot} {now_s - v.heard_s:.1f} s"
        if not prompts:
            prompts[_NONE_HEARD] = "no vehicle heard"
        options = self.query_one("#vehicles-heard", OptionList)
        if list(prompts) != list(self._prompts):  # a vehicle heard first, or a new link: list them anew
            highlighted = options.highlighted_option.id if options.highlighted_option is not None else None
            options.set_options(Option(prompt, id=key, disabled=key == _NONE_HEARD) for key, prompt in prompts.items())
            if highlighted in prompts:
                options.highlighted = options.get_option_index(highlighted)
        else:
            for key, prompt in prompts.items():
                if prompt != self._prompts[key]:
                    options.replace_option_prompt(key, prompt)
        self._prompts = prompts


class ModePanel(_Panel):
    """A button per flight mode; the mode shown is the one the vehicle's heartbeat reports."""

    class ModeRequested(Message):
        def __init__(self, mode: str) -> None:
            super().__init__()
            self.mode = mode

    def __init__(self, **kwargs) -> None:
        super().__init__("Flight modes", **kwargs)

    def compose(self) -> ComposeResult:
        yield Readout("mode -", id="current-mode")
        with Grid(id="mode-buttons"):
            for mode in PANEL_MODES:
                yield Button(_MODE_LABELS.get(mode, mode.title()), id=f"mode-{mode}", classes="mode", compact=True)

    def on_button_pressed(self, event: Button.Pressed) -> None:
        if event.button.id and event.button.id.startswith("mode-"):
            event.stop()
            self.post_message(self.ModeRequested(event.button.id.removeprefix("mode-")))

    def show(self, mode: str, pending: str | None) -> None:
        text = Text.assemble(("mode ", "dim"), (mode, "bold"))
        if pending:
            text.append(f"  → {pending} requested", "yellow")
        self.query_one("#current-mode", Readout).show(text)
        for button in self.query(Button):
            button.variant = "success" if button.id == f"mode-{mode}" else "default"


class StatusPanel(_Panel):
    """Armed state, mode, GNSS fix, link quality; arm and disarm."""

    class ArmRequested(Message):
        def __init__(self, arm: bool) -> None:
            super().__init__()
            self.arm = arm

    def __init__(self, **kwargs) -> None:
        super().__init__("Status", **kwargs)

    def compose(self) -> ComposeResult:
        yield Readout("", id="status-lines")
        with Horizontal(classes="buttons"):
            yield Button("Arm", id="arm", variant="warning", compact=True)
            yield Button("Disarm", id="disarm", compact=True)

    def on_button_pressed(self, event: Button.Pressed) -> None:
        if event.button.id in ("arm", "disarm"):
            event.stop()
            self.post_message(self.ArmRequested(event.button.id == "arm"))

    def show(self, state, link_percent: float | None, sticks: str) -> None:
        armed = Text("ARMED", "bold white on red") if state.armed else Text("disarmed", "green")
        satellites = "-" if state.satellites is None else str(state.satellites)
        lines = Text.assemble(armed, "  ", (state.mode, "bold"), "\n",
                              f"GNSS {FIX_NAMES.get(state.fix_type, state.fix_type)}, {satellites} sats, "
                              f"HDOP {_number(state.hdop, '.1f')}\n",
                              f"link {_number(link_percent, '.0f', ' %')} of packets\n",
                              f"sticks {sticks}")
        self.query_one("#status-lines", Readout).show(lines)


class StatePanel(_Panel):
    """Position, attitude, speeds and both batteries (the thesis's state panel, every 100 ms)."""

    def __init__(self, **kwargs) -> None:
        super().__init__("Vehicle state", **kwargs)

    def compose(self) -> ComposeResult:
        yield Readout("", id="state-lines")

    def show(self, state, local_en: tuple[float, float] | None) -> None:
        vn, ve, vd = state.velocity_ned_mps
        east, north = local_en if local_en is not None else (math.nan, math.nan)
        volts, percent = state.battery(BATTERY_VEHICLE)
        phone_v, phone_percent = state.battery(BATTERY_COMPANION)
        lines = [
            f"lat  {_number(state.lat_deg, '.7f')}",
            f"lon  {_number(state.lon_deg, '.7f')}",
            f"alt  {_number(state.alt_rel_m, '.2f', ' m')} rel, {_number(state.alt_amsl_m, '.1f', ' m')} AMSL",
            f"N {_number(north, '.2f')} E {_number(east, '.2f')} m from home",
            f"roll {_number(math.degrees(state.roll_rad), '.1f')} pitch {_number(math.degrees(state.pitch_rad), '.1f')}"
            f" yaw {_number(math.degrees(state.yaw_rad) % 360 if math.isfinite(state.yaw_rad) else math.nan, '.1f')}"
            " deg",
            f"ground {_number(state.groundspeed_mps, '.2f', ' m/s')}, climb {_number(state.climb_mps, '.2f', ' m/s')}",
            f"vN {_number(vn, '.2f')} vE {_number(ve, '.2f')} vD {_number(vd, '.2f')} m/s",
            f"vehicle battery {_number(volts, '.2f', ' V')} {_number(percent, '.0f', ' %')}",
            f"phone/SBC battery {_number(phone_v, '.2f', ' V')} {_number(phone_percent, '.0f', ' %')}",
            f"mission item {state.mission_seq if state.mission_seq is not None else '-'}"
            + (f" of {state.mission_total}" if state.mission_total else ""),
        ]
        self.query_one("#state-lines", Readout).show("\n".join(lines))


class ConsolePanel(_Panel):
    """The vehicle's STATUSTEXT log with severities, newest last."""

    def __init__(self, **kwargs) -> None:
        super().__init__("Console", **kwargs)
        self._shown: tuple | None = None

    def compose(self) -> ComposeResult:
        yield Readout("", id="console-lines")

    def show(self, lines: list) -> None:
        """``lines``: (severity name, severity, text) tuples, oldest first."""
        key = (len(lines), lines[-1] if lines else None)
        if key == self._shown:
            return
        self._shown = key
        text = Text()
        for name, severity, line in lines[-max(self.content_size.height, 3):]:
            style = SEVERITY_STYLES[severity] if 0 <= severity < len(SEVERITY_STYLES) else ""
            text.append(f"{name[:4]:4} ", style or "dim")
            text.append(line + "\n", style)
        self.query_one("#console-lines", Readout).show(text)
