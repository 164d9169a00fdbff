"""The flight logs off the vehicle (issue 17): the log download protocol against ``fcd run --sitl``.

MAVProxy's ``log list`` and ``log download`` and MAVSDK's log_files plugin each fetch the log
of a flight just flown, and what they write is byte for byte the file on the vehicle; the
protocol's edges (armed, an unknown log, erase, no logs) are asked with pymavlink.
"""

from __future__ import annotations

import asyncio
import re
import time
from pathlib import Path

import pytest

from mavlink_helpers import MavProxy, VehicleProcess, free_udp_port, mavsdk_autopilot, mavutil

from mavsdk.asyncio.plugins.log_files import LogFilesAsync  # noqa: E402  (a test dependency: never skipped)

pytestmark = pytest.mark.e2e

M = mavutil.mavlink


def _entries(vehicle: VehicleProcess) -> list:
    vehicle.drain()
    vehicle.mav.log_request_list_send(1, 1, 0, 0xFFFF)
    entries = [vehicle.recv("LOG_ENTRY", timeout=10)]
    while entries[-1] is not None and entries[-1].id < entries[-1].last_log_num:
        entries.append(vehicle.recv("LOG_ENTRY", timeout=10))
    return entries


def test_pymavlink_lists_refuses_while_armed_ranges_and_erases(tmp_path):
    with VehicleProcess(tmp_path) as vehicle:
        [none] = _entries(vehicle)
        assert (none.id, none.num_logs) == (0, 0)  # no logs yet: one entry of id 0
        log = vehicle.short_flight()
        [entry] = _entries(vehicle)
        assert (entry.id, entry.num_logs, entry.last_log_num, entry.size) == (1, 1, 1, log.stat().st_size)
        assert abs(entry.time_utc - log.stat().st_mtime) < 600  # the flight's start, UTC

        vehicle.drain()
        vehicle.mav.log_request_data_send(1, 1, 1, 1000, 200)  # a range, as MAVProxy fills gaps
        chunks = [vehicle.recv("LOG_DATA", timeout=10) for _ in range(3)]
        assert [(c.ofs, c.count) for c in chunks] == [(1000, 90), (1090, 90), (1180, 20)]
        assert b"".join(bytes(c.data[:c.count]) for c in chunks) == log.read_bytes()[1000:1200]
        vehicle.mav.log_request_data_send(1, 1, 1, entry.size, 0xFFFFFFFF)  # at the end: one empty LOG_DATA
        end = vehicle.recv("LOG_DATA", timeout=10)
        assert (end.ofs, end.count) == (entry.size, 0)
        vehicle.mav.log_request_data_send(1, 1, 7, 0, 0xFFFFFFFF)  # no log 7: nothing comes
        assert vehicle.recv("LOG_DATA", timeout=2) is None

        assert vehicle.command(M.MAV_CMD_DO_SET_MODE, 1, 4) == 0
        vehicle.arm_when_ready()
        assert vehicle.recv("HEARTBEAT", lambda m: m.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED, timeout=10)
        vehicle.drain()
        vehicle.mav.log_request_list_send(1, 1, 0, 0xFFFF)
        assert vehicle.recv("STATUSTEXT", lambda m: m.text == "Disarm for log download", timeout=10) is not None
        assert vehicle.recv("LOG_ENTRY", timeout=2) is None
        assert vehicle.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 0) == 0

        vehicle.mav.log_erase_send(1, 1)
        deadline = time.monotonic() + 10.0
        while log.exists():
            assert time.monotonic() < deadline, "LOG_ERASE left the log"
            time.sleep(0.1)


def test_mavproxy_lists_and_downloads_the_log_byte_for_byte(tmp_path):
    port = free_udp_port()
    with VehicleProcess(tmp_path, extra_links=[f"udpout:127.0.0.1:{port}"]) as vehicle:
        log = vehicle.short_flight()
        (tmp_path / "mavproxy").mkdir()
        proxy = MavProxy(port, tmp_path / "mavproxy", modules="log,param")
        try:
            proxy.expect("Received 1", 60)
            proxy.type("log list")
            at = proxy.expect(f"Log 1  numLogs 1 lastLog 1 size {log.stat().st_size}")
            proxy.type(f"log download 1 {tmp_path / 'fetched.tlog'}")
            proxy.expect(f"Finished downloading {tmp_path / 'fetched.tlog'} ({log.stat().st_size} bytes", 300,
                         since=at)
        finally:
            proxy.close()
    assert (tmp_path / "fetched.tlog").read_bytes() == log.read_bytes()


async def _mavsdk_download(port: int, path: Path) -> list:
    async with mavsdk_autopilot(port) as system:
        log_files = LogFilesAsync(system)
        entries = await log_files.get_entries()
        async for _ in log_files.download_log_file(entries[0], str(path)):
            pass
        return entries


def test_mavsdk_lists_and_downloads_the_log_byte_for_byte(tmp_path):
    port = free_udp_port()
    with VehicleProcess(tmp_path, extra_links=[f"udpout:127.0.0.1:{port}"]) as vehicle:
        log = vehicle.short_flight()
        entries = asyncio.run(asyncio.wait_for(_mavsdk_download(port, tmp_path / "fetched.tlog"), 300))
    assert [(e.id, e.size_bytes) for e in entries] == [(1, log.stat().st_size)]
    assert re.match(r"\d{4}-\d\d-\d\dT", entries[0].date)
    assert (tmp_path / "fetched.tlog").read_bytes() == log.read_bytes()
