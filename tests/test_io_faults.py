"""Files the daemon writes never take the vehicle down: a log directory that cannot be written is a pre-arm
failure, a full filesystem in flight stops logging and refuses store writes, and the flight goes on.

The full filesystem is a real one: a small tmpfs, mounted as root (skipped otherwise).  The daemon is a real
``fcd run --sitl --lockstep`` process flown by pymavlink (docs/daemon.md, "What the I/O side may not do").
"""

from __future__ import annotations

import contextlib
import os
import shutil
import subprocess
import time

import pytest

from mavlink_helpers import VehicleProcess, mavutil
from test_mavlink_mission import _upload
from test_mavlink_params import _set

m = mavutil.mavlink
ARM, TAKEOFF, LAND, SET_MODE = 400, 22, 21, 176
GUIDED = 4
LOGGING = m.MAV_SYS_STATUS_LOGGING
#: In lockstep an armed vehicle on the ground disarms after DISARM_DELAY simulated seconds: keep it armed.
PARAMS = {"DISARM_DELAY": 127.0, "FS_GCS_ENABLE": 0}
#: Only a hang takes this long [s].
ANSWER_S = 60.0

root_only = pytest.mark.skipif(os.geteuid() != 0 or shutil.which("mount") is None,
                               reason="mounting a small tmpfs needs root")


def _move_state(vehicle: VehicleProcess, directory, what=("logs", "params.json", "mission.json")) -> None:
    """Point the config's log directory and stores at ``directory`` instead of the vehicle's state directory."""
    text = vehicle.config.read_text()
    for name in what:
        text = text.replace(f'"{vehicle.state_dir / name}"', f'"{directory / name}"')
    vehicle.config.write_text(text)


@contextlib.contextmanager
def _tmpfs(path, size: str):
    path.mkdir()
    subprocess.run(["mount", "-t", "tmpfs", "-o", f"size={size},mode=0755", "tmpfs", str(path)], check=True)
    try:
        yield path
    finally:
        subprocess.run(["umount", "-l", str(path)], check=False)


def _texts_until(vehicle: VehicleProcess, needle: str, timeout: float = ANSWER_S) -> list[str]:
    texts = []
    found = vehicle.recv("STATUSTEXT", lambda s: texts.append(s.text) or needle in "".join(texts), timeout)
    assert found is not None, f"no STATUSTEXT with {needle!r}; heard {texts}\n{vehicle.log_tail()}"
    return texts


def _sys_status(vehicle: VehicleProcess):
    status = vehicle.recv("SYS_STATUS", timeout=ANSWER_S)
    assert status is not None
    return status


def test_a_log_directory_that_cannot_be_made_refuses_arming_with_its_reason_until_it_can(tmp_path):
    blocker = tmp_path / "blocker"
    blocker.write_text("a file where the log directory should be")
    vehicle = VehicleProcess(tmp_path, params=PARAMS)
    _move_state(vehicle, blocker, ("logs",))
    with vehicle:
        process = vehicle.process
        deadline = time.monotonic() + ANSWER_S
        texts: list[str] = []
        while "PreArm: Logging failed" not in "".join(texts) and time.monotonic() < deadline:
            assert vehicle.command(ARM, 1) != m.MAV_RESULT_ACCEPTED, "armed without a log directory"
            texts += vehicle.statustexts(0.5)
        joined = "".join(texts)
        assert f"PreArm: Logging failed: {blocker / 'logs'}: Not a directory" in joined, texts
        status = _sys_status(vehicle)
        assert status.onboard_control_sensors_present & LOGGING and status.onboard_control_sensors_enabled & LOGGING
        assert not status.onboard_control_sensors_health & LOGGING
        assert vehicle.process.poll() is None
        blocker.unlink()  # the directory can be made now: the next check finds it, arming is allowed
        _texts_until(vehicle, "Logging ok")
        vehicle.arm_when_ready()
        assert _sys_status(vehicle).onboard_control_sensors_health & LOGGING
    assert process.returncode == 0
    assert list((blocker / "logs").glob("flight-*.tlog"))


@root_only
def test_a_full_filesystem_in_flight_stops_logging_refuses_store_writes_and_the_flight_goes_on(tmp_path):
    with _tmpfs(tmp_path / "card", "512k") as card:
        vehicle = VehicleProcess(tmp_path, params=PARAMS)
        shutil.copy(tmp_path / "params.json", card / "params.json")
        _move_state(vehicle, card)
        with vehicle:
            process = vehicle.process
            assert vehicle.command(SET_MODE, 1, GUIDED) == m.MAV_RESULT_ACCEPTED
            vehicle.arm_when_ready()
            assert vehicle.command(TAKEOFF, 0, 0, 0, 0, 0, 0, 10.0) == m.MAV_RESULT_ACCEPTED
            texts = _texts_until(vehicle, "No space left on device")  # the log filled the card
            assert any(t.startswith("Logging failed: flight-") for t in texts), texts
            status = _sys_status(vehicle)
            assert status.onboard_control_sensors_enabled & LOGGING
            assert not status.onboard_control_sensors_health & LOGGING

            echoed, said = _set(vehicle, "RTL_ALT", 4321.0, texts=(refusals := [])), refusals
            assert echoed is not None and echoed.param_value != 4321.0  # the value the vehicle keeps
            assert any("RTL_ALT not stored: No space left on device" in t for t in said), said

            home = vehicle.recv("GLOBAL_POSITION_INT")
            lat, lon = home.lat / 1e7, home.lon / 1e7
            ack = _upload(vehicle, [(0, 16, 0, 0, lat, lon, 0.0), (3, 16, 0, 0, lat + 1e-4, lon, 10.0)])
            assert ack.type == m.MAV_MISSION_ERROR

            climbed = vehicle.recv("GLOBAL_POSITION_INT", lambda p: p.relative_alt > 9000, ANSWER_S)
            assert climbed is not None, "the vehicle did not reach 10 m with its card full"
            assert vehicle.command(LAND) == m.MAV_RESULT_ACCEPTED
            landed = vehicle.recv("HEARTBEAT", lambda h: not h.base_mode & m.MAV_MODE_FLAG_SAFETY_ARMED, ANSWER_S)
            assert landed is not None, "no landing"
            assert vehicle.recv("GLOBAL_POSITION_INT").relative_alt < 300
            assert vehicle.process.poll() is None
        assert process.returncode == 0
        (log,) = (card / "logs").glob("flight-*.tlog")
        assert log.stat().st_size > 256 * 1024  # what was written before the card filled is kept
        assert "Traceback" not in vehicle.log_tail()
