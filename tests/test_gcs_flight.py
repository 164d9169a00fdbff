"""gcs-tui against a live ``fcd run --sitl``: the pilot's clicks and keys through Textual's Pilot.

The daemon runs as a subprocess faster than real time; the ground station listens
where it sends, exactly as with ``gcs-tui --connect udpin:...``.
"""

from __future__ import annotations

import os
import subprocess
import sys
import time

import pytest

from gcs_tui.app import GcsApp
from gcs_tui.link.params import load_metadata
from gcs_tui.screens.confirm import ConfirmScreen
from gcs_tui.widgets.panels import LinkBanner
from mavlink_helpers import VehicleProcess, free_udp_port, mavutil

SIZE = (140, 44)
#: The daemon's pace: simulated seconds per wall second.
SPEEDUP = "3"
#: Ground-station heartbeats come at wall-clock rate while the simulation runs faster.
PARAMS = {"FS_GCS_ENABLE": 0, "WP_SPEED": 4.0}
#: A folder to save the mission's screenshots in (docs/img), or nothing: ``GCS_SCREENSHOTS=docs/img pytest ...``.
SCREENSHOTS = os.environ.get("GCS_SCREENSHOTS")


async def until(pilot, condition, timeout_s: float, what: str):
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if condition():
            return
        await pilot.pause(0.1)
    state = pilot.app.connection.state
    raise AssertionError(f"not within {timeout_s} s: {what}; errors: {pilot.app.errors}; vehicle: {state.mode}, "
                         f"armed {state.armed}, item {state.mission_seq}, alt {state.alt_rel_m:.1f} m, "
                         f"console {[line.text for line in state.console][-5:]}")


def shown(app, selector: str) -> str:
    return str(app.screen.query_one(selector).render())


def vehicles_shown(app) -> list[str]:
    """The Connection panel's list of vehicles heard, top first."""
    return [str(option.prompt) for option in app.screen.query_one("#vehicles-heard").options]


async def confirm(pilot, button: str) -> None:
    """Click ``button``, check the confirmation came up, answer Yes."""
    await pilot.click(button)
    await pilot.pause(0.2)
    assert isinstance(pilot.app.screen, ConfirmScreen)
    await pilot.click("#confirm-yes")
    await pilot.pause(0.1)


@pytest.fixture
def vehicle(tmp_path):
    with VehicleProcess(tmp_path, pacing=("--speedup", SPEEDUP), client=False, params=PARAMS) as process:
        yield process


@pytest.fixture
def two_vehicles(tmp_path):
    """Systems 1 and 2 sending to one ground station's port; system 1 also to an observer's port."""
    (tmp_path / "one").mkdir()
    (tmp_path / "two").mkdir()
    observer_port = free_udp_port()
    with VehicleProcess(tmp_path / "one", extra_links=[f"udpout:127.0.0.1:{observer_port}"],
                        pacing=("--speedup", SPEEDUP), client=False, params=PARAMS) as one, \
            VehicleProcess(tmp_path / "two", pacing=("--speedup", SPEEDUP), client=False, params=PARAMS,
                           port=one.port, system_id=2) as two:
        yield one, two, observer_port


