"""The geofence and rally points end to end against ``fcd run --sitl``: MAVSDK's geofence and raw rally uploads,
MAVProxy's ``fence`` and ``rally`` modules, and pymavlink flights that breach the fence, arm outside it and RTL to a
rally point.

That a breach acts in the very period its estimate is seen is measured in simulated time in test_fence.py (one
period at a time); here the same behaviour is seen as a ground station sees it: the STATUSTEXT naming the breach,
FENCE_STATUS, SYS_STATUS's geofence bits and the HEARTBEAT's mode.
"""

from __future__ import annotations

import asyncio
import math
import time

import pytest

from mavlink_helpers import MavProxy, VehicleProcess, free_udp_port, mavsdk_autopilot, mavutil

# MAVSDK is a test dependency: missing, the test fails, never skips.
from mavsdk.asyncio.plugins.geofence import GeofenceAsync  # noqa: E402
from mavsdk.asyncio.plugins.mission_raw import MissionRawAsync  # noqa: E402
from mavsdk.plugins.geofence import Circle, FenceType, GeofenceData, Point, Polygon  # noqa: E402
from mavsdk.plugins.mission_raw import MissionItem  # noqa: E402

pytestmark = pytest.mark.e2e

M = mavutil.mavlink
#: How long an answer is waited for [s]: only a hang takes this long, a loaded machine does not.
ANSWER_S = 30.0
FENCE, RALLY = M.MAV_MISSION_TYPE_FENCE, M.MAV_MISSION_TYPE_RALLY


def _offset(lat, lon, north_m, east_m):
    """(lat, lon) ``north_m``, ``east_m`` from (lat, lon), flat earth (fine over tens of metres)."""
    return (lat + math.degrees(north_m / 6_378_137.0),
            lon + math.degrees(east_m / (6_378_137.0 * math.cos(math.radians(lat)))))


def _square(lat, lon, half_m, east_m=0.0):
    return [_offset(lat, lon, n * half_m, east_m + e * half_m) for n, e in ((-1, -1), (-1, 1), (1, 1), (1, -1))]


def _here(vehicle):
    m = vehicle.recv("GLOBAL_POSITION_INT", timeout=ANSWER_S)
    return m.lat * 1e-7, m.lon * 1e-7


def _upload(vehicle, rows, mission_type):
    """Upload (frame, command, p1, lat, lon, z) rows to list ``mission_type``; the MISSION_ACK's result."""
    vehicle.drain()
    vehicle.mav.mission_count_send(1, 1, len(rows), mission_type)
    while True:
        m = vehicle.recv(["MISSION_REQUEST_INT", "MISSION_ACK"], lambda m: m.mission_type == mission_type, ANSWER_S)
        assert m is not None, "no answer to the upload"
        if m.get_type() == "MISSION_ACK":
            return m.type
        frame, command, p1, lat, lon, z = rows[m.seq]
        vehicle.mav.mission_item_int_send(1, 1, m.seq, frame, command, 0, 1, p1, 0, 0, 0, int(round(lat * 1e7)),
                                          int(round(lon * 1e7)), z, mission_type)


def _download(vehicle, mission_type):
    vehicle.drain()
    vehicle.mav.mission_request_list_send(1, 1, mission_type)
    count = vehicle.recv("MISSION_COUNT", lambda m: m.mission_type == mission_type, ANSWER_S).count
    items = []
    for seq in range(count):
        vehicle.mav.mission_request_int_send(1, 1, seq, mission_type)
        items.append(vehicle.recv("MISSION_ITEM_INT", lambda m: m.seq == seq and m.mission_type == mission_type,
                                  ANSWER_S))
    vehicle.mav.mission_ack_send(1, 1, 0, mission_type)
    return items


class Texts:
    """STATUSTEXTs as a ground station reads them: chunks of one id (MAVLink 2, longer than 50 bytes) joined."""

    def __init__(self) -> None:
        self.texts: list[str] = []
        self._chunks: dict[int, list[str]] = {}

    def add(self, m) -> None:
        if not m.id:
            self.texts.append(m.text)
            return
        chunks = self._chunks.setdefault(m.id, [])
        chunks.append(m.text)
        if len(m.text.encode()) < 50:  # the last chunk is the short one
            self.texts.append("".join(self._chunks.pop(m.id)))

    def any(self, condition) -> bool:
        """Whether a text so far satisfies ``condition`` (one of 50 bytes times n may not have ended yet)."""
        pending = ["".join(chunks) for chunks in self._chunks.values()]
        return any(condition(text) for text in self.texts + pending)


