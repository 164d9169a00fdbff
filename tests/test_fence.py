"""The geofence and rally points without a link: the items' checks, the protocol's results, the store, the pure
checker, and flights of the core in simulated time (a breach acts in the period it is seen; RTL to a rally point).
"""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest

from daemon_helpers import airborne, fly, ready_vehicle, truth_position
from fcd.flight.commands import CommandResult
from fcd.flight.fence import ALT_MAX, ALT_MIN, CIRCLE, POLYGON, FenceGeometry, FenceMonitor, Polygon, fence_action
from fcd.errors import ParameterError
from fcd.mavlink.mission_protocol import FENCE, RALLY, Failed, Finished, MissionRefusal, MissionResult, UploadSession, \
    WireItem, check_mission, item_to_wire
from fcd.mission.fence import FenceCommand, validate_fence, validate_rally
from fcd.mission.items import MissionError, MissionItem
from fcd.mission.store import list_store_path, load_mission, save_mission
from fcd.modes.rtl import return_point
from fcd.params.registry import ParameterSet

pytestmark = pytest.mark.unit

INC, EXC, CIN, CEX, RET, RALLY_POINT = 5001, 5002, 5003, 5004, 5000, 5100
LAT, LON = 47.0, 8.0


def _square(command=INC, half_deg=1e-3, count=4, lat=LAT, lon=LON):
    corners = [(-1, -1), (-1, 1), (1, 1), (1, -1)][:count]
    return [WireItem(0, 5, command, float(len(corners)), x_deg=lat + a * half_deg, y_deg=lon + b * half_deg)
            for a, b in corners]


def _numbered(wires):
    return [dataclasses.replace(wire, seq=seq) for seq, wire in enumerate(wires)]


def _upload(wires, kind=FENCE):
    """Feed ``wires`` (renumbered) to an upload session, then the whole-list check, as the server does."""
    session = UploadSession(len(wires), 0.0, kind=kind)
    answer = session.first_request()
    for wire in _numbered(wires):
        answer = session.on_item(wire, 0.1 * wire.seq)
        if isinstance(answer, Failed):
            return answer
    try:
        check_mission(answer.items, kind)
    except MissionRefusal as refusal:
        return Failed(refusal.result, refusal.reason)
    return answer


# -- the protocol's results ------------------------------------------------------------------------------------


def test_a_valid_fence_uploads_and_every_field_comes_back_as_sent():
    wires = _square() + [WireItem(0, 6, CEX, 15.0, 2.0, 3.0, 4.0, LAT, LON, 12.5, 0, 0),
                         WireItem(0, 0, RET, x_deg=LAT, y_deg=LON)]
    answer = _upload(wires)
    assert isinstance(answer, Finished)
    assert [item_to_wire(seq, item) for seq, item in enumerate(answer.items)] == _numbered(wires)


@pytest.mark.parametrize("wires, result, words", [
    (_square(count=2), MissionResult.INVALID_PARAM1, "at least 3"),           # a polygon of 2 vertices
    (_square()[:3], MissionResult.INVALID_PARAM1, "has 3 vertices, its items say 4"),  # one vertex short
    (_square()[:2] + [WireItem(0, 5, INC, 5.0, x_deg=LAT, y_deg=LON)] + _square()[3:], MissionResult.INVALID_PARAM1,
     "has 2 vertices, its items say 4"),                                     # inconsistent vertex counts
    ([WireItem(0, 5, CIN, 0.0, x_deg=LAT, y_deg=LON)], MissionResult.INVALID_PARAM1, "not positive"),
    ([WireItem(0, 5, CEX, -3.0, x_deg=LAT, y_deg=LON)], MissionResult.INVALID_PARAM1, "not positive"),
    ([WireItem(0, 5, CIN, float("nan"), x_deg=LAT, y_deg=LON)], MissionResult.INVALID_PARAM1, "NaN"),
    ([WireItem(0, 5, CIN, 10.0, x_deg=91.0, y_deg=LON)], MissionResult.INVALID_PARAM5_X, "latitude 91"),
    ([WireItem(0, 5, CIN, 10.0, x_deg=LAT, y_deg=181.0)], MissionResult.INVALID_PARAM6_Y, "longitude 181"),
    ([WireItem(0, 3, 16, x_deg=LAT, y_deg=LON, z_m=10.0)], MissionResult.UNSUPPORTED, "not a fence item"),
    ([WireItem(0, 2, CIN, 10.0, x_deg=LAT, y_deg=LON)], MissionResult.UNSUPPORTED_FRAME, "frame 2"),
    ([WireItem(0, 5, RET, x_deg=LAT, y_deg=LON)] * 2, MissionResult.INVALID, "more than one return point"),
])
def test_an_invalid_fence_is_refused_with_the_result_of_its_field(wires, result, words):
    answer = _upload(wires)
    assert isinstance(answer, Failed) and answer.result == result and words in answer.reason, answer


