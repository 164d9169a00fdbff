"""Benchmark ``sensors``: what reading every source costs per control period, and one AHRS step.

Every figure is the p50 / p99 of single timed calls (``time.perf_counter``)
after a warm-up, in microseconds, with whose time it is: ``control`` (inside
the 10 ms period's budget) or ``reader`` (a source's own thread, off it).

``iio.sysfs.read``
    the reader thread's read of the MPU-9250's nine channel files with
    ``pread`` on open descriptors, parsed, rotated and queued (one sample set;
    two per 10 ms period at 200 Hz), on the SITL IIO tree (a real part's I2C
    transfer behind each file would add its bus time);
``iio.buffered.decode``
    the reader thread's decoding of one period's two 32-byte scans of the
    character device into six samples;
``iio.poll``
    :meth:`fcd.sensors.iio.IioSource.poll` in the period with one period's
    samples waiting (two scans: six samples, plausibility checks included);
``ahrs.step``
    :meth:`fcd.estimation.ahrs.AttitudeEstimator.update` with one period's
    samples (4 accelerometer, 2 gyro, 1 magnetometer at SITL's rates: two
    filter steps);
``frontend.period``
    the flight core's whole sensor front end for that period
    (:meth:`fcd.flight.sensor_front_end.SensorFrontEnd.process`: plausibility,
    corrections, AHRS);
``gnss.*``
    the GNSS sources' and the MAVLink injection's figures, from
    ``bench.sensors_gnss.gnss_poll_costs`` (the GNSS half of issue 8).
"""

from __future__ import annotations

import tempfile
import time

import numpy as np

from bench.registry import benchmark, percentile_us

__all__ = ["iio_and_ahrs_costs", "run"]


def _figures(samples_s, thread: str) -> dict:
    return {"p50_us": percentile_us(samples_s, 50), "p99_us": percentile_us(samples_s, 99), "runs": len(samples_s),
            "thread": thread}


def _period_samples(seconds: float):
    """A plant on the ground with gnss-module noise: (its simulation, one list of samples per 10 ms period)."""
    from fcd.models.vehicle import VehicleParameters
    from sitl.plant.dynamics import Plant
    from sitl.sensors.suite import SensorSuite
    from sitl.simulation import Simulation

    sim = Simulation(Plant(VehicleParameters()), SensorSuite("gnss-module", seed=0))
    return sim, [sim.advance(0.01) for _ in range(int(seconds / 0.01))]


def iio_and_ahrs_costs(runs: int = 2000) -> dict[str, dict]:
    """The IIO and AHRS figures of the module docstring, ``{name: {"p50_us", "p99_us", "runs", "thread"}}``."""
    import os

    from fcd.flight.sensor_front_end import SensorFrontEnd
    from fcd.estimation.ahrs import AttitudeEstimator
    from fcd.messages import GyroSample
    from fcd.parameter_table import vehicle_parameters
    from fcd.sensors.iio import IioSource, _DeviceReader, decode_scans, discover, scan_layout
    from sitl.sensors.iio_tree import IioTree

    clock = time.perf_counter
    sim, periods = _period_samples(runs * 0.01 + 1.0)
    out: dict[str, dict] = {}
    with tempfile.TemporaryDirectory(prefix="fcd-bench-iio-") as root:
        tree = IioTree(root)
        tree.write(periods[0])
        source = IioSource(tree.devices_dir, ["mpu9250"], tree.dev_dir, clock=lambda: sim.time_s,
                           simulated_clock=True)
        device = discover(tree.devices_dir, ["mpu9250"], tree.dev_dir)[0]
        reader = _DeviceReader(source, device)
        fds = {k: [os.open(c.path, os.O_RDONLY) for c in device.channels[k]] for k in device.kinds}
        times = np.empty(runs)
        for k in range(runs):
            tree.write(periods[1 + k % (len(periods) - 1)])
            t0 = clock()
            for kind in device.kinds:
                values = [c.value(float(os.pread(fd, 64, 0))) for c, fd in zip(device.channels[kind], fds[kind])]
                reader._emit(sim.time_s, kind, values)
            times[k] = clock() - t0
        out["iio.sysfs.read"] = _figures(times, "reader")
        for group in fds.values():
            for fd in group:
                os.close(fd)
        source._queue.drain()
        channels = [c for k in device.kinds for c in device.channels[k]]
        layout = scan_layout(channels, device.timestamp)
        scans = [tree._scan(s) for s in periods[1] if type(s) is GyroSample]
        data = b"".join(scans)
        for k in range(runs):
            t0 = clock()
            for ts, values in decode_scans(data, layout, device.timestamp):
                for kind in device.kinds:
                    reader._emit(ts * 1e-9, kind, [values[c] for c in device.channels[kind]])
            times[k] = clock() - t0
            if k % 100 == 99:
                source._queue.drain()
        out["iio.buffered.decode"] = _figures(times, "reader")
        source._queue.drain()
        for k in range(runs):
            for ts, values in decode_scans(data, layout, device.timestamp):
                for kind in device.kinds:
                    reader._emit(sim.time_s + k * 0.01, kind, [values[c] for c in device.channels[kind]])
            t0 = clock()
            source.poll(sim.time_s)
            times[k] = clock() - t0
        out["iio.poll"] = _figures(times, "control")
        tree.close()
    ahrs = AttitudeEstimator()
    for k in range(runs):
        samples = periods[1 + k % (len(periods) - 1)]
        t0 = clock()
        ahrs.update(samples)
        times[k] = clock() - t0
    out["ahrs.step"] = _figures(times[10:], "control")
    front = SensorFrontEnd(vehicle_parameters(), "ahrs", stuck_check=True)
    for k in range(runs):
        samples = periods[1 + k]
        t0 = clock()
        front.process(samples[-1].t_s if samples else 0.0, samples)
        times[k] = clock() - t0
    out["frontend.period"] = _figures(times[10:], "control")
    return out


@benchmark("sensors", "cost per control period of reading every sensor source (IIO sysfs and buffered, GNSS, "
                      "MAVLink injection) and of one AHRS step, p50 / p99 us")
def run(seconds: float | None = None) -> dict:
    """Every figure of the module docstring as ``<name>_p50_us`` / ``<name>_p99_us`` (``seconds`` scales the runs)."""
    runs = 2000 if seconds is None else max(200, int(seconds * 200))
    costs = iio_and_ahrs_costs(runs)
    try:
        from bench.sensors_gnss import gnss_poll_costs
    except ImportError:  # the GNSS half not merged: the IIO and AHRS figures alone
        gnss = {}
    else:
        gnss = {f"gnss.{name}": figures for name, figures in gnss_poll_costs(runs).items()}
    result = {}
    for name, figures in {**costs, **gnss}.items():
        result[f"{name}_p50_us"] = round(figures["p50_us"], 2)
        result[f"{name}_p99_us"] = round(figures["p99_us"], 2)
    return result
