"""The gateway driver against the real sketch on simavr, and ``fcd run --sitl`` killed in flight.

These run in real time (the simulated board runs on the wall clock), for a few
seconds each; every safety bound is asserted in the gateway's own time: the
simulated microseconds the harness reports (``gwsim --pty``), or the
emulator process's clock.  The driver's own timeouts run on the wall clock
here, so a stalled host is a genuine lost link: the tests run periods until
what they wait for holds, and count only what a stall cannot change.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

from fcd.gateway.codec import StatusFlags, Telemetry
from fcd.gateway.codec import pulse_us_of_command
from fcd.gateway.driver import GatewayDriver, LinkState
from fcd.gateway.link import GatewayLink
from sitl.gateway.emulator import ORPHAN_LINGER_S
from sitl.gateway.mcu import FAILSAFE_BOUND_US, PtyMcu, build_firmware, drop_after_last_rx

os.environ.setdefault("MAVLINK20", "1")
from pymavlink import mavutil  # noqa: E402
from sitl.loopback import free_udp_port

pytestmark = pytest.mark.e2e

#: Long enough that only a hang reaches it, on a loaded machine [s].
TIMEOUT_S = 20.0


@pytest.fixture(scope="module")
def firmware():
    return build_firmware()


def run_periods_until(driver, condition, commands, armed, what, period_s=0.01):
    """The control loop's share of the driver in real time: poll, then send, every period, until
    ``condition(samples so far)`` holds; ``commands`` None is a hung host that still reads."""
    samples = []
    deadline = time.monotonic() + TIMEOUT_S
    while not condition(samples):
        assert time.monotonic() < deadline, f"never {what}: {driver.state}, {driver.counters()}"
        samples += driver.poll()
        if commands is not None:
            driver.send(np.asarray(commands, dtype=float), armed)
        time.sleep(period_s)
    return samples


def test_the_driver_flies_the_real_sketch_and_the_sketch_stops_when_the_driver_does(firmware):
    with PtyMcu(firmware.elf, firmware.harness, battery_pin_mv=2900) as mcu:
        driver = GatewayDriver(mcu.device)
        try:
            linked = lambda: driver.state is LinkState.LINKED
            reports = lambda expected: lambda: (mcu.latest is not None and mcu.latest.pulse_us == expected)
            run_periods_until(driver, lambda samples: linked() and samples
                              and abs(samples[-1].voltage_v - 4 * 2.9) <= 0.03,  # the pin sees a quarter
                              np.zeros(4), False, "linked with the battery's voltage")
            commands = (64.0, 128.0, 192.0, 255.0)
            expected = tuple(pulse_us_of_command(c) for c in commands)
            armed = lambda: driver.telemetry.flags & StatusFlags.ARMED
            run_periods_until(driver, lambda _: reports(expected)() and armed(), commands, True, "flew")
            flying = mcu.latest
            # The host hangs (still reading, no longer sending): the sketch's failsafe, in its time.
            run_periods_until(driver, lambda _: driver.telemetry.flags & StatusFlags.FAILSAFE
                              and reports((1000,) * 4)() and mcu.latest.t_us > flying.t_us, None, True,
                              "saw the failsafe")
            last_rx, drop = drop_after_last_rx([s for s in mcu.history if s.t_us >= flying.t_us], mcu.rx_us)
            assert drop.t_us - last_rx <= FAILSAFE_BOUND_US, (drop, last_rx)
            assert driver.gateway_failsafes >= 1  # a stalled host may have tripped one of its own before
            # The host comes back: the driver sees the gateway disarmed and re-arms it.
            run_periods_until(driver, lambda _: reports(expected)() and mcu.latest.t_us > drop.t_us and armed(),
                              commands, True, "re-armed and flew again")
            flying_again = mcu.latest
            run_periods_until(driver, lambda _: reports((1000,) * 4)() and mcu.latest.t_us > flying_again.t_us
                              and not armed(), commands, False, "disarmed")
            assert driver.counters()["crc_errors"] == 0
        finally:
            driver.close()


def test_the_driver_reconnects_to_a_new_board_behind_the_same_path(firmware, tmp_path):
    """The USB device vanishes and a (reset) board comes back: reopened, restart seen, linked again."""
    path = str(tmp_path / "ttyACM-gw")
    driver = GatewayDriver(path, reopen_interval_s=0.05)
    idle = np.zeros(4)
    try:
        with PtyMcu(firmware.elf, firmware.harness, battery_pin_mv=2800) as mcu:
            os.symlink(mcu.device, path)
            # Up for 2 s by its own clock: the new board, heard within a few periods of its reset, is younger
            # unless the host hangs for seconds, so its uptime goes back.
            run_periods_until(driver, lambda _: driver.state is LinkState.LINKED and driver.telemetry is not None
                              and driver.telemetry.uptime_ms >= 2000, idle, False, "linked")
            assert driver.connects == 1  # only a vanished device reopens: a stall cannot add one
        os.unlink(path)
        run_periods_until(driver, lambda _: not driver.connected, idle, False, "saw the device vanish")
        assert driver.disconnects == 1
        old_board = driver.telemetry
        with PtyMcu(firmware.elf, firmware.harness, battery_pin_mv=2800) as mcu:
            os.symlink(mcu.device, path)
            run_periods_until(driver, lambda _: driver.state is LinkState.LINKED and driver.connects == 2
                              and driver.telemetry is not old_board, idle, False, "heard the new board")
            assert driver.disconnects == 1 and driver.gateway_restarts == 1  # a new board: its uptime went back
    finally:
        driver.close()


# -- fcd run --sitl, killed in flight ----------------------------------------------------------------


def _command(client, command, *params, timeout=5.0):
    params = list(params) + [0.0] * (7 - len(params))
    client.mav.command_long_send(1, 1, command, 0, *params)
    ack = client.recv_match(type="COMMAND_ACK", blocking=True, timeout=timeout)
    return None if ack is None else ack.result


def _read_record(path):
    pty, states, rx = None, [], []
    text = path.read_text()
    for line in text[:text.rfind("\n") + 1].splitlines():  # the gateway may be writing the last line
        words = line.split()
        if words[:1] == ["pty"]:
            pty = words[1]
        elif words[:1] == ["state"]:
            fields = dict(w.split("=") for w in words[1:])
            states.append((float(fields["t_us"]), tuple(int(v) for v in fields["pulse_us"].split(","))))
        elif words[:1] == ["rx"]:
            rx.append(float(words[1][5:]))
    return pty, states, rx


@pytest.mark.parametrize("gateway", ["simavr", "emulator-process"])
def test_sigkill_in_flight_makes_the_simulated_gateway_stop_every_motor_within_its_bound(tmp_path, gateway,
                                                                                         firmware):
    port = free_udp_port()
    logs = tmp_path / "logs"
    config = tmp_path / "fcd.toml"
    config.write_text(f'[links]\nmavlink = ["udpout:127.0.0.1:{port}"]\n[logs]\ndirectory = "{logs}"\n'
                      f'[params]\npath = "{tmp_path / "params.json"}"\n[sitl]\ngateway = "{gateway}"\n')
    client = mavutil.mavlink_connection(f"udpin:127.0.0.1:{port}", source_system=255)
    daemon = subprocess.Popen([sys.executable, "-m", "fcd", "run", "--sitl", "--config", str(config)],
                              stderr=subprocess.PIPE, text=True, start_new_session=True)
    try:
        assert client.wait_heartbeat(timeout=60) is not None
        deadline = time.monotonic() + 60
        while _command(client, 176, 1, 4) != 0:  # Guided, once the control loop answers (a cold design cache)
            assert time.monotonic() < deadline, "Guided never accepted"
            time.sleep(0.2)
        while _command(client, 400, 1) != 0:  # arm, once the filter has aligned
            assert time.monotonic() < deadline, "never ready to arm"
            time.sleep(0.2)
        assert _command(client, 22, 0, 0, 0, 0, 0, 0, 3.0) == 0  # take off to 3 m
        deadline = time.monotonic() + 60
        while True:
            m = client.recv_match(type="GLOBAL_POSITION_INT", blocking=True, timeout=1.0)
            if m is not None and m.relative_alt > 2000:
                break
            assert time.monotonic() < deadline, "never climbed"
        os.kill(daemon.pid, signal.SIGKILL)
        daemon.wait(timeout=10)
        # The gateway, orphaned, runs on for ORPHAN_LINGER_S of wall time: its record shows the fall.
        lingers_until = time.monotonic() + ORPHAN_LINGER_S
        while True:
            device, states, rx = _read_record(logs / "sitl-gateway.log")
            flying = [s for s in states if s[1] != (1000,) * 4]
            assert flying and all(p > 1100 for p in flying[-1][1]), "the gateway never drove the motors up"
            if any(s[0] > flying[-1][0] for s in states):
                break
            assert time.monotonic() < lingers_until, "the outputs never fell"
            time.sleep(0.02)
        drop = next(s for s in states if s[0] > flying[-1][0])
        assert drop[1] == (1000,) * 4
        last_rx = max(t for t in rx if t <= drop[0])
        assert drop[0] - last_rx <= FAILSAFE_BOUND_US, (drop, last_rx)
        # What the board says over its own serial port: the failsafe flag, every output at the minimum.
        with GatewayLink(device) as link:
            while not isinstance(link.last_telemetry, Telemetry) and time.monotonic() < lingers_until:
                link.poll()
                time.sleep(0.01)
        t = link.last_telemetry
        assert t is not None and t.flags & StatusFlags.FAILSAFE and not t.flags & StatusFlags.ARMED
        assert t.pulse_us == (1000,) * 4
        print(f"{gateway}: outputs at the minimum {(drop[0] - last_rx) / 1000:.1f} ms after the last host bytes")
    finally:
        if daemon.poll() is None:
            daemon.kill()
        daemon.wait()
        try:
            os.killpg(daemon.pid, signal.SIGKILL)  # the orphaned gateway, in the daemon's session
        except ProcessLookupError:
            pass
        daemon.stderr.close()
        client.close()


def test_fcd_run_sitl_in_lockstep_flies_through_the_driver_and_the_emulator_on_a_pty(tmp_path):
    """The default SITL gateway: the emulator in the daemon's process, in simulated time."""
    from test_daemon_process import Vehicle, _take_off

    v = Vehicle(tmp_path)
    try:
        _take_off(v, 5.0)
        v.process.send_signal(signal.SIGTERM)
        rc, err = v.finish()
        assert rc == 0, err[-2000:]
        assert "simulated gateway emulated on /dev/pts/" in err and ": linked" in err
        assert "failsafe gateway" not in err and "link lost" not in err
        summary = next(line for line in err.splitlines() if "crc_errors" in line)
        assert "crc_errors 0" in summary and "disconnects 0" in summary and "gateway_failsafes 0" in summary
    finally:
        if v.process.poll() is None:
            v.process.kill()
            v.process.wait()


