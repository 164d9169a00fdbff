"""The mission protocol: the pure upload session and item checks, then a real daemon and pymavlink."""

from __future__ import annotations

import json
import math

import pytest

from fcd.mavlink.mission_protocol import (ITEM_RETRIES, ITEM_RETRY_S, MAX_ITEMS, Failed, Finished, MissionRefusal,
                                          MissionResult, RequestItem, UploadSession, WireItem, check_mission,
                                          item_from_wire, item_to_wire)
from fcd.mission.items import MissionCommand, MissionItem
from fcd.mission.store import load_mission, save_mission
from mavlink_helpers import VehicleProcess, mavutil

pytestmark = pytest.mark.unit

REL = mavutil.mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT
#: How long a reply may take [s]: only a hung daemon takes that long.
REPLY_S = 30.0


def _wire(seq, command=16, frame=3, x=47.3978, y=8.5457, z=10.0, **p):
    return WireItem(seq, frame, command, p.get("p1", 0.0), p.get("p2", 0.0), p.get("p3", 0.0), p.get("p4", 0.0),
                    x, y, z)


# -- pure ----------------------------------------------------------------------------------


def test_an_upload_asks_in_order_and_finishes_with_every_item():
    session = UploadSession(3, now_s=0.0)
    assert session.first_request() == RequestItem(0)
    assert session.on_item(_wire(0, frame=0, z=400.0), 0.1) == RequestItem(1)
    assert session.on_item(_wire(1, command=22, z=5.0), 0.2) == RequestItem(2)
    done = session.on_item(_wire(2, p4=math.nan), 0.3)
    assert isinstance(done, Finished) and len(done.items) == 3
    assert done.items[1].alt_rel_m == 5.0 and done.items[2].p4 == 0.0  # QGC's NaN yaw is "default"


def test_duplicates_and_early_items_are_ignored_and_the_expected_one_asked_again():
    session = UploadSession(3, now_s=0.0)
    session.on_item(_wire(0), 0.0)
    assert session.on_item(_wire(0), 0.1) == RequestItem(1)  # a duplicate
    assert session.on_item(_wire(2), 0.2) == RequestItem(1)  # too early
    assert session.on_item(_wire(1), 0.3) == RequestItem(2)


def test_silence_is_retried_then_the_upload_is_cancelled():
    session = UploadSession(2, now_s=0.0)
    assert session.on_tick(ITEM_RETRY_S / 2) is None
    t = 0.0
    for _ in range(ITEM_RETRIES):
        t += ITEM_RETRY_S
        assert session.on_tick(t) == RequestItem(0)
    result = session.on_tick(t + ITEM_RETRY_S)
    assert isinstance(result, Failed) and result.result == MissionResult.OPERATION_CANCELLED
    assert session.on_item(_wire(0), t + 1) is None


def test_a_legacy_item_switches_the_requests_to_legacy():
    session = UploadSession(2, now_s=0.0)
    assert session.on_item(_wire(0), 0.0, legacy=True) == RequestItem(1, legacy=True)


@pytest.mark.parametrize("wire, result", [
    (_wire(1, command=31000), MissionResult.UNSUPPORTED),
    (_wire(1, frame=0), MissionResult.UNSUPPORTED_FRAME),
    (_wire(1, frame=10), MissionResult.UNSUPPORTED_FRAME),
    (_wire(1, x=math.nan), MissionResult.INVALID_PARAM5_X),
    (_wire(1, y=math.inf), MissionResult.INVALID_PARAM6_Y),
    (_wire(1, z=math.nan), MissionResult.INVALID_PARAM7),
])
def test_bad_items_get_their_specific_result(wire, result):
    with pytest.raises(MissionRefusal) as refusal:
        item_from_wire(wire)
    assert refusal.value.result == result
    session = UploadSession(2, now_s=0.0)
    session.on_item(_wire(0), 0.0)
    failed = session.on_item(wire, 0.1)
    assert isinstance(failed, Failed) and failed.result == result


@pytest.mark.parametrize("item, result", [
    (MissionItem(16, 91.0, 8.5, 10.0), MissionResult.INVALID_PARAM5_X),
    (MissionItem(16, 47.4, 181.0, 10.0), MissionResult.INVALID_PARAM6_Y),
    (MissionItem(16, 47.4, 8.5, 900.0), MissionResult.INVALID_PARAM7),
    (MissionItem(16, 47.4, 8.5, 10.0, p1=-1.0), MissionResult.INVALID_PARAM1),
    (MissionItem(178, p2=50.0), MissionResult.INVALID_PARAM2),
    (MissionItem(177, p1=9.0, p2=1.0), MissionResult.INVALID_PARAM1),
])
def test_whole_mission_checks_name_the_offending_field(item, result):
    with pytest.raises(MissionRefusal) as refusal:
        check_mission([MissionItem(16), item])
    assert refusal.value.result == result


