"""gcs-tui against a live ``fcd run --sitl``: the pilot's clicks and keys through Textual's Pilot.

The daemon runs as a subprocess faster than real time; the ground station listens
where it sends, exactly as with ``gcs-tui --connect udpin:...``.
"""

from __future__ import annotations

import asyncio
import os
import subprocess
import sys
import time

import pytest
from textual.app import ScreenStackError
from textual.css.query import NoMatches

from gcs_tui.app import GcsApp
from gcs_tui.link.params import load_metadata
from gcs_tui.screens.confirm import ConfirmScreen
from gcs_tui.screens.params import ParamsScreen
from gcs_tui.widgets.panels import LinkBanner
from mavlink_helpers import VehicleProcess, free_udp_port, mavutil

pytestmark = pytest.mark.e2e

M = mavutil.mavlink
SIZE = (140, 44)
#: The daemon's pace: simulated seconds per wall second.
SPEEDUP = "3"
#: Ground-station heartbeats come at wall-clock rate while the simulation runs faster; an armed vehicle left on
#: the ground disarms after DISARM_DELAY simulated seconds, 127 (its longest) so that the pilot's next step, at a
#: loaded machine's pace, still finds it armed.
PARAMS = {"FS_GCS_ENABLE": 0, "WP_SPEED": 4.0, "DISARM_DELAY": 127.0}
#: The keyboard sticks' MANUAL_CONTROL comes from a 20 Hz timer of the test's event loop: real time, so the vehicle
#: runs at real time too, with the pilot-input timeout at its longest: only a 10 s stall of the loop is a lost pilot.
STICKS_SPEEDUP = "1"
STICKS_PARAMS = {**PARAMS, "FS_RC_TIMEOUT": 10.0}
#: How long the altitude is watched at mid stick [s, the vehicle's own time, from GLOBAL_POSITION_INT].
HOLD_S = 8.0
#: A folder to save the mission's screenshots in (docs/img), or nothing: ``GCS_SCREENSHOTS=docs/img pytest ...``.
SCREENSHOTS = os.environ.get("GCS_SCREENSHOTS")


async def until(pilot, condition, timeout_s: float, what: str):
    """Let the app run until ``condition()`` holds (a widget not composed yet counts as not yet).

    ``timeout_s`` is for a hang: a slow machine only takes longer to get there.
    """
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        try:
            if condition():
                return
        except (NoMatches, ScreenStackError):  # composing, or between screens
            pass
        await pilot.pause(0.1)
    state = pilot.app.connection.state
    raise AssertionError(f"not within {timeout_s} s: {what}; errors: {pilot.app.errors}; vehicle: {state.mode}, "
                         f"armed {state.armed}, item {state.mission_seq}, alt {state.alt_rel_m:.1f} m, "
                         f"console {[line.text for line in state.console][-5:]}")


def shown(app, selector: str) -> str:
    return str(app.screen.query_one(selector).render())


def placed(app, selector: str) -> bool:
    """``selector`` is laid out on the screen shown (a click before that lands elsewhere) and, a button, not still
    showing its last press (Textual ignores a click on a button for the 0.2 s of its ``-active`` effect)."""
    try:
        widget = app.screen.query_one(selector)
    except (NoMatches, ScreenStackError):
        return False
    return widget.region.area > 0 and not widget.has_class("-active")


async def click(pilot, selector: str, offset: tuple[int, int] = (0, 0)) -> None:
    """Click ``selector`` once it is on the screen, and check the click landed on it."""
    await until(pilot, lambda: placed(pilot.app, selector), 10, f"{selector} on the screen")
    assert await pilot.click(selector, offset=offset), f"the click missed {selector}"


def finished(app, group: str) -> bool:
    """No request of ``group`` (a worker group of :data:`gcs_tui.app.VEHICLE_REQUESTS`) still running."""
    return not any(worker.group == group and not worker.is_finished for worker in app.workers)


