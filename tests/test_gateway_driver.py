"""fcd.gateway.driver flying the flight core through the Python gateway emulator on a real pty.

Lockstep: the core, the driver and the emulator run in this thread, one control
period at a time, in simulated time; the bytes cross a real pty both ways
(pyserial on the slave, the emulator on the master).  Every bound is asserted in
simulated time, and counts are exact because no frame can slip into a later
period, however loaded the machine (the first test of the pty section shows why).
"""

from __future__ import annotations

import os
import threading

import numpy as np
import pytest

from daemon_helpers import fly
from fcd.flight.core import FlightCore
from fcd.gateway.codec import (Arm, Disarm, FrameType, MotorCommand, StatusFlags, StreamDecoder, Telemetry, crc16_ccitt_false,
                               encode)
from fcd.gateway.codec import pulse_us_of_command
from fcd.gateway.driver import LINK_TIMEOUT_S, GatewayDriver, LinkState
from fcd.gateway.link import GatewayLink
from fcd.params.registry import ParameterSet
from sitl.gateway.emulator import GatewayEmulator, PtyGateway, battery_adc_of_volts, battery_mv_of_adc
from sitl.vehicle import make_sitl_gateway_vehicle

pytestmark = pytest.mark.e2e


def gateway_vehicle(link_path=None, settle_s=3.0):
    """A core on the ground behind the driver and the emulator, after ``settle_s`` (linked, aligned)."""
    core = FlightCore(ParameterSet())
    hardware = make_sitl_gateway_vehicle(core.vehicle, core.period_s, "emulated", lockstep=True)
    if link_path is not None:  # the driver opens a symlink that can vanish and come back
        gateway = hardware.sensors.gateway
        gateway.link_path = str(link_path)
        os.symlink(gateway.pts, gateway.link_path)
        hardware.driver.device = gateway.link_path
    fly(core, hardware, settle_s)
    return core, hardware


def take_off(core, hardware, altitude_m=5.0):
    assert core.set_mode("guided").ok
    assert core.arm().ok, core.prearm_failures()
    assert core.takeoff(altitude_m).ok
    fly(core, hardware, altitude_m / core.params["WP_SPEED_UP"] + 5.0)
    assert abs(altitude(hardware) - altitude_m) < 0.3


def altitude(hardware) -> float:
    return float(hardware.sensors.simulation.plant.thesis_state()[4])


@pytest.fixture
def vehicle():
    core, hardware = gateway_vehicle()
    yield core, hardware
    hardware.close()


# -- the emulator alone ----------------------------------------------------------------------------


@pytest.mark.unit
def test_the_emulator_keeps_the_minimum_until_armed_and_a_motor_frame_follows():
    gw = GatewayEmulator()
    gw.receive(encode(MotorCommand(0, (1500,) * 4)), now_ms=0)
    assert gw.pulse_us == (1000,) * 4  # disarmed: counted, not applied
    acks = StreamDecoder().feed(gw.receive(encode(Arm(1)), now_ms=10))
    assert acks[0].acked_type == FrameType.ARM and acks[0].acked_sequence == 1
    assert gw.pulse_us == (1000,) * 4 and gw.flags & StatusFlags.ARMED
    gw.receive(encode(MotorCommand(2, (1200, 1300, 1400, 1500))), now_ms=20)
    assert gw.pulse_us == (1200, 1300, 1400, 1500)


@pytest.mark.unit
def test_the_emulator_failsafe_trips_at_100_ms_and_needs_a_rearm_and_a_fresh_frame():
    gw = GatewayEmulator()
    gw.receive(encode(Arm(0)) + encode(MotorCommand(1, (1600,) * 4)), now_ms=0)
    gw.receive(encode(Arm(2)), now_ms=50)  # arming again does not restart the clock
    gw.tick(99)
    assert gw.pulse_us == (1600,) * 4
    gw.tick(100)
    assert gw.pulse_us == (1000,) * 4 and gw.flags == StatusFlags.FAILSAFE and gw.failsafe_tripped_ms == 100
    gw.receive(encode(MotorCommand(3, (1600,) * 4)), now_ms=110)
    assert gw.pulse_us == (1000,) * 4  # no re-arm yet
    gw.receive(encode(Arm(4)), now_ms=120)
    assert gw.pulse_us == (1000,) * 4 and gw.flags == StatusFlags.ARMED
    gw.receive(encode(MotorCommand(5, (1600,) * 4)), now_ms=130)
    assert gw.pulse_us == (1600,) * 4