async def test_connect_mode_arm_map_mission_rtl_landed(vehicle):
    app = GcsApp(f"udpin:127.0.0.1:{vehicle.port}")
    async with app.run_test(size=SIZE) as pilot:
        state = app.connection.state
        await until(pilot, lambda: app.connection.connected() and state.has_home and state.fix_type >= 3, 60,
                    "connected with home and a 3-D fix")
        await until(pilot, lambda: "▶ 1 quadrotor ArduPilot" in vehicles_shown(app)[0], 2,
                    "the vehicle in the connection panel")

        # A mode change waits for the confirmation, then for the heartbeat.
        await pilot.click("#mode-GUIDED")
        await pilot.pause(0.2)
        assert isinstance(app.screen, ConfirmScreen)
        await pilot.click("#confirm-no")
        await pilot.pause(0.5)
        assert state.mode == "STABILIZE" and app.pending_mode is None
        await confirm(pilot, "#mode-GUIDED")
        await until(pilot, lambda: "GUIDED" in shown(app, "#current-mode") and app.pending_mode is None, 10,
                    "GUIDED shown from the heartbeat")

        # Four waypoints by clicking the map around home (2 m per cell east, 4 m per row north).
        map_widget = app.screen.query_one("#map")
        centre_x, centre_y = map_widget.size.width // 2, (map_widget.size.height - 1) // 2
        for dx, dy in ((4, -2), (4, 2), (-4, 2), (-4, -2)):
            await pilot.click("#map", offset=(centre_x + dx, centre_y + dy))
        await pilot.pause(0.2)
        assert len(app.waypoints) == 4
        assert all(abs(w.lat_deg - state.home_lat_deg) < 2e-4 and abs(w.lon_deg - state.home_lon_deg) < 2e-4
                   for w in app.waypoints)
        assert "4" in str(map_widget.render())  # the fourth waypoint's label is drawn

        await pilot.click("#mission-upload")
        await until(pilot, lambda: app.screen.query_one("#mission-progress").percentage == 1.0, 20,
                    "upload progress complete")
        await pilot.pause(0.3)
        assert app.errors == []
        stored = await app.vehicle.download_mission()
        assert [(round(w.lat_deg, 6), round(w.lon_deg, 6), w.alt_m) for w in stored] == \
            [(round(w.lat_deg, 6), round(w.lon_deg, 6), w.alt_m) for w in app.waypoints]

        # Armed last: on the ground an armed vehicle that does not take off disarms by itself.
        await until(pilot, lambda: "disarmed" in shown(app, "#status-lines"), 5, "disarmed shown")
        await confirm(pilot, "#arm")
        await until(pilot, lambda: state.armed and "ARMED" in shown(app, "#status-lines"), 30, "armed")
        await confirm(pilot, "#mission-start")
        await until(pilot, lambda: state.mode == "AUTO", 10, "AUTO")
        seen = set()

        def mission_item_on_screen():
            text = shown(app, "#state-lines")
            line = next(line for line in text.splitlines() if line.startswith("mission item"))
            value = line.split()[2]
            if value.isdigit():
                seen.add(int(value))
            return {3, 4} <= seen

        await until(pilot, mission_item_on_screen, 90, "MISSION_CURRENT advancing on screen")
        assert min(seen) < 4 and state.alt_rel_m > 5.0
        if SCREENSHOTS:  # the docs' pictures of a live mission
            app.save_screenshot("gcs-fly.svg", SCREENSHOTS)
            await pilot.press("f3")
            await pilot.pause(1.0)
            app.save_screenshot("gcs-plots.svg", SCREENSHOTS)
            await pilot.press("f1")
            await pilot.pause(0.2)

        await confirm(pilot, "#mode-RTL")
        await until(pilot, lambda: "RTL" in shown(app, "#current-mode"), 10, "RTL shown")
        await until(pilot, lambda: not state.armed and state.landed_state == 1, 120, "landed and disarmed")
        assert abs(state.alt_rel_m) < 0.5
        assert app.errors == []


async def test_refused_command_shows_the_vehicle_reason(vehicle):
    app = GcsApp(f"udpin:127.0.0.1:{vehicle.port}")
    async with app.run_test(size=SIZE) as pilot:
        await until(pilot, lambda: app.connection.connected(), 60, "connected")
        await confirm(pilot, "#mode-RTL")  # on the ground: nothing to return from
        await until(pilot, lambda: app.errors, 10, "a refusal")
        assert app.errors[0].startswith("DO_SET_MODE refused (DENIED): ")
        assert "landed" in app.errors[0]  # the vehicle's own words, from its STATUSTEXT
        await pilot.pause(0.3)
        assert app.pending_mode is None and "STABILIZE" in shown(app, "#current-mode")


async def test_invalid_waypoint_is_refused_inline_and_nothing_is_sent(vehicle):
    app = GcsApp(f"udpin:127.0.0.1:{vehicle.port}")
    async with app.run_test(size=SIZE) as pilot:
        await until(pilot, lambda: app.connection.connected(), 60, "connected")
        panel = app.screen.query_one("#waypoints")
        for field, value in (("#wp-lat", "95"), ("#wp-lon", "-76.5"), ("#wp-alt", "10"), ("#wp-hold", "0")):
            app.screen.query_one(field).value = value
        await pilot.click("#wp-add")
        await pilot.pause(0.2)
        assert panel.waypoints == []
        assert "lat: 95 outside -90..90 deg" in shown(app, "#wp-error")
        assert app.screen.query_one("#wp-lat").has_class("-invalid")
        await pilot.click("#mission-upload")
        await pilot.pause(0.3)
        assert "nothing to upload" in shown(app, "#wp-error")
        assert await app.vehicle.download_mission() == []


