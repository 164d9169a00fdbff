"""Benchmarks of what the flight controller costs a vehicle: start-up time, memory, install size.

``startup``: ``fcd --help``, and ``fcd run --sitl`` from its start to the first
HEARTBEAT a client hears: cold (empty design, numba and kernels caches, so the
start builds the ahead-of-time kernels, ``kernels_build_s``, and the six designs
are made in the design process; in an environment without numba, a vehicle's,
the kernels its install built) and warm (every cache filled by the cold run);
then, in the warm run, the daemon's memory once a client has taken off and
hovered (``rss_mb_sitl``), the same with numba's JIT where numba is installed
(``FCD_KERNELS=jit``, ``rss_mb_sitl_jit``), and the memory of ``fcd run`` with a hardware config
(``[sensors] source = "hardware"`` reading an IMU and a barometer from an IIO
tree laid out as the kernel's, :class:`sitl.sensors.iio_tree.IioTree`, and a gateway port
nobody answers on: the process a vehicle runs, without the plant).

``install-size``: the daemon-only install (``pip install fcd``, no extras, and the
kernels its build compiled) in the environment this runs in: the closure of fcd's
requirements, each distribution's installed files summed, the largest named.
"""

from __future__ import annotations

import importlib.metadata
import os
import re
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from bench.loop_jitter import HOVER_ALTITUDE_M, _hover, _memory_mb
from bench.registry import benchmark
from sitl.loopback import free_udp_port

__all__ = ["TARGET_RSS_MB", "TARGET_HELP_S", "TARGET_INSTALL_MB"]

#: Targets (issue 16): the daemon in flight <= 150 MB RSS, ``fcd --help`` <= 0.5 s, the install <= 400 MB.
TARGET_RSS_MB = 150.0
TARGET_HELP_S = 0.5
TARGET_INSTALL_MB = 400.0
HELP_RUNS = 5


def _first_heartbeat(config: Path, env: dict, sitl: bool = True) -> tuple[subprocess.Popen, object, float]:
    """Start ``fcd run``; the process, a client that heard it, and the seconds to its first HEARTBEAT."""
    os.environ.setdefault("MAVLINK20", "1")
    from pymavlink import mavutil

    port = int(re.search(r"udpin:127\.0\.0\.1:(\d+)", config.read_text()).group(1))
    client = mavutil.mavlink_connection(f"udpout:127.0.0.1:{port}", source_system=255)
    started = time.perf_counter()
    daemon = subprocess.Popen([sys.executable, "-m", "fcd", "run", *(["--sitl"] if sitl else []), "--config",
                               str(config)], stderr=subprocess.PIPE, text=True, env=env)
    deadline = time.monotonic() + 600.0
    while client.recv_match(type="HEARTBEAT", blocking=True, timeout=0.2) is None:
        client.mav.heartbeat_send(mavutil.mavlink.MAV_TYPE_GCS, mavutil.mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0)
        if time.monotonic() > deadline or daemon.poll() is not None:
            daemon.kill()
            raise RuntimeError("the daemon did not start:\n" + daemon.communicate()[1][-2000:])
    return daemon, client, time.perf_counter() - started


def _stop(daemon: subprocess.Popen, client) -> str:
    """Stop the daemon; its log (stderr)."""
    daemon.send_signal(signal.SIGTERM)
    try:
        _, log = daemon.communicate(timeout=60)
    except subprocess.TimeoutExpired:
        daemon.kill()
        _, log = daemon.communicate()
    client.close()
    return log


def _config(workdir: Path, name: str, extra: str = "") -> Path:
    config = workdir / f"{name}.toml"
    config.write_text(f'[links]\nmavlink = ["udpin:127.0.0.1:{free_udp_port()}"]\n'
                      f'[logs]\ndirectory = "{workdir / name / "logs"}"\n'
                      f'[params]\npath = "{workdir / name / "params.json"}"\n'
                      f'[mission]\npath = "{workdir / name / "mission.json"}"\n'
                      f'[signing]\nkey_path = "{workdir / name / "signing.key"}"\n' + extra)
    return config


