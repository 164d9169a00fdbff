"""``gcs-tui --sitl``: a simulated vehicle (``fcd run --sitl``) in the background for the session.

The ground station starts the daemon as a separate process, as a pilot would in
another terminal, and talks to it only over MAVLink; quitting stops it (SIGTERM,
then SIGKILL if it lingers).  The daemon's log goes to a file beside its state.
"""

from __future__ import annotations

import importlib.util
import os
import shutil
import signal
import subprocess
import sys
import tempfile
from pathlib import Path

from gcs_tui.link.errors import LinkError
from gcs_tui.link.params import ParamInfo, load_metadata

__all__ = ["SitlVehicle", "SITL_ADDRESS"]

#: Where ``fcd run --sitl`` sends by default (QGroundControl's port).
SITL_ADDRESS = "udpin:127.0.0.1:14550"
#: How long the daemon gets to stop before it is killed [s].
STOP_TIMEOUT_S = 10.0


def _fcd_command() -> list[str]:
    if importlib.util.find_spec("fcd") is not None:
        return [sys.executable, "-m", "fcd"]
    found = shutil.which("fcd")
    if found is None:
        raise LinkError("--sitl needs fcd installed (the `fcd` command was not found)")
    return [found]


class SitlVehicle:
    """``fcd run --sitl`` as a child process."""

    def __init__(self, extra_args: tuple[str, ...] = ()) -> None:
        self.extra_args = extra_args
        self.process: subprocess.Popen | None = None
        self.directory = Path(tempfile.mkdtemp(prefix="gcs-tui-sitl-"))
        self.log_path = self.directory / "fcd.log"

    def start(self) -> str:
        """Start the daemon; returns the link string to reach it."""
        with open(self.log_path, "ab") as log:
            self.process = subprocess.Popen([*_fcd_command(), "run", "--sitl", *self.extra_args],
                                            stdout=subprocess.DEVNULL, stderr=log, start_new_session=True)
        return SITL_ADDRESS

    def metadata(self) -> dict[str, ParamInfo]:
        """fcd's parameter metadata (``fcd params-metadata --format component``), or none if it cannot be had."""
        path = self.directory / "parameter.json"
        result = subprocess.run([*_fcd_command(), "params-metadata", "--format", "component", "--out", str(path)],
                                stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        if result.returncode != 0:
            return {}
        try:
            return load_metadata(path)
        except LinkError:
            return {}

    def stop(self) -> None:
        process, self.process = self.process, None
        if process is None or process.poll() is not None:
            return
        process.send_signal(signal.SIGTERM)
        try:
            process.wait(STOP_TIMEOUT_S)
        except subprocess.TimeoutExpired:
            os.killpg(process.pid, signal.SIGKILL)
            process.wait()