async def ready_to_arm(app, timeout_s: float = 60.0) -> None:
    """Wait until the vehicle's SYS_STATUS says its pre-arm checks pass in the mode it is in."""
    with app.connection.subscribe("SYS_STATUS") as status:
        ready = await status.first(lambda m: m.onboard_control_sensors_health & M.MAV_SYS_STATUS_PREARM_CHECK,
                                   timeout_s)
    assert ready is not None, f"not ready to arm within {timeout_s} s"


def vehicles_shown(app) -> list[str]:
    """The Connection panel's list of vehicles heard, top first."""
    return [str(option.prompt) for option in app.screen.query_one("#vehicles-heard").options]


async def confirm(pilot, button: str, answer: str = "#confirm-yes") -> None:
    """Click ``button``, wait for the confirmation, answer it (Yes by default), wait for it to go."""
    app = pilot.app
    await click(pilot, button)
    await until(pilot, lambda: isinstance(app.screen, ConfirmScreen) and placed(app, answer), 10,
                f"the confirmation of {button}")
    await click(pilot, answer)
    await until(pilot, lambda: not isinstance(app.screen, ConfirmScreen), 10, "the confirmation answered")


@pytest.fixture
def vehicle(tmp_path):
    with VehicleProcess(tmp_path, pacing=("--speedup", SPEEDUP), client=False, params=PARAMS) as process:
        yield process


@pytest.fixture
def sticks_vehicle(tmp_path):
    with VehicleProcess(tmp_path, pacing=("--speedup", STICKS_SPEEDUP), client=False, params=STICKS_PARAMS) as process:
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
        await until(pilot, lambda: "▶ 1 quadrotor ArduPilot" in vehicles_shown(app)[0], 10,
                    "the vehicle in the connection panel")

        # A mode change waits for the confirmation, then for the heartbeat.  No: nothing asked (pending_mode is
        # set as the request goes out).
        await confirm(pilot, "#mode-GUIDED", "#confirm-no")
        assert state.mode == "STABILIZE" and app.pending_mode is None
        await confirm(pilot, "#mode-GUIDED")
        await until(pilot, lambda: "GUIDED" in shown(app, "#current-mode") and app.pending_mode is None, 30,
                    "GUIDED shown from the heartbeat")

        # Four waypoints by clicking the map around home (2 m per cell east, 4 m per row north).
        map_widget = app.screen.query_one("#map")
        centre_x, centre_y = map_widget.size.width // 2, (map_widget.size.height - 1) // 2
        for dx, dy in ((4, -2), (4, 2), (-4, 2), (-4, -2)):
            await click(pilot, "#map", offset=(centre_x + dx, centre_y + dy))
        await until(pilot, lambda: len(app.waypoints) == 4, 10, "four waypoints")
        assert all(abs(w.lat_deg - state.home_lat_deg) < 2e-4 and abs(w.lon_deg - state.home_lon_deg) < 2e-4
                   for w in app.waypoints)
        await until(pilot, lambda: "4" in str(map_widget.render()), 10, "the fourth waypoint's label drawn")

        await click(pilot, "#mission-upload")
        await until(pilot, lambda: app.screen.query_one("#mission-progress").percentage == 1.0, 60,
                    "upload progress complete")
        await until(pilot, lambda: finished(app, "mission"), 30, "the upload's MISSION_ACK")
        assert app.errors == []
        stored = await app.vehicle.download_mission()
        assert [(round(w.lat_deg, 6), round(w.lon_deg, 6), w.alt_m) for w in stored] == \
            [(round(w.lat_deg, 6), round(w.lon_deg, 6), w.alt_m) for w in app.waypoints]

        # Armed last: on the ground an armed vehicle that does not take off disarms by itself.
        await until(pilot, lambda: "disarmed" in shown(app, "#status-lines"), 10, "disarmed shown")
        await ready_to_arm(app)
        await confirm(pilot, "#arm")
        await until(pilot, lambda: state.armed and "ARMED" in shown(app, "#status-lines"), 30, "armed")
        await confirm(pilot, "#mission-start")
        await until(pilot, lambda: state.mode == "AUTO", 30, "AUTO")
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
        await until(pilot, lambda: "RTL" in shown(app, "#current-mode"), 30, "RTL shown")
        await until(pilot, lambda: not state.armed and state.landed_state == 1, 120, "landed and disarmed")
        assert abs(state.alt_rel_m) < 0.5
        assert app.errors == []


