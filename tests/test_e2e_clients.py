"""End to end with unmodified ground tools from PyPI: MAVSDK (its bundled C++ library) and MAVProxy.

Each test starts ``fcd run --sitl`` as a process on free loopback ports.  The
MAVSDK flight runs in lockstep, so the client's wall-clock heartbeats arrive
rarely in simulated time: the GCS failsafe is off for it (its own tests are in
test_daemon_failsafes.py).  MAVSDK's own transfers time out on the wall clock
(0.5 s an attempt, a command three attempts): stretched to sitl.loopback.MAVSDK_TIMEOUT_S, so that
a loaded machine's pause is not a failed command.  MAVProxy is driven by typed commands at a
person's pace, so its session runs at 3x real time, with the GCS failsafe's timeout
stretched to 60 s (20 s of wall clock) so that a loaded machine's pause is not a lost link.
"""

from __future__ import annotations

import asyncio
import contextlib
import glob
import json
import math
import subprocess
import sys
import time
from pathlib import Path

import pytest

from mavlink_helpers import BIN, MavProxy, VehicleProcess, free_udp_port, mavsdk_autopilot, mavutil

# MAVSDK is a test dependency: missing, the test fails, never skips.
from mavsdk.asyncio.plugins.action import ActionAsync  # noqa: E402
from mavsdk.asyncio.plugins.mission_raw import MissionRawAsync  # noqa: E402
from mavsdk.asyncio.plugins.param import ParamAsync  # noqa: E402
from mavsdk.asyncio.plugins.telemetry import TelemetryAsync  # noqa: E402
from mavsdk.plugins.mission_raw import MissionItem  # noqa: E402

pytestmark = pytest.mark.e2e

M = mavutil.mavlink
#: How long an answer is waited for [s]: only a hang takes this long, a loaded machine does not.
ANSWER_S = 30.0
#: An armed vehicle left on the ground disarms after DISARM_DELAY simulated seconds, in lockstep a second or two of
#: wall clock: at its longest, a client's take-off after arming still finds it armed on a loaded machine.
DISARM_DELAY_S = 127.0


async def _until(stream, condition, timeout_s):
    async def wait():
        async for value in stream:
            if condition(value):
                return value
    return await asyncio.wait_for(wait(), timeout_s)


def _item(seq, frame, command, x=0, y=0, z=0.0):
    return MissionItem(seq, frame, command, 1 if seq == 0 else 0, 1, 0.0, 0.0, 0.0, 0.0, x, y, z, 0)


async def _fly_mission(mission, items) -> list[int]:
    """Upload ``items``, start the mission and return its progress until the last item."""
    await mission.upload_mission(items)
    await mission.start_mission()
    progress = []
    async for step in mission.subscribe_mission_progress():
        progress.append(step.current)
        if step.current == step.total:
            break
    return progress


@contextlib.asynccontextmanager
async def _armable_autopilot(port: int):
    """MAVSDK on ``port`` as a ground station: (telemetry, action, mission_raw, param, home) once armable."""
    async with mavsdk_autopilot(port) as system:
        telemetry = TelemetryAsync(system)
        await _until(telemetry.subscribe_health(),
                     lambda h: h.is_global_position_ok and h.is_home_position_ok and h.is_armable, 60)
        yield telemetry, ActionAsync(system), MissionRawAsync(system), ParamAsync(system), await telemetry.home()


