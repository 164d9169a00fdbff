"""Benchmark ``gateway``: the codec's cost, the link's cost on a silent and on a stalled pty, the pty round trip
to the simulated sketch, the driver's cost per control period, the sketch's size, simavr's speed."""

from __future__ import annotations

import subprocess
import time

import numpy as np

from bench.registry import benchmark, percentile_us

#: The codec runs in the daemon's I/O thread beside a 10 ms control period.
TARGET_ENCODE_P99_US = 50.0
TARGET_DECODE_P99_US = 100.0
#: The link's poll on a silent port and a motor frame into a port that takes nothing: both return at once
#: (tests/test_gateway_link.py asserts that they never wait; these are what they cost).
TARGET_POLL_IDLE_P99_US = 2000.0
TARGET_STALLED_SEND_P99_US = 250.0
#: A ping and its acknowledgement are 19 bytes, 1.65 ms of line time at 115200 baud.
TARGET_ROUND_TRIP_P99_MS = 10.0
#: The driver's share of a 10 ms control period (poll, then send) in CPU time: it never waits on the port.
#: Its wall time is reported too; on a loaded machine the kernel's pty locks and the scheduler add to it.
TARGET_DRIVER_PERIOD_CPU_P99_US = 500.0
#: pty mode paces the simulation to real time, so simavr must at least keep up.
TARGET_SIMAVR_RTF = 1.0
#: ATmega2560: 256 KiB of flash less the 8 KiB bootloader; 8 KiB of SRAM, half kept for the stack.
FLASH_AVAILABLE_BYTES = 256 * 1024 - 8 * 1024
TARGET_RAM_BYTES = 4 * 1024


def _codec_costs(samples: int) -> dict:
    from fcd.gateway.codec import MotorCommand, StatusFlags, StreamDecoder, Telemetry, encode

    clock = time.perf_counter
    encode_s = np.empty(samples)
    for k in range(samples):
        t0 = clock()
        encode(MotorCommand(k % 256, (1000 + k % 1001, 1500, 1500, 2000)))  # made and encoded, as each period
        encode_s[k] = clock() - t0
    wire = encode(Telemetry(9, 123456, 12000, 614, StatusFlags.ARMED, 7, 0, 0, 0, 0, 0, (1500,) * 4))
    decoder = StreamDecoder()
    decode_s = np.empty(samples)
    for k in range(samples):
        t0 = clock()
        decoder.feed(wire)
        decode_s[k] = clock() - t0
    return {"encode_motor_p50_us": percentile_us(encode_s, 50), "encode_motor_p99_us": percentile_us(encode_s, 99),
            "decode_telemetry_p50_us": percentile_us(decode_s, 50),
            "decode_telemetry_p99_us": percentile_us(decode_s, 99)}


def _link_costs(samples: int) -> dict:
    """fcd.gateway.link on a pty with nobody at the other end: an idle poll, and a motor frame the full port
    refuses (dropped, never waited for)."""
    import os

    from fcd.gateway.link import GatewayLink

    clock = time.perf_counter
    master, slave = os.openpty()  # the slave stays open here, so the master never reads EIO
    try:
        with GatewayLink(os.ttyname(slave)) as link:
            poll_s = np.empty(samples)
            for k in range(samples):
                t0 = clock()
                link.poll()
                poll_s[k] = clock() - t0
            while link.motor_frames_dropped == 0:  # nobody reads: fill the port and the backlog
                link.send_motor((1500,) * 4)
            send_s = np.empty(samples)
            for k in range(samples):
                t0 = clock()
                link.send_motor((1500,) * 4)
                send_s[k] = clock() - t0
    finally:
        os.close(master)
        os.close(slave)
    return {"link_poll_idle_p50_us": percentile_us(poll_s, 50), "link_poll_idle_p99_us": percentile_us(poll_s, 99),
            "link_send_stalled_p50_us": percentile_us(send_s, 50),
            "link_send_stalled_p99_us": percentile_us(send_s, 99)}


def _sizes(elf) -> dict:
    out = subprocess.run(["avr-size", str(elf)], capture_output=True, text=True, check=True).stdout
    text, data, bss = (int(v) for v in out.splitlines()[1].split()[:3])
    return {"flash_bytes": text + data, "ram_bytes": data + bss,
            "flash_percent": 100.0 * (text + data) / FLASH_AVAILABLE_BYTES}


def _round_trip(build, pings: int) -> dict:
    """Ping to acknowledgement through fcd.gateway.link and a pty to the sketch on simavr in real time."""
    from fcd.gateway.codec import Ack, FrameType
    from fcd.gateway.link import GatewayLink
    from sitl.gateway.mcu import PtyMcu

    with PtyMcu(build.elf, build.harness) as mcu, GatewayLink(mcu.device) as link:
        time.sleep(0.1)  # past setup() and the first telemetry
        link.poll()
        trips = []
        for _ in range(pings):
            sequence = link.ping()
            t0 = time.perf_counter()
            deadline = t0 + 0.5
            while time.perf_counter() < deadline:
                if any(isinstance(f, Ack) and f.acked_type == FrameType.PING and f.acked_sequence == sequence
                       for f in link.poll()):
                    trips.append(time.perf_counter() - t0)
                    break
                time.sleep(0.0001)
            time.sleep(0.002)
    trips_s = np.asarray(trips)
    return {"round_trip_p50_ms": percentile_us(trips_s, 50) / 1e3,
            "round_trip_p99_ms": percentile_us(trips_s, 99) / 1e3,
            "round_trip_lost": pings - len(trips)}


