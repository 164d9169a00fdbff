"""gcs-tui's pure parts: the state fold, the map, waypoints, parameter checks, sticks, button sequences,
and the choice of the vehicle flown among those heard."""

from __future__ import annotations

import asyncio
import json
import math
import os
import subprocess
import sys

import pytest

os.environ.setdefault("MAVLINK20", "1")
from pymavlink.dialects.v20 import ardupilotmega as mavlink  # noqa: E402

from gcs_tui.history import TelemetryHistory  # noqa: E402
from gcs_tui.input.gamepad import ButtonSequences, axis_value  # noqa: E402
from gcs_tui.input.sticks import Sticks  # noqa: E402
from gcs_tui.link.connection import MavlinkConnection, parse_address  # noqa: E402
from gcs_tui.link.errors import LinkError, MissionError, VehicleNotHeard  # noqa: E402
from gcs_tui.link.mission import Waypoint, WaypointError, mission_items, validate_waypoint, waypoints_of  # noqa: E402
from gcs_tui.link.params import ParamEntry, ParamInfo, check_param_value, load_metadata  # noqa: E402
from gcs_tui.link.state import LinkQuality, VehicleState  # noqa: E402
from gcs_tui.link.vehicle import Vehicle  # noqa: E402
from gcs_tui.map.canvas import HEADING_ARROWS, MapLayers, MapView, ZOOM_RANGE_M  # noqa: E402
from gcs_tui.map.local_frame import LocalFrame  # noqa: E402

pytestmark = pytest.mark.unit

M = mavlink


def decoded(message, seq: int = 0, system_id: int = 1):
    mav = mavlink.MAVLink(None, srcSystem=system_id, srcComponent=1)
    mav.seq = seq
    return mav.decode(bytearray(message.pack(mav)))


def heartbeat(system_id: int, custom_mode: int, seq: int = 0):
    """A quadrotor's HEARTBEAT from ``system_id`` in ``custom_mode``, as the reader thread hands it on."""
    return decoded(M.MAVLink_heartbeat_message(M.MAV_TYPE_QUADROTOR, M.MAV_AUTOPILOT_ARDUPILOTMEGA,
                                               M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, custom_mode,
                                               M.MAV_STATE_STANDBY, 3), seq, system_id)


def test_state_converts_mavlink_units():
    s = VehicleState()
    s.update(decoded(M.MAVLink_heartbeat_message(2, 3, M.MAV_MODE_FLAG_SAFETY_ARMED, 5, 4, 3)), 10.0)
    s.update(decoded(M.MAVLink_global_position_int_message(0, 33752000, -765335000, 1012500, 12500, 150, -60, 20,
                                                           9000)), 10.1)
    s.update(decoded(M.MAVLink_battery_status_message(1, 0, 0, 0, [3950] + [65535] * 9, -1, -1, -1, 88)), 10.2)
    s.update(decoded(M.MAVLink_gps_raw_int_message(0, 3, 0, 0, 0, 65535, 0, 0, 0, 255)), 10.3)
    assert s.armed and s.mode == "LOITER" and s.heartbeat_age_s(12.0) == pytest.approx(2.0)
    assert (s.lat_deg, s.lon_deg, s.alt_amsl_m, s.alt_rel_m) == pytest.approx((3.3752, -76.5335, 1012.5, 12.5))
    assert s.velocity_ned_mps == pytest.approx((1.5, -0.6, 0.2)) and s.heading_deg == pytest.approx(90.0)
    assert s.battery(1) == pytest.approx((3.95, 88.0)) and all(map(math.isnan, s.battery(0)))
    assert s.satellites is None and math.isnan(s.hdop)  # 255 / 65535: unknown, not 255 satellites


def test_link_quality_counts_sequence_gaps_and_forgets_old_packets():
    q = LinkQuality(window_s=5.0)
    for i, seq in enumerate([250, 251, 252, 253, 254, 255, 0, 3]):  # wraps at 255, then 1 and 2 lost
        q.packet(seq, i * 0.1)
    assert q.percent(0.8) == pytest.approx(100 * 8 / 10)
    assert q.percent(100.0) is None  # nothing heard in the window


def test_local_frame_round_trip_a_kilometre_out():
    frame = LocalFrame(3.3752, -76.5335)
    lat, lon = frame.to_latlon(800.0, -600.0)
    assert frame.to_en(lat, lon) == pytest.approx((800.0, -600.0), abs=1e-6)
    # One arc-second of latitude is about 30.7 m near the equator.
    assert frame.to_en(3.3752 + 1 / 3600, -76.5335)[1] == pytest.approx(30.7, abs=0.2)


def test_map_click_lands_where_the_point_is_drawn():
    view = MapView(60, 20, metres_per_cell=2.0)
    view.pan(3, -2)
    for en in [(10.0, 20.0), (-33.0, 5.0), (0.0, 0.0)]:
        column, row = view.cell_of(en)
        back = view.en_of(math.floor(column), math.floor(row))
        assert abs(back[0] - en[0]) <= view.metres_per_cell / 2 and abs(back[1] - en[1]) <= view.metres_per_row / 2


