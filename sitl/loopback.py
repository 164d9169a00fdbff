"""Running fcd and its peers as processes on loopback: free ports, and stopping a process for good.

Shared by the end-to-end tests and the benchmarks, which start daemons, ground
tools and simulated gateways as real processes on 127.0.0.1.
"""

from __future__ import annotations

import ctypes
import socket
import subprocess

__all__ = ["free_udp_port", "free_tcp_port", "stop_process", "MAVSDK_TIMEOUT_S", "patient_mavsdk"]

#: One attempt of a MAVSDK transfer (command, mission item, parameter) [s, wall clock] for a client of a
#: daemon on loopback; MAVSDK's default, 0.5 s, is a pause of a loaded machine.
MAVSDK_TIMEOUT_S = 5.0


def _free_port(kind: int) -> int:
    with socket.socket(socket.AF_INET, kind) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def free_udp_port() -> int:
    """A UDP port on 127.0.0.1 that nothing holds now."""
    return _free_port(socket.SOCK_DGRAM)


def free_tcp_port() -> int:
    """A TCP port on 127.0.0.1 that nothing holds now."""
    return _free_port(socket.SOCK_STREAM)


def stop_process(process: subprocess.Popen, timeout_s: float) -> None:
    """SIGTERM, then SIGKILL after ``timeout_s``; returns once the process is reaped."""
    if process.poll() is not None:
        return
    process.terminate()
    try:
        process.wait(timeout=timeout_s)
    except subprocess.TimeoutExpired:
        process.kill()
        process.wait()


def patient_mavsdk(sdk, timeout_s: float = MAVSDK_TIMEOUT_S) -> None:
    """Set an open MAVSDK's transfer timeout (the C++ ``Mavsdk::set_timeout_s``).

    MAVSDK-Python 4's binding does not wrap that call, so it is made through the C
    library the binding loaded; should a new binding rename its internals, this
    raises ``AttributeError`` rather than leave the default.

    Parameters
    ----------
    sdk : mavsdk.asyncio.Mavsdk
        An open instance.
    timeout_s : float
        One attempt's timeout [s].
    """
    core = sdk._mavsdk
    core._lib.mavsdk_set_timeout_s.argtypes = [ctypes.c_void_p, ctypes.c_double]
    core._lib.mavsdk_set_timeout_s.restype = None
    core._lib.mavsdk_set_timeout_s(core._handle, timeout_s)
