"""Benchmarks ``params`` and ``mission-upload``: a ground station's view of the MAVLink endpoint.

Each starts ``fcd run --sitl --lockstep`` on free loopback ports in a
temporary state directory and times what a ground station waits for:

* ``params``: a full parameter download as QGroundControl does it
  (PARAM_REQUEST_LIST, then PARAM_REQUEST_READ of missing indices after
  silence), repeated;
* ``mission-upload``: a 200-item mission (home, take-off, waypoints, RTL)
  uploaded through MAVSDK's mission_raw (pymavlink when MAVSDK is not
  installed), then downloaded back, repeated.

Wall-clock figures on a shared machine: compare them between runs on the
same machine, not against a fixed number.
"""

from __future__ import annotations

import asyncio
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from bench.registry import benchmark
from sitl.loopback import free_udp_port, patient_mavsdk, stop_process

__all__ = ["MISSION_ITEMS", "TARGET_PARAMS_DOWNLOAD_S", "TARGET_MISSION_UPLOAD_S"]

#: The issue's mission size.
MISSION_ITEMS = 200
#: QGroundControl re-requests missing parameters after 3 s: a full download should beat that.
TARGET_PARAMS_DOWNLOAD_S = 3.0
#: MAVSDK's per-item timeout is 250 ms with retries; 200 items well within a second each is the bar.
TARGET_MISSION_UPLOAD_S = 10.0


class _Daemon:
    """The daemon in lockstep with a udpout link to ``port`` (and to ``extra_port``), FS_GCS off."""

    def __init__(self, state: Path, port: int, extra_port: int | None = None) -> None:
        links = [f'"udpout:127.0.0.1:{port}"'] + ([f'"udpout:127.0.0.1:{extra_port}"'] if extra_port else [])
        (state / "params.json").write_text('{"format": "fcd-parameters/1", "values": {"FS_GCS_ENABLE": 0}}')
        config = state / "fcd.toml"
        config.write_text(f"[links]\nmavlink = [{', '.join(links)}]\n[logs]\ndirectory = \"{state / 'logs'}\"\n"
                          f"[params]\npath = \"{state / 'params.json'}\"\n[mission]\npath = \"{state / 'mission.json'}\"\n"
                          f"[signing]\nkey_path = \"{state / 'signing.key'}\"\n")
        self.process = subprocess.Popen([sys.executable, "-m", "fcd", "run", "--sitl", "--lockstep", "--config",
                                         str(config)], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)

    def close(self) -> None:
        stop_process(self.process, 30.0)


def _client(port: int):
    os.environ.setdefault("MAVLINK20", "1")
    from pymavlink import mavutil

    client = mavutil.mavlink_connection(f"udpin:127.0.0.1:{port}", source_system=255)
    if client.wait_heartbeat(timeout=60) is None:
        raise RuntimeError("no heartbeat from the daemon")
    return client


def _download_params(client, silence_s: float = 1.0) -> tuple[int, int]:
    """One full download; returns (parameters, re-requested)."""
    while client.recv_match(blocking=False) is not None:
        pass
    client.mav.param_request_list_send(1, 1)
    seen: set[int] = set()
    count, rerequested = None, 0
    while True:
        m = client.recv_match(type="PARAM_VALUE", blocking=True, timeout=silence_s)
        if m is not None:
            count = m.param_count
            seen.add(m.param_index)
            if len(seen) == count:
                return count, rerequested
            continue
        missing = sorted(set(range(count or 0)) - seen)
        if count is None or rerequested > 10 * count:
            raise RuntimeError("parameter download does not finish")
        for index in missing:
            client.mav.param_request_read_send(1, 1, b"", index)
        rerequested += len(missing)


@benchmark("params", "full parameter download as QGroundControl does it (list, then re-requests), lockstep daemon")
def run_params(seconds: float | None = None) -> dict:
    repeats = max(int(20 * (1.0 if seconds is None else seconds / 10.0)), 3)
    with tempfile.TemporaryDirectory() as state:
        port = free_udp_port()
        daemon = _Daemon(Path(state), port)
        try:
            client = _client(port)
            times, rerequests, count = [], 0, 0
            for _ in range(repeats):
                start = time.perf_counter()
                count, again = _download_params(client)
                times.append(time.perf_counter() - start)
                rerequests += again
            client.close()
        finally:
            daemon.close()
    times_ms = np.asarray(times) * 1e3
    return {"parameters": count, "downloads": repeats, "download_p50_ms": float(np.median(times_ms)),
            "download_max_ms": float(times_ms.max()), "rerequested_total": rerequests,
            "target_download_s": TARGET_PARAMS_DOWNLOAD_S,
            "met": bool(times_ms.max() <= TARGET_PARAMS_DOWNLOAD_S * 1e3)}