# -- MAVSDK -----------------------------------------------------------------------------------------------------


async def _mavsdk_session(port, lat, lon):
    async with mavsdk_autopilot(port) as system:
        geofence, raw = GeofenceAsync(system), MissionRawAsync(system)
        polygon = [Point(a, b) for a, b in _square(lat, lon, 100.0)]
        centre = _offset(lat, lon, 30.0, 30.0)
        await geofence.upload_geofence(GeofenceData([Polygon(polygon, FenceType.INCLUSION)],
                                                    [Circle(Point(*centre), 12.5, FenceType.EXCLUSION)]))
        fence = await geofence.download_geofence()
        fence_raw = await raw.download_geofence()
        rally_point = _offset(lat, lon, 0.0, 40.0)
        await raw.upload_rally_points([MissionItem(0, M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, M.MAV_CMD_NAV_RALLY_POINT,
                                                   0, 1, 0.0, 0.0, 0.0, 0.0, int(round(rally_point[0] * 1e7)),
                                                   int(round(rally_point[1] * 1e7)), 20.0, RALLY)])
        rally = await raw.download_rallypoints()
        return polygon, centre, fence, fence_raw, rally_point, rally


def test_mavsdk_uploads_downloads_and_clears_a_geofence_and_uploads_rally_points(tmp_path):
    port = free_udp_port()
    with VehicleProcess(tmp_path, extra_links=[f"udpout:127.0.0.1:{port}"], params={"FS_GCS_ENABLE": 0}) as vehicle:
        lat, lon = _here(vehicle)
        polygon, centre, fence, raw, rally_point, rally = asyncio.run(
            asyncio.wait_for(_mavsdk_session(port, lat, lon), 300))
        # What MAVSDK reads back is what it sent: the polygon's vertices, the circle's centre and radius.
        (got_polygon,), (got_circle,) = fence.polygons, fence.circles
        assert got_polygon.fence_type == FenceType.INCLUSION and got_circle.fence_type == FenceType.EXCLUSION
        assert [(round(p.latitude_deg, 7), round(p.longitude_deg, 7)) for p in got_polygon.points] == \
            [(round(p.latitude_deg, 7), round(p.longitude_deg, 7)) for p in polygon]
        assert (round(got_circle.point.latitude_deg, 7), round(got_circle.point.longitude_deg, 7),
                got_circle.radius) == (round(centre[0], 7), round(centre[1], 7), 12.5)
        assert [(i.command, i.param1) for i in raw] == [(5001, 4.0)] * 4 + [(5004, 12.5)]
        ((item,),) = (rally,)
        assert (item.command, item.frame, item.x, item.y, item.z) == (
            5100, M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, int(round(rally_point[0] * 1e7)),
            int(round(rally_point[1] * 1e7)), 20.0)
        # The same through pymavlink, field by field, and from the stores after a restart.
        first = [(m.frame, m.command, m.param1, m.x, m.y) for m in _download(vehicle, FENCE)]
        assert [(i.frame, i.command, i.param1, i.x, i.y) for i in raw] == first
    assert (tmp_path / "mission.fence.json").exists() and (tmp_path / "mission.rally.json").exists()
    with VehicleProcess(tmp_path, extra_links=[f"udpout:127.0.0.1:{port}"], params={"FS_GCS_ENABLE": 0}) as vehicle:
        assert [(m.frame, m.command, m.param1, m.x, m.y) for m in _download(vehicle, FENCE)] == first
        assert [m.command for m in _download(vehicle, RALLY)] == [5100]

        async def clear():
            async with mavsdk_autopilot(port) as system:
                geofence = GeofenceAsync(system)
                await geofence.clear_geofence()
                return await geofence.download_geofence()

        cleared = asyncio.run(asyncio.wait_for(clear(), 300))
        assert not cleared.polygons and not cleared.circles
        assert _download(vehicle, FENCE) == []


# -- MAVProxy ---------------------------------------------------------------------------------------------------


def _wpl(path, rows):
    """A QGC WPL 110 file of (frame, command, p1, lat, lon, z) rows, as MAVProxy's ``fence load`` reads it."""
    path.write_text("QGC WPL 110\n" + "".join(
        f"{seq}\t0\t{frame}\t{command}\t{p1}\t0\t0\t0\t{lat:.8f}\t{lon:.8f}\t{z:.2f}\t1\n"
        for seq, (frame, command, p1, lat, lon, z) in enumerate(rows)))