async def test_edit_a_parameter_and_read_it_back(vehicle, tmp_path):
    metadata_path = tmp_path / "pdef.json"
    subprocess.run([sys.executable, "-m", "fcd", "params-metadata", "--out", str(metadata_path)], check=True)
    app = GcsApp(f"udpin:127.0.0.1:{vehicle.port}", metadata=load_metadata(metadata_path))
    async with app.run_test(size=SIZE) as pilot:
        await until(pilot, lambda: app.connection.connected(), 60, "connected")
        await pilot.press("f2")
        await pilot.pause(0.2)
        await pilot.click("#params-download")
        table = app.screen.query_one("#params-table")
        await until(pilot, lambda: table.row_count > 100, 30, "parameters downloaded")
        assert app.screen.query_one("#params-progress").percentage == 1.0

        app.screen.query_one("#params-filter").value = "WPNAV_SPEED"
        await pilot.pause(0.2)
        assert table.row_count == 1
        assert "cm/s" in str(table.get_row_at(0)) and "10..2000" in str(table.get_row_at(0))

        editor = app.screen.query_one("#params-value")
        editor.value = "5000"  # outside the metadata's 10..2000 cm/s: refused here, nothing sent
        await pilot.click("#params-set")
        await pilot.pause(0.2)
        assert "not sent: WPNAV_SPEED 5000 outside 10..2000 cm/s" in shown(app, "#params-result")

        editor.value = "350"
        await pilot.click("#params-set")
        await until(pilot, lambda: "WPNAV_SPEED = 350 (read back)" in shown(app, "#params-result"), 10, "read back")
        assert "350*" in str(table.get_row_at(0))  # differs from the default, marked

        again = await app.vehicle.params.download()
        assert again["WPNAV_SPEED"].value == 350.0

        # A value the vehicle itself refuses comes back unchanged, with the vehicle's reason.
        app.screen.query_one("#params-filter").value = "FRAME_CLASS"
        await pilot.pause(0.2)
        editor.value = "2"
        await pilot.click("#params-set")
        await until(pilot, lambda: "refused" in shown(app, "#params-result"), 10, "the vehicle's refusal")
        assert "FRAME_CLASS = 2 refused, still 1: FRAME_CLASS is read-only" in shown(app, "#params-result")


async def test_link_loss_banner_and_recovery(vehicle):
    app = GcsApp(f"udpin:127.0.0.1:{vehicle.port}")
    async with app.run_test(size=SIZE) as pilot:
        await until(pilot, lambda: app.connection.connected(), 60, "connected")
        banner = app.screen.query_one(LinkBanner)
        assert not banner.display
        vehicle.stop()
        stopped = time.monotonic()
        await until(pilot, lambda: banner.display, 10, "the banner")
        # Shown once 3 s pass without a heartbeat: at most 3 s after the last one (which came at most
        # one simulated period before the stop) plus one 100 ms refresh.
        assert time.monotonic() - stopped <= 3.0 + 0.5
        assert "LINK LOST: no heartbeat from system 1" in shown(app, "#banner")
        vehicle.start()
        await until(pilot, lambda: not banner.display and app.connection.connected(), 60, "recovered")
        before = app.connection.state.messages_received
        await until(pilot, lambda: app.connection.state.messages_received > before + 20, 10, "telemetry again")
        assert "STABILIZE" in shown(app, "#current-mode")

        await pilot.click("#disconnect")  # a chosen disconnection is no link loss
        await until(pilot, lambda: shown(app, "#link-state") == "disconnected", 5, "disconnected")
        await pilot.pause(3.5)
        assert not banner.display
        await pilot.click("#connect")
        await until(pilot, lambda: app.connection.connected(), 10, "connected again")


