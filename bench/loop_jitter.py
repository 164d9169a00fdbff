"""Benchmark ``loop-jitter``: the control period's timing in a real-time daemon flooded over MAVLink.

For each loop rate (100 Hz, the thesis's, and 400 Hz, ``LOOP_RATE_HZ``'s top),
``fcd run --sitl`` runs as its own process in real time with one ``udpin`` link.
A pymavlink client takes off in Guided and hovers at 3 m; then a second process
(:mod:`bench.mavlink_flood`) sends :data:`FLOOD_RATE_HZ` datagrams a second of
mixed valid and invalid frames to the same port for the measured duration.  The
daemon runs as systemd/fcd.service runs it (Nice=-10 where allowed, the control
thread under SCHED_FIFO 20).  Its own period statistics (logged at exit,
:mod:`fcd.daemon.scheduler`) cover the whole run, start and takeoff included;
its memory is read from /proc at the end of the flood.  The same run without the flood (``quiet_`` figures)
tells what the flood adds.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from bench.registry import benchmark
from sitl.loopback import free_udp_port

#: Targets (issue: the daemon runtime): at 100 Hz, p99 start jitter <= 1 ms and no overruns; RSS <= 150 MB.
TARGET_JITTER_P99_US = 1000.0
TARGET_OVERRUNS = 0
TARGET_RSS_MB = 150.0
#: The flood: datagrams per second (issue: the MAVLink vehicle asks 2,000 frames/s of mixed traffic).
FLOOD_RATE_HZ = 2000.0
RATES_HZ = (100, 400)
HOVER_ALTITUDE_M = 3.0
#: As systemd/fcd.service runs the daemon (Nice=-10; the control thread takes SCHED_FIFO by itself).
UNIT_NICE = -10
ARM, TAKEOFF, SET_MODE, FORCE = 400, 22, 176, 21196.0


def _memory_mb(pid: int) -> dict[str, float]:
    """Resident (and peak), proportional and anonymous memory of a process [MB].

    RSS counts every mapped page of the shared libraries (numpy's, LLVM's for
    numba); PSS shares them out among the processes that map them; the anonymous
    part is the process's own heap.
    """
    def read(path: str, keys: tuple[str, ...]) -> dict[str, float]:
        fields = {}
        for line in Path(path).read_text().splitlines():
            key, _, value = line.partition(":")
            if key in keys:
                fields[key] = int(value.split()[0]) / 1024.0
        return fields

    status = read(f"/proc/{pid}/status", ("VmRSS", "VmHWM"))
    rollup = read(f"/proc/{pid}/smaps_rollup", ("Pss", "Anonymous"))
    return {"rss_mb": status["VmRSS"], "peak_rss_mb": status["VmHWM"], "pss_mb": rollup["Pss"],
            "anonymous_mb": rollup["Anonymous"]}


def _as_the_unit_runs() -> None:
    """In the daemon's child process: the nice value systemd/fcd.service gives it, where allowed."""
    try:
        os.nice(UNIT_NICE)
    except OSError:  # not root: the daemon runs at the caller's nice value, which the figures report
        pass


def _command(client, command: int, *params: float) -> int | None:
    client.mav.command_long_send(1, 1, command, 0, *(list(params) + [0.0] * (7 - len(params))))
    deadline = time.monotonic() + 3.0
    while time.monotonic() < deadline:
        ack = client.recv_match(type="COMMAND_ACK", blocking=True, timeout=0.5)
        if ack is not None and ack.command == command:
            return ack.result
    return None


def _hover(client) -> None:
    """Guided, armed (retried until the filter is ready), takeoff, and time to climb."""
    assert _command(client, SET_MODE, 1, 4) == 0, "Guided refused"
    deadline = time.monotonic() + 60.0
    while _command(client, ARM, 1) != 0:
        if time.monotonic() > deadline:
            raise RuntimeError("the daemon never became ready to arm")
        time.sleep(0.5)
    assert _command(client, TAKEOFF, 0, 0, 0, 0, 0, 0, HOVER_ALTITUDE_M) == 0, "takeoff refused"
    time.sleep(HOVER_ALTITUDE_M / 1.5 + 3.0)


