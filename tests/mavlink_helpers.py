"""A ``fcd run --sitl --lockstep`` process on free loopback ports, and a pymavlink ground station for it."""

from __future__ import annotations

import contextlib
import json
import os
import subprocess
import sys
import threading
import time
from pathlib import Path

os.environ.setdefault("MAVLINK20", "1")
from pymavlink import mavutil  # noqa: E402
from fcd.mavlink.dialect import ComponentMetadataMessage  # noqa: E402
from sitl.loopback import free_tcp_port, free_udp_port, patient_mavsdk, stop_process

# The test clients parse with mavutil's dialect, which lacks COMPONENT_METADATA as ArduPilot's does.
mavutil.mavlink.mavlink_map.setdefault(ComponentMetadataMessage.id, ComponentMetadataMessage)

__all__ = ["free_udp_port", "free_tcp_port", "VehicleProcess", "MavProxy", "mavsdk_autopilot", "mavutil", "BIN"]

#: The interpreter's scripts: the test clients' programs (mavproxy.py, pymavlink's tools).
BIN = Path(sys.executable).parent


class VehicleProcess:
    """The daemon as a subprocess sending to a pymavlink client on a free UDP port.

    Use as a context manager: the process is stopped (and killed if it lingers) on exit.

    Parameters
    ----------
    state_dir : Path
        Holds the config, the parameter and mission stores and the logs (reused by a restart).
    extra_links : list of str
        More links for the config (e.g. a tcpin for another client).
    extra_config : str
        TOML appended to the config.
    params : dict, optional
        Parameter values to store before the first start (e.g. FS_GCS_ENABLE 0 for a client whose
        heartbeats come at wall-clock rate while lockstep runs faster than real time).
    client : bool
        Open our pymavlink client on :attr:`port` (False: another ground station listens there).
    port : int, optional
        The UDP port the daemon sends to (default a free one); another vehicle's :attr:`port`
        puts two vehicles on one ground station's link.
    system_id : int
        The vehicle's MAVLink system id (``[links] sysid``).
    python_flags : sequence of str
        Interpreter options for the daemon's process (e.g. ``-X importtime``).
    python : str
        The interpreter the daemon runs in (default this one; another environment's for its install).
    """

    def __init__(self, state_dir, extra_links=(), extra_config: str = "", pacing=("--lockstep",),
                 source_system: int = 255, params: dict | None = None, client: bool = True,
                 port: int | None = None, system_id: int = 1, python_flags=(), python: str = sys.executable) -> None:
        self.state_dir = state_dir
        self.port = free_udp_port() if port is None else port
        links = [f"udpout:127.0.0.1:{self.port}", *extra_links]
        self.config = state_dir / "fcd.toml"
        self.config.write_text(
            "[links]\nmavlink = [" + ", ".join(f'"{link}"' for link in links) + f"]\nsysid = {system_id}\n"
            f'[logs]\ndirectory = "{state_dir / "logs"}"\n'
            f'[params]\npath = "{state_dir / "params.json"}"\n'
            f'[mission]\npath = "{state_dir / "mission.json"}"\n'
            + ("" if "[signing]" in extra_config else f'[signing]\nkey_path = "{state_dir / "signing.key"}"\n')
            + extra_config)
        if params:
            (state_dir / "params.json").write_text(json.dumps({"format": "fcd-parameters/1", "values": params}))
        self.pacing = pacing
        self.python_flags = tuple(python_flags)
        self.python = python
        self.source_system = source_system
        self.with_client = client
        self.process = None
        self.client = None

    def __enter__(self) -> "VehicleProcess":
        self.start()
        return self

    def start(self) -> None:
        """Start the daemon; with a client, wait for its first heartbeat.

        Without one (``client=False``) another ground station listens on :attr:`port`.
        """
        if self.with_client:
            self.client = mavutil.mavlink_connection(f"udpin:127.0.0.1:{self.port}", source_system=self.source_system)
        self.stderr = open(self.state_dir / "stderr.log", "a")
        self.process = subprocess.Popen([self.python, *self.python_flags, "-m", "fcd", "run", "--sitl",
                                         *self.pacing, "--config",
                                         str(self.config)], stderr=self.stderr, stdout=subprocess.DEVNULL)
        if self.with_client and self.client.wait_heartbeat(timeout=60) is None:
            raise AssertionError("no heartbeat from the daemon:\n" + self.log_tail())

    def log_tail(self) -> str:
        return (self.state_dir / "stderr.log").read_text()[-3000:]

    def stop(self) -> None:
        try:
            if self.process is not None:
                stop_process(self.process, 30.0)
        finally:
            if self.client is not None:
                self.client.close()
            if self.process is not None:
                self.stderr.close()
            self.process = self.client = None

    def __exit__(self, *exc) -> None:
        self.stop()

    @property
    def mav(self):
        return self.client.mav

    def recv(self, kind, condition=lambda m: True, timeout: float = 10.0):
        """The next message of ``kind`` (a name or a list of names) satisfying ``condition``, or None."""
        deadline = time.monotonic() + timeout
        while (left := deadline - time.monotonic()) > 0:
            m = self.client.recv_match(type=kind, blocking=True, timeout=min(left, 0.5))
            if m is not None and condition(m):
                return m
        return None

    def drain(self) -> None:
        while self.client.recv_match(blocking=False) is not None:
            pass

    def command(self, command: int, *params, timeout: float = 30.0) -> int:
        """COMMAND_LONG; returns the COMMAND_ACK's result.

        What was queued before is dropped first: a socket left unread fills up and loses the ACK.
        ``timeout`` is for a hang: the answer comes at once, on a loaded machine a little later.
        """
        self.drain()
        params = list(params) + [0.0] * (7 - len(params))
        self.mav.command_long_send(1, 1, command, 0, *params)
        ack = self.recv("COMMAND_ACK", lambda m: m.command == command, timeout)
        assert ack is not None, f"no COMMAND_ACK for {command}"
        return ack.result

    def arm_when_ready(self, timeout: float = 60.0) -> None:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if self.command(400, 1) == 0:
                return
            time.sleep(0.2)
        raise AssertionError("never ready to arm")

    def short_flight(self) -> Path:
        """Arm in Guided, take off to 3 m, land; the flight log, once it has ended."""
        m = mavutil.mavlink
        assert self.command(m.MAV_CMD_DO_SET_MODE, 1, 4) == 0
        self.arm_when_ready()
        assert self.command(m.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 3.0) == 0
        assert self.recv("GLOBAL_POSITION_INT", lambda p: p.relative_alt > 2500, timeout=60) is not None
        assert self.command(m.MAV_CMD_NAV_LAND) == 0
        assert self.recv("HEARTBEAT", lambda h: not h.base_mode & m.MAV_MODE_FLAG_SAFETY_ARMED, timeout=120)
        return self.finished_flight_log()

    def finished_flight_log(self, timeout: float = 30.0) -> Path:
        """The one flight log in the logs directory, once it has ended (its size still for a second)."""
        deadline, size, log = time.monotonic() + timeout, -1, None
        while True:
            assert time.monotonic() < deadline, "no finished flight log"
            logs = list((self.state_dir / "logs").glob("flight-*.tlog"))
            if len(logs) == 1:
                if logs[0] == log and logs[0].stat().st_size == size:
                    return log
                log, size = logs[0], logs[0].stat().st_size
            time.sleep(1.0)

    def upload_mission(self, rows, timeout: float = 10.0):
        """Upload ``rows`` of (frame, command, p1, p2, p3, p4, x, y, z, autocontinue), x and y as sent; the MISSION_ACK."""
        self.drain()
        self.mav.mission_count_send(1, 1, len(rows), 0)
        while (m := self.recv(["MISSION_REQUEST_INT", "MISSION_ACK"], timeout=timeout)).get_type() != "MISSION_ACK":
            frame, command, p1, p2, p3, p4, x, y, z, autocontinue = rows[m.seq]
            self.mav.mission_item_int_send(1, 1, m.seq, frame, command, 0, autocontinue, p1, p2, p3, p4, x, y, z, 0)
        return m

    def statustexts(self, timeout: float = 2.0) -> list[str]:
        texts, deadline = [], time.monotonic() + timeout
        while (left := deadline - time.monotonic()) > 0:
            m = self.client.recv_match(type="STATUSTEXT", blocking=True, timeout=left)
            if m is not None:
                texts.append(m.text)
        return texts


