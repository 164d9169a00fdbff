"""The systemd unit in the repo: systemd accepts it, and it matches what the daemon does."""

from __future__ import annotations

import configparser
import grp
import os
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import pytest

from fcd.daemon.config import DEFAULTS
from fcd.daemon.runtime import LAND_ON_EXIT_TIMEOUT_S
from mavlink_helpers import mavutil
from sitl.loopback import free_udp_port

pytestmark = pytest.mark.e2e

UNIT = Path(__file__).resolve().parents[1] / "systemd" / "fcd.service"


def _service() -> configparser.SectionProxy:
    parser = configparser.ConfigParser(interpolation=None, strict=False)
    parser.optionxform = str
    parser.read_string(UNIT.read_text())
    return parser["Service"]


def _seconds(value: str) -> float:
    return float(value.removesuffix("s"))


@pytest.mark.unit
def test_the_unit_waits_for_the_loop_watches_it_and_restarts_only_what_a_restart_can_fix():
    service = _service()
    assert service["Type"] == "notify" and service["NotifyAccess"] == "main"
    assert service["Restart"] == "on-failure"
    assert service["RestartPreventExitStatus"] == "2"  # a bad config stays down, with its one-line reason
    assert service["StateDirectory"] == "fcd" and service["LogsDirectory"] == "fcd"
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


# -- the documented installation, run as written, as the unit's user -----------------------------------------

DOC = UNIT.parents[1] / "docs" / "daemon.md"
#: Install steps the test's machine has done already (the packages, the clone, the venv it runs from) and
#: systemctl's, which the test does as systemd would (below): each documented line matches one of these.
_DONE_BEFORE = ("sudo apt-get ", "sudo git clone ", "sudo make ", "sudo python3 -m venv ", "sudo /opt/fcd/.venv/bin/pip ",
                "sudo systemctl ", "systemctl ", "journalctl ")
#: What systemd sets for a system service with User= (systemd.exec(5), "Environment Variables in Spawned
#: Processes"); the unit's own Environment=, EnvironmentFile= and directories come on top.
_PATH = "/usr/local/sbin:/usr/local/bin:/usr/sbin:/usr/bin:/sbin:/bin"


def _documented_install_steps() -> list[str]:
    section = DOC.read_text().split("## Installing on a Debian single-board computer", 1)[1]
    block = section.split("```sh\n", 1)[1].split("```", 1)[0]
    return [line.split("  #", 1)[0].strip() for line in block.splitlines()
            if line.strip() and not line.lstrip().startswith("#")]


def _systemd_environment(service, root: Path, user: str, home: str, notify_socket: Path) -> dict[str, str]:
    env = {"PATH": _PATH, "LANG": "C.UTF-8", "USER": user, "LOGNAME": user, "HOME": str(root / home.lstrip("/")),
           "SHELL": "/usr/sbin/nologin", "INVOCATION_ID": "0" * 32, "NOTIFY_SOCKET": str(notify_socket)}
    for line in service.get("Environment", "").split():
        key, _, value = line.partition("=")
        env[key] = value
    environment_file = service["EnvironmentFile"].removeprefix("-")
    path = root / environment_file.lstrip("/")
    if path.exists():
        for line in path.read_text().splitlines():
            if "=" in line and not line.lstrip().startswith("#"):
                key, _, value = line.partition("=")
                env[key.strip()] = value.strip().strip("'\"")
    env["STATE_DIRECTORY"] = str(root / "var/lib" / service["StateDirectory"])
    env["LOGS_DIRECTORY"] = str(root / "var/log" / service["LogsDirectory"])
    return env


@pytest.mark.skipif(os.geteuid() != 0, reason="the install makes a system user and drops to it: needs root")
def test_the_documented_install_flies_as_the_units_user_with_its_state_and_logs_where_the_unit_says():
    """docs/daemon.md's install steps under a throwaway root ``R``, then the unit's ExecStart as systemd runs it.

    systemd itself is not needed (nor running in a container): it is emulated as systemd.exec(5) describes,
    the user and groups dropped to with setpriv, the environment of the unit, its StateDirectory= and
    LogsDirectory= made and owned by the user, READY=1 awaited on a notify socket.
    """
    # Not pytest's tmp_path: its parents are root's alone (0700), and the unit's user must reach its directories.
    tmp_path = Path(tempfile.mkdtemp(prefix="fcd-install-"))
    tmp_path.chmod(0o755)
    try:
        root, uid, journal = _install_and_fly(tmp_path)
        logs = list((root / "var/log/fcd").glob("flight-*.tlog"))
        assert len(logs) == 1 and logs[0].stat().st_uid == uid and logs[0].stat().st_size > 10_000, journal[-3000:]
        assert not (root / "var/lib/fcd/logs").exists() and not (root / "root/.local").exists()
        assert "Traceback" not in journal
    finally:
        shutil.rmtree(tmp_path, ignore_errors=True)