def _same_rows(path, rows) -> bool:
    """Whether the QGC WPL 110 file MAVProxy saved holds ``rows`` (positions to MAVProxy's float32, 1e-5 deg)."""
    saved = [line.split("\t") for line in path.read_text().splitlines()[1:]]
    return len(saved) == len(rows) and all(
        (int(f[2]), int(f[3]), float(f[4]), float(f[10])) == (frame, command, p1, z)
        and abs(float(f[8]) - lat) < 1e-5 and abs(float(f[9]) - lon) < 1e-5
        for f, (frame, command, p1, lat, lon, z) in zip(saved, rows))


def test_mavproxy_fence_and_rally_modules_load_list_save_enable_and_clear(tmp_path):
    port = free_udp_port()
    (tmp_path / "mavproxy").mkdir()
    params = {"FS_GCS_TIMEOUT": 60.0}
    with VehicleProcess(tmp_path, extra_links=[f"udpout:127.0.0.1:{port}"], pacing=("--speedup", "3"),
                        params=params) as vehicle:
        lat, lon = _here(vehicle)
        fence_rows = [(M.MAV_FRAME_GLOBAL, 5001, 4.0, a, b, 0.0) for a, b in _square(lat, lon, 80.0)]
        fence_rows.append((M.MAV_FRAME_GLOBAL, 5003, 150.0, lat, lon, 0.0))
        rally_rows = [(M.MAV_FRAME_GLOBAL_RELATIVE_ALT, 5100, 0.0, *_offset(lat, lon, 20.0, 0.0), 15.0),
                      (M.MAV_FRAME_GLOBAL_RELATIVE_ALT, 5100, 0.0, *_offset(lat, lon, 0.0, -30.0), 25.0)]
        _wpl(tmp_path / "fence.txt", fence_rows)
        _wpl(tmp_path / "rally.txt", rally_rows)
        proxy = MavProxy(port, tmp_path / "mavproxy", modules="mode,wp,param,arm,fence,rally,misc")
        try:
            at = proxy.expect("Received 1", 60)  # the parameters: the vehicle is there
            proxy.type(f"fence load {tmp_path / 'fence.txt'}")
            at = proxy.expect("Sent all 5 fence items", since=at)
            proxy.type(f"rally load {tmp_path / 'rally.txt'}")
            at = proxy.expect("Sent all 2 rally items", since=at)
            proxy.type("fence list")
            at = proxy.expect("5003 0 ", since=at)  # the circle, listed back from the vehicle
            proxy.type(f"fence save {tmp_path / 'fence-back.txt'}")
            at = proxy.expect("Saved 5 fence items", since=at)
            proxy.type(f"rally save {tmp_path / 'rally-back.txt'}")
            at = proxy.expect("Saved 2 rally items", since=at)
            proxy.type("fence enable")  # MAV_CMD_DO_FENCE_ENABLE; MAVProxy reads SYS_STATUS's geofence bits
            at = proxy.expect("fence enabled", since=at)
            proxy.type("fence disable")
            at = proxy.expect("fence disabled", since=at)
            proxy.type("rally clear")
            time.sleep(2.0)
            proxy.type("rally list")
            at = proxy.expect("Requesting 0 rally items", since=at)
        finally:
            proxy.close()
        assert len(_download(vehicle, FENCE)) == 5 and _download(vehicle, RALLY) == []
    assert _same_rows(tmp_path / "fence-back.txt", fence_rows), (tmp_path / "fence-back.txt").read_text()
    assert _same_rows(tmp_path / "rally-back.txt", rally_rows), (tmp_path / "rally-back.txt").read_text()


# -- flights with pymavlink -------------------------------------------------------------------------------------


def _take_off(vehicle, altitude_m):
    assert vehicle.command(M.MAV_CMD_DO_SET_MODE, 1, 4) == 0
    vehicle.arm_when_ready()
    assert vehicle.command(M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, altitude_m) == 0