class MavProxy:
    """MAVProxy as a user types into it: commands on stdin, its console on stdout."""

    def __init__(self, port: int, state_dir: Path,
                 modules: str | None = "mode,wp,param,arm,cmdlong,signing,misc") -> None:
        """``modules``: MAVProxy's ``--default-modules`` (None: its own default set, fence and battery included)."""
        self.process = subprocess.Popen(
            [sys.executable, str(BIN / "mavproxy.py"), f"--master=udpin:127.0.0.1:{port}", "--nowait",
             "--state-basedir", str(state_dir), *([f"--default-modules={modules}"] if modules else [])],
            stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, cwd=state_dir)
        self.lines: list[str] = []
        threading.Thread(target=self._read, daemon=True).start()

    def _read(self) -> None:
        for line in self.process.stdout:
            self.lines.append(line)

    def type(self, command: str) -> None:
        self.process.stdin.write(command + "\n")
        self.process.stdin.flush()

    def expect(self, text: str, timeout_s: float = 30.0, since: int = 0) -> int:
        """Wait for a console line containing ``text``; returns the index after it."""
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            for i in range(since, len(self.lines)):
                if text in self.lines[i]:
                    return i + 1
            time.sleep(0.1)
        raise AssertionError(f"MAVProxy never printed {text!r}:\n" + "".join(self.lines[-60:]))

    def close(self) -> None:
        if self.process.poll() is None:
            self.process.kill()
            self.process.wait()


@contextlib.asynccontextmanager
async def mavsdk_autopilot(port: int):
    """MAVSDK as a ground station listening on UDP ``port``: the first autopilot it hears (its ``System``)."""
    import mavsdk.asyncio as mavsdk  # a test dependency: missing, the test fails, never skips

    config = mavsdk.Configuration.create_with_component_type(mavsdk.ComponentType.GROUND_STATION)
    async with mavsdk.Mavsdk(config) as sdk:
        patient_mavsdk(sdk)
        await sdk.add_any_connection(f"udpin://127.0.0.1:{port}")
        system = await sdk.first_autopilot(timeout_s=20.0)
        assert system is not None
        yield system