def test_map_draws_home_vehicle_heading_waypoints_and_path():
    view = MapView(40, 12, metres_per_cell=1.0)
    layers = MapLayers(home_en=(0, 0), vehicle_en=(5, 4), heading_deg=90.0, waypoints_en=[(10, 0), (10, 10)],
                       current_waypoint=1)
    text = "\n".join("".join(c for c, _ in row) for row in view.render(layers))
    assert "H" in text and "1" in text and "2" in text and HEADING_ARROWS[2] in text  # east: →
    assert any(0x2800 < ord(c) <= 0x28FF for c in text)  # the path in Braille dots
    styles = {style for row in view.render(layers) for c, style in row if c == "2"}
    assert styles == {"bold black on magenta"}  # the current waypoint stands out


def test_map_zoom_stays_within_its_limits():
    view = MapView()
    for _ in range(100):
        view.zoom(0.5)
    assert view.metres_per_cell == ZOOM_RANGE_M[0]
    for _ in range(100):
        view.zoom(2.0)
    assert view.metres_per_cell == ZOOM_RANGE_M[1]
    assert view.scale_bar().endswith(" m")


@pytest.mark.parametrize("fields, field", [(("x", 0, 10), "lat"), ((0, 181, 10), "lon"), ((0, 0, 0.5), "alt"),
                                           ((0, 0, 10, -1), "hold"), ((0, 0, "nan"), "alt")])
def test_invalid_waypoint_names_the_field(fields, field):
    with pytest.raises(WaypointError) as refused:
        validate_waypoint(*fields)
    assert refused.value.field == field


def test_mission_items_home_takeoff_then_waypoints_and_back():
    mav = mavlink.MAVLink(None, srcSystem=255)
    waypoints = [Waypoint(3.3753, -76.5334, 12.0, 2.0), Waypoint(3.3751, -76.5336, 8.0)]
    items = mission_items(mav, 1, waypoints, (3.3752, -76.5335))
    assert [m.seq for m in items] == [0, 1, 2, 3]
    assert [m.command for m in items] == [M.MAV_CMD_NAV_WAYPOINT, M.MAV_CMD_NAV_TAKEOFF, M.MAV_CMD_NAV_WAYPOINT,
                                          M.MAV_CMD_NAV_WAYPOINT]
    assert items[0].frame == M.MAV_FRAME_GLOBAL_INT and items[0].x == 33752000
    assert items[1].z == 12.0 and items[2].frame == M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT
    assert waypoints_of(items) == [Waypoint(3.3753, -76.5334, 12.0, 2.0), Waypoint(3.3751, -76.5336, 8.0, 0.0)]
    with pytest.raises(MissionError):
        mission_items(mav, 1, [], (0.0, 0.0))


def test_parameter_checks_type_and_metadata_range():
    integer = ParamEntry("FS_GCS_ENABLE", 1.0, M.MAV_PARAM_TYPE_INT8, 0)
    real = ParamEntry("WPNAV_SPEED", 100.0, M.MAV_PARAM_TYPE_REAL32, 1)
    assert check_param_value(integer, "5") == 5.0
    for text, rule in (("200", "outside -128..127"), ("x", "not a number"), ("inf", "not a finite number")):
        with pytest.raises(ValueError, match=rule):
            check_param_value(integer, text)
    assert check_param_value(real, "1e9") == 1e9  # no metadata: the vehicle judges the range
    with pytest.raises(ValueError, match="outside 10..2000 cm/s"):
        check_param_value(real, "1e9", ParamInfo(10.0, 2000.0, 100.0, "cm/s"))


@pytest.mark.e2e
def test_metadata_from_fcd_and_bad_files(tmp_path):
    path, component = tmp_path / "pdef.json", tmp_path / "parameter.json"
    subprocess.run([sys.executable, "-m", "fcd", "params-metadata", "--out", str(path)], check=True)
    subprocess.run([sys.executable, "-m", "fcd", "params-metadata", "--format", "component", "--out", str(component)],
                   check=True)
    metadata = load_metadata(path)
    assert metadata["WPNAV_SPEED"].units == "cm/s" and metadata["WPNAV_SPEED"].high == 2000.0
    assert metadata["RTL_ALT"].default is None  # ArduPilot's layout documents no defaults
    with_defaults = load_metadata(component)
    assert with_defaults["WPNAV_SPEED"] == ParamInfo(10.0, 2000.0, 100.0, "cm/s", metadata["WPNAV_SPEED"].description)
    assert with_defaults["RTL_ALT"].default == 1500.0  # ArduCopter's cm on the wire
    (tmp_path / "bad.json").write_text("[1, 2")
    with pytest.raises(LinkError, match="bad.json"):
        load_metadata(tmp_path / "bad.json")
    (tmp_path / "range.json").write_text(json.dumps({"g": {"X": {"Range": {"low": "a", "high": 1}}}}))
    with pytest.raises(LinkError, match="X has a non-numeric range"):
        load_metadata(tmp_path / "range.json")