def _install_and_fly(tmp_path: Path) -> tuple[Path, int, str]:
    """Install as documented under ``tmp_path/R``, fly, stop; (the root, the unit user's uid, its journal)."""
    root = tmp_path / "R"
    for directory in ("etc/default", "etc/systemd/system"):  # as on any Debian
        (root / directory).mkdir(parents=True)
    for name in ("passwd", "group", "shadow", "gshadow"):
        (root / "etc" / name).touch()
    shutil.copy("/etc/login.defs", root / "etc")  # Debian's: a system user gets a group of its own
    (root / "root").mkdir(mode=0o700)
    repo = UNIT.parents[1]
    fcd = Path(sys.executable).with_name("fcd")

    def in_root(word: str) -> str:
        return str(root / word.lstrip("/")) if word.startswith(("/etc/", "/var/")) else word

    for step in _documented_install_steps():
        if step.startswith(_DONE_BEFORE):
            continue
        if step.startswith("sudo useradd "):
            subprocess.run(["useradd", "--prefix", str(root), *step.split()[2:]], check=True)
        elif step.startswith("sudo install -d "):
            subprocess.run([in_root(word) for word in step.split()[1:]], check=True)
        elif "--print-config" in step:
            command, tee = step.split(" | ")
            assert command.split()[1] == "/opt/fcd/.venv/bin/fcd" and tee.split()[:2] == ["sudo", "tee"]
            as_root = {"PATH": _PATH, "HOME": str(root / "root"), "USER": "root", "LOGNAME": "root"}
            printed = subprocess.run([str(fcd), *command.split()[2:]], capture_output=True, text=True, check=True,
                                     env=as_root)
            Path(in_root(tee.split()[2])).write_text(printed.stdout)
        elif step.startswith("echo ") and "| sudo tee " in step:
            text, target = step.split(" | sudo tee ")
            Path(in_root(target)).write_text(text.removeprefix("echo ").strip("'") + "\n")
        elif step.startswith("sudo cp ") and step.endswith("fcd.service /etc/systemd/system/"):
            shutil.copy(UNIT, root / "etc/systemd/system")
        else:
            pytest.fail(f"docs/daemon.md has an install step this test does not know: {step!r}")

    config = root / "etc/fcd/fcd.toml"
    assert str(root) not in config.read_text()  # no path of the machine (root's home) baked into the config
    port = free_udp_port()  # "then edit links": the test's ground station
    config.write_text(config.read_text().replace("mavlink = []", f'mavlink = ["udpout:127.0.0.1:{port}"]', 1))

    parser = configparser.ConfigParser(interpolation=None, strict=False)
    parser.optionxform = str
    parser.read_string((root / "etc/systemd/system/fcd.service").read_text())
    service = parser["Service"]
    user, group = service["User"], service["Group"]
    entry = next(line.split(":") for line in (root / "etc/passwd").read_text().splitlines()
                 if line.startswith(user + ":"))
    uid, home = int(entry[2]), entry[5]
    gid = int(next(line.split(":")[2] for line in (root / "etc/group").read_text().splitlines()
                   if line.startswith(group + ":")))
    supplementary = [str(grp.getgrnam(name).gr_gid) for name in service["SupplementaryGroups"].split()]
    for key, parent in (("StateDirectory", "var/lib"), ("LogsDirectory", "var/log")):
        directory = root / parent / service[key]
        directory.mkdir(parents=True, exist_ok=True)
        os.chown(directory, uid, gid)
        directory.chmod(int(service[key + "Mode"], 8))
    notify = tmp_path / "notify"
    notify.mkdir()
    sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    sock.bind(str(notify / "socket"))
    os.chown(notify / "socket", uid, gid)
    env = _systemd_environment(service, root, user, home, notify / "socket")
    # ExecStart, $FCD_ARGS split on whitespace as systemd does, paths into R and this checkout
    argv = []
    for word in service["ExecStart"].split():
        if word == "$FCD_ARGS":
            argv += env.get("FCD_ARGS", "").split()
        else:
            argv.append(str(fcd) if word == "/opt/fcd/.venv/bin/fcd" else in_root(word))
    assert str(repo) in argv[0] or argv[0] == str(fcd)
    client = mavutil.mavlink_connection(f"udpin:127.0.0.1:{port}", source_system=255)
    process = subprocess.Popen(["setpriv", f"--reuid={uid}", f"--regid={gid}", f"--groups={','.join(supplementary)}",
                                "--inh-caps=-all", "--", *argv], env=env, cwd="/", stdout=subprocess.DEVNULL,
                               stderr=open(tmp_path / "journal.log", "w"))
    try:
        sock.settimeout(300.0)  # a first start may build the kernels (EXTEND_TIMEOUT_USEC, as systemd allows)
        notices = []
        while not any(b"READY=1" in notice for notice in notices):
            notices.append(sock.recv(4096))
        assert client.wait_heartbeat(timeout=30) is not None  # and the ground station knows where to answer

        def command(number, *params):
            client.mav.command_long_send(1, 1, number, 0, *(list(params) + [0.0] * (7 - len(params))))
            ack = client.recv_match(type="COMMAND_ACK", blocking=True, timeout=30)
            assert ack is not None, (tmp_path / "journal.log").read_text()[-3000:]
            return ack.result

        def wait(kind, condition, timeout=90.0):
            deadline = time.monotonic() + timeout
            while time.monotonic() < deadline:
                m = client.recv_match(type=kind, blocking=True, timeout=1.0)
                if m is not None and condition(m):
                    return m
            raise AssertionError(f"no {kind} as expected:\n" + (tmp_path / "journal.log").read_text()[-3000:])

        assert command(176, 1, 4) == 0  # Guided
        deadline = time.monotonic() + 90.0
        while command(400, 1) != 0:
            assert time.monotonic() < deadline, "never ready to arm:\n" + (tmp_path / "journal.log").read_text()
            time.sleep(0.5)
        assert command(22, 0, 0, 0, 0, 0, 0, 3.0) == 0
        wait("GLOBAL_POSITION_INT", lambda m: m.relative_alt > 2500)
        assert command(21) == 0  # Land
        wait("HEARTBEAT", lambda m: not m.base_mode & mavutil.mavlink.MAV_MODE_FLAG_SAFETY_ARMED)
        process.send_signal(signal.SIGTERM)  # systemctl stop
        assert process.wait(timeout=60) == 0
    finally:
        if process.poll() is None:
            process.kill()
            process.wait()
        client.close()
        sock.close()
    return root, uid, (tmp_path / "journal.log").read_text()