async def _mavsdk_flight(port: int, vehicle: VehicleProcess) -> dict:
    report = {}
    async with _armable_autopilot(port) as (telemetry, action, mission, param, home):
        await action.arm()
        await action.set_takeoff_altitude(5.0)
        await action.takeoff()
        await _until(telemetry.subscribe_position(), lambda p: p.relative_altitude_m > 4.7, 60)
        lat, lon = home.latitude_deg + 0.0001, home.longitude_deg  # 11 m north
        await action.goto_location(lat, lon, home.absolute_altitude_m + 6.0, 0.0)
        await _until(telemetry.subscribe_position(),
                     lambda p: abs(p.latitude_deg - lat) < 3e-6 and abs(p.relative_altitude_m - 6.0) < 0.5, 90)

        h = (int(round(home.latitude_deg * 1e7)), int(round(home.longitude_deg * 1e7)))
        items = [_item(0, 0, 16, *h), _item(1, 6, 22, z=5.0)]
        for i, (dn, de) in enumerate([(150, 150), (150, -150), (-150, -150), (-150, 150)]):  # a 33 m square
            items.append(_item(2 + i, 6, 16, h[0] + dn, h[1] + de, 5.0))
        items.append(_item(6, 2, 20))
        progress = await _fly_mission(mission, items)
        await _until(telemetry.subscribe_in_air(), lambda flying: not flying, 180)
        await _until(telemetry.subscribe_armed(), lambda armed: not armed, 60)
        report["progress"] = progress
        report["sent"] = items
        report["downloaded"] = await mission.download_mission()

        await param.set_param_float("WPNAV_SPEED", 150.0)
        report["WPNAV_SPEED"] = await param.get_param_float("WPNAV_SPEED")
        report["FRAME_CLASS"] = await param.get_param_int("FRAME_CLASS")

        # return_to_launch from Loiter, in the air again.  MAVSDK 4 has no Loiter (its hold() is
        # ArduCopter's Brake, which its arm() also asks for outside Stabilize and Guided): a second
        # ground station (pymavlink) switches modes, as a pilot would.
        assert vehicle.command(M.MAV_CMD_DO_SET_MODE, 1, 4) == 0  # Guided (RTL does not allow arming)
        await _until(telemetry.subscribe_flight_mode(), lambda m: m.name != "RETURN_TO_LAUNCH", ANSWER_S)
        await action.arm()
        await action.takeoff()
        await _until(telemetry.subscribe_position(), lambda p: p.relative_altitude_m > 4.0, 60)
        await action.hold()
        await _until(telemetry.subscribe_flight_mode(), lambda m: m.name == "HOLD", ANSWER_S)
        assert vehicle.command(M.MAV_CMD_DO_SET_MODE, 1, 5) == 0
        assert vehicle.recv("HEARTBEAT", lambda m: m.custom_mode == 5, ANSWER_S) is not None
        await action.return_to_launch()
        await _until(telemetry.subscribe_flight_mode(), lambda m: m.name == "RETURN_TO_LAUNCH", ANSWER_S)
        await _until(telemetry.subscribe_armed(), lambda armed: not armed, 180)
    return report


def test_mavsdk_flies_takeoff_goto_mission_and_rtl(tmp_path):
    port = free_udp_port()
    with VehicleProcess(tmp_path, extra_links=[f"udpout:127.0.0.1:{port}"],
                        params={"FS_GCS_ENABLE": 0, "DISARM_DELAY": DISARM_DELAY_S}) as vehicle:
        report = asyncio.run(asyncio.wait_for(_mavsdk_flight(port, vehicle), 600))
    assert report["progress"][-1] == len(report["sent"]) and sorted(set(report["progress"])) == report["progress"]
    downloaded = report["downloaded"]
    assert len(downloaded) == len(report["sent"])
    for sent, got in zip(report["sent"][1:], downloaded[1:]):  # item 0 comes back as the vehicle's home
        assert (got.seq, got.command, got.x, got.y) == (sent.seq, sent.command, sent.x, sent.y)
        assert got.z == pytest.approx(sent.z)
    assert (downloaded[0].x, downloaded[0].y) == (report["sent"][0].x, report["sent"][0].y)
    assert report["WPNAV_SPEED"] == 150.0 and report["FRAME_CLASS"] == 1

    logs = sorted(glob.glob(str(tmp_path / "logs" / "*.tlog")))
    assert logs, "no flight log"
    dump = subprocess.run([sys.executable, str(BIN / "mavlogdump.py"), "--types", "HEARTBEAT,ATTITUDE", logs[0]],
                          capture_output=True, text=True, timeout=120)
    assert dump.returncode == 0 and "ATTITUDE" in dump.stdout and "HEARTBEAT" in dump.stdout


def _mavproxy_takeoff(proxy: MavProxy, vehicle: VehicleProcess, at: int) -> int:
    """Guided, armed once ready, 5 m up, typed into MAVProxy; returns the console index after it."""
    proxy.type("mode GUIDED")
    at = proxy.expect("Mode GUIDED", since=at)
    assert vehicle.recv("SYS_STATUS", lambda m: m.onboard_control_sensors_health
                        & M.MAV_SYS_STATUS_PREARM_CHECK, ANSWER_S) is not None  # ready to arm
    proxy.type("arm throttle")
    at = proxy.expect("ARMED", since=at)
    proxy.type("takeoff 5")
    at = proxy.expect("NAV_TAKEOFF: ACCEPTED", since=at)
    assert vehicle.recv("GLOBAL_POSITION_INT", lambda m: m.relative_alt > 4000, 60.0) is not None
    return at


