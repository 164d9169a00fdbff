"""What handing a period's output to another process costs the flight core: ``ipc``.

Issue 18 puts the flight core in a process of its own; every period it must hand
its :class:`fcd.flight.core.CoreOutput` to the process that runs MAVLink and the
flight log, without ever waiting for it.  This measures candidate mechanisms
between two real processes at 400 Hz, with a real output of a SITL core:

``pickle-connection``
    ``multiprocessing.Pipe``'s ``send`` (pickle, then a blocking write).
``pickle-pipe``
    The same pickle into a non-blocking ``os.pipe``, length-prefixed: a write the
    pipe cannot take whole is dropped and counted, never waited for.
``record-pipe``
    The output's numeric fields (time, flags, motor commands, estimate,
    reference, input: 36 float64) packed into one fixed record of a
    preallocated array, into the same non-blocking pipe.

Reported per mechanism: the writer's cost per period (``send_us_*``, what the flight
core pays), the latency from before the write to the reader holding the decoded
message (``latency_us_*``; ``time.perf_counter`` is the system's monotonic clock, one
for both processes), and the messages dropped or lost.
"""

from __future__ import annotations

import multiprocessing
import os
import pickle
import select
import struct
import time

import numpy as np

from bench.registry import benchmark, percentile_us

__all__ = ["MECHANISMS", "RATE_HZ", "RECORD_FLOATS", "pack_record", "sample_output"]

MECHANISMS = ("pickle-connection", "pickle-pipe", "record-pipe")
#: The period the writer keeps: ArduCopter's main loop rate [Hz].
RATE_HZ = 400.0
#: Floats in a record: t_s, armed, saturated, landed, 4 motor commands, 12 estimate, 12 reference, 4 inputs.
RECORD_FLOATS = 36
_LENGTH = struct.Struct("<I")
_END = b""


def pack_record(out, record: np.ndarray, t_sent: float) -> bytes:
    """``out``'s numeric fields into ``record`` (RECORD_FLOATS float64, preallocated), with the send time first."""
    record[0], record[1], record[2], record[3] = t_sent, out.armed, out.saturated, out.landed
    record[4:8] = out.motor_commands
    record[8:20] = out.estimate
    record[20:32] = out.reference
    record[32:36] = out.u
    return record.tobytes()


def _read_exactly(fd: int, n: int) -> bytes:
    data = b""
    while len(data) < n:
        select.select([fd], [], [])
        chunk = os.read(fd, n - len(data))
        if not chunk:
            return _END
        data += chunk
    return data


def _reader(mechanism: str, source, results) -> None:
    """The other process: receive until the end marker, then send back each message's latency [s]."""
    latencies = []
    if mechanism == "pickle-connection":
        while (message := source.recv()) is not None:
            latencies.append(time.perf_counter() - message[0])
    else:
        while (header := _read_exactly(source, _LENGTH.size)) != _END:
            (length,) = _LENGTH.unpack(header)
            if length == 0:
                break
            payload = _read_exactly(source, length)
            if mechanism == "pickle-pipe":
                t_sent = pickle.loads(payload)[0]
            else:
                t_sent = float(np.frombuffer(payload, dtype=np.float64)[0])
            latencies.append(time.perf_counter() - t_sent)
    results.send(latencies)


def sample_output():
    """A real period's output: a SITL core's, on the ground after a second of filter alignment."""
    from fcd.flight.core import FlightCore
    from fcd.parameter_table import vehicle_parameters
    from sitl.vehicle import fly, make_sitl_vehicle

    core = FlightCore(vehicle_parameters())
    hardware = make_sitl_vehicle(core.vehicle, core.period_s)
    return fly(core, hardware, 1.0)


def _fly_one(mechanism: str, out, periods: int) -> dict:
    context = multiprocessing.get_context("fork")  # the reader inherits the pipe's read end
    results_in, results_out = context.Pipe(duplex=False)
    if mechanism == "pickle-connection":
        source, sink = context.Pipe(duplex=False)
    else:
        source, sink = os.pipe()
        os.set_blocking(sink, False)
    reader = context.Process(target=_reader, args=(mechanism, source, results_out), daemon=True)
    reader.start()
    if mechanism != "pickle-connection":
        os.close(source)
    record = np.empty(RECORD_FLOATS)
    costs, dropped = np.empty(periods), 0
    period_s = 1.0 / RATE_HZ
    next_s = time.perf_counter()
    for k in range(periods):
        t0 = time.perf_counter()
        if mechanism == "pickle-connection":
            sink.send((t0, out))
        else:
            payload = pickle.dumps((t0, out), protocol=pickle.HIGHEST_PROTOCOL) if mechanism == "pickle-pipe" \
                else pack_record(out, record, t0)
            try:
                written = os.write(sink, _LENGTH.pack(len(payload)) + payload)
                if written != _LENGTH.size + len(payload):
                    raise RuntimeError("a partial write: the record exceeds the pipe's atomic size")
            except BlockingIOError:
                dropped += 1
        costs[k] = time.perf_counter() - t0
        next_s += period_s
        time.sleep(max(0.0, next_s - time.perf_counter()))
    if mechanism == "pickle-connection":
        sink.send(None)
    else:
        os.set_blocking(sink, True)
        os.write(sink, _LENGTH.pack(0))
        os.close(sink)
    latencies = np.asarray(results_in.recv())
    reader.join(timeout=30)
    return {f"{mechanism}_send_us_p50": percentile_us(costs, 50), f"{mechanism}_send_us_p99": percentile_us(costs, 99),
            f"{mechanism}_latency_us_p50": percentile_us(latencies, 50),
            f"{mechanism}_latency_us_p99": percentile_us(latencies, 99),
            f"{mechanism}_lost": periods - dropped - len(latencies), f"{mechanism}_dropped": dropped}


@benchmark("ipc", "a period's output to another process at 400 Hz: pickle on a Connection or a pipe, or a fixed "
                  "record on a non-blocking pipe")
def ipc(seconds: float | None = None) -> dict:
    out = sample_output()
    periods = int((5.0 if seconds is None else seconds) * RATE_HZ)
    figures: dict = {"periods": periods, "rate_hz": RATE_HZ,
                     "pickle_bytes": len(pickle.dumps((0.0, out), protocol=pickle.HIGHEST_PROTOCOL)),
                     "record_bytes": RECORD_FLOATS * 8}
    for mechanism in MECHANISMS:
        figures.update(_fly_one(mechanism, out, periods))
    return figures