@pytest.mark.unit
def test_the_emulator_counts_what_it_throws_away_and_reports_it_at_20_hz():
    gw = GatewayEmulator()
    good = encode(MotorCommand(1, (1000,) * 4))
    corrupt = good[:-1] + bytes([good[-1] ^ 0xFF])
    body = bytes((1, 0x7E, 2, 0))  # a CRC-valid frame of an unknown type
    unknown = b"\xa5\x5a" + body + crc16_ccitt_false(body).to_bytes(2, "little")
    gw.receive(encode(MotorCommand(0, (1000,) * 4)) + b"\x00\x01" + corrupt + unknown
               + encode(MotorCommand(5, (1000,) * 4)), now_ms=0)
    frames = StreamDecoder().feed(b"".join(gw.tick(t) for t in range(0, 201)))
    assert [f.uptime_ms for f in frames] == [50, 100, 150, 200]
    t = frames[-1]
    assert (t.crc_errors, t.rejected_frames, t.last_sequence) == (1, 1, 5)
    assert t.dropped_frames == 4  # sequences 1..4 never came


@pytest.mark.unit
def test_battery_voltage_goes_through_the_documented_divider():
    assert battery_adc_of_volts(16.8) == round(4200 * 1023 / 5000)
    assert battery_mv_of_adc(1023) == 20000
    assert abs(battery_mv_of_adc(battery_adc_of_volts(11.1)) - 11100) <= 10


# -- the driver against the emulator over a pty ------------------------------------------------------


def test_a_frame_written_to_the_pty_is_read_by_the_other_end_in_the_same_period():
    """What keeps lockstep exact: bytes written to one end of a pty are there for the other end's very next
    poll or read, however late the kernel's worker would hand them over (Linux's n_tty flushes that hand-over
    before it answers), so ``PtyGateway.lockstep_wait_s`` only caps a wait for bytes nobody sent."""
    gateway = PtyGateway(lockstep_wait_s=0.0)  # never waits: what was written must be there at once
    link = GatewayLink(gateway.device)
    try:
        for now_ms in range(0, 3000, 10):
            sequence = link.send_motor((1000,) * 4)
            gateway.receive(now_ms)
            assert gateway.emulator.last_sequence == sequence, now_ms
            gateway.tick(now_ms)
            reports = [f.uptime_ms for f in link.poll() if isinstance(f, Telemetry)]
            assert reports == ([now_ms] if now_ms >= 50 and now_ms % 50 == 0 else []), now_ms
    finally:
        link.close()
        gateway.close()


def test_motor_frames_arrive_every_period_with_the_core_commands(vehicle):
    core, hardware = vehicle
    emulator = hardware.sensors.gateway.emulator
    assert hardware.driver.state is LinkState.LINKED
    take_off(core, hardware)
    gateway = hardware.sensors.gateway

    def take_frames_in_flight(until_sequence):
        for _ in range(100):  # the kernel hands pty bytes over when it gets to it: wait for them
            gateway.receive(hardware.sensors.gateway_ms(), wait=True)
            if emulator.last_sequence == until_sequence:
                return
        raise AssertionError(f"motor frame {until_sequence} never arrived")

    take_frames_in_flight((emulator.last_sequence + 1) % 256)  # the last period's frame
    before = emulator.last_sequence
    for k in range(1, 51):  # one frame a period, each with that period's commands
        out = fly(core, hardware, core.period_s)
        expected = tuple(pulse_us_of_command(c) for c in out.motor_commands)
        take_frames_in_flight((before + k) % 256)
        assert emulator.pulse_us == expected
    assert (emulator.last_sequence - before) % 256 == 50
    assert emulator.dropped_frames == 0 and emulator.decoder.counters.crc_errors == 0
    assert hardware.driver.counters()["crc_errors"] == 0


def test_the_gateway_battery_voltage_reaches_the_core(vehicle):
    core, hardware = vehicle
    hardware.sensors.battery.voltage_override_v = 11.1
    fly(core, hardware, 0.2)
    assert core.links.battery is not None and abs(core.links.battery.voltage_v - 11.1) <= 0.02
    assert core.health().battery_v == core.links.battery.voltage_v
    hardware.sensors.battery.voltage_override_v = 10.0  # below FS_BATT_CRT_V: the core must see it
    fly(core, hardware, 0.2)
    assert abs(core.health().battery_v - 10.0) <= 0.02