def test_too_many_items_is_no_space_before_any_is_sent():
    assert UploadSession.refusal(MAX_ITEMS + 1).result == MissionResult.NO_SPACE
    assert UploadSession.refusal(5) is None


def test_a_partial_write_replaces_a_range_of_the_stored_mission():
    base = [MissionItem(16), MissionItem(22, alt_rel_m=5.0), MissionItem(16, 47.3, 8.5, 10.0),
            MissionItem(20)]
    assert UploadSession.refusal(0, 2, 2, len(base)) is None
    assert UploadSession.refusal(0, 3, 1, len(base)).result == MissionResult.INVALID_SEQUENCE
    session = UploadSession(1, 0.0, base, first=2)
    assert session.first_request() == RequestItem(2)
    done = session.on_item(_wire(2, x=47.31, z=12.0), 0.1)
    assert [i.command for i in done.items] == [16, 22, 16, 20]
    assert done.items[2].alt_rel_m == 12.0 and done.items[1] == base[1]


def test_items_go_back_out_as_they_came_in():
    for wire in (_wire(1, z=12.5, p1=2.0), _wire(1, command=22, x=0.0, y=0.0, z=5.0),
                 _wire(1, command=178, frame=2, x=0.0, y=0.0, z=0.0, p2=3.0)):
        back = item_to_wire(1, item_from_wire(wire))
        assert (back.command, back.frame, back.p1, back.p2, back.x_deg, back.y_deg, back.z_m) == \
            (wire.command, wire.frame, wire.p1, wire.p2, wire.x_deg, wire.y_deg, wire.z_m)


def test_the_store_round_trips_and_a_torn_store_is_moved_aside(tmp_path):
    store = tmp_path / "mission.json"
    items = [MissionItem(16), MissionItem(22, alt_rel_m=5.0), MissionItem(16, 47.3, 8.5, 10.0, p1=1.0)]
    save_mission(items, store)
    assert load_mission(store) == (items, [])
    store.write_text(store.read_text()[:40])
    loaded, problems = load_mission(store)
    assert loaded == [] and "moved to" in problems[0] and not store.exists()


# -- against the daemon --------------------------------------------------------------------


def _square(home, n=4, alt=10.0):
    """Home, take-off, ``n`` waypoints, RTL: (frame, command, p1, p2, lat, lon, alt) each."""
    lat, lon = home
    items = [(0, 16, 0.0, 0.0, lat, lon, 0.0), (REL, 22, 0.0, 0.0, 0.0, 0.0, 5.0)]
    for i in range(n):
        d = 0.00005 * (1 + i)
        items.append((REL, 16, 0.0, 0.0, lat + d, lon + d * (-1) ** i, alt))
    items.append((2, 20, 0.0, 0.0, 0.0, 0.0, 0.0))
    return items


def _upload(vehicle, items, order=None, legacy=False, drop_first_request=False):
    """Upload ``items`` as (frame, command, p1, p2, lat, lon, alt); returns the MISSION_ACK."""
    vehicle.drain()
    vehicle.mav.mission_count_send(1, 1, len(items), 0)
    dropped = False
    while True:
        m = vehicle.recv(["MISSION_REQUEST_INT", "MISSION_REQUEST", "MISSION_ACK"], timeout=REPLY_S)
        assert m is not None, "the vehicle stopped asking"
        if m.get_type() == "MISSION_ACK":
            return m
        if drop_first_request and not dropped:
            dropped = True  # play a lost reply: the vehicle must ask again
            continue
        frame, command, p1, p2, lat, lon, alt = items[m.seq]
        if legacy:
            vehicle.mav.mission_item_send(1, 1, m.seq, frame, command, 0, 1, p1, p2, 0, 0, lat, lon, alt, 0)
        else:
            scale = 1e7 if frame != 2 else 1
            vehicle.mav.mission_item_int_send(1, 1, m.seq, frame, command, 0, 1, p1, p2, 0, 0,
                                              int(round(lat * scale)), int(round(lon * scale)), alt, 0)


def _download(vehicle, order=None):
    vehicle.drain()
    vehicle.mav.mission_request_list_send(1, 1, 0)
    count = vehicle.recv("MISSION_COUNT", timeout=REPLY_S).count
    seqs = list(order(range(count))) if order else list(range(count))
    got = {}
    for seq in seqs:  # every request at once, as MAVProxy does
        vehicle.mav.mission_request_int_send(1, 1, seq, 0)
    while len(got) < count:
        m = vehicle.recv("MISSION_ITEM_INT", timeout=REPLY_S)
        assert m is not None, f"download stalled at {sorted(got)} of {count}"
        got[m.seq] = m
    vehicle.mav.mission_ack_send(1, 1, 0, 0)
    return [got[i] for i in range(count)]


