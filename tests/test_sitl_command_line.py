"""``fcd run``'s SITL command line, as ``sim_vehicle.py`` and PX4's SITL users type it, on real processes.

``--home``, ``--out`` in MAVProxy's spellings, ``--sysid``, ``--instance`` (two vehicles side by side, heard
by pymavlink, MAVSDK and gcs-tui), ``-v``, a busy port refused in one line, and a closed pipe that ends
any ``fcd`` command quietly.  The vehicles run in real time: they are only listened to, never flown.
"""

from __future__ import annotations

import asyncio
import math
import os
import socket
import subprocess
import sys
import time

import pytest

from fcd.daemon.config import sitl_links
from mavlink_helpers import free_tcp_port, free_udp_port, mavutil
from sitl.loopback import stop_process

pytestmark = pytest.mark.e2e

M = mavutil.mavlink
#: ArduPilot SITL's CMAC field, sim_vehicle.py's default location (lat, lon, alt AMSL, heading).
CMAC = (-35.363261, 149.165230, 584.0, 353.0)
#: Only a hang takes this long [s]: the daemon's start on a loaded machine does not.
START_S = 120.0


def _config(folder, links=None):
    """A config with its stores in ``folder``; ``links`` None: none named (``--sitl`` takes its defaults)."""
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / "fcd.toml"
    text = "" if links is None else "[links]\nmavlink = [" + ", ".join(f'"{link}"' for link in links) + "]\n"
    path.write_text(text + f'[logs]\ndirectory = "{folder / "logs"}"\n[params]\npath = "{folder / "params.json"}"\n'
                    f'[mission]\npath = "{folder / "mission.json"}"\n'
                    f'[signing]\nkey_path = "{folder / "signing.key"}"\n')
    return path


def _fcd_run(folder, *args, links=None):
    """``fcd run --sitl ARGS`` as a process, its stderr in ``folder/stderr.log``."""
    config = _config(folder, links)
    with open(folder / "stderr.log", "w") as stderr:
        return subprocess.Popen([sys.executable, "-m", "fcd", "run", "--sitl", "--config", str(config), *args],
                                stdout=subprocess.DEVNULL, stderr=stderr)


def _heard(client, kind, condition=lambda m: True, timeout_s=START_S):
    deadline = time.monotonic() + timeout_s
    while (left := deadline - time.monotonic()) > 0:
        m = client.recv_match(type=kind, blocking=True, timeout=min(left, 0.5))
        if m is not None and condition(m):
            return m
    return None


def _systems_heard(client, system: int, beats: int) -> set[int]:
    """The system ids of the HEARTBEATs ``client`` hears until ``beats`` more of ``system``'s own.

    The window is counted in the vehicle's own heartbeats (1 Hz of its stream loop), not in seconds of
    this process: a pause of either on a loaded machine shortens no window. Only a hang reaches
    :data:`START_S`.
    """
    heard, count, deadline = set(), 0, time.monotonic() + START_S
    while count < beats:
        left = deadline - time.monotonic()
        assert left > 0, f"fewer than {beats} heartbeats of system {system} in {START_S} s"
        m = client.recv_match(type="HEARTBEAT", blocking=True, timeout=min(left, 0.5))
        if m is not None:
            heard.add(m.get_srcSystem())
            count += m.get_srcSystem() == system
    return heard


# -- one vehicle: --home, --sysid, -v and each spelling of a link -----------------------------------------------


@pytest.fixture(scope="module")
def cmac(tmp_path_factory):
    """A vehicle at CMAC as system 7: its config's link in MAVProxy's ``udp:``, one ``--out`` in the bare
    ``ADDRESS:PORT`` form, one ``--out tcp:`` to a ground station that only starts listening later."""
    folder = tmp_path_factory.mktemp("cmac")
    ports = {"udp": free_udp_port(), "bare": free_udp_port(), "tcp": free_tcp_port()}
    clients = {name: mavutil.mavlink_connection(f"udpin:127.0.0.1:{ports[name]}") for name in ("udp", "bare")}
    process = _fcd_run(folder, "--home", ",".join(map(str, CMAC)), "--sysid", "7", "-v",
                       "--out", f"127.0.0.1:{ports['bare']}", "--out", f"tcp:127.0.0.1:{ports['tcp']}",
                       links=[f"udp:127.0.0.1:{ports['udp']}"])
    try:
        yield process, clients, ports, folder
    finally:
        stop_process(process, 30.0)
        for client in clients.values():
            client.close()


def test_home_puts_the_vehicle_at_the_place_and_heading_given(cmac):
    process, clients, _, folder = cmac
    client = clients["udp"]
    lat, lon, alt, heading = CMAC
    position = _heard(client, "GLOBAL_POSITION_INT", lambda m: m.alt != 0)
    assert position is not None, (folder / "stderr.log").read_text()[-2000:]
    assert abs(position.lat - lat * 1e7) < 20 and abs(position.lon - lon * 1e7) < 20  # 2 m
    assert abs(position.alt - alt * 1000) < 500 and abs(position.relative_alt) < 500
    assert abs(position.hdg - heading * 100) < 200  # 2 degrees
    home = _heard(client, "HOME_POSITION", timeout_s=30)
    assert home is not None
    assert (home.latitude, home.longitude, home.altitude) == (round(lat * 1e7), round(lon * 1e7), alt * 1000)
    attitude = _heard(client, "ATTITUDE", timeout_s=10)
    assert abs(math.degrees(attitude.yaw) - (heading - 360)) < 2