@pytest.mark.parametrize("wire, result", [
    (WireItem(0, 3, RALLY_POINT, x_deg=LAT, y_deg=LON, z_m=20.0), MissionResult.ACCEPTED),
    (WireItem(0, 0, RALLY_POINT, x_deg=LAT, y_deg=LON, z_m=20.0), MissionResult.UNSUPPORTED_FRAME),
    (WireItem(0, 3, 16, x_deg=LAT, y_deg=LON, z_m=20.0), MissionResult.UNSUPPORTED),
    (WireItem(0, 6, RALLY_POINT, x_deg=-95.0, y_deg=LON, z_m=20.0), MissionResult.INVALID_PARAM5_X),
    (WireItem(0, 6, RALLY_POINT, x_deg=LAT, y_deg=LON, z_m=float("nan")), MissionResult.INVALID_PARAM7),
])
def test_rally_points_are_checked_as_arducopter_checks_them(wire, result):
    answer = _upload([wire], RALLY)
    got = MissionResult.ACCEPTED if isinstance(answer, Finished) else answer.result
    assert got == result, answer


def test_the_fence_list_has_no_home_item():
    session = UploadSession(1, 0.0, kind=FENCE)
    item = session.on_item(WireItem(0, 5, CIN, 30.0, x_deg=LAT, y_deg=LON), 0.1).items[0]
    assert (item.command, item.p1, item.lat_deg) == (CIN, 30.0, LAT)  # seq 0 kept as sent, not taken for home


# -- the store -----------------------------------------------------------------------------------------------


def test_fence_and_rally_stores_sit_beside_the_mission_and_a_corrupt_one_is_moved_aside(tmp_path):
    mission = tmp_path / "mission.json"
    fence = list_store_path(mission, "fence")
    assert fence == tmp_path / "mission.fence.json"
    items = [MissionItem(CIN, LAT, LON, 0.0, 30.0, frame=5, autocontinue=0)]
    save_mission(items, fence)
    assert load_mission(fence, validate_fence, "fence") == (items, [])
    document = json.loads(fence.read_text())
    document["items"][0]["p1"] = -1.0  # a radius no upload would have been accepted with
    fence.write_text(json.dumps(document))
    loaded, problems = load_mission(fence, validate_fence, "fence")
    assert loaded == [] and len(problems) == 1 and problems[0].startswith("fence store mission.fence.json")
    assert not fence.exists() and len(list(tmp_path.glob("mission.fence.json.corrupt-*"))) == 1
    rally = list_store_path(mission, "rally")
    save_mission([MissionItem(RALLY_POINT, LAT, LON, 20.0, frame=3)], rally)
    assert load_mission(rally, validate_rally, "rally")[0][0].alt_rel_m == 20.0


# -- parameters --------------------------------------------------------------------------------------------