def test_fcd_run_sitl_flies_a_gateway_on_a_serial_port_and_ignores_its_corrupt_frames(tmp_path):
    """sitl.gateway = "serial": a board on the bench at [gateway] port (here the emulator process
    stands in for the Arduino; the test owns it); the plant takes the outputs the board reports.
    Mid-flight the board sends garbage, a corrupt and a malformed frame: counted, ignored, still flying."""
    from fcd.gateway.codec import crc16_ccitt_false, encode
    from sitl.gateway.emulator import emulator_process

    port = free_udp_port()
    with emulator_process(battery_pin_mv=2900) as board:
        config = tmp_path / "fcd.toml"
        config.write_text(f'[links]\nmavlink = ["udpout:127.0.0.1:{port}"]\n[logs]\ndirectory = "{tmp_path}"\n'
                          f'[params]\npath = "{tmp_path / "params.json"}"\n[sitl]\ngateway = "serial"\n'
                          f'[gateway]\nport = "{board.device}"\n')
        client = mavutil.mavlink_connection(f"udpin:127.0.0.1:{port}", source_system=255)
        daemon = subprocess.Popen([sys.executable, "-m", "fcd", "run", "--sitl", "--config", str(config)],
                                  stderr=subprocess.PIPE, text=True)
        try:
            assert client.wait_heartbeat(timeout=60) is not None
            deadline = time.monotonic() + 10  # the first SYS_STATUS may precede the board's first telemetry
            while (battery := client.recv_match(type="SYS_STATUS", blocking=True, timeout=1.0)) is None \
                    or battery.voltage_battery in (0, 65535):
                assert time.monotonic() < deadline, "no battery voltage from the board"
            assert abs(battery.voltage_battery - 11600) <= 30
            assert _command(client, 176, 1, 4) == 0
            deadline = time.monotonic() + 60
            while _command(client, 400, 1) != 0:
                assert time.monotonic() < deadline, "never ready to arm"
                time.sleep(0.2)
            assert _command(client, 22, 0, 0, 0, 0, 0, 0, 3.0) == 0
            altitude_mm = lambda: client.recv_match(type="GLOBAL_POSITION_INT", blocking=True, timeout=2.0)
            deadline = time.monotonic() + 60
            while (m := altitude_mm()) is None or m.relative_alt < 2800:
                assert time.monotonic() < deadline, "never climbed"
            lie = Telemetry(99, uptime_ms=1, battery_mv=5000, battery_adc=256, flags=StatusFlags(0), last_sequence=0,
                            crc_errors=0, header_errors=0, rejected_frames=0, dropped_frames=0, rx_overruns=0,
                            pulse_us=(1000,) * 4)
            wire = encode(lie)
            body = bytes((1, 0x81, 100, 3)) + b"\x00\x00\x00"  # a telemetry type with a 3-byte payload
            for chunk in (b"\x00garbage\xa5", wire[:-1] + bytes([wire[-1] ^ 1]),
                          b"\xa5\x5a" + body + crc16_ccitt_false(body).to_bytes(2, "little"),
                          b"\xa5\x5a\x09\x81\x00\x00\x00\x00"):
                board.command(f"inject {chunk.hex()}")
                time.sleep(0.2)
            end = time.monotonic() + 2.0
            while time.monotonic() < end:
                m = altitude_mm()
                assert m is not None and 2500 < m.relative_alt < 3500, m
            heartbeat = client.recv_match(type="HEARTBEAT", blocking=True, timeout=2.0)
            assert heartbeat.base_mode & 128  # still armed
            battery = client.recv_match(type="SYS_STATUS", blocking=True, timeout=2.0)
            assert abs(battery.voltage_battery - 11600) <= 30  # the lie's 5 V never reached the daemon
            daemon.send_signal(signal.SIGTERM)  # lands ...
            time.sleep(0.5)
            daemon.send_signal(signal.SIGINT)  # ... no: a second signal exits at once, motors stopped
            _, err = daemon.communicate(timeout=60)
            assert daemon.returncode == 0, err[-2000:]
            assert "real gateway serial on" in err and "failsafe gateway" not in err and "link lost" not in err
            summary = next(line for line in err.splitlines() if "crc_errors" in line)
            counts = dict(item.rsplit(" ", 1) for item in summary.split(": ", 2)[-1].split(", "))
            assert int(counts["crc_errors"]) >= 1 and counts["rejected_frames"] == "1"
            assert int(counts["header_errors"]) >= 1 and int(counts["skipped_bytes"]) > 0
            board.wait_for(lambda s: s.pulse_us == (1000,) * 4, timeout_s=5.0)
        finally:
            if daemon.poll() is None:
                daemon.kill()
                daemon.wait()
            client.close()