def test_mavproxy_scripted_session_with_signing(tmp_path):
    port = free_udp_port()
    signing = f'[signing]\nkey_path = "{tmp_path / "signing.key"}"\nrequire = true\n'
    (tmp_path / "mavproxy").mkdir()
    waypoints = tmp_path / "square.txt"
    params = {"FS_GCS_TIMEOUT": 60.0, "DISARM_DELAY": DISARM_DELAY_S}
    with VehicleProcess(tmp_path, extra_links=[f"udpout:127.0.0.1:{port}"], extra_config=signing,
                        pacing=("--speedup", "3"), params=params) as vehicle:
        here = vehicle.recv("GLOBAL_POSITION_INT", timeout=ANSWER_S)
        lat, lon = here.lat * 1e-7, here.lon * 1e-7
        rows = [(0, 1, 0, 16, lat, lon, 0.0), (1, 0, 3, 22, 0.0, 0.0, 5.0),
                (2, 0, 3, 16, lat + 0.0001, lon, 5.0), (3, 0, 3, 16, lat + 0.0001, lon + 0.0001, 5.0),
                (4, 0, 3, 20, 0.0, 0.0, 0.0)]
        waypoints.write_text("QGC WPL 110\n" + "".join(
            f"{seq}\t{current}\t{frame}\t{command}\t0\t0\t0\t0\t{x:.8f}\t{y:.8f}\t{z:.2f}\t1\n"
            for seq, current, frame, command, x, y, z in rows))
        proxy = MavProxy(port, tmp_path / "mavproxy")
        try:
            at = proxy.expect("Received 1", 60)  # the parameter download (over FTP: @PARAM/param.pck)
            at = _mavproxy_takeoff(proxy, vehicle, at)
            proxy.type("mode LOITER")
            at = proxy.expect("Mode LOITER", since=at)
            proxy.type(f"wp load {waypoints}")
            at = proxy.expect("Sent all 5 waypoints", since=at)
            proxy.type("wp list")
            at = proxy.expect("Saved 5 waypoints", since=at)
            proxy.type("param set WPNAV_SPEED 200")
            deadline = time.monotonic() + ANSWER_S
            while True:  # MAVProxy shows its copy, updated when the vehicle's echo arrives: ask until it has
                proxy.type("param show WPNAV_SPEED")
                try:
                    at = proxy.expect("WPNAV_SPEED      200", 0.5, since=at)
                    break
                except AssertionError:
                    if time.monotonic() > deadline:
                        raise AssertionError("MAVProxy never showed the new WPNAV_SPEED") from None
            proxy.type("mode RTL")
            at = proxy.expect("Mode RTL", since=at)

            proxy.type("signing setup fcd-e2e-passphrase")
            at = proxy.expect("signing on", since=at)
            proxy.type("mode LOITER")  # signed now: still obeyed
            at = proxy.expect("Mode LOITER", since=at)
            vehicle.mav.command_long_send(1, 1, M.MAV_CMD_DO_SET_MODE, 0, 1, 6, 0, 0, 0, 0, 0)  # unsigned: dropped
            assert vehicle.recv("COMMAND_ACK", timeout=2.0) is None
            proxy.type("mode LAND")
            at = proxy.expect("Mode LAND", since=at)
            at = proxy.expect("DISARMED", 60, since=at)
        finally:
            proxy.close()
    assert (tmp_path / "signing.key").stat().st_mode & 0o777 == 0o600
    assert "dropped unsigned" in vehicle.log_tail()


#: What MAVProxy says about a vehicle that is not healthy (its fence, arm, link, battery and wp modules).
FALSE_ALARMS = ("fence breach", "Arming checks disabled", " fail", "unhealthy", "GPS fix lost", "battery warning",
                "Cell warning", "link 1 down", "no link")


def _write_waypoints(path: Path, rows) -> None:
    """A QGC WPL 110 file of (seq, current, frame, command, x, y, z) rows, as MAVProxy's ``wp load`` reads."""
    path.write_text("QGC WPL 110\n" + "".join(
        f"{seq}\t{current}\t{frame}\t{command}\t0\t0\t0\t0\t{x:.8f}\t{y:.8f}\t{z:.2f}\t1\n"
        for seq, current, frame, command, x, y, z in rows))