def test_fence_parameters_are_arducopters_and_smartrtl_actions_are_refused():
    params = ParameterSet()
    assert (params["FENCE_ENABLE"], params["FENCE_TYPE"], params["FENCE_ALT_MAX"], params["FENCE_RADIUS"],
            params["FENCE_MARGIN"], params["FENCE_ACTION"], params["RALLY_INCL_HOME"]) == (0, 7, 100.0, 300.0, 2.0,
                                                                                          1, 1)
    for value in (3, 5):
        with pytest.raises(ParameterError, match=r"FENCE_ACTION = \d is invalid: allowed one of 0 \(Report only\), "
                                                 r"1 \(RTL or Land\), 2 \(Land\), 4 \(Brake or Land\)"):
            params.set("FENCE_ACTION", value)
    assert params.set("FENCE_ACTION", 4) == 4
    assert params.table["FENCE_ALT_MAX"].unit == "m" and params.table["FENCE_RADIUS"].minimum == 30.0


# -- the pure checker -------------------------------------------------------------------------------------


def _local(lat, lon):
    return ((lon - LON) * 1e5, (lat - LAT) * 1e5)  # a flat, exact-enough frame for the geometry


def _monitor(items=(), **values):
    params = ParameterSet({"FENCE_ENABLE": 1, **values})
    monitor = FenceMonitor()
    monitor.geometry = FenceGeometry.from_items([MissionItem(w.command, w.x_deg, w.y_deg, p1=w.p1) for w in items],
                                                _local)
    return monitor, params


def test_point_in_polygon_on_a_concave_polygon():
    l_shape = Polygon(np.array([[0, 0], [20, 0], [20, 10], [10, 10], [10, 20], [0, 20]], dtype=float))
    assert l_shape.contains(5, 15) and l_shape.contains(15, 5)
    assert not l_shape.contains(15, 15) and not l_shape.contains(-1, 5)


@pytest.mark.parametrize("position, types, bit, words", [
    ((0.0, 0.0, 101.0), ALT_MAX, ALT_MAX, "altitude 101.0 m above FENCE_ALT_MAX 100 m"),
    ((301.0, 0.0, 10.0), CIRCLE, CIRCLE, "301 m from home, beyond FENCE_RADIUS 300 m"),
    ((150.0, 0.0, 10.0), POLYGON, POLYGON, "outside the inclusion polygon of item 0"),
    ((0.0, 0.0, 10.0), POLYGON, POLYGON, "inside the exclusion circle of item 4"),
    ((0.0, 60.0, 10.0), POLYGON, 0, ""),
])
def test_each_limit_is_breached_beyond_itself_only(position, types, bit, words):
    fence = _square() + [WireItem(0, 5, CEX, 20.0, x_deg=LAT, y_deg=LON)]
    monitor, params = _monitor(fence, FENCE_TYPE=types)
    status = monitor.check(7.0, position, (0.0, 0.0, 0.0), params, True, True, False)
    assert status.breaches == bit and words in status.reason
    assert (status.breach_count, status.breach_time_s) == ((1, 7.0) if bit else (0, 0.0))


def test_breaches_are_counted_once_each_timed_and_nothing_is_checked_when_disabled():
    monitor, params = _monitor(FENCE_TYPE=ALT_MAX)
    home = (0.0, 0.0, 0.0)
    times = {1.0: 50.0, 2.0: 120.0, 3.0: 130.0, 4.0: 50.0, 5.0: 110.0}
    for t, altitude in times.items():
        status = monitor.check(t, (0.0, 0.0, altitude), home, params, True, True, False)
    assert (status.breach_count, status.breach_time_s, status.outside_m) == (2, 5.0, pytest.approx(10.0))
    params.set("FENCE_ENABLE", 0)
    status = monitor.check(6.0, (0.0, 0.0, 500.0), home, params, True, True, False)
    assert not status.enabled and status.breaches == 0 and status.breach_count == 2


