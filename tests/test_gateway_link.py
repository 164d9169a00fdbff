"""fcd.gateway.link over real ptys: against a Python peer, and against the simulated sketch in real time.

Nothing here counts on how fast the machine hands pty bytes over: every read
waits until what was sent has arrived (or a timeout only a hang would hit), and
the failsafe bound is measured in the simulated gateway's microseconds.
"""

import os
import select
import threading
import time

import pytest
import serial

from fcd.gateway.codec import (Ack, Arm, Disarm, FrameType, Led, MotorCommand, Ping, StatusFlags,
                               StreamDecoder, Telemetry, encode)
from fcd.gateway.link import GatewayLink
from sitl.gateway.emulator import FAILSAFE_TIMEOUT_MS
from sitl.gateway.mcu import FAILSAFE_BOUND_US, PtyMcu, build_firmware, drop_after_last_rx

pytestmark = pytest.mark.e2e

#: Long enough that only a hang reaches it, on a loaded machine [s].
TIMEOUT_S = 20.0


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


def read_available(fd):
    """What the master holds now, without waiting."""
    data = b""
    while True:
        try:
            chunk = os.read(fd, 65536)
        except BlockingIOError:
            return data
        if not chunk:
            return data
        data += chunk


def read_frames(fd, count, decoder=None):
    """Decode what the master receives until ``count`` frames have come, then whatever else is there."""
    decoder = decoder or StreamDecoder()
    frames = []
    deadline = time.monotonic() + TIMEOUT_S
    while len(frames) < count:
        remaining = deadline - time.monotonic()
        assert remaining > 0, f"{len(frames)} of {count} frames arrived: {frames}"
        select.select([fd], [], [], min(remaining, 0.1))
        frames += decoder.feed(read_available(fd))
    return frames + decoder.feed(read_available(fd))


def poll_until(link, condition, what, step=None):
    """Poll ``link`` until ``condition(frames so far)``; ``step()`` runs between polls (a control period)."""
    frames = []
    deadline = time.monotonic() + TIMEOUT_S
    while not condition(frames):
        assert time.monotonic() < deadline, f"never {what}; frames {frames[-5:]}"
        if step is not None:
            step()
        else:
            select.select([link.fileno()], [], [], 0.01)
        frames += link.poll()
    return frames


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
        frames = read_frames(master, 5)
    assert sequences == [0, 1, 2, 3, 4]
    assert frames == [Arm(0), MotorCommand(1, (1100, 1200, 1300, 1400)), Led(2, True), Ping(3), Disarm(4)]


def test_an_invalid_pulse_is_refused_before_anything_is_sent(pty_pair):
    master, device = pty_pair
    with GatewayLink(device) as link:
        with pytest.raises(ValueError):
            link.send_motor((1000, 1000, 1000, 2500))
        assert link.ping() == 0
        assert read_frames(master, 1) == [Ping(0)]


def test_poll_returns_telemetry_and_acks_in_pieces_among_garbage_and_counts_gaps(pty_pair):
    master, device = pty_pair
    with GatewayLink(device) as link:
        assert link.poll() == []
        wire = b"\x00\xa5" + encode(telemetry(10)) + encode(Ack(11, FrameType.ARM, 0, StatusFlags.ARMED))
        os.write(master, wire[:9])
        # The two garbage bytes counted show the piece arrived; half a frame is no frame.
        assert poll_until(link, lambda _: link.counters.skipped_bytes == 2, "skipped the garbage") == []
        os.write(master, wire[9:] + encode(telemetry(14, battery_mv=10500)))
        frames = poll_until(link, lambda got: len(got) >= 3, "got the three frames")
    assert [type(f) for f in frames] == [Telemetry, Ack, Telemetry]
    assert link.last_telemetry.battery_mv == 10500
    assert link.gateway_frames_dropped == 2  # 12 and 13 never came
    assert link.counters.skipped_bytes == 2
    assert link.last_frame_s is not None


