"""Running fcd and its peers as processes on loopback: free ports, and stopping a process for good.

Shared by the end-to-end tests and the benchmarks, which start daemons, ground
tools and simulated gateways as real processes on 127.0.0.1.
"""

from __future__ import annotations

import socket
import subprocess

__all__ = ["free_udp_port", "free_tcp_port", "stop_process"]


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