def test_mavproxy_announces_no_false_alarm_on_the_ground_or_in_a_mission(tmp_path):
    port = free_udp_port()
    (tmp_path / "mavproxy").mkdir()
    waypoints = tmp_path / "mission.txt"
    params = {"FS_GCS_TIMEOUT": 60.0, "DISARM_DELAY": DISARM_DELAY_S}
    with VehicleProcess(tmp_path, extra_links=[f"udpout:127.0.0.1:{port}"], pacing=("--speedup", "3"),
                        params=params) as vehicle:
        here = vehicle.recv("GLOBAL_POSITION_INT", timeout=ANSWER_S)
        lat, lon = here.lat * 1e-7, here.lon * 1e-7
        _write_waypoints(waypoints, [(0, 1, 0, 16, lat, lon, 0.0), (1, 0, 3, 22, 0.0, 0.0, 5.0),
                                     (2, 0, 3, 16, lat + 0.0001, lon, 5.0), (3, 0, 3, 16, lat + 0.0001, lon + 0.0001, 5.0),
                                     (4, 0, 3, 21, 0.0, 0.0, 0.0)])
        proxy = MavProxy(port, tmp_path / "mavproxy", modules=None)
        statuses = []
        try:
            at = proxy.expect("Received 1", 60)  # every parameter, ARMING_CHECK among them
            proxy.type(f"wp load {waypoints}")
            at = proxy.expect("Sent all 5 waypoints", since=at)
            time.sleep(3.0)  # on the ground, healthy: MAVProxy has had time to read a few SYS_STATUS
            at = _mavproxy_takeoff(proxy, vehicle, at)
            proxy.type("mode AUTO")
            at = proxy.expect("Mode AUTO", since=at)
            deadline = time.monotonic() + 180.0
            armed = True
            while not any("DISARMED" in line for line in proxy.lines[at:]):
                assert time.monotonic() < deadline, "the mission never landed:\n" + "".join(proxy.lines[-40:])
                m = vehicle.recv(["SYS_STATUS", "HEARTBEAT"], timeout=1.0)
                if m is not None and m.get_type() == "HEARTBEAT":
                    # The vehicle's own word: MAVProxy prints DISARMED a little later, and a disarmed
                    # vehicle's pre-arm bit rightly says whether it could arm again.
                    armed = bool(m.base_mode & mavutil.mavlink.MAV_MODE_FLAG_SAFETY_ARMED)
                elif m is not None and armed:
                    statuses.append(m)  # armed, in flight
        finally:
            proxy.close()
    console = "".join(proxy.lines)
    alarms = [line for line in proxy.lines if any(alarm in line for alarm in FALSE_ALARMS)]
    assert not alarms, console
    assert "waypoint 3" in console  # the mission was flown
    # What MAVProxy's console colours red: an enabled subsystem that is not healthy, in flight.
    assert statuses and all(m.onboard_control_sensors_enabled & ~m.onboard_control_sensors_health == 0
                            for m in statuses), [(i, hex(m.onboard_control_sensors_enabled
                                                         & ~m.onboard_control_sensors_health))
                                                     for i, m in enumerate(statuses)
                                                     if m.onboard_control_sensors_enabled
                                                     & ~m.onboard_control_sensors_health]


#: The build of issue 15's end-to-end flight: 20 % heavier than the configured thesis vehicle, its
#: centre of mass 2 cm off the motors' centre (diagonally), motors that differ by +-5 % in thrust and
#: 20..40 ms in lag. The daemon's controllers are designed for the configured vehicle.
AS_BUILT_VEHICLE = """[vehicle]
mass_kg = 1.8816
cg_offset_x_m = 0.0141
cg_offset_y_m = -0.0141
motor_thrust_scale = [1.05, 0.96, 0.95, 1.03]
motor_time_constant_s = [0.02, 0.04, 0.03, 0.025]
"""


def _metres(lat0, lon0, lat, lon):
    """(north, east) of (lat, lon) from (lat0, lon0) [m], flat earth (fine over metres)."""
    north = math.radians(lat - lat0) * 6_378_137.0
    east = math.radians(lon - lon0) * 6_378_137.0 * math.cos(math.radians(lat0))
    return north, east


