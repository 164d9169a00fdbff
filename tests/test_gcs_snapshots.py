"""Snapshots of each gcs-tui screen at a fixed terminal size with fixed telemetry.

The telemetry is real MAVLink: messages encoded and decoded by pymavlink and
folded into the app's state exactly as the link does, at a frozen clock, so the
screens are the same on every run.  Update after an intended change with
``pytest tests/test_gcs_snapshots.py --snapshot-update`` and look at the SVGs.
"""

from __future__ import annotations

import math
import os
import time

import pytest

os.environ.setdefault("MAVLINK20", "1")
from pymavlink.dialects.v20 import ardupilotmega as mavlink  # noqa: E402

from textual.app import ScreenStackError  # noqa: E402
from textual.css.query import NoMatches  # noqa: E402

from gcs_tui.app import GcsApp  # noqa: E402
from gcs_tui.link.connection import HEARTBEAT_TIMEOUT_S, HeardVehicle  # noqa: E402
from gcs_tui.link.mission import Waypoint  # noqa: E402
from gcs_tui.link.params import ParamEntry, ParamInfo  # noqa: E402
from gcs_tui.screens.confirm import ConfirmScreen  # noqa: E402
from gcs_tui.screens.fly import FlyScreen  # noqa: E402
from gcs_tui.screens.params import ParamsScreen  # noqa: E402
from gcs_tui.screens.plots import PlotsScreen  # noqa: E402

pytestmark = pytest.mark.unit

SIZE = (140, 44)
NOW_S = 1000.0
HOME = (3.3752, -76.5335, 1000.0)
M = mavlink


def _decoded(mav, message):
    return mav.decode(bytearray(message.pack(mav)))


def telemetry_app() -> GcsApp:
    """A ground station showing a vehicle in Auto at 10 m, 30 s into its mission."""
    app = GcsApp("udpin:127.0.0.1:14550", connect=False, clock=lambda: NOW_S)
    state = app.connection.state
    state.system_id = 1  # as the connection sets it on the first heartbeat
    mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    lat = HOME[0] + 9e-5
    lon = HOME[1] + 4e-5
    messages = [
        M.MAVLink_heartbeat_message(M.MAV_TYPE_QUADROTOR, M.MAV_AUTOPILOT_ARDUPILOTMEGA,
                                    M.MAV_MODE_FLAG_SAFETY_ARMED | M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 3,
                                    M.MAV_STATE_ACTIVE, 3),
        M.MAVLink_home_position_message(int(HOME[0] * 1e7), int(HOME[1] * 1e7), int(HOME[2] * 1e3), 0, 0, 0,
                                        [1, 0, 0, 0], 0, 0, 0),
        M.MAVLink_gps_raw_int_message(0, 3, int(lat * 1e7), int(lon * 1e7), 1010000, 80, 120, 150, 4500, 11),
        M.MAVLink_global_position_int_message(30000, int(lat * 1e7), int(lon * 1e7), 1010000, 10000, 150, 60,
                                              -5, 2200),
        M.MAVLink_vfr_hud_message(0.0, 1.62, 22, 52, 1010.0, -0.05),
        M.MAVLink_attitude_message(30000, math.radians(2.5), math.radians(-4.0), math.radians(22.0), 0.01, -0.02,
                                   0.0),
        M.MAVLink_nav_controller_output_message(3.0, -5.0, 22, 22, 6, 0.2, 0.0, 0.0),
        M.MAVLink_battery_status_message(0, 0, 0, 32767, [11800] + [65535] * 9, -1, -1, -1, 71),
        M.MAVLink_battery_status_message(1, 0, 0, 32767, [3950] + [65535] * 9, -1, -1, -1, 88),
        M.MAVLink_mission_current_message(3, 6),
        M.MAVLink_extended_sys_state_message(0, M.MAV_LANDED_STATE_IN_AIR),
        M.MAVLink_statustext_message(M.MAV_SEVERITY_INFO, b"armed in guided"),
        M.MAVLink_statustext_message(M.MAV_SEVERITY_INFO, b"mode auto (mission start)"),
        M.MAVLink_statustext_message(M.MAV_SEVERITY_WARNING, b"gust: position error 1.2 m"),
        M.MAVLink_statustext_message(M.MAV_SEVERITY_CRITICAL, b"battery low: 10.5 V"),
    ]
    for i, message in enumerate(messages):
        state.update(_decoded(mav, message), NOW_S - 0.5 + i * 0.01)
    app.connection.vehicles[1] = HeardVehicle(1, 1, M.MAV_AUTOPILOT_ARDUPILOTMEGA, M.MAV_TYPE_QUADROTOR,
                                              NOW_S - 0.5)
    app.waypoints = [Waypoint(HOME[0] + dn, HOME[1] + de, 10.0, hold) for dn, de, hold in
                     ((1e-4, 1e-4, 0.0), (1e-4, -1e-4, 2.0), (-1e-4, -1e-4, 0.0), (-1e-4, 1e-4, 0.0))]
    frame_trail = [(i * 0.6, i * 1.6) for i in range(7)]
    app.trail.extend(frame_trail)
    _history(app, state)
    app.vehicle.params.table = {
        name: ParamEntry(name, value, kind, i) for i, (name, value, kind) in enumerate([
            ("ANGLE_MAX", 20.0, M.MAV_PARAM_TYPE_REAL32), ("FS_GCS_ENABLE", 1.0, M.MAV_PARAM_TYPE_INT8),
            ("RTL_ALT", 2000.0, M.MAV_PARAM_TYPE_REAL32), ("WPNAV_SPEED", 350.0, M.MAV_PARAM_TYPE_REAL32),
            ("FRAME_CLASS", 1.0, M.MAV_PARAM_TYPE_INT8)])}
    app.metadata = {"ANGLE_MAX": ParamInfo(5.0, 45.0, 20.0, "deg", "Tilt at full roll or pitch stick."),
                    "RTL_ALT": ParamInfo(0.0, 30000.0, 1500.0, "cm", "RTL altitude"),
                    "WPNAV_SPEED": ParamInfo(10.0, 2000.0, 100.0, "cm/s", "Horizontal speed between waypoints.")}
    return app


