"""Benchmark ``gcs``: what the ground station costs while it flies a vehicle, and how fast it answers.

Starts ``fcd run --sitl`` in real time on free loopback ports and runs gcs-tui
headless in this process (Textual's test driver at 140 x 44), connected to it:

* CPU: process time of this process (the app, its reader thread, Textual's
  rendering) per wall second, as a share of one core, while the vehicle streams
  QGroundControl's default rates (fcd's defaults are those) plus ATTITUDE at
  50 Hz, asked for by SET_MESSAGE_INTERVAL; on the Fly screen and on the Plots
  screen.  Target: at most 15 % of one core.
* Input-to-screen latency of a mode change: from the click on *Yes* in the
  confirmation to the frame in which the mode panel shows the new mode (which it
  only does once the vehicle's HEARTBEAT reports it).

Wall-clock figures on a shared machine: the CPU share is the meaningful one.
"""

from __future__ import annotations

import asyncio
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from bench.registry import benchmark
from sitl.loopback import free_udp_port, stop_process

__all__ = ["TARGET_CPU_PERCENT", "ATTITUDE_RATE_HZ"]

#: The issue's bound on the ground station's CPU use [% of one core].
TARGET_CPU_PERCENT = 15.0
#: ATTITUDE rate on top of the defaults [Hz].
ATTITUDE_RATE_HZ = 50.0
_SIZE = (140, 44)
_MODES = ("ALT_HOLD", "STABILIZE", "GUIDED", "STABILIZE")


def _start_daemon(state: Path, port: int) -> subprocess.Popen:
    (state / "params.json").write_text('{"format": "fcd-parameters/1", "values": {"FS_GCS_ENABLE": 0}}')
    config = state / "fcd.toml"
    config.write_text(f"[links]\nmavlink = [\"udpout:127.0.0.1:{port}\"]\n[logs]\ndirectory = \"{state / 'logs'}\"\n"
                      f"[params]\npath = \"{state / 'params.json'}\"\n[mission]\npath = \"{state / 'mission.json'}\"\n"
                      f"[signing]\nkey_path = \"{state / 'signing.key'}\"\n")
    return subprocess.Popen([sys.executable, "-m", "fcd", "run", "--sitl", "--config", str(config)],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)


async def _until(pilot, condition, timeout_s: float, what: str) -> None:
    deadline = time.monotonic() + timeout_s
    while not condition():
        if time.monotonic() > deadline:
            raise RuntimeError(f"gcs benchmark: {what} not within {timeout_s} s")
        await pilot.pause(0.02)


async def _measure(port: int, seconds: float) -> dict:
    from gcs_tui.app import GcsApp

    app = GcsApp(f"udpin:127.0.0.1:{port}")
    figures: dict = {}
    async with app.run_test(size=_SIZE) as pilot:
        state = app.connection.state
        await _until(pilot, lambda: app.connection.connected() and state.has_home, 60, "connection")
        app.vehicle.request_streams({30: ATTITUDE_RATE_HZ})
        await pilot.pause(2.0)
        for screen in ("fly", "plots"):
            await pilot.press("f1" if screen == "fly" else "f3")
            await pilot.pause(1.0)
            received, wall, cpu = state.messages_received, time.perf_counter(), time.process_time()
            await pilot.pause(seconds)
            wall, cpu = time.perf_counter() - wall, time.process_time() - cpu
            figures[f"cpu_{screen}_percent"] = 100.0 * cpu / wall
            figures[f"messages_per_s_{screen}"] = (state.messages_received - received) / wall
        await pilot.press("f1")
        await pilot.pause(0.5)
        latencies = []
        label = app.screen.query_one("#current-mode")
        for mode in _MODES * 2:
            await pilot.click(f"#mode-{mode}")
            await pilot.pause(0.2)
            start = time.perf_counter()
            await pilot.click("#confirm-yes")
            await _until(pilot, lambda: f"mode {mode}" in str(label.render()), 10, f"mode {mode} on screen")
            latencies.append(time.perf_counter() - start)
            await pilot.pause(0.3)
    figures["mode_change_latency_p50_ms"] = float(np.median(latencies) * 1e3)
    figures["mode_change_latency_max_ms"] = float(np.max(latencies) * 1e3)
    figures["mode_changes"] = len(latencies)
    return figures


@benchmark("gcs", "gcs-tui headless against a real-time daemon: CPU at QGC's rates + 50 Hz ATTITUDE, "
                  "mode-change latency to screen")
def run_gcs(seconds: float | None = None) -> dict:
    seconds = 20.0 if seconds is None else seconds
    with tempfile.TemporaryDirectory() as state:
        port = free_udp_port()
        daemon = _start_daemon(Path(state), port)
        try:
            figures = asyncio.run(_measure(port, seconds))
        finally:
            stop_process(daemon, 30.0)
    worst = max(figures["cpu_fly_percent"], figures["cpu_plots_percent"])
    figures["target_cpu_percent"] = TARGET_CPU_PERCENT
    figures["met"] = bool(worst <= TARGET_CPU_PERCENT)
    return figures
