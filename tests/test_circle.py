"""Circle (ArduCopter's mode 7) and MAV_CMD_DO_ORBIT (issue 17), flown in the daemon's core on the SITL plant,
then end to end: MAVSDK's upstream do_orbit example's call and MAVProxy's ``mode CIRCLE``."""

from __future__ import annotations

import asyncio
import math

import numpy as np
import pytest

from daemon_helpers import airborne, fly, truth_position
from fcd.modes.base import PilotInput
from mavlink_helpers import MavProxy, VehicleProcess, free_udp_port, mavsdk_autopilot, mavutil

pytestmark = pytest.mark.scenario

M = mavutil.mavlink


def _track(core, hw, seconds: float, center) -> tuple[np.ndarray, np.ndarray, list[float]]:
    """Distance to ``center`` and the angle round it (counter-clockwise from east, unwrapped) of the truth,
    and the truth's heading's error from facing the centre, each period, the sticks centred."""
    radii, angles, facing = [], [], []
    for _ in range(int(round(seconds / core.period_s))):
        core.pilot_input(PilotInput(hw.now_s(), throttle=0.5))
        fly(core, hw, core.period_s)
        p = truth_position(hw)
        d = p[:2] - np.asarray(center[:2])
        radii.append(float(np.hypot(*d)))
        angles.append(math.atan2(d[1], d[0]))
        psi = hw.simulation.plant.thesis_state()[6]
        facing.append(abs(math.remainder(psi - math.atan2(-d[1], -d[0]), 2 * math.pi)))
    return np.array(radii), np.unwrap(angles), facing


def test_circle_starts_on_a_circle_ahead_and_turns_clockwise_at_circle_rate():
    core, hw = airborne(10.0)
    radius, rate_dps = core.params["CIRCLE_RADIUS"], core.params["CIRCLE_RATE"]
    psi = core.last.estimate[6]
    here = truth_position(hw)
    center = here[:2] + radius * np.array([math.cos(psi), math.sin(psi)])
    assert core.set_mode("circle").ok
    radii, angles, facing = _track(core, hw, 60.0, center)
    half = len(radii) // 2
    assert np.max(np.abs(radii - radius)) < 1.0  # on the circle all along, within a metre
    # Clockwise seen from above: the angle decreases, at the rate the circle's acceleration allows.
    expected = min(math.radians(rate_dps), math.sqrt(1.0 / radius))
    measured = -(angles[-1] - angles[half]) / ((len(angles) - half) * core.period_s)
    assert measured == pytest.approx(expected, rel=0.05)
    assert max(facing[half:]) < math.radians(10.0)  # facing the centre
    assert abs(truth_position(hw)[2] - here[2]) < 0.5


@pytest.mark.parametrize("radius_m, yaw_behaviour", [(8.0, 0), (-8.0, 1), (8.0, 3)])
def test_an_orbit_flies_to_its_circle_then_round_it_in_its_direction_and_heading(radius_m, yaw_behaviour):
    core, hw = airborne(10.0)
    here = truth_position(hw)
    lat, lon, _ = core.projection.to_geodetic(here[0] + 20.0, here[1], 0.0)
    speed = 2.0
    assert core.orbit(lat, lon, math.nan, radius_m, speed, yaw_behaviour).ok
    assert core.modes.name == "circle"
    center = (here[0] + 20.0, here[1])
    fly(core, hw, 20.0)  # there, 12 m away, and on the circle
    psi_before = hw.simulation.plant.thesis_state()[6]
    radii, angles, facing = _track(core, hw, 30.0, center)
    assert np.max(np.abs(radii - abs(radius_m))) < 1.0
    rate = (angles[-1] - angles[0]) / (len(angles) * core.period_s)  # counter-clockwise positive
    assert -math.copysign(1.0, radius_m) * rate == pytest.approx(speed / abs(radius_m), rel=0.05)
    psi = hw.simulation.plant.thesis_state()[6]
    if yaw_behaviour == 0:
        assert max(facing) < math.radians(10.0)
    elif yaw_behaviour == 1:
        assert abs(math.remainder(psi - psi_before, 2 * math.pi)) < math.radians(5.0)
    else:  # along the circle: a quarter turn from facing the centre
        assert abs(facing[-1] - math.pi / 2) < math.radians(10.0)