def _loiter_track(vehicle: VehicleProcess, seconds: float) -> list[tuple[float, float, float, float]]:
    """(simulated time [s], north [m], east [m], altitude [m]) from GLOBAL_POSITION_INT over ``seconds``,
    north and east from the first position."""
    messages = []
    while not messages or (messages[-1].time_boot_ms - messages[0].time_boot_ms) / 1000.0 < seconds:
        m = vehicle.recv("GLOBAL_POSITION_INT", timeout=ANSWER_S)
        assert m is not None
        messages.append(m)
    lat0, lon0 = messages[0].lat * 1e-7, messages[0].lon * 1e-7
    return [(m.time_boot_ms / 1000.0, *_metres(lat0, lon0, m.lat * 1e-7, m.lon * 1e-7), m.relative_alt / 1000.0)
            for m in messages]


async def _as_built_flight(port: int, vehicle: VehicleProcess) -> dict:
    report = {}
    async with _armable_autopilot(port) as (telemetry, action, mission, param, home):
        report["hover_before"] = await param.get_param_float("MOT_THST_HOVER")
        await action.arm()
        await action.set_takeoff_altitude(5.0)
        await action.takeoff()  # Guided (ArduCopter's take-off mode)
        await _until(telemetry.subscribe_position(), lambda p: p.relative_altitude_m > 4.7, 60)
        assert vehicle.command(M.MAV_CMD_DO_SET_MODE, 1, 5) == 0  # Loiter, from a second ground station
        assert vehicle.recv("HEARTBEAT", lambda m: m.custom_mode == 5, ANSWER_S) is not None
        report["held"] = await asyncio.to_thread(_loiter_track, vehicle, 30.0)

        h = (int(round(home.latitude_deg * 1e7)), int(round(home.longitude_deg * 1e7)))
        items = [_item(0, 0, 16, *h)]
        for i, (dn, de) in enumerate([(100, 100), (100, -100), (-100, -100), (-100, 100)]):  # a 22 m square
            items.append(_item(1 + i, 6, 16, h[0] + dn, h[1] + de, 5.0))
        items.append(_item(5, 2, 20))  # RTL: home, land, disarm
        progress = await _fly_mission(mission, items)
        await _until(telemetry.subscribe_armed(), lambda armed: not armed, 240)
        end = await telemetry.position()
        report["landed_from_home_m"] = math.hypot(*_metres(home.latitude_deg, home.longitude_deg,
                                                             end.latitude_deg, end.longitude_deg))
        report["progress"] = progress
        report["hover_after"] = await param.get_param_float("MOT_THST_HOVER")
    return report


def test_mavsdk_flies_a_vehicle_as_built_heavier_off_centre_and_uneven(tmp_path):
    """Issue 15: 20 % extra mass, 2 cm CG offset, mismatched motors, flown by the designs of the configured vehicle.

    MAVSDK takes off in Guided; Loiter holds 30 s of simulated time within 1.5 m; a four-waypoint mission
    ends in RTL, which lands within 1 m of home and disarms; the hover thrust learned in flight is in the
    parameter store after the daemon has stopped.
    """
    vehicle_file = tmp_path / "as-built.toml"
    vehicle_file.write_text(AS_BUILT_VEHICLE)
    port = free_udp_port()
    with VehicleProcess(tmp_path, extra_links=[f"udpout:127.0.0.1:{port}"],
                        extra_config=f'[sitl]\nvehicle = "{vehicle_file}"\n',
                        params={"FS_GCS_ENABLE": 0, "DISARM_DELAY": DISARM_DELAY_S}) as vehicle:
        report = asyncio.run(asyncio.wait_for(_as_built_flight(port, vehicle), 600))
    held = report["held"]
    assert held[-1][0] - held[0][0] >= 30.0
    assert max(math.hypot(north, east) for _, north, east, _ in held) <= 1.5, held
    assert max(abs(alt - held[0][3]) for *_, alt in held) <= 1.5
    assert report["progress"][-1] == 6
    assert report["landed_from_home_m"] <= 1.0
    assert report["hover_before"] == 0.0 and report["hover_after"] > 0.0
    stored = json.loads((tmp_path / "params.json").read_text())["values"]
    assert stored["MOT_THST_HOVER"] == pytest.approx(report["hover_after"], rel=1e-6)
    # 20 % heavier: the learned hover is about 1.2 times the configured m g (the thrust fit's error aside)
    from fcd.models.vehicle import VehicleParameters
    nominal = VehicleParameters()
    configured_fraction = nominal.hover_thrust_n / (4.0 * nominal.thrust.max_force_n)
    assert report["hover_after"] == pytest.approx(1.2 * configured_fraction, rel=0.05)
