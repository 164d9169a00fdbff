"""The Fly screen: the thesis's GCS panels (5.2) around the map.

Left: connection, flight modes, status.  Centre: the map over the waypoint table.
Right: the vehicle's state and the console.  Every request that changes how the
vehicle flies (a mode, arm, disarm, start mission) asks for a confirmation first;
what the panels show comes from the vehicle's messages only.
"""

from __future__ import annotations

from textual import events
from textual.app import ComposeResult
from textual.binding import Binding
from textual.containers import Horizontal, Vertical
from textual.screen import Screen
from textual.widgets import Footer, Input, Static

from gcs_tui.input.sticks import KEYS as STICK_KEYS
from gcs_tui.link.mission import Waypoint
from gcs_tui.map.canvas import MapLayers
from gcs_tui.widgets.map_widget import MapWidget
from gcs_tui.widgets.panels import ConnectionPanel, ConsolePanel, LinkBanner, ModePanel, StatePanel, StatusPanel
from gcs_tui.widgets.waypoints import WaypointPanel

__all__ = ["FlyScreen"]


class FlyScreen(Screen):
    """Connection, modes, status, map, waypoints, vehicle state and console."""

    BINDINGS = [Binding("f5", "toggle_sticks", "sticks on/off"), Binding("space", "centre_sticks", "centre sticks",
                                                                        show=False),
                Binding("v", "choose_vehicle", "vehicles")]

    def compose(self) -> ComposeResult:
        yield Static("fcd ground station", id="title")
        yield LinkBanner("", id="banner")
        with Horizontal(id="body"):
            with Vertical(id="left"):
                yield ConnectionPanel(self.app.address, id="connection")
                yield ModePanel(id="modes")
                yield StatusPanel(id="status")
            with Vertical(id="centre"):
                yield MapWidget(id="map")
                yield WaypointPanel(id="waypoints")
            with Vertical(id="right"):
                yield StatePanel(id="state")
                yield ConsolePanel(id="console")
        yield Footer()

    def on_mount(self) -> None:
        self.query_one("#map", MapWidget).border_title = "Map"
        self.query_one("#map", MapWidget).focus()
        self.query_one(WaypointPanel).set_waypoints(self.app.waypoints)

    # -- what is shown ----------------------------------------------------------------------

    def refresh_from_vehicle(self, now_s: float) -> None:
        app = self.app
        state = app.connection.state
        self.query_one(LinkBanner).show(app.link_banner(now_s))
        self.query_one(ConnectionPanel).show(app.link_summary(now_s), app.connection.vehicles,
                                             app.connection.target_system, now_s)
        self.query_one(ModePanel).show(state.mode, app.pending_mode)
        self.query_one(StatusPanel).show(state, state.link.percent(now_s), app.sticks_summary())
        frame = app.frame
        local = frame.to_en(state.lat_deg, state.lon_deg) if frame is not None and state.has_position else None
        self.query_one(StatePanel).show(state, local)
        self.query_one(ConsolePanel).show([(line.severity_name, line.severity, line.text) for line in state.console])
        self.query_one(MapWidget).set_layers(self._layers(local), "" if frame is not None else "waiting for home")

    def _layers(self, vehicle_en) -> MapLayers:
        app, state = self.app, self.app.connection.state
        frame = app.frame
        if frame is None:
            return MapLayers()
        current = None
        if state.mission_seq is not None and state.mission_seq >= 2 and state.mode == "AUTO":
            current = state.mission_seq - 2  # item 0 home, item 1 take-off, then the waypoints
        return MapLayers(home_en=(0.0, 0.0), vehicle_en=vehicle_en, heading_deg=state.heading_deg,
                         trail_en=list(app.trail), current_waypoint=current,
                         waypoints_en=[frame.to_en(w.lat_deg, w.lon_deg) for w in app.waypoints])

    # -- what the pilot asks for --------------------------------------------------------------

    def on_connection_panel_connect_requested(self, message: ConnectionPanel.ConnectRequested) -> None:
        self.app.connect(message.address)

    def on_connection_panel_disconnect_requested(self, message: ConnectionPanel.DisconnectRequested) -> None:
        self.app.disconnect()

    def on_connection_panel_vehicle_selected(self, message: ConnectionPanel.VehicleSelected) -> None:
        if self.app.select_vehicle(message.system_id):
            self.query_one(WaypointPanel).set_waypoints(self.app.waypoints)
            self.refresh_from_vehicle(self.app.clock())

    def on_mode_panel_mode_requested(self, message: ModePanel.ModeRequested) -> None:
        self.app.confirm_then(f"Change flight mode to {message.mode}?", self.app.set_mode, message.mode)

    def on_status_panel_arm_requested(self, message: StatusPanel.ArmRequested) -> None:
        if message.arm:
            self.app.confirm_then("Arm the motors?", self.app.arm, True)
        else:
            self.app.confirm_then("Disarm the motors?", self.app.arm, False)

    def on_map_widget_clicked(self, message: MapWidget.Clicked) -> None:
        frame = self.app.frame
        panel = self.query_one(WaypointPanel)
        if frame is None:
            panel.refuse("no home position yet: a waypoint needs home to place it")
            return
        lat, lon = frame.to_latlon(*message.en)
        panel.add(Waypoint(round(lat, 7), round(lon, 7), panel.default_altitude_m))

    def on_waypoint_panel_changed(self, message: WaypointPanel.Changed) -> None:
        self.app.waypoints = list(self.query_one(WaypointPanel).waypoints)

    def on_waypoint_panel_mission_action(self, message: WaypointPanel.MissionAction) -> None:
        panel = self.query_one(WaypointPanel)
        if message.action == "upload":
            self.app.upload_mission(list(panel.waypoints), panel)
        elif message.action == "download":
            self.app.download_mission(panel)
        elif message.action == "clear":
            self.app.confirm_then("Clear the vehicle's mission?", self.app.clear_mission, panel)
        elif message.action == "start":
            self.app.confirm_then("Start the mission (AUTO)?", self.app.start_mission)

    def action_choose_vehicle(self) -> None:
        """Into the list of vehicles heard, at the one flown: arrows move, Enter flies the one chosen."""
        self.query_one(ConnectionPanel).choose(self.app.connection.target_system)

    # -- keyboard sticks ----------------------------------------------------------------------

    def action_toggle_sticks(self) -> None:
        self.app.enable_sticks(not self.app.sticks_enabled)

    def action_centre_sticks(self) -> None:
        self.app.sticks.centre()

    def on_key(self, event: events.Key) -> None:
        if not self.app.sticks_enabled or isinstance(self.focused, Input):
            return
        if event.character in STICK_KEYS and self.app.sticks.press(event.character):
            event.stop()
