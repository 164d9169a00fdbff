"""fcd.gateway.link over real ptys: against a Python peer, and against the simulated sketch in real time."""

import os
import time

import pytest
import serial

from fcd.gateway.codec import (Ack, Arm, Disarm, FrameType, Led, MotorCommand, Ping, StatusFlags,
                               StreamDecoder, Telemetry, encode)
from fcd.gateway.link import GatewayLink
from sitl.gateway_mcu import PtyMcu, build_firmware


@pytest.fixture
def pty_pair():
    """(master fd, slave path); the test's slave fd stays open so the master never reads EIO."""
    master, slave = os.openpty()
    os.set_blocking(master, False)
    yield master, os.ttyname(slave)
    for fd in (master, slave):
        try:
            os.close(fd)
        except OSError:
            pass


def read_all(fd, settle_s=0.02):
    time.sleep(settle_s)
    data = b""
    while True:
        try:
            chunk = os.read(fd, 65536)
        except BlockingIOError:
            return data
        if not chunk:
            return data
        data += chunk


def telemetry(sequence, **changes):
    fields = dict(uptime_ms=1000, battery_mv=11100, battery_adc=568, flags=StatusFlags.ARMED,
                  last_sequence=3, crc_errors=0, header_errors=0, rejected_frames=0, dropped_frames=0,
                  rx_overruns=0, pulse_us=(1000,) * 4)
    fields.update(changes)
    return Telemetry(sequence, **fields)


def test_every_command_goes_out_as_one_frame_with_the_next_sequence(pty_pair):
    master, device = pty_pair
    with GatewayLink(device) as link:
        sequences = [link.arm(), link.send_motor((1100, 1200, 1300, 1400)), link.set_led(True),
                     link.ping(), link.disarm()]
        frames = StreamDecoder().feed(read_all(master))
    assert sequences == [0, 1, 2, 3, 4]
    assert frames == [Arm(0), MotorCommand(1, (1100, 1200, 1300, 1400)), Led(2, True), Ping(3), Disarm(4)]


def test_an_invalid_pulse_is_refused_before_anything_is_sent(pty_pair):
    master, device = pty_pair
    with GatewayLink(device) as link:
        with pytest.raises(ValueError):
            link.send_motor((1000, 1000, 1000, 2500))
        assert link.ping() == 0
        assert StreamDecoder().feed(read_all(master)) == [Ping(0)]


def test_poll_returns_telemetry_and_acks_in_pieces_among_garbage_and_counts_gaps(pty_pair):
    master, device = pty_pair
    with GatewayLink(device) as link:
        assert link.poll() == []
        wire = b"\x00\xa5" + encode(telemetry(10)) + encode(Ack(11, FrameType.ARM, 0, StatusFlags.ARMED))
        os.write(master, wire[:9])
        time.sleep(0.01)
        assert link.poll() == []
        os.write(master, wire[9:] + encode(telemetry(14, battery_mv=10500)))
        time.sleep(0.01)
        frames = link.poll()
    assert [type(f) for f in frames] == [Telemetry, Ack, Telemetry]
    assert link.last_telemetry.battery_mv == 10500
    assert link.gateway_frames_dropped == 2  # 12 and 13 never came
    assert link.counters.skipped_bytes == 2
    assert link.last_frame_s is not None


def test_poll_does_not_wait(pty_pair):
    _, device = pty_pair
    with GatewayLink(device) as link:
        t0 = time.perf_counter()
        for _ in range(100):
            link.poll()
        assert (time.perf_counter() - t0) / 100 < 0.002


def test_a_stalled_port_never_blocks_drops_motor_frames_and_never_cuts_one(pty_pair):
    master, device = pty_pair
    with GatewayLink(device) as link:
        t0 = time.perf_counter()
        sent = [link.send_motor((1500,) * 4) for _ in range(20000)]  # far more than a pty buffers
        link.disarm()  # a command frame is never dropped
        elapsed = time.perf_counter() - t0
        assert link.motor_frames_dropped > 0 and link.backlog_bytes > 0
        assert elapsed < 5.0
        decoder = StreamDecoder()
        received = []
        for _ in range(200):
            received += decoder.feed(read_all(master, settle_s=0.001))
            link.poll()
            if link.backlog_bytes == 0:
                break
        received += decoder.feed(read_all(master))
    assert decoder.counters.skipped_bytes == 0 and decoder.counters.crc_errors == 0
    delivered = [s for s in sent if s is not None]
    assert [f.sequence for f in received[:-1]] == delivered
    assert isinstance(received[-1], Disarm)
    assert len(delivered) + link.motor_frames_dropped == 20000


def test_a_vanished_device_raises_serial_exception(pty_pair):
    master, device = pty_pair
    link = GatewayLink(device)
    try:
        os.close(master)
        with pytest.raises(serial.SerialException):
            for _ in range(10):
                link.poll()
                link.ping()
    finally:
        link.close()


def test_two_links_cannot_share_one_device(pty_pair):
    _, device = pty_pair
    with GatewayLink(device):
        with pytest.raises(serial.SerialException):
            GatewayLink(device)


@pytest.fixture(scope="module")
def firmware():
    return build_firmware()


def test_the_link_flies_the_simulated_sketch_over_its_pty_in_real_time(firmware):
    """The harness's --pty mode, as the daemon's end-to-end test will use it."""
    with PtyMcu(firmware.elf, firmware.harness, battery_pin_mv=2900) as mcu, GatewayLink(mcu.device) as link:
        frames = []
        deadline = time.monotonic() + 2.0
        while not any(isinstance(f, Telemetry) for f in frames) and time.monotonic() < deadline:
            frames += link.poll()
            time.sleep(0.005)
        arm = link.arm()
        start = time.monotonic()
        while time.monotonic() - start < 0.3:  # the control loop: a motor frame every 10 ms
            link.send_motor((1300, 1400, 1500, 1600))
            last_sent_s = time.monotonic()
            frames += link.poll()
            time.sleep(0.01)
        flying = mcu.wait_for(lambda s: s.pulse_us == (1300, 1400, 1500, 1600), timeout_s=1.0)
        assert any(isinstance(f, Ack) and f.acked_sequence == arm for f in frames)
        armed = link.last_telemetry
        assert armed.flags & StatusFlags.ARMED and armed.pulse_us == (1300, 1400, 1500, 1600)
        assert abs(armed.battery_mv - 4 * 2900) <= 25
        # The host stops (as a killed daemon would): the gateway's failsafe, in its own time.
        stopped = mcu.wait_for(lambda s: s.pulse_us == (1000,) * 4 and s.t_us > flying.t_us, timeout_s=1.0)
        # 100..104 ms of simulated time on the gateway (the 120 ms bound is tested in simulated
        # time, in test_gateway_firmware.py); here the wall clock adds the pty, the harness's
        # 250 us steps, its stdout, and whatever else the machine is running.
        assert 0.09 <= stopped.wall_s - last_sent_s <= 0.3
        time.sleep(0.12)
        link.poll()
        assert link.last_telemetry.flags & StatusFlags.FAILSAFE