def _one_rate(rate_hz: int, seconds: float, workdir: Path, flood_rate_hz: float) -> dict:
    os.environ.setdefault("MAVLINK20", "1")
    from pymavlink import mavutil

    from fcd.daemon.scheduler import parse_loop_statistics
    from fcd.parameter_table import vehicle_parameters
    from fcd.params.store import save_parameters

    port = free_udp_port()
    params = vehicle_parameters()
    params.set("LOOP_RATE_HZ", rate_hz)
    save_parameters(params, workdir / f"params-{rate_hz}.json")
    config = workdir / f"fcd-{rate_hz}.toml"
    config.write_text(f'[links]\nmavlink = ["udpin:127.0.0.1:{port}"]\n'
                      f'[logs]\ndirectory = "{workdir / "logs"}"\n'
                      f'[params]\npath = "{workdir / f"params-{rate_hz}.json"}"\n')
    daemon = subprocess.Popen([sys.executable, "-m", "fcd", "run", "--sitl", "--config", str(config)],
                              stderr=subprocess.PIPE, text=True, preexec_fn=_as_the_unit_runs)
    client = mavutil.mavlink_connection(f"udpout:127.0.0.1:{port}", source_system=255)
    try:
        deadline = time.monotonic() + 120.0
        while client.recv_match(type="HEARTBEAT", blocking=True, timeout=0.5) is None:
            client.mav.heartbeat_send(mavutil.mavlink.MAV_TYPE_GCS, mavutil.mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0)
            if time.monotonic() > deadline or daemon.poll() is not None:
                raise RuntimeError("the daemon did not start")
        _hover(client)
        if flood_rate_hz > 0:
            flooder = subprocess.run([sys.executable, "-m", "bench.mavlink_flood", "127.0.0.1", str(port),
                                      str(flood_rate_hz), str(seconds)], capture_output=True, text=True, check=True)
            flooded = int(flooder.stdout.strip())
        else:
            time.sleep(seconds)
            flooded = 0
        memory = _memory_mb(daemon.pid)
        nice = os.getpriority(os.PRIO_PROCESS, daemon.pid)
        airborne = _command(client, ARM, 0, FORCE) == 0  # still answering after the flood
        daemon.send_signal(signal.SIGTERM)
        _, log_text = daemon.communicate(timeout=60)
    finally:
        if daemon.poll() is None:
            daemon.kill()
            daemon.wait()
        client.close()
    stats = parse_loop_statistics(log_text)
    if not stats:
        raise RuntimeError(f"no loop statistics in the daemon's log:\n{log_text[-2000:]}")
    figures = {key: stats[key] for key in ("jitter_p50_us", "jitter_p99_us", "jitter_max_us", "compute_p99_us")}
    figures.update({key: int(stats[key]) for key in ("periods", "overruns", "skipped")})
    figures.update(memory, flood_frames=flooded, answered_after_flood=airborne, nice=nice)
    return {f"{key}_{rate_hz}hz": value for key, value in figures.items()}


@benchmark("loop-jitter", "control-period jitter, overruns and RSS of a real-time fcd flooded with MAVLink, 100 and 400 Hz")
def loop_jitter(seconds: float | None = None) -> dict:
    seconds = 60.0 if seconds is None else seconds
    figures: dict = {"flood_seconds": seconds, "flood_rate_hz": FLOOD_RATE_HZ}
    with tempfile.TemporaryDirectory(prefix="fcd-bench-") as tmp:
        for rate in RATES_HZ:
            figures.update(_one_rate(rate, seconds, Path(tmp), FLOOD_RATE_HZ))
            quiet = _one_rate(rate, seconds, Path(tmp), 0.0)
            figures.update({f"quiet_{key}": quiet[key] for key in (f"jitter_p99_us_{rate}hz", f"jitter_max_us_{rate}hz",
                                                                   f"overruns_{rate}hz")})
    figures.update(target_jitter_p99_us_100hz=TARGET_JITTER_P99_US, target_overruns_100hz=TARGET_OVERRUNS,
                   target_rss_mb=TARGET_RSS_MB)
    figures["met"] = bool(figures["jitter_p99_us_100hz"] <= TARGET_JITTER_P99_US
                          and figures["overruns_100hz"] <= TARGET_OVERRUNS
                          and max(figures[f"peak_rss_mb_{r}hz"] for r in RATES_HZ) <= TARGET_RSS_MB)
    return figures


@benchmark("loop-jitter-flood", "the MAVLink vehicle's check: loop-jitter's 100 Hz flooded run alone, against the same targets")
def loop_jitter_flood(seconds: float | None = None) -> dict:
    seconds = 60.0 if seconds is None else seconds
    with tempfile.TemporaryDirectory(prefix="fcd-bench-") as tmp:
        figures = {"flood_seconds": seconds, "flood_rate_hz": FLOOD_RATE_HZ,
                   **_one_rate(100, seconds, Path(tmp), FLOOD_RATE_HZ)}
    figures.update(target_jitter_p99_us_100hz=TARGET_JITTER_P99_US, target_overruns_100hz=TARGET_OVERRUNS)
    figures["met"] = bool(figures["jitter_p99_us_100hz"] <= TARGET_JITTER_P99_US
                          and figures["overruns_100hz"] <= TARGET_OVERRUNS)
    return figures
