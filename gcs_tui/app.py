"""``gcs-tui``: the Textual ground station.

    gcs-tui [--connect udpin:0.0.0.0:14550 | tcp:HOST:5760 | serial:DEV:BAUD] [--sysid N]
            [--param-metadata FILE.json] [--sitl]

F1 Fly (the thesis's panels), F2 Parameters, F3 Plots; ``q`` quits.  ``--sitl``
starts ``fcd run --sitl`` in the background, connects to it, and stops it on quit.
The vehicle flown is the first heard, or ``--sysid``'s, or the one the pilot picks
in the Connection panel.
The app talks only MAVLink through :mod:`gcs_tui.link`; it imports nothing of fcd.
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from collections import deque
from typing import Callable

from textual.app import App, ScreenStackError
from textual.binding import Binding
from textual.css.query import NoMatches

from gcs_tui.input.gamepad import EvdevGamepad, find_gamepad
from gcs_tui.input.sticks import SEND_RATE_HZ, Sticks
from gcs_tui.history import TelemetryHistory
from gcs_tui.link.connection import DEFAULT_ADDRESS, MavlinkConnection
from gcs_tui.link.errors import LinkError, VehicleNotHeard
from gcs_tui.link.mission import Waypoint
from gcs_tui.link.params import ParamInfo, load_metadata
from gcs_tui.link.vehicle import Vehicle
from gcs_tui.map.local_frame import LocalFrame
from gcs_tui.screens.confirm import ConfirmScreen
from gcs_tui.screens.fly import FlyScreen
from gcs_tui.screens.params import ParamsScreen
from gcs_tui.screens.plots import PlotsScreen

__all__ = ["GcsApp", "main", "REFRESH_HZ"]

#: How often the panels are refreshed from the vehicle's state [Hz] (the thesis's 100 ms).
REFRESH_HZ = 10.0
#: A trail point is kept every this many metres of travel, up to TRAIL_POINTS.
TRAIL_SPACING_M, TRAIL_POINTS = 0.5, 2000
#: The workers that talk to the vehicle flown; selecting another abandons them.
VEHICLE_REQUESTS = ("mode", "arm", "mission", "params")


class GcsApp(App):
    """The ground station.

    Parameters
    ----------
    address : str
        The link string (:func:`gcs_tui.link.connection.parse_address`).
    target_system : int, optional
        Fly this system id; None takes the first vehicle heard.
    metadata : dict, optional
        Parameter metadata (:func:`gcs_tui.link.params.load_metadata`).
    connect : bool
        Open the link at start (False: the tests feed the state themselves).
    clock : callable
        Monotonic seconds, for the panels' ages.
    """

    CSS_PATH = "gcs.tcss"
    TITLE = "fcd ground station"
    MODES = {"fly": FlyScreen, "params": ParamsScreen, "plots": PlotsScreen}
    DEFAULT_MODE = "fly"
    BINDINGS = [Binding("f1", "switch_mode('fly')", "fly"), Binding("f2", "switch_mode('params')", "parameters"),
                Binding("f3", "switch_mode('plots')", "plots"), Binding("q", "quit", "quit")]

    def __init__(self, address: str = DEFAULT_ADDRESS, target_system: int | None = None,
                 metadata: dict[str, ParamInfo] | None = None, connect: bool = True,
                 clock: Callable[[], float] = time.monotonic) -> None:
        super().__init__()
        self.address, self.target_system, self.clock = address, target_system, clock
        self.metadata = metadata or {}
        self.auto_connect = connect
        self.connection = MavlinkConnection(address, target_system, clock=clock)
        self.vehicle = Vehicle(self.connection)
        self.waypoints: list[Waypoint] = []
        self._waypoints_by_system: dict[int | None, list[Waypoint]] = {}  # of the vehicles not flown now
        self.trail: deque[tuple[float, float]] = deque(maxlen=TRAIL_POINTS)
        self.history = TelemetryHistory()
        self.frame: LocalFrame | None = None
        self.pending_mode: str | None = None
        self.disconnected = False  # the pilot pressed Disconnect
        self.sticks = Sticks()
        self.sticks_enabled = False
        self.gamepad = None
        self.errors: list[str] = []

    # -- lifetime ---------------------------------------------------------------------------

    async def on_mount(self) -> None:
        if self.auto_connect:
            await self.connection.open()
        self.set_interval(1.0 / REFRESH_HZ, self.refresh_from_vehicle)
        self._sticks_timer = self.set_interval(1.0 / SEND_RATE_HZ, self._send_sticks, pause=True)
        device = find_gamepad() if self.auto_connect else None
        if device is not None:
            self.gamepad = EvdevGamepad(device, lambda a: self.call_from_thread(self.gamepad_action, a),
                                        lambda *s: self.call_from_thread(self._gamepad_sticks, *s))

    async def on_unmount(self) -> None:
        await self.connection.close()
        if self.gamepad is not None:
            self.gamepad.close()

    def connect(self, address: str) -> None:
        """Replace the link with one to ``address``."""
        async def reconnect():
            try:
                connection = MavlinkConnection(address, self.target_system, clock=self.clock)
            except LinkError as e:
                self.report(str(e))
                return
            await self.connection.close()
            self.address, self.connection = address, connection
            self.vehicle = Vehicle(connection)
            self.frame = None
            self.disconnected = False
            await connection.open()
        self.run_worker(reconnect(), group="link")

    def disconnect(self) -> None:
        self.disconnected = True
        self.run_worker(self.connection.close(), group="link")

    def select_vehicle(self, system_id: int) -> bool:
        """Fly ``system_id``, one of the vehicles heard; True when the target changed.

        What belonged to the vehicle flown before is put away: requests to it still
        waiting are abandoned, the sticks are turned off (the pilot turns them on for
        the new vehicle), the trail, the plots and the map's home start afresh, and
        the waypoint list becomes the new vehicle's (empty until drawn or downloaded;
        the old one's comes back when it is selected again).  A system not heard is
        refused with the reason told to the pilot.
        """
        before = self.connection.target_system
        try:
            if not self.vehicle.select(system_id):
                return False
        except VehicleNotHeard as e:
            self.report(str(e))
            return False
        for group in VEHICLE_REQUESTS:
            self.workers.cancel_group(self, group)
        self.pending_mode = None
        self.enable_sticks(False)
        self.trail.clear()
        self.history.clear()
        self.frame = None
        self._waypoints_by_system[before] = self.waypoints
        self.waypoints = self._waypoints_by_system.pop(system_id, [])
        self.target_system = system_id  # a reconnection keeps it
        self.report(f"flying system {system_id}", "information")
        return True

    # -- the 100 ms refresh -------------------------------------------------------------------

    def refresh_from_vehicle(self) -> None:
        now = self.clock()
        state = self.connection.state
        if self.frame is None and state.has_home:
            self.frame = LocalFrame(state.home_lat_deg, state.home_lon_deg)
        if self.frame is not None and state.has_position:
            en = self.frame.to_en(state.lat_deg, state.lon_deg)
            if not self.trail or math.dist(self.trail[-1], en) >= TRAIL_SPACING_M:
                self.trail.append(en)
        self.history.sample(state, self.frame, now)
        if self.pending_mode is not None and state.mode == self.pending_mode:
            self.pending_mode = None
        try:
            screen = self.screen
            if hasattr(screen, "refresh_from_vehicle"):
                screen.refresh_from_vehicle(now)
        except (NoMatches, ScreenStackError):  # a screen still composing, or the app shutting down
            pass

    def link_banner(self, now_s: float) -> str:
        """The banner's text: empty while the vehicle is heard."""
        c = self.connection
        age = c.state.heartbeat_age_s(now_s)
        if self.disconnected or c.state.heartbeat_s is None or age <= c.heartbeat_timeout_s:
            return ""
        return (f"LINK LOST: no heartbeat from system {c.target_system} for {age:.1f} s; "
                f"reconnecting to {c.address}" + (f" ({c.port_error})" if c.port_error else ""))

    def link_summary(self, now_s: float) -> str:
        c = self.connection
        if self.disconnected:
            return "disconnected"
        if c.connected():
            return f"connected to {c.address}"
        if c.state.heartbeat_s is None:
            return f"listening on {c.address}" + (f" ({c.port_error})" if c.port_error else "")
        return f"lost on {c.address}"

    def sticks_summary(self) -> str:
        if not self.sticks_enabled:
            return "off (F5)"
        pitch, roll, throttle, yaw = self.sticks.axes()
        return f"P{pitch:+.1f} R{roll:+.1f} T{throttle:.1f} Y{yaw:+.1f}"

    def report(self, message: str, severity: str = "error") -> None:
        """Tell the pilot (a notification; the tests read :attr:`errors`)."""
        if severity == "error":
            self.errors.append(message)
        self.notify(message, severity=severity, timeout=6)

    # -- requests ---------------------------------------------------------------------------

    def confirm_then(self, question: str, action: Callable, *args) -> None:
        """Ask ``question``; on *Yes* run ``action(*args)``."""
        def answered(yes: bool | None) -> None:
            if yes:
                action(*args)
        self.push_screen(ConfirmScreen(question), answered)

    def _run(self, what: str, coroutine, done: Callable | None = None, failed: Callable | None = None) -> None:
        async def attempt():
            try:
                result = await coroutine
            except LinkError as e:
                self.report(str(e))
                if what == "mode":
                    self.pending_mode = None
                if failed is not None:
                    failed(e)
                return
            if done is not None:
                done(result)
        self.run_worker(attempt(), group=what)

    def set_mode(self, mode: str) -> None:
        self.pending_mode = mode
        self._run("mode", self.vehicle.set_mode(mode))

    def arm(self, arm: bool) -> None:
        self._run("arm", self.vehicle.arm() if arm else self.vehicle.disarm())

    def start_mission(self) -> None:
        self._run("mission", self.vehicle.start_mission())

    def upload_mission(self, waypoints: list[Waypoint], panel) -> None:
        if not waypoints:
            panel.refuse("nothing to upload: add waypoints first")
            return
        panel.progress(0, 1)
        self._run("mission", self.vehicle.upload_mission(waypoints, panel.progress),
                  lambda _: self.report(f"mission of {len(waypoints)} waypoints uploaded", "information"))

    def download_mission(self, panel) -> None:
        panel.progress(0, 1)
        self._run("mission", self.vehicle.download_mission(panel.progress), panel.set_waypoints)

    def clear_mission(self, panel) -> None:
        self._run("mission", self.vehicle.clear_mission(), lambda _: panel.set_waypoints([]))

    def download_params(self, screen) -> None:
        screen.progress(0, 1)
        self._run("params", self.vehicle.params.download(screen.progress), lambda _: screen.show_table())

    def set_param(self, name: str, value: float, screen) -> None:
        def done(entry):
            screen.result(f"{name} = {entry.value:g} (read back)")
            screen.show_table()
        self._run("params", self.vehicle.params.set(name, value), done, lambda e: screen.result(f"refused: {e}"))

    # -- pilot input ------------------------------------------------------------------------

    def enable_sticks(self, enabled: bool) -> None:
        self.sticks_enabled = enabled
        if enabled:
            self._sticks_timer.resume()
        else:
            self._sticks_timer.pause()

    def _send_sticks(self) -> None:
        try:
            self.vehicle.manual_control(*self.sticks.axes())
        except LinkError:
            pass  # the banner already says the link is down

    def _gamepad_sticks(self, pitch: float, roll: float, throttle: float, yaw: float) -> None:
        self.sticks.pitch, self.sticks.roll, self.sticks.throttle, self.sticks.yaw = pitch, roll, throttle, yaw
        if not self.sticks_enabled:
            self.enable_sticks(True)

    def gamepad_action(self, action: str) -> None:
        """A completed button sequence: connect, arm, disarm or mode:NAME (no confirmation: the sequence is one)."""
        if action == "connect":
            self.connect(self.address)
        elif action in ("arm", "disarm"):
            self.arm(action == "arm")
        elif action.startswith("mode:"):
            self.set_mode(action.removeprefix("mode:"))


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="gcs-tui", description="A terminal ground station for MAVLink vehicles.")
    parser.add_argument("--connect", default=DEFAULT_ADDRESS, metavar="LINK",
                        help="udpin:HOST:PORT, udpout:HOST:PORT, tcp:HOST:PORT, tcpin:HOST:PORT or serial:DEV:BAUD "
                             f"(default {DEFAULT_ADDRESS})")
    parser.add_argument("--sysid", type=int, default=None, metavar="N",
                        help="the system id flown at start (default: the first heard; the Connection panel "
                             "picks another)")
    parser.add_argument("--param-metadata", metavar="FILE", help="parameter metadata (apm.pdef.json layout)")
    parser.add_argument("--sitl", action="store_true",
                        help="start `fcd run --sitl` in the background, connect to it, stop it on quit")
    return parser


def main(argv: list[str] | None = None) -> int:
    """Run the ground station; exit status 2 with one line for a bad argument."""
    from gcs_tui.link.connection import parse_address
    from gcs_tui.sitl_vehicle import SitlVehicle

    args = build_parser().parse_args(argv)
    try:
        parse_address(args.connect)
        if args.sysid is not None and not 1 <= args.sysid <= 255:
            raise LinkError(f"--sysid {args.sysid}: a system id is 1..255")
        metadata = load_metadata(args.param_metadata) if args.param_metadata else {}
    except LinkError as e:
        print(f"gcs-tui: {e}", file=sys.stderr)
        return 2
    vehicle = None
    try:
        if args.sitl:
            vehicle = SitlVehicle()
            address = vehicle.start()
            metadata = metadata or vehicle.metadata()
            args.connect = address if args.connect == DEFAULT_ADDRESS else args.connect
        GcsApp(args.connect, args.sysid, metadata).run()
    except LinkError as e:
        print(f"gcs-tui: {e}", file=sys.stderr)
        return 1
    finally:
        if vehicle is not None:
            vehicle.stop()
    return 0


if __name__ == "__main__":
    sys.exit(main())
