"""The flight modes in the daemon's core, flown in simulated time on the SITL plant."""

from __future__ import annotations

import math

import numpy as np
import pytest

from daemon_helpers import airborne, fly, ready_vehicle, truth_position
from fcd.flight.commands import CommandResult
from fcd.messages import GnssSample
from fcd.mission.items import MissionCommand as C, MissionItem
from fcd.modes.base import PilotInput

pytestmark = [pytest.mark.scenario, pytest.mark.filterwarnings("ignore::DeprecationWarning")]


def _hover_pilot(core, hardware):
    core.pilot_input(PilotInput(hardware.now_s(), throttle=0.5))


def _keep_pilot(core, hardware, seconds):
    """Fly with the sticks centred, input refreshed every period (as a transmitter sends)."""
    out = None
    for _ in range(int(seconds / core.period_s)):
        _hover_pilot(core, hardware)
        out = fly(core, hardware, core.period_s)
    return out


def _square_mission(core, side_m=10.0, altitude_m=8.0, extra=()):
    lat0, lon0, _ = core.home_geodetic()
    to = core.projection.to_geodetic
    corners = [(side_m, 0.0), (side_m, side_m), (0.0, side_m)]
    items = [MissionItem(C.NAV_WAYPOINT, lat0, lon0, 0.0), MissionItem(C.NAV_TAKEOFF, alt_rel_m=altitude_m)]
    for east, north in corners:
        lat, lon, _ = to(core.home_enu_m[0] + east, core.home_enu_m[1] + north, 0.0)
        items.append(MissionItem(C.NAV_WAYPOINT, lat, lon, altitude_m, p1=1.0))
    return items + list(extra)


def test_every_mode_is_entered_and_left_in_flight():
    core, hw = airborne(10.0)
    assert core.set_mission(_square_mission(core)).ok
    visited = []
    for mode in ("loiter", "brake", "althold", "stabilize", "auto", "guided", "rtl", "loiter", "land", "loiter"):
        assert core.set_mode(mode).ok, mode
        _keep_pilot(core, hw, 1.0 if mode == "stabilize" else 2.0)  # a pilot is there: no RC failsafe
        assert core.modes.name == mode
        assert core.armed and not core.last.landed
        assert 7.5 < truth_position(hw)[2] < 16.0, mode  # RTL climbs towards RTL_ALT 15 m
        visited.append(mode)
    assert {c.mode for c in core.modes.history} >= {"stabilize", "althold", "loiter", "auto", "guided", "rtl",
                                                     "land", "brake"}


def test_loiter_holds_position_and_the_sticks_move_it_in_the_heading_frame():
    core, hw = airborne(10.0)
    assert core.set_mode("loiter").ok
    start = truth_position(hw)
    _keep_pilot(core, hw, 5.0)
    assert np.linalg.norm(truth_position(hw) - start) < 0.3
    psi = core.last.estimate[6]
    for _ in range(200):  # 2 s of full forward stick at LOIT_SPEED 2 m/s
        core.pilot_input(PilotInput(hw.now_s(), pitch=1.0, throttle=0.5))
        fly(core, hw, core.period_s)
    _keep_pilot(core, hw, 5.0)
    moved = truth_position(hw) - start
    forward = moved[0] * math.cos(psi) + moved[1] * math.sin(psi)
    assert 3.0 < forward < 5.0 and abs(moved[2]) < 0.5


def test_althold_climbs_with_the_throttle_stick_and_holds_when_centred():
    core, hw = airborne(10.0)
    assert core.set_mode("althold").ok
    for _ in range(300):  # 3 s of full throttle: PILOT_CLIMB_MAX 1 m/s
        core.pilot_input(PilotInput(hw.now_s(), throttle=1.0))
        fly(core, hw, core.period_s)
    _keep_pilot(core, hw, 4.0)
    z = truth_position(hw)[2]
    assert 12.3 < z < 13.7
    _keep_pilot(core, hw, 3.0)
    assert abs(truth_position(hw)[2] - z) < 0.2


