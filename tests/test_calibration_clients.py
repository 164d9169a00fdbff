"""Calibration through the standard ground stations against ``fcd run --sitl`` (issue 17, item 4).

MAVProxy's ``accelcal`` (older MAVProxy's COMMAND_ACK confirmations), a ground station confirming with
MAV_CMD_ACCELCAL_VEHICLE_POS as QGroundControl does (pymavlink), MAVProxy's ``magcal start`` (DO_START_MAG_CAL,
MAG_CAL_PROGRESS / MAG_CAL_REPORT), ``gyrocal``, ``ahrstrim`` and ``calpress``, and MAVSDK's calibration plugin.  In SITL the simulated user (:mod:`sitl.bench_user`) turns the
vehicle into each position; the offsets found are the noise profile's accelerometer biases.
"""

from __future__ import annotations

import asyncio
import json

import numpy as np
import pytest

from fcd.sensors.calibration import ACCEL_POSITIONS
from mavlink_helpers import MavProxy, VehicleProcess, free_udp_port, mavsdk_autopilot, mavutil
from sitl.sensors.suite import SensorSuite

pytestmark = pytest.mark.e2e

M = mavutil.mavlink
NOISE, SEED = "gnss-module", 7  # seed 7: accelerometer biases up to 0.12 m/s^2, hard iron up to 1.9 uT
SITL = f'[sitl]\nnoise = "{NOISE}"\nseed = {SEED}\n'
#: Wall-clock bound on a hang: the lockstep daemon's simulated seconds take what this machine gives them.
ANSWER_S = 60.0


def _true_accel_bias() -> np.ndarray:
    return np.array(SensorSuite(NOISE, seed=SEED).accel_bias_mps2)


def _stored(state_dir, prefix: str) -> np.ndarray:
    values = json.loads((state_dir / "params.json").read_text())["values"]
    return np.array([values[f"{prefix}_{a}"] for a in "XYZ"])


def _param(vehicle, name: str) -> float:
    vehicle.drain()
    vehicle.mav.param_request_read_send(1, 1, name.encode(), -1)
    m = vehicle.recv("PARAM_VALUE", lambda m: m.param_id == name, timeout=ANSWER_S)
    assert m is not None, f"no PARAM_VALUE {name}"
    return m.param_value


def test_mavproxy_accelcal_magcal_gyrocal_ahrstrim_and_calpress_complete_and_persist(tmp_path):
    port = free_udp_port()
    (tmp_path / "mavproxy").mkdir()
    with VehicleProcess(tmp_path, extra_links=[f"udpout:127.0.0.1:{port}"], extra_config=SITL,
                        params={"FS_GCS_ENABLE": 0}) as vehicle:
        proxy = MavProxy(port, tmp_path / "mavproxy", modules="calibration,misc")
        try:
            at = proxy.expect("online system 1", ANSWER_S)
            proxy.type("accelcal")
            for name in ACCEL_POSITIONS:
                at = proxy.expect(f"Place vehicle {name} and press any key.", ANSWER_S, since=at)
                proxy.type("")  # the key MAVProxy waits for: its COMMAND_ACK(command = position)
            at = proxy.expect("Calibration successful", ANSWER_S, since=at)
            at = proxy.expect("accelerometer calibrated: offsets", ANSWER_S, since=at)
            six = np.array([_param(vehicle, f"INS_ACCOFFS_{a}") for a in "XYZ"])
            proxy.type("magcal start")  # MAV_CMD_DO_START_MAG_CAL; MAVProxy accepts each MAG_CAL_REPORT
            at = proxy.expect("Calibration of compass 0 SUCCESS", ANSWER_S, since=at)
            proxy.type("gyrocal")
            at = proxy.expect("gyro calibrated: bias", ANSWER_S, since=at)
            proxy.type("calpress")
            at = proxy.expect("barometer ground pressure", ANSWER_S, since=at)
            proxy.type("ahrstrim")
            at = proxy.expect("accelerometer level calibrated", ANSWER_S, since=at)
        finally:
            proxy.close()
        level = np.array([_param(vehicle, f"INS_ACCOFFS_{a}") for a in "XYZ"])
        vehicle.stop()
        vehicle.start()  # the calibration survives a restart
        restarted = np.array([_param(vehicle, f"INS_ACCOFFS_{a}") for a in "XYZ"])
        pressure = _param(vehicle, "BARO_GND_PRESS")
        compass = np.array([_param(vehicle, f"COMPASS_OFS_{a}") for a in "XYZ"])
    bias, hard_iron = _true_accel_bias(), np.array(SensorSuite(NOISE, seed=SEED).mag_bias_ut)
    print(f"six positions: offsets {six} m/s^2 (SITL biases {bias}), level {level}; "
          f"compass offsets {compass} uT (SITL hard iron {hard_iron})")
    assert np.allclose(compass, hard_iron, atol=0.5), compass
    assert np.allclose(six, bias, atol=0.01), (six, bias)
    assert np.allclose(level, bias, atol=0.01), (level, bias)  # standing level, the level calibration agrees
    assert np.allclose(restarted, level, atol=1e-5)
    assert np.allclose(_stored(tmp_path, "INS_ACCOFFS"), level, atol=1e-5)
    assert np.allclose(_stored(tmp_path, "INS_ACCSCAL"), 1.0, atol=0.002)
    assert np.any(_stored(tmp_path, "INS_GYROFFS") != 0.0)
    assert 900.0 < pressure < 1100.0


