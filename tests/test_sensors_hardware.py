"""``fcd run`` without ``--sitl``: the hardware composition (IIO source, gateway driver) as a vehicle runs it.

The IIO tree stands in for the kernel's: a thread here advances a SITL plant at
wall-clock pace and writes it (:class:`sitl.sensors.iio_tree.IioTree`), and the daemon,
told only ``root`` and ``dev_root``, reads it with its monotonic clock. No ESC
gateway is plugged in. A pymavlink ground station watches SYS_STATUS and the
pre-arm reasons while the IMU is unbound and bound again.  The daemon judges its
sensors on the wall clock, as a vehicle does, so a stall of this machine's
writer thread is, to it, a stale sensor: each check waits for the state it
means with a timeout only a hang reaches, and a refusal naming a stale sensor
before the unbinding is asked again rather than taken as the answer.
"""

from __future__ import annotations

import re
import subprocess
import sys
import threading
import time

import pytest

from fcd.models.vehicle import VehicleParameters
from mavlink_helpers import free_udp_port, mavutil
from sitl.sensors.iio_tree import IioTree
from sitl.loopback import stop_process
from sitl.plant.dynamics import Plant
from sitl.sensors.suite import SensorSuite
from sitl.simulation import Simulation

pytestmark = pytest.mark.e2e

GYRO = mavutil.mavlink.MAV_SYS_STATUS_SENSOR_3D_GYRO
ACCEL = mavutil.mavlink.MAV_SYS_STATUS_SENSOR_3D_ACCEL
BARO = mavutil.mavlink.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE
#: A refusal this machine's pace may cause: the gyro calibration at start, or a sensor gone stale while the
#: LiveTree thread was not scheduled (the IMU's bound is 0.1 s); neither says the sensors are read wrong.
PASSING_REFUSAL = re.compile(r"PreArm: (.*calibration running|(gyro|accel|mag|baro): \S+: stale: .*)$")


class LiveTree:
    """A plant on the ground written into an IIO tree at real-time pace, on its own thread."""

    def __init__(self, root) -> None:
        self.sim = Simulation(Plant(VehicleParameters()), SensorSuite("gnss-module", seed=4))
        self.tree = IioTree(root)
        self.tree.timestamp_offset_s = time.monotonic()
        self._stop = threading.Event()
        self.thread = threading.Thread(target=self._run, daemon=True)

    def _run(self) -> None:
        start = time.monotonic()
        while not self._stop.is_set():
            self.tree.write(self.sim.advance(0.01))
            delay = start + self.sim.time_s - time.monotonic()
            if delay > 0:
                time.sleep(delay)

    def __enter__(self):
        self.thread.start()
        return self

    def __exit__(self, *exc):
        self._stop.set()
        self.thread.join(5.0)
        self.tree.close()


def _status(client, condition, timeout=20.0):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        m = client.recv_match(type="SYS_STATUS", blocking=True, timeout=1.0)
        if m is not None and condition(m.onboard_control_sensors_health):
            return m
    return None


def _arm_refusal(client) -> str:
    client.mav.command_long_send(1, 1, mavutil.mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0)
    deadline = time.monotonic() + 20.0
    while time.monotonic() < deadline:
        m = client.recv_match(type="STATUSTEXT", blocking=True, timeout=1.0)
        if m is not None and m.text.startswith("PreArm: "):
            return m.text
    return ""


def test_the_vehicle_reads_iio_reports_a_vanished_imu_and_takes_it_back(tmp_path):
    port = free_udp_port()
    with LiveTree(tmp_path / "hw") as live:
        config = tmp_path / "fcd.toml"
        config.write_text(f"""[links]
mavlink = ["udpout:127.0.0.1:{port}"]
[logs]
directory = "{tmp_path / 'logs'}"
[params]
path = "{tmp_path / 'params.json'}"
[gateway]
port = "{tmp_path / 'no-gateway'}"
[sensors]
source = "hardware"
attitude = "ahrs"
[sensors.iio]
devices = ["mpu9250", "bmp280"]
root = "{live.tree.devices_dir}"
dev_root = "{live.tree.dev_dir}"
""")
        client = mavutil.mavlink_connection(f"udpin:127.0.0.1:{port}", source_system=255)
        stderr = open(tmp_path / "stderr.log", "w")
        process = subprocess.Popen([sys.executable, "-m", "fcd", "run", "--config", str(config)], stderr=stderr)
        try:
            assert client.wait_heartbeat(timeout=60) is not None, (tmp_path / "stderr.log").read_text()
            healthy = _status(client, lambda h: h & (GYRO | ACCEL | BARO) == GYRO | ACCEL | BARO)
            assert healthy is not None, (tmp_path / "stderr.log").read_text()[-2000:]
            # Refused for what is really missing (no GNSS, no gateway), not for the sensors.
            deadline = time.monotonic() + 60.0
            while not (refusal := _arm_refusal(client)).startswith("PreArm: estimator not aligned"):
                assert PASSING_REFUSAL.match(refusal) and time.monotonic() < deadline, refusal
                time.sleep(0.5)
            live.tree.vanish("mpu9250")
            assert _status(client, lambda h: not h & GYRO and not h & ACCEL and h & BARO) is not None
            refusal = _arm_refusal(client)
            assert refusal.startswith("PreArm: accel: mpu9250: ") or refusal.startswith("PreArm: gyro: mpu9250: "), \
                refusal
            live.tree.restore("mpu9250")
            assert _status(client, lambda h: h & (GYRO | ACCEL) == GYRO | ACCEL, timeout=30) is not None
            assert process.poll() is None  # nothing crashed
        finally:
            stop_process(process, 30.0)
            stderr.close()
            client.close()
    log = (tmp_path / "stderr.log").read_text()
    assert "iio mpu9250 at" in log and "buffered" in log and "vanished" in log and "back at" in log
    assert process.returncode == 0