async def test_refused_command_shows_the_vehicle_reason(vehicle):
    app = GcsApp(f"udpin:127.0.0.1:{vehicle.port}")
    async with app.run_test(size=SIZE) as pilot:
        await until(pilot, lambda: app.connection.connected(), 60, "connected")
        await confirm(pilot, "#mode-RTL")  # on the ground: nothing to return from
        await until(pilot, lambda: app.errors, 30, "a refusal")
        assert app.errors[0].startswith("DO_SET_MODE refused (DENIED): ")
        assert "landed" in app.errors[0]  # the vehicle's own words, from its STATUSTEXT
        assert app.pending_mode is None  # reset with the refusal
        await until(pilot, lambda: "requested" not in shown(app, "#current-mode"), 10, "the request no longer shown")
        assert "STABILIZE" in shown(app, "#current-mode")


async def test_invalid_waypoint_is_refused_inline_and_nothing_is_sent(vehicle):
    app = GcsApp(f"udpin:127.0.0.1:{vehicle.port}")
    async with app.run_test(size=SIZE) as pilot:
        await until(pilot, lambda: app.connection.connected(), 60, "connected")
        panel = app.screen.query_one("#waypoints")
        for field, value in (("#wp-lat", "95"), ("#wp-lon", "-76.5"), ("#wp-alt", "10"), ("#wp-hold", "0")):
            app.screen.query_one(field).value = value
        await click(pilot, "#wp-add")
        await until(pilot, lambda: "lat: 95 outside -90..90 deg" in shown(app, "#wp-error"), 10, "the refusal")
        assert panel.waypoints == []
        assert app.screen.query_one("#wp-lat").has_class("-invalid")
        await click(pilot, "#mission-upload")
        await until(pilot, lambda: "nothing to upload" in shown(app, "#wp-error"), 10, "nothing to upload")
        assert await app.vehicle.download_mission() == []


async def test_edit_a_parameter_and_read_it_back(vehicle, tmp_path):
    metadata_path = tmp_path / "parameter.json"  # the component metadata: ranges, units and defaults
    subprocess.run([sys.executable, "-m", "fcd", "params-metadata", "--format", "component", "--out",
                    str(metadata_path)], check=True)
    app = GcsApp(f"udpin:127.0.0.1:{vehicle.port}", metadata=load_metadata(metadata_path))
    async with app.run_test(size=SIZE) as pilot:
        await until(pilot, lambda: app.connection.connected(), 60, "connected")
        await pilot.press("f2")
        await until(pilot, lambda: isinstance(app.screen, ParamsScreen), 10, "the Parameters screen")
        await click(pilot, "#params-download")
        table = app.screen.query_one("#params-table")
        await until(pilot, lambda: table.row_count > 100, 60, "parameters downloaded")  # drawn once all came
        assert app.screen.query_one("#params-progress").percentage == 1.0

        async def select(name: str) -> None:
            """Filter the table down to ``name``, selected: its value in the editor (typed over after this)."""
            app.screen.query_one("#params-filter").value = name
            await until(pilot, lambda: table.row_count == 1 and shown(app, "#params-selected").startswith(name), 10,
                        f"{name} alone in the table, selected")
            await pilot.pause()  # the selection's events handled: nothing rewrites the editor after this

        await select("WPNAV_SPEED")
        assert "cm/s" in str(table.get_row_at(0)) and "10..2000" in str(table.get_row_at(0))

        editor = app.screen.query_one("#params-value")
        editor.value = "5000"  # outside the metadata's 10..2000 cm/s: refused here, nothing sent
        await click(pilot, "#params-set")
        await until(pilot, lambda: "not sent: WPNAV_SPEED 5000 outside 10..2000 cm/s" in shown(app, "#params-result"),
                    10, "refused before sending")

        editor.value = "350"
        await click(pilot, "#params-set")
        await until(pilot, lambda: "WPNAV_SPEED = 350 (read back)" in shown(app, "#params-result"), 30, "read back")
        assert "350*" in str(table.get_row_at(0))  # differs from the default, marked

        again = await app.vehicle.params.download()
        assert again["WPNAV_SPEED"].value == 350.0

        # A value the vehicle itself refuses comes back unchanged, with the vehicle's reason.
        await select("FRAME_CLASS")
        editor.value = "2"
        await click(pilot, "#params-set")
        await until(pilot, lambda: "refused" in shown(app, "#params-result"), 30, "the vehicle's refusal")
        assert "FRAME_CLASS = 2 refused, still 1: FRAME_CLASS is read-only" in shown(app, "#params-result")


