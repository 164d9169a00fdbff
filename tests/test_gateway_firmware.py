"""The ESC gateway sketch on a simulated ATmega2560 (simavr): outputs, failsafe, LED, telemetry, watchdog.

Pulse widths are measured from the simulated pin changes; time is simulated
time, which moves only when a test runs it.
"""

import pytest

from fcd.gateway.codec import (Ack, Arm, Disarm, FrameType, Led, MotorCommand, Ping, StatusFlags,
                               StreamDecoder, Telemetry, encode)
from sitl.gateway.mcu import ScriptedMcu, build_firmware

pytestmark = pytest.mark.e2e

MIN_US = 1000
FRAME_US = 16 * 10 / 115200 * 1e6  # a motor frame's time on the wire at 115200 8N1 [us]


@pytest.fixture(scope="module")
def firmware():
    return build_firmware()


class Gateway:
    """The simulated sketch with a host's sequence counter and decoder."""

    def __init__(self, mcu: ScriptedMcu) -> None:
        self.mcu = mcu
        self.sequence = 0
        self.decoder = StreamDecoder()
        self.frames = []
        # Bytes that arrive before setup() enables the UART are lost, as on the real chip.
        self.run_ms(1)

    def send(self, make, *args) -> int:
        sequence = self.sequence
        self.sequence = (self.sequence + 1) % 256
        self.mcu.send(encode(make(sequence, *args)))
        return sequence

    def motor(self, pulses) -> int:
        return self.send(MotorCommand, tuple(pulses))

    def run_ms(self, ms: float) -> None:
        self.mcu.run_us(int(ms * 1000))
        self.frames += self.decoder.feed(self.mcu.received())

    def fly(self, pulses, ms: float) -> None:
        """Motor frames at 100 Hz for ``ms``."""
        for _ in range(int(ms // 10)):
            self.motor(pulses)
            self.run_ms(10)

    def telemetry(self) -> Telemetry:
        """The newest telemetry frame, waiting up to one telemetry period for it."""
        self.frames.clear()
        self.run_ms(51)
        found = [f for f in self.frames if isinstance(f, Telemetry)]
        assert found, f"no telemetry in 51 ms: {self.frames}"
        return found[-1]

    def acks(self):
        return [f for f in self.frames if isinstance(f, Ack)]

    def high_us(self):
        return self.mcu.pulses().high_us


@pytest.fixture(params=["avr-libc", "arduino-core"])
def gateway(firmware, request):
    """The sketch built on avr-libc alone, and built on the Arduino core as the IDE would."""
    elf = firmware.elf if request.param == "avr-libc" else firmware.elf_arduino
    with ScriptedMcu(elf, firmware.harness) as mcu:
        yield Gateway(mcu)


def assert_pulses(measured, commanded, tolerance_us=1.0):
    assert all(abs(m - c) <= tolerance_us for m, c in zip(measured, commanded)), (measured, commanded)


def test_outputs_stay_at_the_minimum_from_power_on_until_armed(gateway):
    gateway.run_ms(20)
    assert_pulses(gateway.high_us(), [MIN_US] * 4)
    gateway.fly([1500, 1600, 1700, 1800], 100)
    assert_pulses(gateway.high_us(), [MIN_US] * 4)
    telemetry = gateway.telemetry()
    assert not telemetry.flags & StatusFlags.ARMED
    assert telemetry.pulse_us == (MIN_US,) * 4
    assert telemetry.last_sequence == gateway.sequence - 1


@pytest.mark.parametrize("commanded", [(1000, 1250, 1500, 2000), (1999, 1001, 1333, 1777), (2000,) * 4])
def test_motor_frames_produce_the_commanded_pulse_widths_within_1_us(gateway, commanded):
    gateway.send(Arm)
    gateway.run_ms(5)
    assert_pulses(gateway.high_us(), [MIN_US] * 4)  # armed, but no motor frame yet
    gateway.fly(commanded, 30)
    assert_pulses(gateway.high_us(), commanded)
    period = gateway.mcu.pulses().period_us
    assert all(abs(p - 1e6 / 490) < 1.5 for p in period), period  # 4081 ticks of 0.5 us
    assert gateway.telemetry().pulse_us == commanded


def test_the_pulse_rate_is_configurable_down_to_50_hz(firmware):
    with ScriptedMcu(firmware.elf_50hz, firmware.harness) as mcu:
        gateway = Gateway(mcu)
        gateway.send(Arm)
        gateway.fly((1100, 1400, 1700, 2000), 80)
        assert_pulses(gateway.high_us(), (1100, 1400, 1700, 2000))
        assert_pulses(mcu.pulses().period_us, [20000.0] * 4)


def corrupted_motor_frames(sequence):
    """A frame each way the decoder rejects, each of which would have set 1900 us."""
    good = bytearray(encode(MotorCommand(sequence, (1900,) * 4)))
    crc = bytearray(good)
    crc[8] ^= 0x10
    version = bytearray(good)
    version[2] = 2
    out_of_range = bytearray(good)
    out_of_range[6:8] = (2100).to_bytes(2, "little")
    body = bytes(out_of_range[2:-2])
    from fcd.gateway.codec import crc16_ccitt_false
    out_of_range[-2:] = crc16_ccitt_false(body).to_bytes(2, "little")
    return {"crc_errors": bytes(crc), "header_errors": bytes(version), "rejected_frames": bytes(out_of_range)}


def test_corrupt_frames_change_nothing_and_increment_the_error_counts(gateway):
    gateway.send(Arm)
    gateway.fly((1500,) * 4, 30)
    before = gateway.telemetry()
    gateway.fly((1500,) * 4, 30)
    for counter, frame in corrupted_motor_frames(gateway.sequence).items():
        gateway.mcu.send(frame)
        gateway.run_ms(5)
        gateway.fly((1500,) * 4, 20)
        assert_pulses(gateway.high_us(), (1500,) * 4)
    gateway.motor((1500,) * 4)  # keep the failsafe at bay while telemetry is awaited
    after = gateway.telemetry()
    assert after.crc_errors == before.crc_errors + 1
    assert after.header_errors == before.header_errors + 1
    assert after.rejected_frames == before.rejected_frames + 1
    assert after.flags & StatusFlags.ARMED and not after.flags & StatusFlags.FAILSAFE
    assert after.pulse_us == (1500,) * 4


def test_silence_of_100_ms_drops_every_output_to_the_minimum_within_120_ms(gateway):
    gateway.send(Arm)
    gateway.fly((1600,) * 4, 50)
    gateway.motor((1600,) * 4)
    sent_at_us = gateway.mcu.time_us()
    last_byte_in_us = sent_at_us + FRAME_US
    dropped_at_us = None
    while gateway.mcu.time_us() < sent_at_us + 130_000:
        gateway.run_ms(1)
        pulses = gateway.mcu.pulses()
        if dropped_at_us is None and all(abs(h - MIN_US) <= 1 for h in pulses.high_us):
            dropped_at_us = max(pulses.last_fall_us)
    assert dropped_at_us is not None, "outputs never dropped"
    # The end of the first minimum pulse: 100 ms, a 1 ms tick, one period of 2.04 ms.
    assert 100_000 <= dropped_at_us - last_byte_in_us <= 120_000
    telemetry = gateway.telemetry()
    assert telemetry.flags & StatusFlags.FAILSAFE and not telemetry.flags & StatusFlags.ARMED
    assert telemetry.pulse_us == (MIN_US,) * 4


def test_after_a_failsafe_only_a_re_arm_and_a_fresh_motor_frame_restore_the_outputs(gateway):
    gateway.send(Arm)
    gateway.fly((1600,) * 4, 30)
    gateway.run_ms(110)
    gateway.fly((1700,) * 4, 50)
    assert_pulses(gateway.high_us(), [MIN_US] * 4)  # fresh frames alone do nothing
    gateway.send(Arm)
    gateway.run_ms(5)
    assert_pulses(gateway.high_us(), [MIN_US] * 4)  # re-armed, still waiting for a motor frame
    assert gateway.acks()[-1].flags == StatusFlags.ARMED  # the re-arm cleared the flag
    gateway.fly((1700,) * 4, 30)
    assert_pulses(gateway.high_us(), (1700,) * 4)


def test_disarm_returns_the_outputs_to_the_minimum(gateway):
    gateway.send(Arm)
    gateway.fly((1800,) * 4, 30)
    sequence = gateway.send(Disarm)
    gateway.fly((1800,) * 4, 30)
    assert_pulses(gateway.high_us(), [MIN_US] * 4)
    ack = gateway.acks()[-1]
    assert (ack.acked_type, ack.acked_sequence, ack.flags) == (FrameType.DISARM, sequence, StatusFlags(0))


def test_the_led_frame_toggles_pin_13(gateway):
    gateway.run_ms(5)
    assert gateway.mcu.led() == (0, 0)
    on = gateway.send(Led, True)
    gateway.run_ms(5)
    assert gateway.mcu.led() == (1, 1)
    off = gateway.send(Led, False)
    gateway.run_ms(5)
    assert gateway.mcu.led() == (0, 2)
    assert [(a.acked_type, a.acked_sequence) for a in gateway.acks()] == [(FrameType.LED, on), (FrameType.LED, off)]
    assert not gateway.telemetry().flags & StatusFlags.LED


@pytest.mark.parametrize("pin_mv", [0, 2100, 3000, 4200])
def test_telemetry_reports_the_battery_voltage_set_on_the_adc_pin(gateway, pin_mv):
    gateway.mcu.set_battery_pin_mv(pin_mv)
    gateway.run_ms(5)
    telemetry = gateway.telemetry()
    expected_counts = pin_mv / 5000 * 1023
    assert abs(telemetry.battery_adc - expected_counts) <= 1
    # The documented 15 k / 5 k divider: the battery is four times the pin.
    assert abs(telemetry.battery_mv - 4 * pin_mv) <= 4 * 5000 / 1023 + 1


def test_telemetry_arrives_at_20_hz_and_ping_is_acknowledged(gateway):
    gateway.run_ms(1000)
    telemetry = [f for f in gateway.frames if isinstance(f, Telemetry)]
    assert len(telemetry) in (19, 20, 21)
    assert all(b.sequence == (a.sequence + 1) % 256 for a, b in zip(telemetry, telemetry[1:]))
    sequence = gateway.send(Ping)
    gateway.run_ms(10)  # the ping, the acknowledgement, and maybe a telemetry frame before it
    assert [(a.acked_type, a.acked_sequence) for a in gateway.acks()] == [(FrameType.PING, sequence)]


def test_sequence_gaps_count_as_dropped_frames(gateway):
    for sequence in (0, 1, 2, 6, 7):
        gateway.mcu.send(encode(Ping(sequence)))
    gateway.run_ms(10)
    telemetry = gateway.telemetry()
    assert telemetry.dropped_frames == 3
    assert telemetry.last_sequence == 7


def test_the_watchdog_resets_a_hung_mcu_into_the_safe_state(gateway):
    gateway.send(Arm)
    gateway.fly((1700,) * 4, 30)
    gateway.motor((1700,) * 4)
    gateway.run_ms(2)
    gateway.mcu.hang()
    gateway.run_ms(20)
    assert_pulses(gateway.high_us(), (1700,) * 4)  # the timers run on while the code is stuck
    gateway.run_ms(80)
    assert_pulses(gateway.high_us(), [MIN_US] * 4)
    telemetry = gateway.telemetry()
    assert telemetry.flags == StatusFlags.WATCHDOG_RESET  # disarmed, and says why
    assert telemetry.uptime_ms < 150
    gateway.send(Arm)
    gateway.fly((1200,) * 4, 30)
    assert_pulses(gateway.high_us(), (1200,) * 4)