def test_a_ground_station_confirming_with_accelcal_vehicle_pos_completes_the_six_positions(tmp_path):
    """QGroundControl's form: the vehicle asks with COMMAND_LONG MAV_CMD_ACCELCAL_VEHICLE_POS, the ground
    station answers with the same command naming the position."""
    with VehicleProcess(tmp_path, extra_config=SITL, params={"FS_GCS_ENABLE": 0}) as v:
        assert v.command(M.MAV_CMD_PREFLIGHT_CALIBRATION, 0, 0, 0, 0, 1) == M.MAV_RESULT_ACCEPTED
        for position in range(1, 7):
            asked = v.recv("COMMAND_LONG", lambda m: m.command == M.MAV_CMD_ACCELCAL_VEHICLE_POS
                           and m.param1 == position, timeout=ANSWER_S)
            assert asked is not None and (asked.target_system, asked.target_component) == (0, 0), position
            wrong = position % 6 + 1
            assert v.command(M.MAV_CMD_ACCELCAL_VEHICLE_POS, wrong) == M.MAV_RESULT_FAILED
            assert v.command(M.MAV_CMD_ACCELCAL_VEHICLE_POS, position) == M.MAV_RESULT_ACCEPTED
        done = v.recv("COMMAND_LONG", lambda m: m.command == M.MAV_CMD_ACCELCAL_VEHICLE_POS
                      and m.param1 > 6, timeout=ANSWER_S)
        assert done is not None and int(done.param1) == M.ACCELCAL_VEHICLE_POS_SUCCESS, v.log_tail()
        offsets = np.array([_param(v, f"INS_ACCOFFS_{a}") for a in "XYZ"])
    assert np.allclose(offsets, _true_accel_bias(), atol=0.01)