@benchmark("startup", "fcd --help, fcd run to its first HEARTBEAT cold and warm, and the daemon's memory in flight")
def startup(seconds: float | None = None) -> dict:
    helps = []
    for _ in range(HELP_RUNS):
        started = time.perf_counter()
        subprocess.run([sys.executable, "-m", "fcd", "--help"], capture_output=True, check=True)
        helps.append(time.perf_counter() - started)
    figures: dict = {"help_s_median": sorted(helps)[len(helps) // 2]}
    from fcd.kernels import numba_installed

    with tempfile.TemporaryDirectory(prefix="fcd-bench-") as tmp:
        workdir = Path(tmp)
        env = {**os.environ, "FCD_CACHE_DIR": str(workdir / "designs"), "NUMBA_CACHE_DIR": str(workdir / "numba"),
               "FCD_KERNELS": "auto"}
        jit = {**env, "FCD_KERNELS": "jit"}
        # cold: every cache empty (the start builds the kernels, where numba is here to; a vehicle's install
        # without numba flies the module its install built); warm: as it left them; then numba's JIT, once to
        # fill numba's cache with the entry points (the build compiled them for pycc only), once measured
        figures["numba_installed"] = numba_installed()
        runs = [("cold", env), ("warm", env)]
        if figures["numba_installed"]:
            env["FCD_KERNELS_DIR"] = str(workdir / "kernels")
            runs += [("jit-cache", jit), ("jit", jit)]
        for run, run_env in runs:
            daemon, client, heartbeat_s = _first_heartbeat(_config(workdir, run), run_env)
            if run in ("cold", "warm"):
                figures[f"first_heartbeat_s_{run}"] = heartbeat_s
            try:
                if run in ("warm", "jit"):
                    _hover(client)
                    time.sleep(5.0 if seconds is None else seconds)
                    memory = _memory_mb(daemon.pid)
                    figures.update({f"{key}_sitl{'_jit' if run == 'jit' else ''}": value
                                    for key, value in memory.items()})
            finally:
                log = _stop(daemon, client)
            built = re.search(r"kernels: built the ahead-of-time module in ([0-9.]+) s", log)
            if run == "cold":
                figures["kernels_build_s"] = float(built.group(1)) if built else None
        from sitl.sensors.iio_tree import IioTree

        tree = IioTree(workdir / "iio")
        master, slave = os.openpty()  # the gateway's port: a pty nobody answers on
        try:
            hardware = _config(workdir, "hardware",
                               f'[sensors]\nsource = "hardware"\nattitude = "ahrs"\n'
                               f'[sensors.iio]\ndevices = ["mpu9250", "bmp280"]\nroot = "{tree.devices_dir}"\n'
                               f'dev_root = "{tree.dev_dir}"\n[gateway]\nport = "{os.ttyname(slave)}"\n')
            daemon, client, figures["first_heartbeat_s_hardware"] = _first_heartbeat(hardware, env, sitl=False)
            try:
                time.sleep(5.0)
                figures.update({f"{key}_hardware": value for key, value in _memory_mb(daemon.pid).items()})
            finally:
                _stop(daemon, client)
        finally:
            os.close(master)
            os.close(slave)
            tree.close()
    figures.update(hover_altitude_m=HOVER_ALTITUDE_M, target_help_s=TARGET_HELP_S, target_rss_mb=TARGET_RSS_MB)
    figures["met"] = bool(figures["help_s_median"] <= TARGET_HELP_S
                          and max(figures["peak_rss_mb_sitl"], figures["peak_rss_mb_hardware"]) <= TARGET_RSS_MB)
    return figures


def _requirement_closure(name: str) -> list[importlib.metadata.Distribution]:
    """``name``'s distribution and every one its unconditional requirements pull in, as installed here."""
    marker_free = re.compile(r"^([A-Za-z0-9][A-Za-z0-9._-]*)")
    seen: dict[str, importlib.metadata.Distribution] = {}
    todo = [name]
    while todo:
        key = re.sub(r"[-_.]+", "-", todo.pop()).lower()
        if key in seen:
            continue
        try:
            dist = importlib.metadata.distribution(key)
        except importlib.metadata.PackageNotFoundError:
            continue
        seen[key] = dist
        for requirement in dist.requires or ():
            if "extra ==" in requirement:
                continue  # an extra of its own: not installed by a plain requirement
            if ";" in requirement and not _marker_holds(requirement.split(";", 1)[1]):
                continue
            todo.append(marker_free.match(requirement).group(1))
    return list(seen.values())


def _marker_holds(marker: str) -> bool:
    from packaging.markers import Marker

    return Marker(marker).evaluate()


def _installed_mb(dist: importlib.metadata.Distribution) -> float:
    total = 0
    for file in dist.files or ():
        path = Path(dist.locate_file(file))
        if path.is_file():
            total += path.stat().st_size
    return total / 1e6


@benchmark("install-size", "the daemon-only install (pip install fcd, no extras): its size and what takes it")
def install_size(seconds: float | None = None) -> dict:
    from fcd.kernels import built_module

    sizes = {dist.metadata["Name"]: _installed_mb(dist) for dist in _requirement_closure("fcd")}
    module = built_module()  # the install's build, beside the distributions' files
    sizes["fcd kernels"] = module.stat().st_size / 1e6 if module is not None else 0.0
    total = sum(sizes.values())
    figures: dict = {"distributions": len(sizes), "install_mb": round(total, 1)}
    for name, size in sorted(sizes.items(), key=lambda item: -item[1])[:8]:
        figures[f"mb_{name}"] = round(size, 1)
    figures.update(target_install_mb=TARGET_INSTALL_MB, met=total <= TARGET_INSTALL_MB)
    return figures
