"""A flown flight log read by pymavlink's own log tools (issue 17): mavtogpx.py, mavflighttime.py,
mavparms.py and mavflightmodes.py, run unmodified on the .tlog of a mission flown by ``fcd run --sitl``.

Each answer is checked against the flight: the track's points against the fixes in the log, the
flight time and distance against the plant's truth (SIM_STATE), the parameters against what the
vehicle serves afterwards, the modes against the ones flown.
"""

from __future__ import annotations

import math
import re
import subprocess
import sys
from pathlib import Path

import pytest

from mavlink_helpers import BIN, VehicleProcess, mavutil
from pymavlink.mavextra import distance_two

pytestmark = pytest.mark.e2e

M = mavutil.mavlink
#: mavflighttime.py's "in the air" threshold for this flight [m/s] (its default, 3, is above WP_SPEED).
GROUNDSPEED_MPS = 1.0
LEG_NORTH_M = 40.0


def _tool(name: str, *args) -> str:
    done = subprocess.run([sys.executable, str(BIN / name), *map(str, args)], capture_output=True, text=True,
                          timeout=300)
    assert done.returncode == 0, done.stdout + done.stderr
    return done.stdout


def _fly_the_mission(vehicle: VehicleProcess) -> dict[str, float]:
    """Take off in Guided, fly one straight 40 m leg north in Auto (changing WPNAV_SPEED on the way), land
    there; returns every parameter the vehicle serves afterwards (the hover thrust learned at disarm too)."""
    here = vehicle.recv("GLOBAL_POSITION_INT", timeout=60)
    lat, lon = here.lat, here.lon
    north = lat + round(LEG_NORTH_M / 111_320.0 * 1e7)
    rows = [(0, 16, 0, 0, 0, 0, lat, lon, 0.0, 1), (3, 22, 0, 0, 0, 0, 0, 0, 5.0, 1),
            (3, 16, 0, 0, 0, 0, north, lon, 5.0, 1), (3, 21, 0, 0, 0, 0, 0, 0, 0.0, 1)]
    assert vehicle.upload_mission(rows).type == M.MAV_MISSION_ACCEPTED
    assert vehicle.command(M.MAV_CMD_DO_SET_MODE, 1, 4) == 0  # Guided
    vehicle.arm_when_ready()
    assert vehicle.command(M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 5.0) == 0
    assert vehicle.recv("GLOBAL_POSITION_INT", lambda m: m.relative_alt > 4500, timeout=60) is not None
    assert vehicle.command(M.MAV_CMD_DO_SET_MODE, 1, 3) == 0  # Auto
    assert vehicle.recv("GLOBAL_POSITION_INT", lambda m: m.lat > lat + (north - lat) // 4, timeout=120) is not None
    vehicle.mav.manual_control_send(1, 0, 0, 500, 0, 0)  # sticks centred: in Auto, nothing to do
    vehicle.mav.param_set_send(1, 1, b"WPNAV_SPEED", 250.0, M.MAV_PARAM_TYPE_REAL32)  # in flight
    assert vehicle.recv("PARAM_VALUE", lambda m: m.param_id == "WPNAV_SPEED", timeout=10).param_value == 250.0
    assert vehicle.recv("HEARTBEAT", lambda m: not m.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED, timeout=180)
    vehicle.drain()
    vehicle.mav.param_request_list_send(1, 1)
    served: dict[str, float] = {}
    while (m := vehicle.recv("PARAM_VALUE", timeout=5)) is not None:
        served[m.param_id] = m.param_value
        if len(served) == m.param_count:
            break
    return served, rows


def _read(log: Path, types: list[str] | None) -> list:
    mlog = mavutil.mavlink_connection(str(log))
    messages = []
    while (m := mlog.recv_match(type=types)) is not None:
        if m.get_type() == "BAD_DATA":
            continue
        messages.append(m)
    return messages


def test_pymavlink_log_tools_read_a_flown_log(tmp_path):
    with VehicleProcess(tmp_path, params={"WP_SPEED": 2.0, "DISARM_DELAY": 2.0}) as vehicle:
        served, rows = _fly_the_mission(vehicle)
    (log,) = (tmp_path / "logs").glob("flight-*.tlog")

    # What a ground station's log holds beside the periods' records.
    kinds = {m.get_type() for m in _read(log, None)}
    assert {"GLOBAL_POSITION_INT", "GPS_RAW_INT", "SYS_STATUS", "BATTERY_STATUS", "VFR_HUD", "ESTIMATOR_STATUS",
            "COMMAND_LONG", "COMMAND_ACK", "MANUAL_CONTROL", "PARAM_VALUE", "MISSION_COUNT"} <= kinds
    items = _read(log, ["MISSION_ITEM_INT"])  # the mission in force at arming, item 0 as home
    assert [(m.seq, m.command, m.x, m.y) for m in items[1:]] == [(i, r[1], r[6], r[7]) for i, r in enumerate(rows)][1:]
    estimator = _read(log, ["ESTIMATOR_STATUS"])
    assert all(m.flags & M.ESTIMATOR_POS_HORIZ_ABS for m in estimator)
    assert sum(m.pos_vert_ratio < 1.0 for m in estimator) == len(estimator)  # ideal sensors: every sample accepted

    # mavtogpx.py: a point for every fix and every position estimate after the first fix.
    fixes, truth = _read(log, ["GPS_RAW_INT", "GLOBAL_POSITION_INT"]), _read(log, ["SIM_STATE"])
    first_fix = next(i for i, m in enumerate(fixes) if m.get_type() == "GPS_RAW_INT" and m.fix_type >= 2)
    points = [m for m in fixes[first_fix:] if m.lat and m.lon]
    out = _tool("mavtogpx.py", log)
    assert f"with {len(points)} points" in out
    assert Path(str(log) + ".gpx").read_text().count("<trkpt") == len(points)

    # mavflighttime.py: the time above its groundspeed threshold and the distance, against the truth.
    out = _tool("mavflighttime.py", "--groundspeed", GROUNDSPEED_MPS, log)
    minutes, seconds = map(int, re.search(r"Total time in air: (\d+):(\d+)", out).groups())
    distance_m = float(re.search(r"Total distance travelled: ([\d.]+) meters", out).group(1))
    moving = [m._timestamp for m in truth if math.hypot(m.vn, m.ve) > GROUNDSPEED_MPS]
    assert moving and 60 * minutes + seconds == pytest.approx(moving[-1] - moving[0], abs=1.0)
    flown = sum(distance_two(a, b) for a, b in zip(truth, truth[1:]))
    assert flown > 0.9 * LEG_NORTH_M and distance_m == pytest.approx(flown, rel=0.05)

    # mavparms.py: every parameter as the vehicle serves it, and the change made in flight.
    logged = dict(line.rsplit(None, 1) for line in _tool("mavparms.py", log).splitlines() if line.strip())
    assert set(logged) == set(served)
    differ = {name: (logged[name], value) for name, value in served.items()
              if float(logged[name]) != pytest.approx(value, rel=1e-6, abs=1e-6)}
    assert not differ
    changes = _tool("mavparms.py", "--changes", log)
    assert re.search(r"WPNAV_SPEED\s+200\.0+ -> 250\.0+", changes), changes

    # mavflightmodes.py: the modes in the order flown (Auto hands the mission's land item to Land).
    modes = re.findall(r"MAV\.flightmode=(\S+)", _tool("mavflightmodes.py", log))
    assert [mode for i, mode in enumerate(modes) if i == 0 or modes[i - 1] != mode] == ["GUIDED", "AUTO", "LAND"]