def test_sysid_and_every_spelling_of_a_link_are_served(cmac):
    process, clients, ports, _ = cmac
    for name in ("udp", "bare"):
        beat = _heard(clients[name], "HEARTBEAT")
        assert beat is not None and beat.get_srcSystem() == 7, name
    # The udp: link answers where it sends: a command round trip.
    client = clients["udp"]
    client.mav.srcSystem = 255
    client.mav.command_long_send(7, 1, M.MAV_CMD_REQUEST_MESSAGE, 0, M.MAVLINK_MSG_ID_AUTOPILOT_VERSION,
                                 0, 0, 0, 0, 0, 0)
    ack = _heard(client, "COMMAND_ACK", lambda m: m.command == M.MAV_CMD_REQUEST_MESSAGE, 30)
    assert ack is not None and ack.result == M.MAV_RESULT_ACCEPTED
    # tcp: connects to a ground station that starts after the vehicle, and says so.
    station = mavutil.mavlink_connection(f"tcpin:127.0.0.1:{ports['tcp']}")
    try:
        beat = station.wait_heartbeat(timeout=30)
        assert beat is not None and beat.get_srcSystem() == 7
    finally:
        station.close()
    assert process.poll() is None


def test_verbose_logs_the_daemons_debug_lines_only(cmac):
    process, clients, ports, folder = cmac
    assert _heard(clients["udp"], "HEARTBEAT") is not None
    log = (folder / "stderr.log").read_text()
    assert f"DEBUG fcd.mavlink.links: link udp:127.0.0.1:{ports['udp']} open" in log
    assert f"link tcp:127.0.0.1:{ports['tcp']}:" in log and "trying every 1 s" in log  # nobody listened yet
    assert "DEBUG numba" not in log and "DEBUG asyncio" not in log


def test_the_log_levels_are_those_of_the_config():
    for flag, level in (("-v", "debug"), ("-q", "warning"), ("--verbose", "debug")):
        out = subprocess.run([sys.executable, "-m", "fcd", "run", "--sitl", flag, "--print-config"],
                             capture_output=True, text=True, timeout=120).stdout
        assert f'level = "{level}"' in out


# -- refusals -----------------------------------------------------------------------------------------------


@pytest.mark.parametrize("kind", ["tcpin", "udpin"])
def test_a_port_in_use_is_exit_2_with_one_line_naming_the_link(tmp_path, kind):
    holder = socket.socket(socket.AF_INET, socket.SOCK_STREAM if kind == "tcpin" else socket.SOCK_DGRAM)
    holder.bind(("127.0.0.1", 0))
    if kind == "tcpin":
        holder.listen()
    link = f"{kind}:127.0.0.1:{holder.getsockname()[1]}"
    try:
        for args, links in (((), [link]), (("--out", link), [f"udpout:127.0.0.1:{free_udp_port()}"])):
            process = _fcd_run(tmp_path, *args, links=links)
            assert process.wait(timeout=START_S) == 2
            lines = (tmp_path / "stderr.log").read_text().strip().splitlines()
            assert len(lines) == 1 and lines[0].startswith(f"fcd run: link {link}: ") \
                and "address already in use" in lines[0].lower(), lines
    finally:
        holder.close()


@pytest.mark.parametrize("args, message", [
    (("--out", "udpot:127.0.0.1:14550"), "--out: 'udpot:127.0.0.1:14550': the link kind must be"),
    (("--out", "tcp:127.0.0.1:0"), "--out: 'tcp:127.0.0.1:0' is not tcp:HOST:PORT"),
    (("--home", "-35.36,149.17"), "--home '-35.36,149.17': not LAT,LON,ALT or LAT,LON,ALT,HEADING"),
    (("--home", "95,8,400"), "--home: config: home.lat_deg: 95.0 must be a number in -90..90"),
    (("--home", "1,2,3,361"), "--home: config: sitl.heading_deg: 361.0 must be a number in 0..360"),
    (("--sysid", "256"), "--sysid: config: links.sysid: 256 must be an integer in 1..255"),
    (("--instance", "255"), "--instance 255: must be in 0..254"),
])
def test_bad_options_exit_2_with_one_line_naming_the_option(args, message):
    result = subprocess.run([sys.executable, "-m", "fcd", "run", "--sitl", *args, "--print-config"],
                            capture_output=True, text=True, timeout=120)
    lines = result.stderr.strip().splitlines()
    assert result.returncode == 2 and len(lines) == 1 and lines[0].startswith(f"fcd run: {message}"), lines


def test_home_and_instance_are_for_sitl():
    for args in (("--home", "1,2,3"), ("--instance", "1")):
        result = subprocess.run([sys.executable, "-m", "fcd", "run", *args, "--print-config"],
                                capture_output=True, text=True, timeout=120)
        assert result.returncode == 2 and "need --sitl" in result.stderr