async def test_link_loss_banner_and_recovery(vehicle):
    app = GcsApp(f"udpin:127.0.0.1:{vehicle.port}")
    async with app.run_test(size=SIZE) as pilot:
        link = app.connection
        await until(pilot, lambda: link.connected(), 60, "connected")
        banner = app.screen.query_one(LinkBanner)
        assert not banner.display
        await asyncio.to_thread(vehicle.stop)  # off the event loop: the app goes on as it would
        await until(pilot, lambda: banner.display, 30, "the banner")
        # Never before the rule allows: 3 s without a heartbeat on the app's own clock.  That it shows right
        # then is tested at a frozen clock in test_gcs_snapshots.py: here the heartbeats and refreshes are real time.
        assert link.state.heartbeat_age_s(app.clock()) > link.heartbeat_timeout_s
        assert "LINK LOST: no heartbeat from system 1" in shown(app, "#banner")
        vehicle.start()
        await until(pilot, lambda: not banner.display and link.connected(), 60, "recovered")
        before = link.state.messages_received
        await until(pilot, lambda: link.state.messages_received > before + 20, 30, "telemetry again")
        await until(pilot, lambda: "STABILIZE" in shown(app, "#current-mode"), 10, "the mode again")

        await click(pilot, "#disconnect")  # a chosen disconnection is no link loss
        await until(pilot, lambda: shown(app, "#link-state") == "disconnected", 10, "disconnected")
        await until(pilot, lambda: link.state.heartbeat_age_s(app.clock()) > link.heartbeat_timeout_s, 30,
                    "past the heartbeat timeout")
        app.refresh_from_vehicle()  # a refresh after the timeout, whatever its timer did meanwhile
        assert not banner.display
        await click(pilot, "#connect")
        await until(pilot, lambda: app.connection.connected(), 30, "connected again")