def test_the_floor_counts_once_the_vehicle_has_flown_above_it_and_not_while_landing():
    monitor, params = _monitor(FENCE_TYPE=ALT_MIN, FENCE_ALT_MIN=5.0)
    home = (0.0, 0.0, 0.0)
    assert not monitor.check(0.0, (0, 0, 0.0), home, params, True, False, False).breaches  # on the ground
    assert not monitor.check(1.0, (0, 0, 2.0), home, params, True, True, False).breaches   # climbing, under it
    assert not monitor.check(2.0, (0, 0, 8.0), home, params, True, True, False).breaches
    assert monitor.check(3.0, (0, 0, 3.0), home, params, True, True, False).breaches == ALT_MIN
    assert not monitor.check(4.0, (0, 0, 3.0), home, params, True, True, True).breaches     # landing


def test_the_horizontal_limits_wait_for_a_position_and_the_action_follows_fence_action():
    monitor, params = _monitor(FENCE_TYPE=CIRCLE)
    assert not monitor.check(0.0, (500.0, 0.0, 10.0), (0, 0, 0), params, False, True, False).breaches
    assert monitor.prearm_failure(params, position_ok=False) == "Fence: enabled, needs a position"
    assert [fence_action(ParameterSet({"FENCE_ACTION": a}), 1.0) for a in (0, 1, 2, 4)] == \
        [None, "rtl", "land", "brake"]
    assert fence_action(ParameterSet({"FENCE_ACTION": 4}), 101.0) == "land"  # ArduCopter gives up beyond 100 m


def test_rtl_returns_to_the_nearest_rally_point_or_home_when_nearer():
    rally = [np.array([100.0, 0.0]), np.array([0.0, -50.0])]
    assert list(return_point((90.0, 5.0), (0.0, 0.0), rally, True, 300.0)) == [100.0, 0.0]
    assert list(return_point((5.0, -5.0), (0.0, 0.0), rally, True, 300.0)) == [0.0, 0.0]
    assert list(return_point((5.0, -5.0), (0.0, 0.0), rally, False, 0.0)) == [0.0, -50.0]
    assert list(return_point((5.0, -5.0), (0.0, 0.0), [], False, 0.0)) == [0.0, 0.0]


# -- flights of the core in simulated time ---------------------------------------------------------------


def _fence_around_home(core, half_m=20.0, command=FenceCommand.POLYGON_VERTEX_INCLUSION, east_m=0.0):
    """An inclusion square of ``half_m`` about a point ``east_m`` east of the local frame's origin."""
    corners = [(-1, -1), (1, -1), (1, 1), (-1, 1)]
    items = []
    for a, b in corners:
        lat, lon, _ = core.projection.to_geodetic(east_m + a * half_m, b * half_m, 0.0)
        items.append(MissionItem(command, lat, lon, p1=4.0, frame=5))
    return items


@pytest.mark.scenario
@pytest.mark.parametrize("action, mode", [(1, "rtl"), (2, "land"), (4, "brake")])
def test_a_polygon_breach_takes_the_action_in_the_period_it_is_seen(action, mode):
    core, hw = airborne(5.0)
    assert core.set_fence(_fence_around_home(core)).ok
    for name, value in (("FENCE_ENABLE", 1), ("FENCE_TYPE", POLYGON), ("FENCE_ACTION", action)):
        core.params.set(name, value)
    lat, lon, _ = core.projection.to_geodetic(40.0, 0.0, 0.0)
    assert core.go_to(lat, lon, 5.0).ok
    previous = fly(core, hw, core.period_s)
    for _ in range(int(30.0 / core.period_s)):  # one period at a time
        out = fly(core, hw, core.period_s)
        if out.fence.breaches:
            break
        previous = out
    assert out.fence.breaches == POLYGON and previous.mode == "guided"
    assert previous.estimate[0] <= 20.0 < out.estimate[0]  # the first period whose estimate is outside ...
    assert out.mode == mode and out.fence.breach_time_s == out.t_s  # ... flies the action (0 periods late, bound 1)
    texts = [text for _, _, text in core.take_events()]
    assert any(t.startswith("Fence breached: outside the inclusion polygon of item 0") for t in texts), texts
    assert any(t.startswith(f"mode {mode} (failsafe fence)") for t in texts), texts
    if mode == "brake":
        stop = fly(core, hw, 5.0)
        assert np.hypot(*stop.estimate[[1, 3]]) < 0.2 and stop.estimate[0] < 25.0  # stopped near the fence