def _history(app, state) -> None:
    """30 s of a climb and a step to the side, sampled at 10 Hz, ending at NOW_S."""
    from gcs_tui.map.local_frame import LocalFrame

    frame = LocalFrame(*HOME[:2])
    saved = (state.roll_rad, state.pitch_rad, state.alt_rel_m, state.alt_error_m, state.lat_deg, state.lon_deg,
             state.wp_dist_m, state.nav_roll_deg, state.nav_pitch_deg)
    for k in range(300):
        t = NOW_S - 30.0 + k * 0.1
        s = k * 0.1
        state.alt_rel_m = 10.0 * (1.0 - math.exp(-s / 3.0))
        state.alt_error_m = 10.0 - state.alt_rel_m
        state.nav_roll_deg = 5.0 if 10 <= s < 20 else 0.0
        state.roll_rad = math.radians(state.nav_roll_deg * (1.0 - math.exp(-((s - 10) % 10) / 0.3)))
        state.nav_pitch_deg, state.pitch_rad = 0.0, 0.0
        state.lat_deg, state.lon_deg = frame.to_latlon(0.0, min(s, 20.0) * 0.5)
        state.wp_dist_m = max(10.0 - min(s, 20.0) * 0.5, 0.0)
        app.history.sample(state, frame, t)
    (state.roll_rad, state.pitch_rad, state.alt_rel_m, state.alt_error_m, state.lat_deg, state.lon_deg,
     state.wp_dist_m, state.nav_roll_deg, state.nav_pitch_deg) = saved


async def _until(pilot, condition, what: str, timeout_s: float = 20.0) -> None:
    """Let the app run until ``condition()`` holds (a widget not composed yet counts as not yet).

    The timeout is for a hang: a slow machine only takes longer to get there.
    """
    deadline = time.monotonic() + timeout_s
    while True:
        try:
            if condition():
                return
        except (NoMatches, ScreenStackError):  # composing, or between screens
            pass
        assert time.monotonic() < deadline, f"not within {timeout_s} s: {what}"
        await pilot.pause(0.05)


def _text(app, selector: str) -> str:
    return str(app.screen.query_one(selector).render())


async def _drawn(pilot, mode: str = "AUTO") -> None:
    """The Fly screen as its 100 ms refresh draws it, run here rather than left to its timer.

    The clock is frozen, so a refresh more or less from the timer draws the same screen.
    """
    app = pilot.app
    await _until(pilot, lambda: isinstance(app.screen, FlyScreen)
                 and app.screen.query_one("#current-mode") is not None, "the Fly screen composed")
    app.refresh_from_vehicle()
    await pilot.pause()
    assert f"mode {mode}" in _text(app, "#current-mode")


def test_fly_screen(snap_compare):
    assert snap_compare(telemetry_app(), terminal_size=SIZE, run_before=_drawn)


def test_parameters_screen(snap_compare):
    async def show(pilot):
        await pilot.press("f2")
        await _until(pilot, lambda: isinstance(pilot.app.screen, ParamsScreen)
                     and pilot.app.screen.query_one("#params-table").row_count == 5, "the Parameters screen's table")
        pilot.app.screen.show_table()
        await pilot.pause()

    assert snap_compare(telemetry_app(), terminal_size=SIZE, run_before=show)