def test_sticks_clamp_and_centre():
    s = Sticks()
    for _ in range(30):
        s.press("w")
        s.press("k")
        s.press("a")
    assert s.axes() == (1.0, -1.0, 0.0, 0.0)
    assert not s.press("x")
    s.centre()
    assert s.axes() == (0.0, 0.0, 0.0, 0.0)


def test_button_sequences_need_the_guard_and_the_window():
    b = ButtonSequences()
    assert b.press("BTN_SOUTH", 0.0) is None
    assert b.press("BTN_SELECT", 1.0) is None and b.press("BTN_NORTH", 1.5) == "mode:LOITER"
    assert b.press("BTN_NORTH", 1.6) is None  # the guard is used up
    assert b.press("BTN_SELECT", 2.0) is None and b.press("BTN_START", 2.1) == "connect"
    assert axis_value(100, -32768, 32767) == 0.0 and axis_value(-16384, -32768, 32767) == pytest.approx(-0.5, 1e-3)


@pytest.mark.parametrize("address", ["udp:1.2.3.4:1", "tcp:localhost", "serial:/dev/ttyUSB0", "udpin:h:70000"])
def test_bad_link_strings_are_refused(address):
    with pytest.raises(LinkError, match=address.split(":")[0]):
        parse_address(address)


@pytest.mark.e2e
def test_cli_refuses_bad_arguments_with_status_2(tmp_path):
    for args, problem in ((["--connect", "bogus:1"], "the link must start with"),
                          (["--sysid", "0"], "a system id is 1..255"),
                          (["--param-metadata", str(tmp_path / "none.json")], "none.json")):
        result = subprocess.run([sys.executable, "-m", "gcs_tui.app", *args], capture_output=True, text=True,
                                timeout=60)
        assert result.returncode == 2
        assert result.stderr.count("\n") == 1 and problem in result.stderr


async def test_selecting_another_vehicle_switches_the_target_and_starts_its_state_afresh():
    # No port: the reader thread's hand-over (_dispatch) is fed directly, at a fixed clock.
    link = MavlinkConnection("udpin:127.0.0.1:14550", clock=lambda: 10.0)
    link._dispatch(heartbeat(1, 0))  # STABILIZE
    link._dispatch(heartbeat(2, 5))  # LOITER
    link._dispatch(decoded(M.MAVLink_statustext_message(M.MAV_SEVERITY_INFO, b"one: ready"), 1, system_id=1))
    assert link.target_system == 1 and link.state.mode == "STABILIZE" and sorted(link.vehicles) == [1, 2]
    assert [line.text for line in link.state.console] == ["one: ready"]

    with link.subscribe("HEARTBEAT") as heartbeats:
        link._dispatch(heartbeat(1, 0, seq=2))  # waiting in the subscription when the target changes
        assert link.select(2) is True
        assert link.target_system == 2
        fresh = link.state
        assert fresh.system_id == 2 and fresh.heartbeat_s is None and fresh.mode == "-"
        assert not fresh.console and fresh.messages_received == 0 and fresh.link.percent(10.0) is None

        link._dispatch(heartbeat(1, 2, seq=3))  # vehicle 1 goes on talking: no longer ours
        link._dispatch(heartbeat(2, 5, seq=1))
        delivered = await heartbeats.get(0.1)
        assert (delivered.get_srcSystem(), delivered.custom_mode) == (2, 5)
        with pytest.raises(asyncio.TimeoutError):
            await heartbeats.get(0.05)  # nothing of vehicle 1, neither queued before nor sent after
    assert link.state is fresh and fresh.mode == "LOITER" and fresh.messages_received == 1

    assert link.select(2) is False  # the vehicle flown already: nothing changes
    assert link.state is fresh and fresh.mode == "LOITER"

    with pytest.raises(VehicleNotHeard) as refused:
        link.select(7)
    assert (refused.value.system_id, refused.value.heard) == (7, (1, 2))
    assert str(refused.value) == "system 7 not heard on this link (heard: 1, 2)"
    assert link.target_system == 2 and link.state is fresh


def test_selecting_another_vehicle_shows_its_own_parameters_never_the_old_ones():
    link = MavlinkConnection("udpin:127.0.0.1:14550", clock=lambda: 10.0)
    vehicle = Vehicle(link)
    link._dispatch(heartbeat(1, 0))
    link._dispatch(heartbeat(2, 0))
    vehicle.params.table = {"ANGLE_MAX": ParamEntry("ANGLE_MAX", 20.0, M.MAV_PARAM_TYPE_REAL32, 0)}
    assert vehicle.select(2) is True  # the port is closed: the requests for its heartbeat are skipped
    assert vehicle.params.table == {}  # vehicle 2's are not downloaded yet
    with pytest.raises(LinkError, match="download the parameters first"):
        asyncio.run(vehicle.params.set("ANGLE_MAX", 30.0))
    assert vehicle.select(1) is True
    assert list(vehicle.params.table) == ["ANGLE_MAX"]  # vehicle 1's own, as downloaded


def test_history_starts_afresh():
    history = TelemetryHistory()
    history.sample(VehicleState(), None, 1.0)
    history.clear()
    assert len(history) == 0 and all(len(buffer) == 0 for buffer in history.series.values())