def test_instance_moves_the_default_ports_and_the_system_id(tmp_path):
    out = subprocess.run([sys.executable, "-m", "fcd", "run", "--sitl", "--instance", "3", "--out",
                          "udp:10.0.0.2:14550", "--print-config"], capture_output=True, text=True, timeout=120).stdout
    assert 'mavlink = ["udpout:127.0.0.1:14580", "udpout:127.0.0.1:14543", "tcpin:127.0.0.1:5790", ' \
           '"udp:10.0.0.2:14550"]' in out and "sysid = 4" in out
    out = subprocess.run([sys.executable, "-m", "fcd", "run", "--sitl", "--instance", "3", "--sysid", "9",
                          "--print-config"], capture_output=True, text=True, timeout=120).stdout
    assert "sysid = 9" in out


# -- two instances side by side -----------------------------------------------------------------------------


@pytest.fixture
def two_instances(tmp_path):
    """``--instance 0`` and ``--instance 1`` on their default links, both also ``--out`` to one ground station."""
    station = free_udp_port()
    processes = [_fcd_run(tmp_path / str(n), "--instance", str(n), "--out", f"udp:127.0.0.1:{station}")
                 for n in (0, 1)]
    try:
        yield processes, station, tmp_path
    finally:
        for process in processes:
            stop_process(process, 30.0)


async def _mavsdk_systems(urls, timeout_s: float) -> list[int]:
    """The system ids MAVSDK (its C++ library, as a ground station) discovers on ``urls``."""
    import mavsdk.asyncio as mavsdk

    config = mavsdk.Configuration.create_with_component_type(mavsdk.ComponentType.GROUND_STATION)
    ids: list[int] = []
    async with mavsdk.Mavsdk(config) as sdk:
        for url in urls:
            await sdk.add_any_connection(url)
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            ids = sorted([await system.get_system_id() for system in await sdk.get_systems()
                          if await system.is_connected()])
            if ids == [1, 2]:
                break
            await asyncio.sleep(0.5)
    return ids


async def test_two_instances_are_two_vehicles_to_pymavlink_mavsdk_and_gcs_tui(two_instances):
    from gcs_tui.app import GcsApp
    from test_gcs_flight import SIZE, until, vehicles_shown

    processes, station, folder = two_instances
    assert sitl_links(1) == ["udpout:127.0.0.1:14560", "udpout:127.0.0.1:14541", "tcpin:127.0.0.1:5770"]

    # Each instance's own ports: QGroundControl's 14550 + 10 N and the TCP server 5760 + 10 N.
    listeners = [mavutil.mavlink_connection(f"udpin:127.0.0.1:{14550 + 10 * n}") for n in (0, 1)]
    try:
        for n, listener in enumerate(listeners):
            first = _heard(listener, "HEARTBEAT")
            assert first is not None, (folder / str(n) / "stderr.log").read_text()[-2000:]
            assert _systems_heard(listener, first.get_srcSystem(), 3) | {first.get_srcSystem()} == {n + 1}
    finally:
        for listener in listeners:
            listener.close()
    station_tcp = mavutil.mavlink_connection("tcp:127.0.0.1:5770")
    try:
        beat = station_tcp.wait_heartbeat(timeout=30)
        assert beat is not None and beat.get_srcSystem() == 2
    finally:
        station_tcp.close()

    # MAVSDK on PX4's offboard ports, 14540 + N: two systems.
    assert await _mavsdk_systems(["udpin://127.0.0.1:14540", "udpin://127.0.0.1:14541"], 60) == [1, 2]

    # gcs-tui on the one port both --out to: two vehicles in its list.
    app = GcsApp(f"udpin:127.0.0.1:{station}", target_system=1)  # as gcs-tui --sysid 1
    async with app.run_test(size=SIZE) as pilot:
        await until(pilot, lambda: sorted(app.connection.vehicles) == [1, 2], 60, "both vehicles heard")
        await until(pilot, lambda: [line[:3] for line in vehicles_shown(app)] == ["▶ 1", "  2"], 10,
                    "both listed")
    assert all(process.poll() is None for process in processes)


# -- a closed pipe ------------------------------------------------------------------------------------------


def _into_a_closed_pipe(*args):
    """``fcd ARGS`` writing into a pipe whose reader has gone, as after ``| head -1``."""
    read, write = os.pipe()
    os.close(read)
    try:
        return subprocess.run([sys.executable, "-m", "fcd", *args], stdout=write, stderr=subprocess.PIPE, text=True,
                              timeout=300)
    finally:
        os.close(write)


@pytest.mark.parametrize("args, status", [(("design", "--mode", "althold", "--controller", "lqi", "--json"), 141),
                                          (("params-metadata",), 141), (("run", "--sitl", "--print-config"), 141),
                                          (("sim", "--help"), 0)])  # argparse drops its help quietly itself
def test_a_reader_gone_early_ends_fcd_quietly(args, status):
    result = _into_a_closed_pipe(*args)
    assert result.returncode == status and result.stderr == ""