def test_a_silent_gateway_is_a_lost_link_and_fires_the_gateway_failsafe_within_its_bound(vehicle):
    core, hardware = vehicle
    take_off(core, hardware)
    gateway = hardware.sensors.gateway
    heard = hardware.driver.heard_s
    gateway.silent = True  # deaf and mute: the driver hears nothing, the gateway gets no motor frame
    silent_at = hardware.now_s()
    lost_at = None
    out = None
    for _ in range(200):
        out = fly(core, hardware, core.period_s)
        if lost_at is None and hardware.driver.state is LinkState.LOST:
            lost_at = hardware.now_s()
        if not out.armed:
            break
    assert not out.armed
    fired = [t for t, a in core.failsafes.fired if a.failsafe == "gateway"]
    assert fired and fired[0] - heard <= core.params["FS_GW_TIMEOUT"] + core.period_s + 1e-9
    assert lost_at is not None and lost_at - heard <= LINK_TIMEOUT_S + core.period_s + 1e-9
    # Its own side: no motor frame since the silence began, so the outputs dropped 100 ms after the last.
    emulator = gateway.emulator
    assert emulator.failsafe_tripped_ms - emulator.last_motor_ms == 100
    assert emulator.failsafe_tripped_ms / 1000.0 <= silent_at + 0.1 + 1e-9
    assert emulator.pulse_us == (1000,) * 4 and not emulator.flags & StatusFlags.ARMED


def test_corrupt_and_malformed_frames_from_the_gateway_are_counted_ignored_and_the_vehicle_keeps_flying(vehicle):
    core, hardware = vehicle
    take_off(core, hardware)
    gateway = hardware.sensors.gateway
    lie = Telemetry(200, uptime_ms=1, battery_mv=5000, battery_adc=256, flags=StatusFlags(0), last_sequence=0,
                    crc_errors=0, header_errors=0, rejected_frames=0, dropped_frames=0, rx_overruns=0,
                    pulse_us=(1000,) * 4)
    wire = encode(lie)
    corrupt = wire[:10] + bytes([wire[10] ^ 0x40]) + wire[11:]  # a 5 V battery, but a bad CRC
    body = bytes((1, 0x81, 201, 3)) + b"\x00\x00\x00"  # telemetry with a 3-byte payload: rejected
    malformed = b"\xa5\x5a" + body + crc16_ccitt_false(body).to_bytes(2, "little")
    bad_version = b"\xa5\x5a\x07\x81\x00\x00\x00\x00"
    for chunk in (b"\xff\x00garbage", corrupt, malformed, wire[:15], bad_version):
        gateway.inject(chunk)
        fly(core, hardware, 0.1)
    fly(core, hardware, 2.0)
    counters = hardware.driver.counters()
    assert counters["crc_errors"] >= 1 and counters["rejected_frames"] == 1 and counters["header_errors"] >= 1
    assert counters["skipped_bytes"] > 0
    assert core.armed and core.failsafes.fired == []
    assert abs(core.health().battery_v - hardware.sensors.battery.voltage_v) < 0.05  # the 5 V lie never did
    assert abs(altitude(hardware) - 5.0) < 0.3
    assert hardware.driver.state is LinkState.LINKED
    hardware.close()
    assert hardware.driver.counters() == counters  # what fcd run logs at exit, after closing


def test_the_driver_reconnects_when_the_device_vanishes_and_returns(tmp_path):
    core, hardware = gateway_vehicle(link_path=tmp_path / "ttyGW")
    try:
        driver, gateway = hardware.driver, hardware.sensors.gateway
        assert driver.state is LinkState.LINKED and driver.connects == 1
        take_off(core, hardware, 10.0)
        gateway.unplug()  # the USB cable: the symlink and the pty are gone
        fly(core, hardware, 0.2)
        assert not driver.connected and driver.disconnects == 1
        assert gateway.emulator.flags & StatusFlags.FAILSAFE  # the board stopped its motors itself
        gateway.plug()  # back, on a new /dev/pts/N behind the same path
        fly(core, hardware, hardware.driver.reopen_interval_s + 0.05)
        assert driver.connects == 2 and driver.state is LinkState.LINKED
        # Still armed (gone 0.2 s, under FS_GW_TIMEOUT): the driver re-arms the gateway, and the vehicle climbs back.
        fly(core, hardware, 6.0)
        assert core.armed and gateway.emulator.flags & StatusFlags.ARMED
        assert driver.gateway_failsafes == 1
        assert abs(altitude(hardware) - 10.0) < 0.5
    finally:
        hardware.close()


def test_a_device_gone_for_longer_than_the_failsafe_timeout_disarms_and_comes_back_disarmed(tmp_path):
    core, hardware = gateway_vehicle(link_path=tmp_path / "ttyGW")
    try:
        take_off(core, hardware)
        hardware.sensors.gateway.unplug()
        fly(core, hardware, core.params["FS_GW_TIMEOUT"] + 0.1)
        assert not core.armed
        assert [a.action for _, a in core.failsafes.fired if a.failsafe == "gateway"] == ["disarm"]
        hardware.sensors.gateway.plug()
        fly(core, hardware, 0.5)
        assert hardware.driver.state is LinkState.LINKED
        assert not hardware.sensors.gateway.emulator.flags & StatusFlags.ARMED
    finally:
        hardware.close()


