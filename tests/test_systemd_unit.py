"""The systemd unit in the repo: systemd accepts it, and it matches what the daemon does."""

from __future__ import annotations

import configparser
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from fcd.daemon.config import DEFAULTS
from fcd.daemon.runtime import LAND_ON_EXIT_TIMEOUT_S

UNIT = Path(__file__).resolve().parents[1] / "systemd" / "fcd.service"


def _service() -> configparser.SectionProxy:
    parser = configparser.ConfigParser(interpolation=None, strict=False)
    parser.optionxform = str
    parser.read_string(UNIT.read_text())
    return parser["Service"]


def _seconds(value: str) -> float:
    return float(value.removesuffix("s"))


def test_the_unit_waits_for_the_loop_watches_it_and_restarts_only_what_a_restart_can_fix():
    service = _service()
    assert service["Type"] == "notify" and service["NotifyAccess"] == "main"
    assert service["Restart"] == "on-failure"
    assert service["RestartPreventExitStatus"] == "2"  # a bad config stays down, with its one-line reason
    assert service["StateDirectory"] == "fcd"
    assert " run " in service["ExecStart"] and service["ExecStart"].split()[0].endswith("/fcd")
    # fed every WatchdogSec / 2 while a period ran in the last 0.5 s: a healthy loop is never killed
    assert _seconds(service["WatchdogSec"]) >= 2 * 0.5
    # a stop in flight lands first: systemd must not SIGKILL a landing vehicle
    assert service["KillSignal"] == "SIGTERM"
    assert _seconds(service["TimeoutStopSec"]) > LAND_ON_EXIT_TIMEOUT_S
    # the fcd user may give the control thread the default real-time priority
    assert int(service["LimitRTPRIO"]) >= DEFAULTS["loop"]["rt_priority"]


@pytest.mark.skipif(shutil.which("systemd-analyze") is None, reason="systemd-analyze is not installed")
def test_systemd_accepts_every_line_of_the_unit(tmp_path):
    fcd = Path(sys.executable).with_name("fcd")
    local = tmp_path / "fcd.service"
    local.write_text(UNIT.read_text().replace("/opt/fcd/.venv/bin/fcd", str(fcd)))
    result = subprocess.run(["systemd-analyze", "verify", str(local)], capture_output=True, text=True)
    complaints = [line for line in result.stderr.splitlines() if str(local) in line]
    assert result.returncode == 0 and not complaints, result.stderr
