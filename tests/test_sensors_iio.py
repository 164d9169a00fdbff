"""The IIO source against a tree laid out as the kernel's, filled from the SITL plant.

Each test builds :class:`sitl.sensors.iio_tree.IioTree` in a temporary directory, runs
the plant on the ground (or through a manoeuvre) and reads the tree back with
:class:`fcd.sensors.iio.IioSource`, through the buffered character device (a
FIFO) or through sysfs, comparing with the samples the plant wrote.

The source's reader threads run on the simulated clock the bench steps, and the
bench hands each instant over before the next: it steps on only once every scan
written has been decoded and every sysfs reader has made the reads its own
schedule has due at that instant (:class:`fcd.sensors.iio.SysfsSchedule`).  What the readers
read, and when in simulated time, is then the same on any machine; the wall
clock only bounds a hang.
"""

from __future__ import annotations

import time
from collections import Counter
from pathlib import Path

import numpy as np
import pytest

from fcd.messages import AccelSample, BaroSample, GyroSample, MagSample
from fcd.models.vehicle import VehicleParameters
from fcd.sensors.iio import IioChannel, IioSource, discover, parse_scan_type, rotation_matrix, scan_layout
from fcd.sensors.iio import SysfsSchedule
from sitl.sensors.iio_tree import ACCEL_SCALE, GYRO_SCALE, MAG_ASA, MAG_SCALE_GAUSS, IioTree
from sitl.plant.dynamics import Plant
from sitl.sensors.suite import SensorSuite
from sitl.simulation import Simulation

pytestmark = pytest.mark.e2e

KINDS = (AccelSample, GyroSample, MagSample, BaroSample)
#: The bench's period [s].
PERIOD_S = 0.01
#: Longest wall-clock wait for a reader thread [s]: only a hang reaches it.
HANG_S = 30.0


class Bench:
    """A plant, its tree and a source reading it, stepped one 10 ms period at a time and handed over."""

    def __init__(self, tmp_path, buffered="auto", mount="1, 0, 0; 0, 1, 0; 0, 0, 1", rotation="none",
                 noise="gnss-module", stuck_after_s=1.0, sampling_frequency_hz=0.0):
        self.sim = Simulation(Plant(VehicleParameters()), SensorSuite(noise, seed=2))
        self.tree = IioTree(tmp_path, mount_matrix=mount)
        # The readers' clock moves only once the tree holds the new instant's values.
        self.now_s = self.sim.time_s
        self.source = IioSource(self.tree.devices_dir, ["mpu9250", "bmp280"], self.tree.dev_dir, rotation,
                                buffered=buffered, clock=lambda: self.now_s, simulated_clock=True,
                                stuck_after_s=stuck_after_s, reopen_interval_s=0.2,
                                sampling_frequency_hz=sampling_frequency_hz)
        self.written, self.read = [], []
        self.schedules: dict[str, SysfsSchedule] = {}

    def __enter__(self):
        source = self.source
        source.start()
        if source.buffered == "auto":  # the part records from when its reader enabled the buffer
            self._wait(self.tree.ready_for_scans, "the IIO reader never opened the buffer")
        # The sysfs readers make their first read at the start instant; the clock waits for it.
        schedules = self.tree.sysfs_schedules(source, self.now_s)
        self._wait(lambda: all(self._reads(kind) >= 1 for kind in schedules), "a sysfs reader never read")
        self.schedules = schedules
        return self

    def __exit__(self, *exc):
        self.source.close()
        self.tree.close()

    def _reads(self, kind) -> int:
        """Reads of ``kind`` the source has polled: plausible or dropped, each counts."""
        return sum(self.source.monitor.counts(kind))

    def _wait(self, condition, message):
        deadline = time.monotonic() + HANG_S
        while True:
            self.read += self.source.poll(self.now_s)
            if condition():
                return
            assert time.monotonic() < deadline, f"{message} in {HANG_S} s of wall time"
            time.sleep(0.0002)

    def hand_over(self):
        """Until the readers are done with this instant: every scan written decoded, every sysfs read due made."""
        due = {kind: schedule.reads_done(self.now_s) for kind, schedule in self.schedules.items()}
        self._wait(lambda: self.source.scans_read >= self.tree.scans_written
                   and all(self._reads(kind) >= n for kind, n in due.items()),
                   f"the readers never took the instant {self.now_s:.2f} s")

    def run(self, seconds, write=True):
        for _ in range(int(round(seconds / PERIOD_S))):
            samples = self.sim.advance(PERIOD_S)
            if write:
                self.tree.write(samples)
                self.written += samples
            self.now_s = self.sim.time_s
            self.hand_over()

    def run_until(self, condition, max_wall_s=HANG_S):
        """Periods of 0.1 s until ``condition()`` holds (a vanished device is looked for again on the wall clock)."""
        deadline = time.monotonic() + max_wall_s
        while not condition() and time.monotonic() < deadline:
            self.run(0.1)
            time.sleep(0.01)
        return condition()

    def last(self, kind, samples=None):
        return [s for s in (samples if samples is not None else self.read) if type(s) is kind][-1]