def test_a_gateway_that_takes_nothing_never_blocks_the_driver(tmp_path):
    """Nobody reads the pty: the port fills, the driver drops motor frames instead of waiting."""
    gateway = PtyGateway()
    t = [0.0]
    driver = GatewayDriver(gateway.device, clock=lambda: t[0])
    done = threading.Event()

    def periods():
        for i in range(20000):
            t[0] = i * 0.01
            driver.poll()
            driver.send(np.full(4, 100.0), armed=True)
        done.set()

    worker = threading.Thread(target=periods, daemon=True)
    worker.start()
    worker.join(timeout=120)
    try:
        assert done.is_set(), "the driver blocked on a full port"
        assert driver.counters()["motor_frames_dropped"] > 0
        assert driver.state is LinkState.CONNECTING  # never heard
    finally:
        driver.close()
        gateway.close()


# -- the emulator against the real sketch ------------------------------------------------------------


def test_the_emulator_behaves_as_the_sketch_on_simavr_through_the_same_script():
    """One script of host frames through both: the same outputs, flags, counters and acknowledgements.

    Events sit at least 5 ms away from the instants where the two may differ by
    the UART's time on the wire (1.4 ms a motor frame) and the PWM period (2 ms).
    """
    from sitl.gateway.mcu import ScriptedMcu, build_firmware

    good = encode(MotorCommand(7, (1500,) * 4))
    corrupt = good[:-1] + bytes([good[-1] ^ 0x01])
    script = [  # (gateway time [ms], bytes)
        (20, encode(MotorCommand(0, (1500,) * 4))),           # disarmed: counted, not applied
        (40, encode(Arm(1))),
        (60, encode(MotorCommand(2, (1100, 1200, 1300, 1400)))),
        (90, encode(Arm(3))),                                  # armed again: the clock keeps running
        (180, encode(MotorCommand(4, (1700,) * 4))),          # after the trip at 160: ignored
        (210, encode(Arm(5))),
        (230, encode(MotorCommand(6, (1800, 1700, 1600, 1500)))),
        (260, corrupt + encode(MotorCommand(9, (1800, 1700, 1600, 1500)))),  # a CRC error; 7, 8 dropped
        (290, encode(Disarm(10))),
    ]
    checkpoints_ms = [30, 50, 80, 150, 175, 200, 220, 250, 280, 300, 320]
    build = build_firmware()

    emulator = GatewayEmulator()
    emulator.battery_adc = round(2900 * 1023 / 5000)  # what the emulator process makes of "adc 2900"
    emulated, emulator_frames = {}, b""
    events = dict(script)
    for t in range(0, 341):
        if t in events:
            emulator_frames += emulator.receive(events[t], t)
        emulator_frames += emulator.tick(t)
        if t in checkpoints_ms:
            emulated[t] = (emulator.pulse_us, emulator.flags)

    sketch, sketch_frames = {}, b""
    with ScriptedMcu(build.elf, build.harness) as mcu:
        mcu.set_battery_pin_mv(2900)
        now = 0
        for t in sorted(set(events) | set(checkpoints_ms) | {340}):
            mcu.run_us((t - now) * 1000)
            now = t
            sketch_frames += mcu.received()
            if t in events:
                mcu.send(events[t])
            if t in checkpoints_ms:
                sketch[t] = tuple(round(p) for p in mcu.pulses().high_us)
    mine = StreamDecoder().feed(emulator_frames)
    theirs = StreamDecoder().feed(sketch_frames)
    for t in checkpoints_ms:
        assert sketch[t] == emulated[t][0], (t, sketch[t], emulated[t])
    acks = lambda frames: [(f.acked_type, f.acked_sequence, f.flags) for f in frames if not isinstance(f, Telemetry)]
    assert acks(mine) == acks(theirs)
    last = lambda frames: [f for f in frames if isinstance(f, Telemetry)][-1]
    fields = ("flags", "last_sequence", "crc_errors", "header_errors", "rejected_frames", "dropped_frames", "pulse_us")
    assert {k: getattr(last(mine), k) for k in fields} == {k: getattr(last(theirs), k) for k in fields}
    assert last(mine).flags == StatusFlags(0) and last(mine).crc_errors == 1 and last(mine).dropped_frames == 2
    reports = lambda frames: [(f.uptime_ms, f.flags, f.pulse_us, f.last_sequence, f.battery_adc, f.battery_mv)
                              for f in frames
                              if isinstance(f, Telemetry)]
    assert reports(mine) == reports(theirs)  # every telemetry frame, at the same instants of the gateway's clock