def test_stabilize_levels_and_the_pitch_stick_tilts():
    core, hw = airborne(10.0)
    assert core.set_mode("stabilize").ok
    for _ in range(100):
        core.pilot_input(PilotInput(hw.now_s(), pitch=0.5, throttle=0.5))
        fly(core, hw, core.period_s)
    theta = hw.simulation.plant.thesis_state()[8]
    assert theta == pytest.approx(math.radians(10.0), abs=math.radians(2.0))  # half of ANGLE_MAX 20 deg
    _keep_pilot(core, hw, 1.5)
    assert abs(hw.simulation.plant.thesis_state()[8]) < math.radians(2.0)


def test_guided_goes_to_a_position_and_holds():
    core, hw = airborne(10.0)
    assert core.go_to_local((15.0, -5.0, 12.0)).ok
    fly(core, hw, 30.0)
    assert np.linalg.norm(truth_position(hw) - [15.0, -5.0, 12.0]) < 0.3


def test_guided_go_to_a_wgs84_position():
    core, hw = airborne(10.0)
    lat, lon, _ = core.projection.to_geodetic(-8.0, 6.0, 0.0)
    assert core.go_to(lat, lon, 10.0).ok
    fly(core, hw, 25.0)
    assert np.linalg.norm(truth_position(hw)[:2] - [-8.0, 6.0]) < 0.3


def test_brake_stops_and_holds():
    core, hw = airborne(10.0)
    core.go_to_local((40.0, 0.0, 10.0))
    fly(core, hw, 8.0)
    assert core.set_mode("brake").ok
    fly(core, hw, 6.0)
    held = truth_position(hw)
    fly(core, hw, 4.0)
    assert np.linalg.norm(truth_position(hw) - held) < 0.1
    assert np.linalg.norm(hw.simulation.plant.thesis_state()[[1, 3]]) < 0.05


def test_land_descends_at_land_speed_and_disarms_at_touchdown():
    core, hw = airborne(6.0)
    assert core.set_mode("land").ok
    fly(core, hw, 4.0)
    vz = hw.simulation.plant.thesis_state()[5]
    assert vz == pytest.approx(-core.params["LAND_SPEED"], abs=0.1)
    out = fly(core, hw, 20.0, until=lambda o: not o.armed)
    assert not out.armed and hw.simulation.plant.landed
    assert hw.simulation.plant.touchdown_speed_mps < 0.7
    assert "disarmed: landed" in [text for _, _, text in core.take_events()]


def test_rtl_from_50_m_away_lands_within_1_5_m_of_home():
    core, hw = airborne(10.0)
    core.go_to_local((40.0, 30.0, 10.0))  # 50 m from home
    fly(core, hw, 60.0)
    assert np.linalg.norm(truth_position(hw)[:2] - [40.0, 30.0]) < 0.5
    assert core.set_mode("rtl").ok
    phases = set()
    out = None
    for _ in range(int(180 / 0.5)):
        out = fly(core, hw, 0.5)
        phases.add(core.modes.current.status)
        if not out.armed:
            break
    assert phases >= {"climb", "return", "loiter", "descend"}
    assert not out.armed and hw.simulation.plant.landed
    assert np.linalg.norm(truth_position(hw)[:2]) < 1.5


def test_rtl_climbs_to_rtl_alt_first():
    core, hw = airborne(5.0)
    core.go_to_local((20.0, 0.0, 5.0))
    fly(core, hw, 25.0)
    assert core.set_mode("rtl").ok
    peak = 0.0
    for _ in range(60):
        fly(core, hw, 0.5)
        peak = max(peak, truth_position(hw)[2])
    assert peak == pytest.approx(core.params["RTL_ALT"], abs=0.5)


def test_a_full_auto_mission_from_arming_to_landed_and_disarmed():
    core, hw = ready_vehicle()
    extra = [MissionItem(C.DO_CHANGE_SPEED, p2=2.0),
             MissionItem(C.DO_JUMP, p1=3, p2=1),            # fly the last two corners once more
             MissionItem(C.CONDITION_YAW, p1=0.0),          # face North
             MissionItem(C.NAV_LOITER_TIME, *core.projection.to_geodetic(5.0, 5.0, 0.0)[:2], 6.0, p1=2.0)]
    mission = _square_mission(core, extra=extra)
    assert core.set_mission(mission).ok
    assert core.set_mode("auto").ok
    assert core.arm().ok
    seen_modes, out = set(), None
    for _ in range(int(300 / 0.5)):
        out = fly(core, hw, 0.5)
        seen_modes.add(out.mode)
        if not out.armed:
            break
    auto = core.modes.modes["auto"]
    assert auto.executor.reached == [1, 2, 3, 4, 5, 6, 3, 4, 5, 6, 7, 8]
    assert seen_modes >= {"auto", "rtl"}
    assert not out.armed and hw.simulation.plant.landed
    assert np.linalg.norm(truth_position(hw)[:2]) < 1.5