def test_a_compass_calibration_without_autosave_reports_progress_and_waits_to_be_accepted(tmp_path):
    """QGroundControl's and MAVProxy's messages: MAV_CMD_DO_START_MAG_CAL, MAG_CAL_PROGRESS, MAG_CAL_REPORT,
    MAV_CMD_DO_ACCEPT_MAG_CAL; here with autosave 0, so nothing is stored before the accept."""
    with VehicleProcess(tmp_path, extra_config=SITL, params={"FS_GCS_ENABLE": 0}) as v:
        assert v.command(M.MAV_CMD_DO_START_MAG_CAL, 2) == M.MAV_RESULT_FAILED  # compass 1: there is none
        assert v.command(M.MAV_CMD_DO_ACCEPT_MAG_CAL) == M.MAV_RESULT_FAILED  # nothing to accept yet
        assert v.command(M.MAV_CMD_DO_START_MAG_CAL, 0, 0, 0) == M.MAV_RESULT_ACCEPTED
        progress = []
        while (m := v.recv(["MAG_CAL_PROGRESS", "MAG_CAL_REPORT"], timeout=ANSWER_S)).get_type() != "MAG_CAL_REPORT":
            progress.append(m.completion_pct)
        assert len(progress) >= 2 and progress == sorted(progress) and progress[-1] > progress[0], progress
        assert (m.compass_id, m.cal_status, m.autosaved) == (0, M.MAG_CAL_SUCCESS, 0)
        hard_iron_mg = 10.0 * np.array(SensorSuite(NOISE, seed=SEED).mag_bias_ut)  # ArduPilot's milligauss
        assert np.allclose([m.ofs_x, m.ofs_y, m.ofs_z], hard_iron_mg, atol=5.0) and 0.0 < m.fitness < 20.0
        assert _param(v, "COMPASS_OFS_Y") == 0.0  # waits for the accept
        assert v.command(M.MAV_CMD_DO_ACCEPT_MAG_CAL) == M.MAV_RESULT_ACCEPTED
        stored = np.array([_param(v, f"COMPASS_OFS_{a}") for a in "XYZ"])
    assert np.allclose(10.0 * stored, [m.ofs_x, m.ofs_y, m.ofs_z], atol=1e-3)
    assert np.allclose(_stored(tmp_path, "COMPASS_OFS"), stored, atol=1e-5)


async def _mavsdk_calibrations(port: int) -> dict[str, str]:
    """Each of MAVSDK's calibrations, as its calibration example calls them: how each ended."""
    from mavsdk.asyncio.plugins.calibration import CalibrationAsync, CalibrationError, CalibrationResult

    ended = {}
    async with mavsdk_autopilot(port) as system:
        calibration = CalibrationAsync(system)
        for name in ("gyro", "accelerometer", "magnetometer", "level_horizon"):
            try:
                async for result, _ in getattr(calibration, f"calibrate_{name}")():
                    ended[name] = CalibrationResult(result).name
            except CalibrationError as error:
                ended[name] = CalibrationResult(error.result).name
    return ended


def _mavsdk_against_fcd(tmp_path) -> tuple[dict[str, str], list[str]]:
    """MAVSDK's calibrations against a daemon, and the daemon's STATUSTEXTs meanwhile (our pymavlink client)."""
    port = free_udp_port()
    with VehicleProcess(tmp_path, extra_links=[f"udpout:127.0.0.1:{port}"], extra_config=SITL,
                        params={"FS_GCS_ENABLE": 0}) as vehicle:
        ended = asyncio.run(asyncio.wait_for(_mavsdk_calibrations(port), 300))
        texts = vehicle.statustexts(3.0)
    return ended, texts


def test_mavsdk_refuses_every_calibration_of_an_ardupilot_itself_without_asking_the_vehicle(tmp_path):
    """Which side refuses: MAVSDK's calibration plugin answers UNSUPPORTED for any autopilot but PX4
    (``effective_autopilot() != Autopilot::Px4`` in calibration_impl.cpp) and sends nothing; fcd, an
    ArduCopter in its HEARTBEAT, never hears a PREFLIGHT_CALIBRATION.  When this fails, MAVSDK has learnt
    ArduPilot's calibration: make the strict xfail below pass."""
    ended, texts = _mavsdk_against_fcd(tmp_path)
    assert ended == dict.fromkeys(("gyro", "accelerometer", "magnetometer", "level_horizon"), "UNSUPPORTED")
    assert not any("calibration started" in t or t.startswith("Place vehicle") for t in texts), texts


@pytest.mark.xfail(strict=True, reason="MAVSDK 4.1.0 refuses calibration client-side for every non-PX4 "
                                       "autopilot (measured: UNSUPPORTED for all four, no command sent)")
def test_mavsdk_calibrations_complete(tmp_path):
    ended, _ = _mavsdk_against_fcd(tmp_path)
    assert ended == dict.fromkeys(("gyro", "accelerometer", "magnetometer", "level_horizon"), "SUCCESS")
