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
import sys
import time

import pytest

from mavlink_helpers import VehicleProcess, mavutil
from test_mavlink_mission import _upload
from test_mavlink_params import _set

pytestmark = pytest.mark.e2e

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


def _move_state(vehicle: VehicleProcess, directory,
                what=("logs", "params.json", "mission.json", "signing.key")) -> None:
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

            vehicle.mav.setup_signing_send(1, 1, list(range(1, 33)), 0)
            _texts_until(vehicle, "signing key not stored")
            vehicle.drain()
            assert vehicle.command(512, 148) == m.MAV_RESULT_ACCEPTED  # still served unsigned: signing unchanged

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


# -- each path alone, in process ----------------------------------------------------------------------------


@pytest.mark.unit
def test_stores_that_cannot_be_read_at_start_are_reported_and_the_daemon_starts_on_defaults(tmp_path):
    from fcd.mission.store import load_mission
    from fcd.params.registry import ParameterSet
    from fcd.params.store import load_parameters

    blocker = tmp_path / "blocker"
    blocker.write_text("a file where the state directory should be")
    params = ParameterSet()
    report = load_parameters(blocker / "params.json", params)
    assert report.loaded == 0 and report.problems == [
        f"parameter store {blocker / 'params.json'} cannot be read (Not a directory); using defaults"]
    assert params.values() == ParameterSet().values()
    items, problems = load_mission(blocker / "mission.json")
    assert items == [] and problems == [
        f"mission store {blocker / 'mission.json'} cannot be read (Not a directory); starting empty"]


def test_a_signing_key_that_cannot_be_read_at_start_is_exit_2_with_one_line(tmp_path):
    blocker = tmp_path / "blocker"
    blocker.write_text("a file where the key's folder should be")
    vehicle = VehicleProcess(tmp_path, extra_config=f'[signing]\nkey_path = "{blocker / "signing.key"}"\n'
                                                    "require = true\n")
    run = subprocess.run([sys.executable, "-m", "fcd", "run", "--sitl", "--lockstep", "--config", str(vehicle.config)],
                         capture_output=True, text=True, timeout=120)
    assert run.returncode == 2
    assert run.stderr.strip().splitlines() == [
        f"fcd run: config: signing.key_path: cannot read {blocker / 'signing.key'} (Not a directory)"]


@pytest.mark.scenario
def test_a_period_that_cannot_be_encoded_is_dropped_and_counted_and_the_log_goes_on(tmp_path):
    import dataclasses

    from daemon_helpers import ready_vehicle
    from fcd.mavlink.tlog import FlightLog

    core, _ = ready_vehicle(settle_s=0.5)
    faults = []
    flight_log = FlightLog(tmp_path / "logs", on_fault=faults.append)
    armed = dataclasses.replace(core.last, armed=True)
    flight_log.period(armed)
    flight_log.period(dataclasses.replace(armed, t_s=float("nan")))  # a bug upstream: no integer time stamp
    flight_log.period(dataclasses.replace(armed, t_s=armed.t_s + 0.01))
    assert flight_log.dropped_records == 1 and flight_log.open and not faults and not flight_log.fault
    flight_log.close()
    reader = mavutil.mavlink_connection(str(flight_log.path))
    assert len([m for m in iter(lambda: reader.recv_match(type="ATTITUDE"), None)]) == 2


@root_only
def test_a_log_that_fills_its_filesystem_stops_with_its_reason_and_the_check_keeps_it_from_arming(tmp_path):
    import dataclasses

    from daemon_helpers import ready_vehicle
    from fcd.mavlink.tlog import FlightLog

    core, _ = ready_vehicle(settle_s=0.5)
    with _tmpfs(tmp_path / "card", "128k") as card:
        faults = []
        flight_log = FlightLog(card, on_fault=faults.append)
        assert flight_log.check() == ""
        out = dataclasses.replace(core.last, armed=True)
        for i in range(2000):  # 20 s at 100 Hz: far more than 128 KiB
            flight_log.period(dataclasses.replace(out, t_s=out.t_s + 0.01 * i))
        assert not flight_log.open and flight_log.write_failures == 1
        assert faults == [f"{flight_log.path.name}: No space left on device; logging stopped"]
        flight_log.period(dataclasses.replace(out, armed=False))  # disarmed: checked again, still full
        assert faults[-1] == f"{card}: 0 KiB free" and flight_log.fault == faults[-1]


async def test_a_telemetry_builder_that_raises_loses_its_message_not_the_link(monkeypatch):
    import asyncio

    from daemon_helpers import ready_vehicle
    from fcd.daemon.runtime import Daemon, Pacing
    from fcd.mavlink import telemetry
    from fcd.mavlink.endpoint import VehicleEndpoint
    from mavlink_helpers import free_udp_port

    def broken(out, status, projection):
        raise ZeroDivisionError("a builder's bug")

    monkeypatch.setitem(telemetry.BUILDERS, "ATTITUDE", broken)
    core, hw = ready_vehicle(settle_s=0.5)
    daemon = Daemon(core, hw, Pacing(lockstep=True))
    port = free_udp_port()
    client = mavutil.mavlink_connection(f"udpin:127.0.0.1:{port}", source_system=255)
    endpoint = VehicleEndpoint(daemon, [f"udpout:127.0.0.1:{port}"])
    runner = asyncio.ensure_future(daemon.run([lambda d: endpoint.run()]))
    loop = asyncio.get_running_loop()
    try:
        heard = []
        for _ in range(3):  # heartbeats go on, at 1 Hz, while every ATTITUDE fails
            heard.append(await loop.run_in_executor(None, lambda: client.recv_match(type="HEARTBEAT", blocking=True,
                                                                                    timeout=10)))
        assert all(heard) and endpoint.handler_errors >= 3 and not runner.done()
    finally:
        daemon.request_stop("test")
        assert await asyncio.wait_for(runner, 30) == 0
        client.close()


@pytest.mark.unit
def test_a_sensor_source_whose_poll_raises_loses_its_samples_not_the_period():
    from fcd.messages import BaroSample
    from fcd.sensors.hub import SourceHub
    from fcd.sensors.source import SourceStatus

    class Source:  # the SensorSource protocol: one source that works and one with a bug
        def __init__(self, name, broken):
            self.name, self.broken = name, broken

        def start(self):
            pass

        def poll(self, now_s):
            if self.broken:
                raise IndexError("a decoder's bug")
            return [BaroSample(now_s, 1013.25)]

        def status(self, now_s):
            return SourceStatus(now_s, True, True, "")

        def close(self):
            pass

    hub = SourceHub([Source("broken", True), Source("good", False)], clock=lambda: 1.0)
    for _ in range(3):
        assert hub.read() == [BaroSample(1.0, 1013.25)]
    assert hub.poll_failures == {"broken": 3}
