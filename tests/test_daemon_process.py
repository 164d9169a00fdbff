"""``fcd run --sitl`` as a process, flown by a real MAVLink client (pymavlink), stopped by signals.

The daemon runs in lockstep (simulated time as fast as the machine goes); the
client talks MAVLink 2 over UDP as a ground station would.
"""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import time

import pytest

os.environ.setdefault("MAVLINK20", "1")
from pymavlink import mavutil  # noqa: E402
from sitl.loopback import free_udp_port

pytestmark = pytest.mark.e2e

ARM, TAKEOFF, SET_MODE = 400, 22, 176
GUIDED = 4
#: How long an answer is waited for [s]: only a hang takes this long, a loaded machine does not.
ANSWER_S = 30.0
#: In lockstep an armed vehicle left on the ground disarms after DISARM_DELAY simulated seconds, a second or two of
#: wall clock: at its longest, the take-off after arming still finds it armed on a loaded machine.
PARAMS = {"DISARM_DELAY": 127.0}


class Vehicle:
    """A daemon process and a pymavlink client connected to it."""

    def __init__(self, tmp_path, pacing=("--lockstep",), env=None) -> None:
        port = free_udp_port()
        self.logs = tmp_path / "logs"
        config = tmp_path / "fcd.toml"
        config.write_text(f'[links]\nmavlink = ["udpout:127.0.0.1:{port}"]\n[logs]\ndirectory = "{self.logs}"\n'
                          f'[params]\npath = "{tmp_path / "params.json"}"\n')
        (tmp_path / "params.json").write_text(json.dumps({"format": "fcd-parameters/1", "values": PARAMS}))
        self.client = mavutil.mavlink_connection(f"udpin:127.0.0.1:{port}", source_system=255)
        self.process = subprocess.Popen([sys.executable, "-m", "fcd", "run", "--sitl", *pacing, "--config",
                                         str(config)], stderr=subprocess.PIPE, text=True,
                                        env={**os.environ, **(env or {})})
        assert self.client.wait_heartbeat(timeout=60) is not None

    def command(self, command, *params, timeout=ANSWER_S):
        params = list(params) + [0.0] * (7 - len(params))
        self.client.mav.command_long_send(1, 1, command, 0, *params)
        ack = self.client.recv_match(type="COMMAND_ACK", blocking=True, timeout=timeout)
        assert ack is not None and ack.command == command
        return ack.result

    def arm_when_ready(self, timeout=60.0):
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if self.command(ARM, 1) == 0:
                return
            time.sleep(0.2)
        raise AssertionError("never ready to arm")

    def wait(self, condition, kind, timeout=60.0):
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            m = self.client.recv_match(type=kind, blocking=True, timeout=1.0)
            if m is not None and condition(m):
                return m
        raise AssertionError(f"no {kind} satisfying the condition")

    def finish(self, timeout=60.0):
        try:
            _, err = self.process.communicate(timeout=timeout)
        except subprocess.TimeoutExpired:
            self.process.kill()
            _, err = self.process.communicate()
            raise AssertionError("the daemon did not exit:\n" + err[-3000:])
        return self.process.returncode, err


@pytest.fixture
def vehicle(tmp_path):
    v = Vehicle(tmp_path)
    yield v
    if v.process.poll() is None:
        v.process.kill()
        v.process.wait()


def _take_off(v, altitude_m=10.0):
    assert v.command(SET_MODE, 1, GUIDED) == 0
    v.arm_when_ready()
    assert v.command(TAKEOFF, 0, 0, 0, 0, 0, 0, altitude_m) == 0
    v.wait(lambda m: m.relative_alt > 0.8 * altitude_m * 1000, "GLOBAL_POSITION_INT")