def _driver_period_cost(build, periods: int) -> dict:
    """fcd.gateway.driver flying the sketch on simavr at 100 Hz: the cost of its poll and send each period."""
    from fcd.gateway.driver import GatewayDriver
    from sitl.gateway.mcu import PtyMcu

    commands = np.full(4, 120.0)
    with PtyMcu(build.elf, build.harness, battery_pin_mv=2900) as mcu:
        driver = GatewayDriver(mcu.device)
        try:
            costs, cpu = np.empty(periods), np.empty(periods)
            next_s = time.perf_counter()
            for k in range(periods):
                t0, c0 = time.perf_counter(), time.thread_time()
                driver.poll()
                driver.send(commands, armed=k > 10)
                costs[k], cpu[k] = time.perf_counter() - t0, time.thread_time() - c0
                next_s += 0.01
                time.sleep(max(0.0, next_s - time.perf_counter()))
            counters = driver.counters()
        finally:
            driver.close()
    return {"driver_period_cpu_p50_us": percentile_us(cpu, 50), "driver_period_cpu_p99_us": percentile_us(cpu, 99),
            "driver_period_wall_p50_us": percentile_us(costs, 50),
            "driver_period_wall_p99_us": percentile_us(costs, 99),
            "driver_motor_frames_dropped": counters["motor_frames_dropped"],
            "driver_crc_errors": counters["crc_errors"]}


def _simavr_rtf(build, sim_s: float) -> float:
    """Armed, a motor frame every 10 ms and telemetry at 20 Hz: the sketch's flying workload."""
    from fcd.gateway.codec import Arm, MotorCommand, encode
    from sitl.gateway.mcu import ScriptedMcu

    with ScriptedMcu(build.elf, build.harness) as mcu:
        mcu.run_us(1000)
        mcu.send(encode(Arm(0)))
        periods = int(sim_s * 100)
        t0 = time.perf_counter()
        for k in range(periods):
            mcu.send(encode(MotorCommand((k + 1) % 256, (1500,) * 4)))
            mcu.run_us(10_000)
            mcu.received()
        return periods * 0.01 / (time.perf_counter() - t0)


@benchmark("gateway", "ESC gateway: codec cost, link cost on a silent and a stalled pty, pty round trip to the "
                      "simulated sketch, driver cost per period, flash and RAM, simavr speed")
def run(seconds: float | None = None) -> dict:
    from sitl.gateway.mcu import build_firmware

    scale = 1.0 if seconds is None else max(seconds / 10.0, 0.02)
    build = build_firmware()
    figures = _codec_costs(int(20000 * scale))
    figures.update(_link_costs(max(int(5000 * scale), 100)))
    figures.update(_round_trip(build, max(int(300 * scale), 10)))
    figures["round_trip_peer"] = "simulated sketch (gwsim --pty, real time)"
    figures.update(_driver_period_cost(build, max(int(300 * scale), 20)))
    figures.update(_sizes(build.elf))
    figures["simavr_rtf"] = _simavr_rtf(build, max(5.0 * scale, 0.2))
    figures.update(target_encode_p99_us=TARGET_ENCODE_P99_US, target_decode_p99_us=TARGET_DECODE_P99_US,
                   target_poll_idle_p99_us=TARGET_POLL_IDLE_P99_US,
                   target_stalled_send_p99_us=TARGET_STALLED_SEND_P99_US,
                   target_round_trip_p99_ms=TARGET_ROUND_TRIP_P99_MS, target_simavr_rtf=TARGET_SIMAVR_RTF,
                   target_driver_period_cpu_p99_us=TARGET_DRIVER_PERIOD_CPU_P99_US,
                   target_ram_bytes=TARGET_RAM_BYTES)
    figures["met"] = bool(figures["encode_motor_p99_us"] <= TARGET_ENCODE_P99_US
                          and figures["decode_telemetry_p99_us"] <= TARGET_DECODE_P99_US
                          and figures["link_poll_idle_p99_us"] <= TARGET_POLL_IDLE_P99_US
                          and figures["link_send_stalled_p99_us"] <= TARGET_STALLED_SEND_P99_US
                          and figures["round_trip_p99_ms"] <= TARGET_ROUND_TRIP_P99_MS
                          and figures["round_trip_lost"] == 0
                          and figures["driver_period_cpu_p99_us"] <= TARGET_DRIVER_PERIOD_CPU_P99_US
                          and figures["driver_motor_frames_dropped"] == 0
                          and figures["simavr_rtf"] >= TARGET_SIMAVR_RTF
                          and figures["ram_bytes"] <= TARGET_RAM_BYTES)
    return figures