@pytest.mark.scenario
def test_an_altitude_breach_in_a_climb_acts_at_once_and_rtl_then_stays_under_the_ceiling():
    core, hw = ready_vehicle()
    for name, value in (("FENCE_ENABLE", 1), ("FENCE_ALT_MAX", 10.0), ("RTL_ALT", 15.0)):
        core.params.set(name, value)
    assert core.set_mode("guided").ok and core.arm().ok and core.takeoff(14.0).ok
    out = fly(core, hw, 30.0, until=lambda o: o.fence.breaches)
    assert out.fence.breaches == ALT_MAX and out.mode == "rtl" and out.estimate[4] - core.home_enu_m[2] > 10.0
    landed = fly(core, hw, 120.0, until=lambda o: not o.armed)
    assert not landed.armed and np.hypot(*truth_position(hw)[:2]) < 1.0


@pytest.mark.scenario
def test_arming_outside_an_enabled_fence_is_refused_with_its_reason():
    core, hw = ready_vehicle()
    assert core.set_fence(_fence_around_home(core, half_m=10.0, east_m=50.0)).ok  # home outside it
    assert core.set_mode("loiter").ok
    core.params.set("FENCE_ENABLE", 1)
    fly(core, hw, 0.1)
    outcome = core.arm()
    assert outcome.result == CommandResult.DENIED
    assert outcome.reason == "Fence: vehicle outside the fence: outside the inclusion polygon of item 0"
    assert any(text == "PreArm: " + outcome.reason for _, _, text in core.take_events())
    core.params.set("FENCE_ENABLE", 0)
    fly(core, hw, 0.1)
    assert core.arm().ok  # the fence was the only reason


@pytest.mark.scenario
def test_rtl_lands_at_the_nearest_rally_point():
    core, hw = airborne(5.0)
    rally = []
    for east in (30.0, -60.0):
        lat, lon, _ = core.projection.to_geodetic(east, 0.0, 0.0)
        rally.append(MissionItem(RALLY_POINT, lat, lon, 20.0, frame=3))
    assert core.set_rally(rally).ok
    lat, lon, _ = core.projection.to_geodetic(25.0, 5.0, 0.0)
    assert core.go_to(lat, lon, 5.0).ok
    fly(core, hw, 25.0)
    assert core.set_mode("rtl").ok
    out = fly(core, hw, 120.0, until=lambda o: not o.armed)
    assert not out.armed
    assert np.hypot(*(truth_position(hw)[:2] - [30.0, 0.0])) < 1.0, truth_position(hw)


@pytest.mark.scenario
def test_a_bad_fence_or_rally_list_changes_nothing_in_the_core():
    core, hw = ready_vehicle()
    good = _fence_around_home(core)
    assert core.set_fence(good).ok
    assert not core.set_fence(good[:3]).ok and core.fence_items == good
    assert not core.set_rally([MissionItem(RALLY_POINT, 0.0, 0.0, 10.0)]).ok and core.rally_items == []
    with pytest.raises(MissionError):
        validate_fence(good[:3])


def test_the_fence_check_benchmark_reports_its_figures():
    """What the figures are is the benchmark's to print (``fcd bench fence-check``); only the structure is checked."""
    from bench.registry import registry

    figures = registry()["fence-check"].run(seconds=0.05)
    assert figures["periods"] == 5
    timings = [key for key in figures if key != "periods"]
    assert len(timings) == 6 and all(key.endswith("_us") and np.isfinite(figures[key]) for key in timings)
