"""The README's main command: ``gcs-tui --sitl`` in a real terminal (a pty) starts a simulated
vehicle, shows it, and quitting stops the vehicle it started."""

from __future__ import annotations

import fcntl
import os
import struct
import subprocess
import sys
import termios
import threading
import time
from pathlib import Path

import pytest

pytestmark = pytest.mark.e2e

ROWS, COLUMNS = 44, 140


def _children(pid: int) -> list[int]:
    children = []
    for task in Path(f"/proc/{pid}/task").iterdir():
        text = (task / "children").read_text().split()
        children.extend(int(c) for c in text)
    return children


def _cmdline(pid: int) -> str:
    try:
        return Path(f"/proc/{pid}/cmdline").read_bytes().replace(b"\0", b" ").decode()
    except OSError:
        return ""


def _alive(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return False
    return state != "Z"


def test_gcs_tui_sitl_starts_the_vehicle_and_quitting_stops_it(tmp_path):
    master, slave = os.openpty()
    fcntl.ioctl(slave, termios.TIOCSWINSZ, struct.pack("HHHH", ROWS, COLUMNS, 0, 0))
    env = dict(os.environ, TERM="xterm-256color", XDG_STATE_HOME=str(tmp_path / "state"))
    gcs = subprocess.Popen([sys.executable, "-m", "gcs_tui.app", "--sitl"], stdin=slave, stdout=slave, stderr=slave,
                           env=env, start_new_session=True)
    os.close(slave)
    screen = bytearray()

    def drain():
        while True:
            try:
                chunk = os.read(master, 65536)
            except OSError:
                return
            if not chunk:
                return
            screen.extend(chunk)

    reader = threading.Thread(target=drain, daemon=True)
    reader.start()
    try:
        deadline, vehicle = time.monotonic() + 60, None
        while time.monotonic() < deadline and vehicle is None:
            vehicle = next((c for c in _children(gcs.pid) if "fcd run --sitl" in _cmdline(c)), None)
            time.sleep(0.2)
        assert vehicle is not None, "gcs-tui --sitl started no `fcd run --sitl`"
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline and b"connected to udpin:127.0.0.1:14550" not in screen:
            time.sleep(0.2)
        assert b"connected to udpin:127.0.0.1:14550" in screen, "the ground station never heard the vehicle"

        os.write(master, b"q")
        gcs.wait(30)
        assert gcs.returncode == 0
        deadline = time.monotonic() + 15
        while time.monotonic() < deadline and _alive(vehicle):
            time.sleep(0.1)
        assert not _alive(vehicle), "the simulated vehicle outlived the ground station"
    finally:
        if gcs.poll() is None:
            gcs.kill()
            gcs.wait()
        os.close(master)