def test_auto_heading_change_keeps_the_position_loop_stable():
    core, hw = airborne(8.0)
    items = _square_mission(core, side_m=8.0)[:2] + [MissionItem(C.CONDITION_YAW, p1=180.0),
                                                      *_square_mission(core, side_m=8.0)[2:]]
    assert core.set_mission(items).ok
    assert core.set_mode("auto").ok
    fly(core, hw, 60.0, until=lambda o: core.modes.name != "auto")
    psi = hw.simulation.plant.thesis_state()[6]
    assert math.remainder(psi - (math.pi / 2 - math.pi), 2 * math.pi) == pytest.approx(0.0, abs=0.1)
    assert core.modes.modes["auto"].executor.reached[-1] == 5


def test_the_controller_kind_changes_in_flight_without_a_bump():
    core, hw = airborne(10.0)
    assert core.set_mode("loiter").ok
    fly(core, hw, 2.0)
    start = truth_position(hw)
    worst = 0.0
    for kind in (1, 0, 1):
        core.params.set("CTL_TYPE", kind)
        for _ in range(300):
            fly(core, hw, core.period_s)
            worst = max(worst, float(np.linalg.norm(truth_position(hw) - start)))
    assert worst < 0.15
    assert core._controller.kind == "hinf"


# -- refusals --------------------------------------------------------------------------------------


def test_position_modes_are_refused_without_a_position_and_the_mode_stays():
    core, hw = ready_vehicle(failed_sensors={GnssSample})  # no GNSS fix
    for mode in ("loiter", "auto", "guided", "rtl", "brake"):
        outcome = core.set_mode(mode)
        assert outcome.result == CommandResult.DENIED
        assert "needs a position" in outcome.reason
        assert core.modes.name == "stabilize"


def test_mode_refusals_name_their_reason():
    core, hw = ready_vehicle()
    assert core.set_mode("auto").reason == "auto: no mission loaded"
    assert core.set_mode("rtl").reason == "rtl: already landed"
    assert "unknown mode" in core.set_mode("acro").reason
    assert core.takeoff(10.0).reason == "take-off needs Guided mode"
    core.set_mode("guided")
    assert core.takeoff(10.0).reason == "not armed"
    assert "outside" in core.takeoff(float("nan")).reason
    assert core.go_to_local((1.0, 1.0, 5.0)).reason == "go-to needs Guided mode" or \
        core.go_to_local((1.0, 1.0, 5.0)).reason == "not flying: take off first"


def test_a_lost_gnss_in_flight_refuses_position_modes():
    core, hw = airborne(10.0)
    core.set_mode("althold")
    hw.failed_sensors.add(GnssSample)
    fly(core, hw, core.params["FS_GNSS_TIMEOUT"] + 1.5)
    assert "needs a position" in core.set_mode("loiter").reason
    assert core.modes.name == "althold"


def test_an_invalid_mission_is_refused_and_the_loaded_one_kept():
    core, hw = ready_vehicle()
    good = _square_mission(core)
    assert core.set_mission(good).ok
    bad = list(good)
    bad[3] = MissionItem(C.NAV_WAYPOINT, 95.0, 0.0, 5.0)
    outcome = core.set_mission(bad)
    assert outcome.result == CommandResult.DENIED and "mission item 3" in outcome.reason
    assert core.mission == good
    for item, words in ((MissionItem(C.NAV_WAYPOINT, good[2].lat_deg, good[2].lon_deg, float("nan")), "NaN"),
                        (MissionItem(C.DO_JUMP, p1=99), "jump target"),
                        (MissionItem(999), "not supported"),
                        (MissionItem(C.NAV_TAKEOFF, alt_rel_m=0.5), "take-off altitude"),
                        (MissionItem(C.DO_CHANGE_SPEED, p2=-1.0), "speed")):
        assert words in core.set_mission(good[:2] + [item]).reason
    assert core.mission == good