@pytest.mark.e2e
def test_upload_download_refusals_clear_and_restart(tmp_path):
    with VehicleProcess(tmp_path) as vehicle:
        home = vehicle.recv("GLOBAL_POSITION_INT", timeout=REPLY_S)
        home = (home.lat * 1e-7, home.lon * 1e-7)
        mission = _square(home)
        ack = _upload(vehicle, mission, drop_first_request=True)
        assert ack.type == 0, ack
        got = _download(vehicle, order=lambda seqs: reversed(seqs))
        assert len(got) == len(mission)
        assert got[0].frame == 0 and got[0].command == 16  # home
        for sent, item in zip(mission[1:], got[1:]):
            frame, command, p1, p2, lat, lon, alt = sent
            assert item.command == command and item.z == pytest.approx(alt)
            if command == 16:
                assert (item.x, item.y) == (int(round(lat * 1e7)), int(round(lon * 1e7)))

        # refused uploads leave the stored mission as it was
        bad = list(mission)
        bad[3] = (REL, 16, 0.0, 0.0, math.nan, home[1], 10.0)
        assert _upload(vehicle, bad, legacy=True).type == mavutil.mavlink.MAV_MISSION_INVALID_PARAM5_X  # float x
        bad[3] = (REL, 31337, 0.0, 0.0, home[0], home[1], 10.0)
        assert _upload(vehicle, bad).type == mavutil.mavlink.MAV_MISSION_UNSUPPORTED
        bad[3] = (0, 16, 0.0, 0.0, home[0], home[1], 410.0)
        assert _upload(vehicle, bad).type == mavutil.mavlink.MAV_MISSION_UNSUPPORTED_FRAME
        bad[3] = (REL, 16, 0.0, 0.0, home[0] + 1.0, home[1], 10.0)  # 111 km away
        assert _upload(vehicle, bad).type == mavutil.mavlink.MAV_MISSION_INVALID
        vehicle.mav.mission_count_send(1, 1, MAX_ITEMS + 1, 0)
        assert vehicle.recv("MISSION_ACK", timeout=REPLY_S).type == mavutil.mavlink.MAV_MISSION_NO_SPACE
        assert len(_download(vehicle)) == len(mission)

        # a legacy upload, answered in kind
        assert _upload(vehicle, mission[:3], legacy=True).type == 0
        assert len(_download(vehicle)) == 3
        # partial write of item 2
        vehicle.mav.mission_write_partial_list_send(1, 1, 2, 2, 0)
        req = vehicle.recv("MISSION_REQUEST_INT", timeout=REPLY_S)
        assert req.seq == 2
        vehicle.mav.mission_item_int_send(1, 1, 2, REL, 16, 0, 1, 0, 0, 0, 0, int(home[0] * 1e7),
                                          int(home[1] * 1e7), 7.0, 0)
        assert vehicle.recv("MISSION_ACK", timeout=REPLY_S).type == 0
        assert _download(vehicle)[2].z == 7.0
        # set current: MISSION_CURRENT says so
        vehicle.mav.mission_set_current_send(1, 1, 2)
        assert vehicle.recv("MISSION_CURRENT", lambda m: m.seq == 2, timeout=REPLY_S) is not None
        # a list of every type is not kept
        vehicle.mav.mission_count_send(1, 1, 3, mavutil.mavlink.MAV_MISSION_TYPE_ALL)
        assert vehicle.recv("MISSION_ACK", timeout=REPLY_S).type == mavutil.mavlink.MAV_MISSION_UNSUPPORTED

        assert _upload(vehicle, mission).type == 0
    stored = json.loads((tmp_path / "mission.json").read_text())
    assert len(stored["items"]) == len(mission)
    with VehicleProcess(tmp_path) as vehicle:  # the mission survives a restart
        got = _download(vehicle)
        assert [m.command for m in got] == [item[1] for item in mission]
        vehicle.mav.mission_clear_all_send(1, 1, 0)
        assert vehicle.recv("MISSION_ACK", timeout=REPLY_S).type == 0
        assert len(_download(vehicle)) == 1  # home only