@pytest.mark.parametrize("action, breach, mode", [
    (1, "polygon", 6),   # RTL
    (2, "altitude", 9),  # Land
    (4, "polygon", 17),  # Brake
])
def test_a_breach_in_flight_is_reported_and_takes_the_fence_action(tmp_path, action, breach, mode):
    params = {"FENCE_ENABLE": 1, "FENCE_ACTION": action, "FENCE_ALT_MAX": 10.0,
              "FENCE_TYPE": 4 if breach == "polygon" else 1}
    with VehicleProcess(tmp_path, params=params) as vehicle:
        lat, lon = _here(vehicle)
        square = [(M.MAV_FRAME_GLOBAL_INT, 5001, 4.0, a, b, 0.0) for a, b in _square(lat, lon, 20.0)]
        assert _upload(vehicle, square, FENCE) == M.MAV_MISSION_ACCEPTED
        _take_off(vehicle, 5.0 if breach == "polygon" else 14.0)
        assert vehicle.recv("GLOBAL_POSITION_INT", lambda p: p.relative_alt > 4500, timeout=ANSWER_S)
        if breach == "polygon":
            target = _offset(lat, lon, 0.0, 40.0)
            assert vehicle.command(M.MAV_CMD_DO_REPOSITION, -1, 1, 0, math.nan, target[0], target[1], 5.0) == 0
        texts, status = Texts(), None
        deadline = time.monotonic() + 120.0
        while time.monotonic() < deadline and not (status and texts.any(lambda t: "Fence breached" in t)):
            m = vehicle.recv(["STATUSTEXT", "FENCE_STATUS"], timeout=5.0)
            if m is not None and m.get_type() == "STATUSTEXT":
                texts.add(m)
            elif m is not None and m.breach_count and status is None:
                status = m  # the first that counts it (a climb through the ceiling may be back under it by then)
        words = "outside the inclusion polygon of item 0" if breach == "polygon" else "above FENCE_ALT_MAX 10 m"
        assert texts.any(lambda t: t.startswith("Fence breached: ") and words in t), texts.texts
        assert status.breach_count == 1 and status.breach_time > 0
        if mode == 6:  # RTL climbs where it is, outside, before it returns: the breach lasts
            assert status.breach_status == 1
        if status.breach_status:  # Land goes back under the ceiling; Brake holds where it was seen, on the line
            assert status.breach_type == (M.FENCE_BREACH_BOUNDARY if breach == "polygon" else M.FENCE_BREACH_MAXALT)
        assert vehicle.recv("HEARTBEAT", lambda h: h.custom_mode == mode, timeout=ANSWER_S) is not None
        sys_status = vehicle.recv("SYS_STATUS", timeout=ANSWER_S)
        bit = M.MAV_SYS_STATUS_GEOFENCE
        assert sys_status.onboard_control_sensors_present & bit and sys_status.onboard_control_sensors_enabled & bit
        if mode != 17:  # RTL and Land end down and disarmed; Brake holds outside the fence
            assert vehicle.recv("HEARTBEAT", lambda h: not h.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED, timeout=180)


def test_arming_outside_an_enabled_fence_is_refused_with_its_reason(tmp_path):
    with VehicleProcess(tmp_path, params={"FENCE_ENABLE": 1}) as vehicle:
        lat, lon = _here(vehicle)
        away = [(M.MAV_FRAME_GLOBAL_INT, 5001, 4.0, a, b, 0.0) for a, b in _square(lat, lon, 10.0, east_m=60.0)]
        assert _upload(vehicle, away, FENCE) == M.MAV_MISSION_ACCEPTED
        assert vehicle.command(M.MAV_CMD_DO_SET_MODE, 1, 5) == 0
        reason = "PreArm: Fence: vehicle outside the fence: outside the inclusion polygon of item 0"
        texts, deadline = Texts(), time.monotonic() + 60.0
        while not texts.any(lambda t: t == reason):  # once the estimate has aligned, the fence is the reason
            assert time.monotonic() < deadline, texts.texts
            vehicle.drain()
            vehicle.mav.command_long_send(1, 1, M.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0)
            ack = vehicle.recv("COMMAND_ACK", lambda m: m.command == M.MAV_CMD_COMPONENT_ARM_DISARM, ANSWER_S)
            assert ack.result != M.MAV_RESULT_ACCEPTED
            end = time.monotonic() + 1.0
            while (m := vehicle.recv("STATUSTEXT", timeout=max(end - time.monotonic(), 0.01))) is not None:
                texts.add(m)
        assert ack.result == M.MAV_RESULT_DENIED
        sys_status = vehicle.recv("SYS_STATUS", timeout=ANSWER_S)
        assert not sys_status.onboard_control_sensors_health & M.MAV_SYS_STATUS_GEOFENCE  # breached, on the ground
        # A fence around the vehicle: it arms.
        around = [(M.MAV_FRAME_GLOBAL_INT, 5001, 4.0, a, b, 0.0) for a, b in _square(lat, lon, 30.0)]
        assert _upload(vehicle, around, FENCE) == M.MAV_MISSION_ACCEPTED
        vehicle.arm_when_ready()