def test_sigterm_in_flight_lands_disarms_and_exits_cleanly(vehicle):
    _take_off(vehicle)
    vehicle.process.send_signal(signal.SIGTERM)
    vehicle.wait(lambda m: m.custom_mode == 9, "HEARTBEAT")  # Land
    rc, err = vehicle.finish()
    assert rc == 0, err[-2000:]
    assert "mode guided -> land (SIGTERM)" in err
    assert "disarmed: landed" in err
    assert "exit (SIGTERM): disarmed" in err


def test_the_flight_log_is_a_tlog_that_mavlogdump_reads(vehicle):
    _take_off(vehicle, 5.0)
    vehicle.process.send_signal(signal.SIGTERM)
    rc, _ = vehicle.finish()
    assert rc == 0
    (log,) = vehicle.logs.glob("flight-*.tlog")
    dump = subprocess.run([sys.executable, "-m", "pymavlink.tools.mavlogdump", "--types",
                           "ACTUATOR_CONTROL_TARGET", str(log)], capture_output=True, text=True, timeout=120)
    rows = [line for line in dump.stdout.splitlines() if "ACTUATOR_CONTROL_TARGET" in line]
    assert len(rows) > 500
    reader = mavutil.mavlink_connection(str(log))
    thrusts, motors = [], []
    while (m := reader.recv_match(type=["ACTUATOR_CONTROL_TARGET", "SERVO_OUTPUT_RAW"])) is not None:
        if m.get_type() == "ACTUATOR_CONTROL_TARGET":
            thrusts.append(m.controls[0])
        else:
            motors.append(m.servo1_raw)
    assert max(thrusts) > 15.0 and 1000 < max(motors) <= 2000  # take-off thrust above hover (15.4 N)


def test_sigterm_on_the_ground_exits_at_once(vehicle):
    vehicle.process.send_signal(signal.SIGTERM)
    rc, err = vehicle.finish(timeout=ANSWER_S)  # the timeout is for a hang: "at once" is no landing first
    assert rc == 0 and "-> land" not in err
    assert "exit (SIGTERM): disarmed" in err


def test_a_second_signal_exits_at_once_with_the_motors_stopped(tmp_path):
    v = Vehicle(tmp_path, pacing=("--speedup", "1"))
    try:
        _take_off(v, 3.0)
        v.process.send_signal(signal.SIGTERM)
        v.wait(lambda m: m.custom_mode == 9, "HEARTBEAT")
        v.process.send_signal(signal.SIGINT)
        rc, err = v.finish(timeout=ANSWER_S)  # a hang, not a slow exit, takes this long
        assert rc == 0 and "second stop request" in err and "motors stopped" in err
    finally:
        if v.process.poll() is None:
            v.process.kill()


def test_unsupported_and_refused_commands_are_answered(vehicle):
    assert vehicle.command(31999) == 3  # UNSUPPORTED
    assert vehicle.command(SET_MODE, 1, 77) == 2  # not a mode of this vehicle: DENIED
    assert vehicle.command(TAKEOFF, 0, 0, 0, 0, 0, 0, 10.0) == 2  # not in Guided
    text = vehicle.wait(lambda m: "Guided" in m.text, "STATUSTEXT", timeout=ANSWER_S)
    assert text.text == "take-off needs Guided mode"


def test_systemd_notifications_ready_watchdog_stopping(tmp_path):
    address = str(tmp_path / "notify.sock")
    sink = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    sink.bind(address)
    sink.settimeout(60)
    v = Vehicle(tmp_path, pacing=("--speedup", "1"), env={"NOTIFY_SOCKET": address, "WATCHDOG_USEC": "400000"})
    try:
        seen = []
        while not (any("READY=1" in s for s in seen) and sum("WATCHDOG=1" in s for s in seen) >= 3):
            seen.append(sink.recv(4096).decode())
        v.process.send_signal(signal.SIGTERM)
        while "STOPPING=1" not in seen[-1]:
            seen.append(sink.recv(4096).decode())
        assert v.finish()[0] == 0
    finally:
        sink.close()
        if v.process.poll() is None:
            v.process.kill()