def test_discovery_finds_the_parts_by_name_with_their_channels_scales_and_buffers(tmp_path):
    tree = IioTree(tmp_path)
    imu, baro = discover(tree.devices_dir, ["mpu9250", "bmp280"], tree.dev_dir)
    assert (imu.name, baro.name) == ("mpu9250", "bmp280")
    assert imu.kinds == ["accel", "anglvel", "magn"] and baro.kinds == ["pressure"]
    assert [c.scale for c in imu.channels["accel"]] == [ACCEL_SCALE] * 3  # the shared in_accel_scale
    assert [round(c.scale, 9) for c in imu.channels["magn"]] == [round(MAG_SCALE_GAUSS * a, 9) for a in MAG_ASA]
    assert baro.channels["pressure"][0].processed  # in_pressure_input: kPa already
    assert imu.buffered and not baro.buffered
    assert imu.set_sampling_frequency_hz(100) == 100.0
    assert discover(tree.devices_dir, ["lsm9ds1_accel"], tree.dev_dir) == []
    assert discover(tmp_path / "nowhere") == []


@pytest.mark.unit
def test_scan_types_and_the_kernel_alignment_of_a_scan():
    assert parse_scan_type("le:s12/16>>4").bits == 12
    with pytest.raises(ValueError, match="not an IIO scan type"):
        parse_scan_type("s16")
    channels = [IioChannel("accel", axis, Path("x"), False, 1.0, 0.0, i, parse_scan_type("be:s16/16>>0"))
                for i, axis in enumerate("xyz")]
    timestamp = IioChannel("timestamp", None, Path("t"), True, 1.0, 0.0, 3, parse_scan_type("le:s64/64>>0"))
    layout = scan_layout(channels, timestamp)
    assert layout.timestamp_offset == 8 and layout.size == 16  # 6 bytes, padded to the 8-byte timestamp


def _reads_per_instant(samples, seconds) -> set[int]:
    """How many reads each of the bench's instants over ``seconds`` had (a missed instant counts 0)."""
    per_instant = Counter(round(s.t_s, 6) for s in samples)
    return {per_instant[round(k * PERIOD_S, 6)] for k in range(int(round(seconds / PERIOD_S)) + 1)}


@pytest.mark.parametrize("buffered", ["auto", "no"])
def test_values_come_back_in_our_units_within_one_count(tmp_path, buffered):
    with Bench(tmp_path, buffered) as bench:
        bench.run(1.0)
        for kind in KINDS:
            assert sum(type(s) is kind for s in bench.read) > 0, kind
        # Buffered: every gyro sample is one scan, stamped with its own time.
        gyro_read = [s for s in bench.read if type(s) is GyroSample]
        if buffered == "auto":
            written = {round(s.t_s, 6): s for s in bench.written if type(s) is GyroSample}
            assert len(gyro_read) == bench.tree.scans_written == len(written) and bench.tree.dropped_scans == 0
            for s in gyro_read:
                assert np.allclose(s.rate_flu_rads, written[round(s.t_s, 6)].rate_flu_rads, atol=GYRO_SCALE * 0.51)
        else:  # sysfs: read at the device's 200 Hz, stamped at the read
            assert _reads_per_instant(gyro_read, 1.0) <= {1, 2}
            # Two reads a period, but for the float rounding of the reader's schedule, which now and then
            # leaves one read for the next instant (the same ones on every machine).
            assert 0.9 * 200 <= len(gyro_read) <= 201
        last = {kind: bench.last(kind, bench.written) for kind in KINDS}
        assert np.allclose(bench.last(AccelSample).accel_flu_mps2, last[AccelSample].accel_flu_mps2,
                           atol=0.3)  # 400 Hz accel held at the 200 Hz scan; noise 0.05 m/s^2
        assert np.allclose(bench.last(MagSample).field_flu_ut, last[MagSample].field_flu_ut, atol=1.5)
        assert abs(bench.last(BaroSample).pressure_hpa - last[BaroSample].pressure_hpa) < 0.05
        status = bench.source.status(bench.sim.time_s)
        assert status.present and status.healthy and status.reason == "", status