def test_poll_does_not_wait(pty_pair):
    """A silent port: poll returns at once. Its cost per call is bench/gateway.py's (``fcd bench gateway``)."""
    _, device = pty_pair
    with GatewayLink(device) as link:
        assert not os.get_blocking(link.fileno())  # no read on it can block
        polled = []
        worker = threading.Thread(target=lambda: polled.extend(link.poll() for _ in range(100)), daemon=True)
        worker.start()
        worker.join(timeout=TIMEOUT_S)  # a blocking read on a silent pty would never return
        assert not worker.is_alive(), "poll waited for bytes that never come"
        assert polled == [[]] * 100


def test_a_stalled_port_never_blocks_drops_motor_frames_and_never_cuts_one(pty_pair):
    master, device = pty_pair
    with GatewayLink(device) as link:
        sent = []

        def control_loop():
            sent.extend(link.send_motor((1500,) * 4) for _ in range(20000))  # far more than a pty buffers
            link.disarm()  # a command frame is never dropped

        worker = threading.Thread(target=control_loop, daemon=True)
        worker.start()
        worker.join(timeout=120)
        assert not worker.is_alive(), "the link blocked on a full port"
        assert link.motor_frames_dropped > 0 and link.backlog_bytes > 0
        # The port drains: the backlog goes out as it takes bytes, up to the disarm, sent last.
        decoder = StreamDecoder()
        received = []
        deadline = time.monotonic() + TIMEOUT_S
        while not (received and isinstance(received[-1], Disarm) and link.backlog_bytes == 0):
            assert time.monotonic() < deadline, f"drained {len(received)} frames, backlog {link.backlog_bytes}"
            select.select([master], [], [], 0.01)
            received += decoder.feed(read_available(master))
            link.poll()
    assert decoder.counters.skipped_bytes == 0 and decoder.counters.crc_errors == 0
    delivered = [s for s in sent if s is not None]
    assert [f.sequence for f in received[:-1]] == delivered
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
    flying_us = (1300, 1400, 1500, 1600)
    with PtyMcu(firmware.elf, firmware.harness, battery_pin_mv=2900) as mcu, GatewayLink(mcu.device) as link:
        poll_until(link, lambda got: any(isinstance(f, Telemetry) for f in got), "heard telemetry")
        arms = {link.arm()}

        def control_period():  # a motor frame every 10 ms
            t = link.last_telemetry
            if t is not None and t.flags & StatusFlags.FAILSAFE:
                arms.add(link.arm())  # a stalled host tripped the sketch's failsafe: re-arm, as the driver does
            link.send_motor(flying_us)
            time.sleep(0.01)

        def flying(frames):
            t = link.last_telemetry
            return (any(isinstance(f, Ack) and f.acked_sequence in arms for f in frames)
                    and mcu.latest is not None and mcu.latest.pulse_us == flying_us
                    and bool(t.flags & StatusFlags.ARMED) and t.pulse_us == flying_us)

        poll_until(link, flying, "flew", step=control_period)
        flown = mcu.latest
        assert abs(link.last_telemetry.battery_mv - 4 * 2900) <= 25
        # The host stops (as a killed daemon would), still reading: the gateway's failsafe, in its own time.
        poll_until(link, lambda _: (link.last_telemetry.flags & StatusFlags.FAILSAFE
                                    and mcu.latest.pulse_us == (1000,) * 4 and mcu.latest.t_us > flown.t_us),
                   "saw the failsafe")
        last_rx, drop = drop_after_last_rx([s for s in mcu.history if s.t_us >= flown.t_us], mcu.rx_us)
        # Not before the sketch's timeout, and within the bound (test_gateway_firmware.py tests it to the
        # microsecond in scripted time); gateway microseconds, whatever the wall clock did meanwhile.
        assert FAILSAFE_TIMEOUT_MS * 1000 <= drop.t_us - last_rx <= FAILSAFE_BOUND_US, (drop, last_rx)