def test_an_invalid_fence_upload_gets_its_result_and_changes_nothing(tmp_path):
    with VehicleProcess(tmp_path) as vehicle:
        lat, lon = _here(vehicle)
        good = [(M.MAV_FRAME_GLOBAL_INT, 5001, 3.0, a, b, 0.0) for a, b in _square(lat, lon, 30.0)[:3]]
        assert _upload(vehicle, good, FENCE) == M.MAV_MISSION_ACCEPTED
        for rows, result in (
                (good[:2], M.MAV_MISSION_INVALID_PARAM1),                                   # 2 of 3 vertices
                ([(M.MAV_FRAME_GLOBAL_INT, 5003, -1.0, lat, lon, 0.0)], M.MAV_MISSION_INVALID_PARAM1),
                ([(M.MAV_FRAME_GLOBAL_INT, 5003, 10.0, 95.0, lon, 0.0)], M.MAV_MISSION_INVALID_PARAM5_X),
                ([(M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, 16, 0.0, lat, lon, 5.0)], M.MAV_MISSION_UNSUPPORTED)):
            assert _upload(vehicle, rows, FENCE) == result, rows
        assert [m.param1 for m in _download(vehicle, FENCE)] == [3.0, 3.0, 3.0]
        assert _upload(vehicle, [(M.MAV_FRAME_GLOBAL, 5100, 0.0, lat, lon, 5.0)], RALLY) == \
            M.MAV_MISSION_UNSUPPORTED_FRAME  # a rally point's altitude is relative to home
        # ArduCopter's SmartRTL actions: refused by name, the value kept
        vehicle.drain()
        vehicle.mav.param_set_send(1, 1, b"FENCE_ACTION", 3.0, M.MAV_PARAM_TYPE_INT32)
        texts, value = Texts(), None
        while value is None and (m := vehicle.recv(["STATUSTEXT", "PARAM_VALUE"], timeout=ANSWER_S)) is not None:
            if m.get_type() == "STATUSTEXT":  # the refusal comes first, then the value kept
                texts.add(m)
            elif m.param_id == "FENCE_ACTION":
                value = m
        assert value.param_value == 1.0
        assert texts.any(lambda t: t.startswith("FENCE_ACTION 3 refused: allowed one of 0 (Report only)")), \
            texts.texts


def test_rtl_lands_at_the_nearest_rally_point(tmp_path):
    with VehicleProcess(tmp_path) as vehicle:
        lat, lon = _here(vehicle)
        near, far = _offset(lat, lon, 0.0, 30.0), _offset(lat, lon, 0.0, -60.0)
        rally = [(M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, 5100, 0.0, *point, 20.0) for point in (far, near)]
        assert _upload(vehicle, rally, RALLY) == M.MAV_MISSION_ACCEPTED
        _take_off(vehicle, 5.0)
        assert vehicle.recv("GLOBAL_POSITION_INT", lambda p: p.relative_alt > 4500, timeout=ANSWER_S)
        target = _offset(lat, lon, 5.0, 22.0)
        assert vehicle.command(M.MAV_CMD_DO_REPOSITION, -1, 1, 0, math.nan, target[0], target[1], 5.0) == 0
        assert vehicle.recv("GLOBAL_POSITION_INT", lambda p: abs(p.lon * 1e-7 - target[1]) < 2e-6, timeout=120)
        assert vehicle.command(M.MAV_CMD_DO_SET_MODE, 1, 6) == 0
        end, deadline = None, time.monotonic() + 180.0
        while True:  # the last position before the vehicle disarmed on touchdown
            assert time.monotonic() < deadline, "RTL never landed"
            m = vehicle.recv(["HEARTBEAT", "GLOBAL_POSITION_INT"], timeout=ANSWER_S)
            if m is not None and m.get_type() == "GLOBAL_POSITION_INT":
                end = m
            elif m is not None and not m.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED and end is not None:
                break
        north = math.radians(end.lat * 1e-7 - near[0]) * 6_378_137.0
        east = math.radians(end.lon * 1e-7 - near[1]) * 6_378_137.0 * math.cos(math.radians(lat))
        print(f"RTL landed {math.hypot(north, east):.2f} m from the nearest rally point")
        assert math.hypot(north, east) < 1.5