async def test_keyboard_sticks_fly_alt_hold(vehicle):
    app = GcsApp(f"udpin:127.0.0.1:{vehicle.port}")
    async with app.run_test(size=SIZE) as pilot:
        state = app.connection.state
        await until(pilot, lambda: app.connection.connected() and state.fix_type >= 3, 60, "connected")
        await confirm(pilot, "#mode-ALT_HOLD")
        await until(pilot, lambda: state.mode == "ALT_HOLD", 10, "ALT_HOLD")
        await pilot.pause(0.5)
        assert app.vehicle.manual_controls_sent == 0  # nothing until the pilot turns the sticks on
        await pilot.press("f5")
        await until(pilot, lambda: "T0.5" in shown(app, "#status-lines"), 2, "sticks shown")
        await confirm(pilot, "#arm")
        await until(pilot, lambda: state.armed, 30, "armed")
        for _ in range(3):
            await pilot.press("i")  # throttle 0.8: climb
        await until(pilot, lambda: state.alt_rel_m > 3.0, 60, "climbing on the throttle stick")
        for _ in range(3):
            await pilot.press("k")  # back to mid stick: hold the altitude
        sent = app.vehicle.manual_controls_sent
        await pilot.pause(1.0)
        assert app.vehicle.manual_controls_sent > sent  # still streaming while enabled
        held = state.alt_rel_m
        await pilot.pause(3.0)
        assert abs(state.alt_rel_m - held) < 1.5
        await pilot.press("f5")
        await pilot.pause(0.3)
        stopped = app.vehicle.manual_controls_sent
        await pilot.pause(0.5)
        assert app.vehicle.manual_controls_sent == stopped


async def test_pick_the_vehicle_flown_in_the_connection_panel(two_vehicles):
    one, _, observer_port = two_vehicles
    observer = mavutil.mavlink_connection(f"udpin:127.0.0.1:{observer_port}")  # hears system 1 only
    app = GcsApp(f"udpin:127.0.0.1:{one.port}", target_system=1)  # as gcs-tui --sysid 1
    try:
        async with app.run_test(size=SIZE) as pilot:
            link = app.connection
            await until(pilot, lambda: sorted(link.vehicles) == [1, 2] and link.connected(), 60, "both heard")
            await until(pilot, lambda: [line[:3] for line in vehicles_shown(app)] == ["▶ 1", "  2"], 2,
                        "both listed, system 1 flown")

            await pilot.click("#vehicles-heard", offset=(4, 1))  # the second line: system 2
            await until(pilot, lambda: link.target_system == 2, 2, "system 2 selected")
            assert link.state.system_id == 2
            await until(pilot, lambda: link.connected() and link.state.mode == "STABILIZE", 5,
                        "system 2's own heartbeat")
            await until(pilot, lambda: [line[:3] for line in vehicles_shown(app)] == ["  1", "▶ 2"], 2,
                        "system 2 marked as flown")

            await confirm(pilot, "#mode-ALT_HOLD")
            await until(pilot, lambda: "ALT_HOLD" in shown(app, "#current-mode") and app.pending_mode is None, 10,
                        "ALT_HOLD shown from system 2's heartbeat")
            assert app.errors == []
            assert link.state.system_id == 2 and link.state.mode == "ALT_HOLD"

            # System 1 never took it: its heartbeats, heard apart from the app, still say STABILIZE.
            while observer.recv_match(blocking=False) is not None:
                pass
            heard_after = []
            deadline = time.monotonic() + 5.0
            while len(heard_after) < 2 and time.monotonic() < deadline:
                m = observer.recv_match(type="HEARTBEAT", blocking=False)
                if m is not None and m.get_srcSystem() == 1:
                    heard_after.append(m.custom_mode)
                await pilot.pause(0.05)
            assert heard_after == [0, 0]  # STABILIZE

            # And back: system 1's state starts afresh, from its own messages.
            await pilot.click("#vehicles-heard", offset=(4, 0))
            await until(pilot, lambda: link.target_system == 1 and link.connected(), 5, "system 1 again")
            await until(pilot, lambda: "STABILIZE" in shown(app, "#current-mode"), 2, "system 1's mode")
            assert app.errors == []
    finally:
        observer.close()