@pytest.mark.e2e
def test_a_mission_flies_with_current_and_reached_reports(tmp_path):
    with VehicleProcess(tmp_path, extra_config="") as vehicle:
        home = vehicle.recv("GLOBAL_POSITION_INT", timeout=REPLY_S)
        home = (home.lat * 1e-7, home.lon * 1e-7)
        assert _upload(vehicle, _square(home, n=2, alt=5.0)).type == 0
        vehicle.command(mavutil.mavlink.MAV_CMD_DO_SET_MODE, 1, 4)  # Guided
        vehicle.arm_when_ready()
        vehicle.mav.set_mode_send(1, mavutil.mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 3)  # Auto
        reached = set()
        current = set()
        while 3 not in reached:
            m = vehicle.recv(["MISSION_ITEM_REACHED", "MISSION_CURRENT"], timeout=60.0)
            assert m is not None, f"reached {sorted(reached)}, current {sorted(current)}"
            (reached if m.get_type() == "MISSION_ITEM_REACHED" else current).add(m.seq)
        assert {1, 2, 3} <= reached and {1, 2, 3} <= current
        done = vehicle.recv("MISSION_CURRENT", lambda m: m.mission_state == mavutil.mavlink.MISSION_STATE_COMPLETE,
                            60.0)
        assert done is not None and done.seq == 4 and done.total == 5


def _every_command(home):
    """Home and one item of each command fcd accepts, every field non-zero, as MISSION_ITEM_INT fields.

    Each row: (frame, command, p1, p2, p3, p4, x, y, z, autocontinue), x and y as sent on the wire.
    """
    lat, lon = (int(round(v * 1e7)) for v in home)
    MISSION = mavutil.mavlink.MAV_FRAME_MISSION
    rows = [(0, 16, 0.0, 0.0, 0.0, 0.0, lat, lon, 0.0, 1),
            (REL, 22, 1.5, 2.5, 3.5, 4.5, lat + 11, lon + 12, 5.0, 1),  # take-off: its lat and lon come back
            (3, 16, 2.0, 1.5, 0.5, 90.0, lat + 300, lon - 200, 6.0, 1),
            (REL, 19, 3.0, 0.25, 0.75, 45.0, lat + 350, lon - 250, 7.0, 0),
            (MISSION, 115, 30.0, 10.0, 1.0, 1.0, 7, 8, 9.0, 1),
            (3, 178, 1.0, 2.0, -1.0, 1.0, lat + 5, lon + 6, 4.0, 1),  # a do command in a global frame
            (MISSION, 177, 2.0, 1.0, 3.0, 4.0, 5, 6, 7.0, 1),
            (REL, 17, 1.0, 2.0, 3.0, 4.0, lat + 400, lon + 100, 8.0, 1),
            (REL, 21, 1.0, 2.0, 3.0, 4.0, lat + 10, lon + 20, 1.0, 1),
            (MISSION, 20, 1.0, 2.0, 3.0, 4.0, 1, 2, 3.0, 1)]
    assert {row[1] for row in rows[1:]} == {int(c) for c in MissionCommand}
    return rows


def _fields(m):
    return (m.frame, m.command, m.param1, m.param2, m.param3, m.param4, m.x, m.y, m.z, m.autocontinue)


@pytest.mark.e2e
def test_every_item_downloads_as_it_was_uploaded_also_after_a_restart(tmp_path):
    with VehicleProcess(tmp_path) as vehicle:
        here = vehicle.recv("GLOBAL_POSITION_INT", timeout=REPLY_S)
        rows = _every_command((here.lat * 1e-7, here.lon * 1e-7))
        assert vehicle.upload_mission(rows).type == 0
        got = _download(vehicle)
        assert [(m.mission_type, *_fields(m)) for m in got[1:]] == [(0, *row) for row in rows[1:]]
        assert (got[0].x, got[0].y) == rows[0][6:8]  # seq 0 is the vehicle's home, as ArduPilot sends it
    with VehicleProcess(tmp_path) as vehicle:  # the mission store keeps every field
        assert [_fields(m) for m in _download(vehicle)[1:]] == rows[1:]


def test_a_store_of_the_first_format_is_still_read(tmp_path):
    store = tmp_path / "mission.json"
    store.write_text(json.dumps({"format": "fcd-mission/1", "items": [
        {"command": 16, "lat_deg": 0.0, "lon_deg": 0.0, "alt_rel_m": 0.0, "p1": 0.0, "p2": 0.0, "p3": 0.0, "p4": 0.0},
        {"command": 22, "lat_deg": 0.0, "lon_deg": 0.0, "alt_rel_m": 5.0, "p1": 0.0, "p2": 0.0, "p3": 0.0,
         "p4": 0.0}]}))
    items, problems = load_mission(store)
    assert problems == [] and items[1] == MissionItem(22, alt_rel_m=5.0)
    assert item_to_wire(1, items[1]).frame == 3 and item_to_wire(1, items[1]).autocontinue == 1