async def test_keyboard_sticks_fly_alt_hold(sticks_vehicle):
    app = GcsApp(f"udpin:127.0.0.1:{sticks_vehicle.port}")
    async with app.run_test(size=SIZE) as pilot:
        state = app.connection.state
        await until(pilot, lambda: app.connection.connected() and state.fix_type >= 3, 60, "connected")
        await confirm(pilot, "#mode-ALT_HOLD")
        await until(pilot, lambda: state.mode == "ALT_HOLD", 30, "ALT_HOLD")
        await pilot.pause(0.5)  # room for a stray send (a slow machine can hide one, never invent one)
        assert app.vehicle.manual_controls_sent == 0  # nothing until the pilot turns the sticks on
        await pilot.press("f5")
        await until(pilot, lambda: "T0.5" in shown(app, "#status-lines"), 10, "sticks shown")
        await ready_to_arm(app)
        await confirm(pilot, "#arm")
        await until(pilot, lambda: state.armed, 30, "armed")
        for _ in range(3):
            await pilot.press("i")  # throttle 0.8: climb
        await until(pilot, lambda: state.alt_rel_m > 3.0, 60, "climbing on the throttle stick")
        for _ in range(3):
            await pilot.press("k")  # back to mid stick: hold the altitude
        sent = app.vehicle.manual_controls_sent
        await until(pilot, lambda: app.vehicle.manual_controls_sent > sent, 10, "still streaming while enabled")

        # The hold, in the vehicle's own time: from the climb's end, HOLD_S of GLOBAL_POSITION_INT.
        with app.connection.subscribe("GLOBAL_POSITION_INT") as positions:
            settled = await positions.first(lambda m: abs(m.vz) < 30, 30.0)  # below 0.3 m/s: the climb braked
            assert settled is not None, "the climb never stopped at mid stick"
            worst_mm = 0
            while (m := await positions.get(30.0)).time_boot_ms < settled.time_boot_ms + HOLD_S * 1000:
                worst_mm = max(worst_mm, abs(m.relative_alt - settled.relative_alt))
        assert worst_mm < 1500, worst_mm
        assert state.landed_state == M.MAV_LANDED_STATE_IN_AIR
        for _ in range(6):
            await pilot.press("k")  # throttle 0.2: down to the ground
        await until(pilot, lambda: state.landed_state == M.MAV_LANDED_STATE_ON_GROUND, 60, "landed on the stick")
        assert state.mode == "ALT_HOLD" and state.armed
        assert not [line.text for line in state.console if "failsafe" in line.text]

        await pilot.press("f5")
        await pilot.pause()  # a send already posted by the timer is handled
        stopped = app.vehicle.manual_controls_sent
        await pilot.pause(0.5)  # ten sends' worth at 20 Hz
        assert app.vehicle.manual_controls_sent == stopped


async def test_pick_the_vehicle_flown_in_the_connection_panel(two_vehicles):
    one, _, observer_port = two_vehicles
    observer = mavutil.mavlink_connection(f"udpin:127.0.0.1:{observer_port}")  # hears system 1 only
    app = GcsApp(f"udpin:127.0.0.1:{one.port}", target_system=1)  # as gcs-tui --sysid 1
    try:
        async with app.run_test(size=SIZE) as pilot:
            link = app.connection
            await until(pilot, lambda: sorted(link.vehicles) == [1, 2] and link.connected(), 60, "both heard")
            await until(pilot, lambda: [line[:3] for line in vehicles_shown(app)] == ["▶ 1", "  2"], 10,
                        "both listed, system 1 flown")

            await click(pilot, "#vehicles-heard", offset=(4, 1))  # the second line: system 2
            await until(pilot, lambda: link.target_system == 2, 10, "system 2 selected")
            assert link.state.system_id == 2
            await until(pilot, lambda: link.connected() and link.state.mode == "STABILIZE", 30,
                        "system 2's own heartbeat")
            await until(pilot, lambda: [line[:3] for line in vehicles_shown(app)] == ["  1", "▶ 2"], 10,
                        "system 2 marked as flown")

            await confirm(pilot, "#mode-ALT_HOLD")
            await until(pilot, lambda: "ALT_HOLD" in shown(app, "#current-mode") and app.pending_mode is None, 30,
                        "ALT_HOLD shown from system 2's heartbeat")
            assert app.errors == []
            assert link.state.system_id == 2 and link.state.mode == "ALT_HOLD"

            # System 1 never took it: its heartbeats, heard apart from the app, still say STABILIZE.
            while observer.recv_match(blocking=False) is not None:
                pass
            heard_after = []
            deadline = time.monotonic() + 30.0
            while len(heard_after) < 2 and time.monotonic() < deadline:
                m = observer.recv_match(type="HEARTBEAT", blocking=False)
                if m is not None and m.get_srcSystem() == 1:
                    heard_after.append(m.custom_mode)
                await pilot.pause(0.05)
            assert heard_after == [0, 0]  # STABILIZE

            # And back: system 1's state starts afresh, from its own messages.
            await click(pilot, "#vehicles-heard", offset=(4, 0))
            await until(pilot, lambda: link.target_system == 1 and link.connected(), 30, "system 1 again")
            await until(pilot, lambda: "STABILIZE" in shown(app, "#current-mode"), 10, "system 1's mode")
            assert app.errors == []
    finally:
        observer.close()