def test_orbit_refusals_name_their_reason():
    core, hw = airborne(10.0)
    outcome = core.orbit(math.nan, math.nan, math.nan, 5.0, 1.0, 2)
    assert not outcome.ok and "yaw behaviour 2" in outcome.reason
    outcome = core.orbit(95.0, 0.0, math.nan, 5.0, 1.0, 0)
    assert not outcome.ok and outcome.reason.startswith("Orbit:")
    assert core.modes.name == "guided"
    assert core.orbit(math.nan, math.nan, math.nan, math.nan, math.nan, 0).ok  # defaults: round the vehicle


async def _upstream_do_orbit(port: int) -> dict:
    """The call of MAVSDK-Python's examples/do_orbit.py, the centre 15 m north of the vehicle."""
    from mavsdk.plugins.action import OrbitYawBehavior
    from mavsdk.asyncio.plugins.action import ActionAsync
    from mavsdk.asyncio.plugins.telemetry import TelemetryAsync

    async with mavsdk_autopilot(port) as system:
        telemetry, action = TelemetryAsync(system), ActionAsync(system)
        async for position in telemetry.subscribe_position():
            break
        await action.arm()
        await action.takeoff()
        async for position in telemetry.subscribe_position():
            if position.relative_altitude_m > 2.0:
                break
        north = position.latitude_deg + 15.0 / 111_320.0
        await action.do_orbit(radius_m=10, velocity_ms=2, yaw_behavior=OrbitYawBehavior.HOLD_FRONT_TO_CIRCLE_CENTER,
                              latitude_deg=north, longitude_deg=position.longitude_deg,
                              absolute_altitude_m=position.absolute_altitude_m + 3)
        async for mode in telemetry.subscribe_flight_mode():
            break
        return {"center": (north, position.longitude_deg), "mode": mode.name}


@pytest.mark.e2e
def test_mavsdk_do_orbit_flies_circle_round_its_centre(tmp_path):
    port = free_udp_port()
    with VehicleProcess(tmp_path, extra_links=[f"udpout:127.0.0.1:{port}"],
                        params={"FS_GCS_ENABLE": 0}) as vehicle:
        report = asyncio.run(asyncio.wait_for(_upstream_do_orbit(port), 300))
        assert vehicle.recv("HEARTBEAT", lambda m: m.custom_mode == 7, timeout=30) is not None
        lat0, lon0 = report["center"]
        distances = []
        deadline = vehicle.recv("SYSTEM_TIME", timeout=10).time_boot_ms + 60_000
        while (m := vehicle.recv("GLOBAL_POSITION_INT", timeout=10)) is not None and m.time_boot_ms < deadline:
            north = (m.lat * 1e-7 - lat0) * 111_320.0
            east = (m.lon * 1e-7 - lon0) * 111_320.0 * math.cos(math.radians(lat0))
            distances.append(math.hypot(north, east))
    settled = distances[len(distances) // 2:]
    assert settled and max(abs(d - 10.0) for d in settled) < 1.5


@pytest.mark.e2e
def test_mavproxy_mode_circle(tmp_path):
    port = free_udp_port()
    with VehicleProcess(tmp_path, extra_links=[f"udpout:127.0.0.1:{port}"], params={"FS_GCS_ENABLE": 0}) as vehicle:
        assert vehicle.command(M.MAV_CMD_DO_SET_MODE, 1, 4) == 0
        vehicle.arm_when_ready()
        assert vehicle.command(M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 5.0) == 0
        assert vehicle.recv("GLOBAL_POSITION_INT", lambda m: m.relative_alt > 4500, timeout=60) is not None
        (tmp_path / "mavproxy").mkdir()
        proxy = MavProxy(port, tmp_path / "mavproxy", modules="mode")
        try:
            at = proxy.expect("GUIDED", 60)
            proxy.type("mode CIRCLE")
            proxy.expect("CIRCLE", 30, since=at)
        finally:
            proxy.close()
        assert vehicle.recv("HEARTBEAT", lambda m: m.custom_mode == 7, timeout=10) is not None