def test_plots_screen(snap_compare):
    async def show(pilot):
        # The plots are drawn on mount from the history, which then holds the 30 s above and the refreshes' samples
        # at the frozen NOW_S (one or more draw the same): one refresh first, so there is at least one on any machine.
        await _drawn(pilot)
        await pilot.press("f3")
        await _until(pilot, lambda: isinstance(pilot.app.screen, PlotsScreen)
                     and pilot.app.screen.query_one("#plot-position") is not None, "the Plots screen composed")
        await pilot.pause()

    assert snap_compare(telemetry_app(), terminal_size=SIZE, run_before=show)


def test_confirmation_dialog(snap_compare):
    async def ask(pilot):
        await _drawn(pilot)
        assert await pilot.click("#mode-LOITER")
        await _until(pilot, lambda: isinstance(pilot.app.screen, ConfirmScreen)
                     and pilot.app.screen.query_one("#confirm-no").has_focus, "the confirmation up")
        await pilot.pause()

    assert snap_compare(telemetry_app(), terminal_size=SIZE, run_before=ask)


def test_link_lost_banner(snap_compare):
    app = telemetry_app()
    app.clock = lambda: NOW_S + 4.2  # 4.7 s after the last heartbeat (received at NOW_S - 0.5)
    app.connection.clock = app.clock

    async def lost(pilot):
        await _drawn(pilot)
        assert pilot.app.screen.query_one("#banner").display

    assert snap_compare(app, terminal_size=SIZE, run_before=lost)


def test_the_link_is_lost_only_after_the_heartbeat_timeout():
    """The banner's rule at a frozen clock: heard up to HEARTBEAT_TIMEOUT_S after the last heartbeat, lost after it;
    no banner for a link the pilot closed."""
    app = telemetry_app()
    last = app.connection.state.heartbeat_s
    for age_s, lost in ((0.0, False), (HEARTBEAT_TIMEOUT_S - 0.01, False), (HEARTBEAT_TIMEOUT_S, False),
                        (HEARTBEAT_TIMEOUT_S + 0.01, True), (60.0, True)):
        app.clock = app.connection.clock = lambda age_s=age_s: last + age_s
        banner = app.link_banner(app.clock())
        assert app.connection.connected() is not lost and bool(banner) is lost, age_s
        if lost:
            assert banner.startswith(f"LINK LOST: no heartbeat from system 1 for {age_s:.1f} s; reconnecting to ")
            assert app.link_summary(app.clock()) == "lost on udpin:127.0.0.1:14550"
    app.disconnected = True
    assert app.link_banner(app.clock()) == "" and app.link_summary(app.clock()) == "disconnected"


def test_second_vehicle_picked(snap_compare):
    """System 2 picked in the Connection panel from the keyboard (the flight test clicks): only its own
    heartbeat so far, nothing of system 1 kept."""
    app = telemetry_app()
    app.connection.vehicles[2] = HeardVehicle(2, 1, M.MAV_AUTOPILOT_ARDUPILOTMEGA, M.MAV_TYPE_QUADROTOR, NOW_S - 0.3)

    async def pick(pilot):
        await _drawn(pilot)
        await pilot.press("v", "down", "enter")  # into the list at the vehicle flown, one down, fly it
        await _until(pilot, lambda: app.connection.target_system == 2, "system 2 picked")
        assert not app.connection.state.console
        assert not app.trail and app.waypoints == [] and app.vehicle.params.table == {}
        assert all(math.isnan(alt) for alt in app.history.series["alt_m"])  # sampled afresh: nothing known yet
        two = mavlink.MAVLink(None, srcSystem=2, srcComponent=1)
        app.connection._dispatch(_decoded(two, M.MAVLink_heartbeat_message(
            M.MAV_TYPE_QUADROTOR, M.MAV_AUTOPILOT_ARDUPILOTMEGA, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 5,
            M.MAV_STATE_STANDBY, 3)))
        await _drawn(pilot, "LOITER")

    assert snap_compare(app, terminal_size=SIZE, run_before=pick)


async def test_parameters_screen_shows_the_picked_vehicles_own():
    app = telemetry_app()
    app.connection.vehicles[2] = HeardVehicle(2, 1, M.MAV_AUTOPILOT_ARDUPILOTMEGA, M.MAV_TYPE_QUADROTOR, NOW_S - 0.3)

    def table(rows: int) -> bool:
        """The Parameters screen is shown with ``rows`` rows."""
        return isinstance(app.screen, ParamsScreen) and app.screen.query_one("#params-table").row_count == rows

    async with app.run_test(size=SIZE) as pilot:
        await pilot.press("f2")
        await _until(pilot, lambda: table(5), "system 1's 5 parameters")
        await pilot.press("f1")
        await _drawn(pilot)
        await pilot.press("v", "down", "enter")
        await _until(pilot, lambda: app.connection.target_system == 2, "system 2 picked")
        await pilot.press("f2")
        await _until(pilot, lambda: table(0) and _text(app, "#params-selected").startswith("0 parameters"),
                     "system 2's table: not downloaded yet")
        assert table(0), "system 2's own table, not system 1's 5 rows"