@pytest.mark.parametrize("buffered", ["auto", "no"])
def test_the_sampling_frequency_asked_is_the_rate_samples_come_at(tmp_path, buffered):
    with Bench(tmp_path, buffered, sampling_frequency_hz=100.0) as bench:
        assert (bench.tree.imu_path / "sampling_frequency").read_text().strip() == "100"
        bench.run(1.0)
        times = [s.t_s for s in bench.read if type(s) is GyroSample]
        if buffered == "auto":  # the part samples every 10 ms, not at the plant's 200 Hz
            on_the_period = [s.t_s for s in bench.written if type(s) is GyroSample and round(s.t_s * 1e3) % 10 == 0]
            assert times == pytest.approx(on_the_period) and len(times) == bench.tree.scans_written
        else:  # the reader polls at the device's 100 Hz: one read per 10 ms period
            per_instant = Counter(round(t, 6) for t in times)
            # The float rounding of the reader's schedule may put a period's read at the next instant, never later.
            assert max(per_instant.values()) <= 2 and np.max(np.diff(sorted(per_instant))) < 2 * PERIOD_S + 1e-6
            assert abs(len(times) - 101) <= 2


def test_the_mount_matrix_and_the_board_rotation_put_vectors_in_the_body_frame(tmp_path):
    # The board sits turned 90 deg: the tree writes in the part's axes, the mount matrix brings them back.
    mount = "0, -1, 0; 1, 0, 0; 0, 0, 1"
    with Bench(tmp_path, "auto", mount) as bench:
        bench.run(0.5)
        truth = bench.last(MagSample, bench.written).field_flu_ut
        assert np.allclose(bench.last(MagSample).field_flu_ut, truth, atol=1.5)
    assert np.allclose(rotation_matrix("roll180") @ [0.0, 0.0, 9.8], [0.0, 0.0, -9.8])
    with pytest.raises(ValueError, match="not a proper rotation"):
        rotation_matrix("1, 0, 0; 0, 1, 0; 0, 0, -1")


def test_a_vanished_device_is_reported_and_the_source_recovers_when_it_returns(tmp_path):
    with Bench(tmp_path) as bench:
        bench.run(0.5)
        bench.tree.vanish("mpu9250")
        bench.run(0.5, write=False)  # no scan for 0.5 s: stale in simulated time, if not seen vanished yet
        faults = bench.source.faults(bench.sim.time_s)
        assert "mpu9250" in faults["gyro"] and ("vanished" in faults["gyro"] or "stale" in faults["gyro"])
        status = bench.source.status(bench.sim.time_s)
        assert not status.healthy
        bench.tree.restore("mpu9250")
        assert bench.run_until(lambda: bench.source.faults(bench.sim.time_s) == {})


def test_a_frozen_device_is_stuck_and_a_garbled_value_is_dropped(tmp_path):
    with Bench(tmp_path, buffered="no") as bench:
        bench.run(0.5)
        bench.tree.frozen.add("bmp280")
        bench.run(1.5)
        assert bench.source.faults(bench.sim.time_s).get("baro", "").startswith("bmp280: stuck")
        bench.tree.frozen.discard("bmp280")
        assert bench.run_until(lambda: "baro" not in bench.source.faults(bench.sim.time_s))
        bench.tree.frozen.add("bmp280")
        bench.tree._baro.value("in_pressure_input", "garbage")
        errors, reads = bench.source.status(bench.sim.time_s).errors, bench.schedules["baro"].reads
        bench.run(0.3)  # the baro reads due at 10 Hz, each handed over before the bench steps on
        garbled = bench.schedules["baro"].reads - reads
        assert garbled >= 2 and bench.source.status(bench.sim.time_s).errors == errors + garbled  # each refused


def test_the_sensors_benchmark_reports_every_source_and_the_ahrs():
    from bench.registry import registry

    result = registry()["sensors"].run(seconds=1.0)
    for name in ("iio.sysfs.read", "iio.buffered.decode", "iio.poll", "ahrs.step", "frontend.period", "gnss.gpsd.poll"):
        assert result[f"{name}_p50_us"] > 0 and result[f"{name}_p99_us"] >= result[f"{name}_p50_us"], name


@pytest.mark.unit
def test_offsets_per_channel_and_a_device_without_a_complete_vector(tmp_path):
    device = tmp_path / "iio:device3"
    device.mkdir()
    files = {"name": "icm20602", "in_accel_scale": "0.01", "in_accel_x_offset": "-50", "in_accel_offset": "10",
             "in_accel_x_raw": "100", "in_accel_y_raw": "100", "in_accel_z_raw": "100",
             "in_anglvel_x_raw": "5", "in_anglvel_y_raw": "5"}  # a gyro missing its z axis is not a gyro
    for name, text in files.items():
        (device / name).write_text(text + "\n")
    [found] = discover(tmp_path, ["icm20602"], tmp_path)
    assert found.kinds == ["accel"] and not found.buffered
    assert [c.value(100) for c in found.channels["accel"]] == [0.5, 1.1, 1.1]  # (raw + offset) * scale