def _mission(lat_e7: int, lon_e7: int, n: int) -> list[tuple]:
    """(frame, command, x, y, z) of home, take-off, n - 3 waypoints on a 100 m circle, RTL."""
    items = [(0, 16, lat_e7, lon_e7, 0.0), (6, 22, 0, 0, 10.0)]
    for i in range(n - 3):
        angle = 2 * np.pi * i / (n - 3)
        items.append((6, 16, lat_e7 + int(9000 * np.cos(angle)), lon_e7 + int(9000 * np.sin(angle)), 10.0))
    items.append((2, 20, 0, 0, 0.0))
    return items


async def _mavsdk_uploads(port: int, items: list[tuple], repeats: int) -> tuple[list, list]:
    from mavsdk.asyncio import ComponentType, Configuration, Mavsdk
    from mavsdk.asyncio.plugins.mission_raw import MissionRawAsync
    from mavsdk.plugins.mission_raw import MissionItem

    config = Configuration.create_with_component_type(ComponentType.GROUND_STATION)
    async with Mavsdk(config) as sdk:
        patient_mavsdk(sdk)  # a retransmission after a loaded machine's pause, not an exception
        await sdk.add_any_connection(f"udpin://127.0.0.1:{port}")
        system = await sdk.first_autopilot(timeout_s=30.0)
        mission = MissionRawAsync(system)
        raw = [MissionItem(seq, frame, command, int(seq == 0), 1, 0.0, 0.0, 0.0, 0.0, x, y, z, 0)
               for seq, (frame, command, x, y, z) in enumerate(items)]
        uploads, downloads = [], []
        for _ in range(repeats):
            start = time.perf_counter()
            await mission.upload_mission(raw)
            uploads.append(time.perf_counter() - start)
            start = time.perf_counter()
            got = await mission.download_mission()
            downloads.append(time.perf_counter() - start)
            if len(got) != len(items):
                raise RuntimeError(f"downloaded {len(got)} items of {len(items)}")
    return uploads, downloads


def _pymavlink_uploads(client, items: list[tuple], repeats: int) -> tuple[list, list]:
    uploads = []
    for _ in range(repeats):
        start = time.perf_counter()
        client.mav.mission_count_send(1, 1, len(items), 0)
        while True:
            m = client.recv_match(type=["MISSION_REQUEST_INT", "MISSION_ACK"], blocking=True, timeout=5.0)
            if m is None or m.get_type() == "MISSION_ACK":
                break
            frame, command, x, y, z = items[m.seq]
            client.mav.mission_item_int_send(1, 1, m.seq, frame, command, 0, 1, 0, 0, 0, 0, x, y, z, 0)
        if m is None or m.type != 0:
            raise RuntimeError(f"upload failed: {m}")
        uploads.append(time.perf_counter() - start)
    return uploads, []


@benchmark("mission-upload", f"{MISSION_ITEMS}-item mission upload (and download) through MAVSDK, lockstep daemon")
def run_mission_upload(seconds: float | None = None) -> dict:
    repeats = max(int(5 * (1.0 if seconds is None else seconds / 10.0)), 2)
    try:
        import mavsdk.asyncio  # noqa: F401
        client_name = "mavsdk"
    except ImportError:
        client_name = "pymavlink"
    with tempfile.TemporaryDirectory() as state:
        port, sdk_port = free_udp_port(), free_udp_port()
        daemon = _Daemon(Path(state), port, sdk_port)
        try:
            client = _client(port)
            here = client.recv_match(type="GLOBAL_POSITION_INT", blocking=True, timeout=10.0)
            items = _mission(here.lat, here.lon, MISSION_ITEMS)
            if client_name == "mavsdk":
                uploads, downloads = asyncio.run(_mavsdk_uploads(sdk_port, items, repeats))
            else:
                uploads, downloads = _pymavlink_uploads(client, items, repeats)
            client.close()
        finally:
            daemon.close()
    figures = {"client": client_name, "items": MISSION_ITEMS, "uploads": repeats,
               "upload_p50_s": float(np.median(uploads)), "upload_max_s": float(np.max(uploads))}
    if downloads:
        figures.update(download_p50_s=float(np.median(downloads)), download_max_s=float(np.max(downloads)))
    figures.update(target_upload_s=TARGET_MISSION_UPLOAD_S, met=bool(max(uploads) <= TARGET_MISSION_UPLOAD_S))
    return figures
