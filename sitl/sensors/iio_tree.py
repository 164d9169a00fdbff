"""A Linux IIO device tree filled from the SITL plant, so the IIO source runs with no hardware.

:class:`IioTree` lays out a directory exactly as the kernel's
``/sys/bus/iio/devices`` (``Documentation/ABI/testing/sysfs-bus-iio``) for two
parts, and :meth:`IioTree.write` turns each period's SITL samples
(:class:`sitl.sensors.suite.SensorSuite`) into what their drivers would show:

``iio:device0``, ``name`` = ``mpu9250`` (the ``inv_mpu6050`` driver, which exposes the AK8963 too)
    ``in_accel_{x,y,z}_raw`` with ``in_accel_scale`` = 0.004788403 (+-16 g,
    2048 LSB/g), ``in_anglvel_{x,y,z}_raw`` with ``in_anglvel_scale`` =
    0.001065264 (+-2000 deg/s, 16.4 LSB/(deg/s)), ``in_magn_{x,y,z}_raw`` with
    per-axis ``in_magn_{x,y,z}_scale`` (0.15 uT/LSB = 0.0015 gauss, times the
    AK8963's factory sensitivity adjustment of each axis), ``in_temp_*``,
    ``sampling_frequency`` (200), the mount matrices, and the buffered
    interface: ``scan_elements`` (accel and anglvel ``be:s16/16>>0``, magn
    ``le:s16/16>>0``, ``in_timestamp`` ``le:s64/64>>0``), ``buffer/enable``,
    ``buffer/length`` and the character device ``dev/iio:device0``, here a
    FIFO.  A gyro sample becomes one scan (the part samples accel and gyro
    together at ``sampling_frequency``; a rate written there below the plant's
    gyro rate takes every gyro sample that falls on its period, a rate above
    it gets them all, as the plant samples no faster), with the newest accelerometer and
    magnetometer values, stamped with the sample's time [ns] on the daemon's
    clock (``current_timestamp_clock`` = monotonic).
``iio:device1``, ``name`` = ``bmp280`` (the ``bmp280`` driver)
    ``in_pressure_input`` [kPa] at the part's 1/256 Pa resolution and
    ``in_temp_input`` [milli-degree C], ``in_pressure_oversampling_ratio``;
    no buffer, as that driver has none: read through sysfs.

Quantization is the parts' own: each value is rounded to counts and clipped
to the converter's range (a 16-bit accelerometer saturates at 16 g).  The
sysfs files are rewritten in place (one ``pwrite`` of a fixed-width line) so a
reader holding them open always reads a whole number; the FIFO gets scans
only while ``buffer/enable`` is 1 and a reader holds it open, and a full FIFO
drops scans as the kernel's buffer would (counted in :attr:`IioTree.dropped_scans`).
:meth:`IioTree.vanish` removes a device (an unbound driver), :meth:`IioTree.restore`
puts it back; ``freeze`` keeps a device's values unchanged (a stuck bus).

A reader of the sysfs files polls its clock; on a simulated clock,
:class:`fcd.sensors.iio.SysfsSchedule` (from :meth:`IioTree.sysfs_schedules`) says how many
reads it has made once it is done with an instant, so whoever steps the clock
can wait for exactly those before stepping on, whatever the machine's pace.
"""

from __future__ import annotations

import errno
import math
import os
import shutil
import struct
import threading
from pathlib import Path

import numpy as np

from fcd.messages import AccelSample, BaroSample, GyroSample, MagSample, SensorSample
from fcd.sensors.iio import SysfsSchedule

__all__ = ["IioTree", "ACCEL_SCALE", "GYRO_SCALE", "MAG_SCALE_GAUSS", "MAG_ASA"]

#: inv_mpu6050 at +-16 g: 9.80665 / 2048 m/s^2 per LSB, as the driver prints it.
ACCEL_SCALE = 0.004788403
#: At +-2000 deg/s: pi / 180 / 16.4 rad/s per LSB.
GYRO_SCALE = 0.001065264
#: AK8963 16-bit output: 0.15 uT per LSB, in gauss.
MAG_SCALE_GAUSS = 0.0015
#: A plausible factory sensitivity adjustment of each AK8963 axis ((ASA - 128) / 256 + 1).
MAG_ASA = (1.0078125, 1.01171875, 0.9765625)
_S16 = (-32768, 32767)
_WIDTH = 14


def _counts(value: float, scale: float) -> int:
    return int(min(max(round(value / scale), _S16[0]), _S16[1]))


class _Files:
    """sysfs attribute files rewritten in place, each a fixed-width line."""

    def __init__(self, directory: Path) -> None:
        self.directory = directory
        self._fds: dict[str, int] = {}

    def create(self, name: str, text: str, writable: bool = False) -> None:
        path = self.directory / name
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(text if text.endswith("\n") else text + "\n")
        path.chmod(0o644 if writable else 0o444)

    def value(self, name: str, text: str) -> None:
        fd = self._fds.get(name)
        if fd is None:
            path = self.directory / name
            path.write_text(" " * _WIDTH + "\n")
            fd = self._fds[name] = os.open(path, os.O_WRONLY)
        os.pwrite(fd, text.rjust(_WIDTH)[:_WIDTH].encode() + b"\n", 0)

    def close(self) -> None:
        for fd in self._fds.values():
            os.close(fd)
        self._fds.clear()


class IioTree:
    """The two simulated IIO devices under ``root`` (module docstring).

    Parameters
    ----------
    root : path
        Made if missing: ``root/sys/bus/iio/devices`` and ``root/dev`` are created in it.
    mount_matrix : str
        The MPU-9250's ``in_*_mount_matrix`` (the board's orientation in the
        vehicle as the device tree would state it); values are written in the
        part's own axes so that ``mount @ raw`` is the body-frame sample.
    buffered : bool
        Give the MPU-9250 its buffered interface (scan elements and the FIFO).
    temperature_c : float
        The parts' temperature [deg C].

    Attributes
    ----------
    devices_dir, dev_dir : Path
        What to give :class:`fcd.sensors.iio.IioSource` as ``root`` and ``dev_root``.
    """

    def __init__(self, root, mount_matrix: str = "1, 0, 0; 0, 1, 0; 0, 0, 1", buffered: bool = True,
                 temperature_c: float = 25.0) -> None:
        self.root = Path(root)
        self.devices_dir = self.root / "sys" / "bus" / "iio" / "devices"
        self.dev_dir = self.root / "dev"
        self.devices_dir.mkdir(parents=True, exist_ok=True)
        self.dev_dir.mkdir(parents=True, exist_ok=True)
        self.mount_matrix_text = mount_matrix
        mount = np.array([[float(v) for v in row.split(",")] for row in mount_matrix.split(";")])
        self._to_part = np.linalg.inv(mount)  # body -> the part's axes
        self.buffered = buffered
        self.temperature_c = temperature_c
        self.frozen: set[str] = set()
        #: Added to the samples' times for the scans' timestamps [s]: 0 when the reader's clock is the
        #: plant's (SITL), the monotonic clock at the plant's t = 0 for a daemon that runs on real time.
        self.timestamp_offset_s = 0.0
        self.dropped_scans = 0
        self.scans_written = 0
        self._fifo_fd: int | None = None
        self._next_scan_s = -math.inf  # the part's next sampling instant at sampling_frequency
        self._rate_hz = 200.0  # the sampling_frequency last read
        self._lock = threading.Lock()  # a writer thread and a test that unbinds a device
        #: The newest sample of each kind, held between samples as the part's registers hold them.
        self._held: dict[type, SensorSample] = {AccelSample: AccelSample(0.0, (0.0, 0.0, 9.807)),
                                                 MagSample: MagSample(0.0, (0.0, 20.0, -10.0))}
        self._imu = _Files(self.devices_dir / "iio:device0")
        self._baro = _Files(self.devices_dir / "iio:device1")
        self._make_mpu9250()
        self._make_bmp280()

    # -- layout -------------------------------------------------------------------------------

    @property
    def imu_path(self) -> Path:
        return self.devices_dir / "iio:device0"

    @property
    def baro_path(self) -> Path:
        return self.devices_dir / "iio:device1"

    @property
    def fifo_path(self) -> Path:
        return self.dev_dir / "iio:device0"

    def _make_mpu9250(self) -> None:
        f = self._imu
        f.create("name", "mpu9250")
        f.create("sampling_frequency", "200", writable=True)
        f.create("sampling_frequency_available", "10 20 50 100 200 500")
        f.create("current_timestamp_clock", "monotonic", writable=True)
        f.create("in_accel_scale", f"{ACCEL_SCALE:.9f}")
        f.create("in_anglvel_scale", f"{GYRO_SCALE:.9f}")
        for axis, asa in zip("xyz", MAG_ASA):
            f.create(f"in_magn_{axis}_scale", f"{MAG_SCALE_GAUSS * asa:.9f}")
        f.create("in_temp_offset", "12420")  # inv_mpu6050 (MPU-9250): T = (raw + 12420) * 2.995178 m deg C
        f.create("in_temp_scale", "2.995178")
        for kind in ("accel", "anglvel", "magn"):
            f.create(f"in_{kind}_mount_matrix", self.mount_matrix_text)
            for axis in "xyz":
                f.value(f"in_{kind}_{axis}_raw", "0")
        f.value("in_temp_raw", "0")
        if not self.buffered:
            return
        index = 0
        for kind, kind_type in (("accel", "be:s16/16>>0"), ("temp", None), ("anglvel", "be:s16/16>>0"),
                                ("magn", "le:s16/16>>0")):
            for axis in ("x", "y", "z") if kind != "temp" else (None,):
                stem = f"in_{kind}_{axis}" if axis else f"in_{kind}"
                f.create(f"scan_elements/{stem}_en", "0", writable=True)
                f.create(f"scan_elements/{stem}_index", str(index))
                f.create(f"scan_elements/{stem}_type", kind_type or "be:s16/16>>0")
                index += 1
        f.create("scan_elements/in_timestamp_en", "0", writable=True)
        f.create("scan_elements/in_timestamp_index", str(index))
        f.create("scan_elements/in_timestamp_type", "le:s64/64>>0")
        f.create("buffer/enable", "0", writable=True)
        f.create("buffer/length", "256", writable=True)
        if not self.fifo_path.exists():
            os.mkfifo(self.fifo_path)

    def _make_bmp280(self) -> None:
        f = self._baro
        f.create("name", "bmp280")
        f.create("in_pressure_oversampling_ratio", "16", writable=True)
        f.create("in_pressure_oversampling_ratio_available", "1 2 4 8 16")
        f.create("in_temp_oversampling_ratio", "2", writable=True)
        f.value("in_pressure_input", "101.325000000")
        f.value("in_temp_input", str(round(self.temperature_c * 1000)))

    def sysfs_schedules(self, source, start_s: float) -> dict[str, SysfsSchedule]:
        """The :class:`SysfsSchedule` of each device of this tree that ``source`` reads through sysfs.

        Keyed by the sensor kind (:data:`fcd.sensors.plausibility.KINDS`) its reader emits last in
        each read, so ``sum(source.monitor.counts(kind))`` counts its reads, dropped ones included:
        ``"baro"`` for the BMP280 (it has no buffer), ``"mag"`` for the MPU-9250 when it is not read
        buffered; only the devices ``source`` was told to read.  ``start_s``: the clock when the
        readers made their first read.
        """
        schedules = {}
        if "bmp280" in source.names:
            schedules["baro"] = SysfsSchedule(1.0 / max(source.poll_rate_hz["pressure"], 0.1), start_s)
        if "mpu9250" in source.names and (source.buffered == "no" or not self.buffered):
            rate_hz = float((self.imu_path / "sampling_frequency").read_text().split()[0])
            schedules["mag"] = SysfsSchedule(1.0 / max(rate_hz, 0.1), start_s)
        return schedules

    # -- faults -------------------------------------------------------------------------------

    def vanish(self, device: str = "mpu9250") -> None:
        """Remove a device (the driver unbound); its FIFO closes."""
        with self._lock:
            self._vanish(device)

    def _vanish(self, device: str) -> None:
        if device == "mpu9250":
            self._close_fifo()
            self._imu.close()
            shutil.rmtree(self.imu_path, ignore_errors=True)
            if self.fifo_path.exists():
                self.fifo_path.unlink()
        else:
            self._baro.close()
            shutil.rmtree(self.baro_path, ignore_errors=True)

    def restore(self, device: str = "mpu9250") -> None:
        """Put a vanished device back (the driver bound again)."""
        with self._lock:
            if device == "mpu9250":
                self._make_mpu9250()
            else:
                self._make_bmp280()

    # -- values ---------------------------------------------------------------------------------

    def _part(self, v) -> np.ndarray:
        return self._to_part @ np.asarray(v, dtype=float)

    def _open_fifo(self) -> None:
        if self._fifo_fd is not None or not self.buffered:
            return
        try:
            if (self.imu_path / "buffer" / "enable").read_text().strip() != "1":
                return
            self._fifo_fd = os.open(self.fifo_path, os.O_WRONLY | os.O_NONBLOCK)
        except OSError:  # ENXIO: nobody reads it yet; or the device is gone
            self._fifo_fd = None

    def ready_for_scans(self) -> bool:
        """A reader has enabled the buffer and holds the character device open (scans will reach it)."""
        with self._lock:
            self._open_fifo()
            return self._fifo_fd is not None

    def _close_fifo(self) -> None:
        if self._fifo_fd is not None:
            os.close(self._fifo_fd)
            self._fifo_fd = None

    def _scan(self, gyro: GyroSample) -> bytes:
        a = [_counts(v, ACCEL_SCALE) for v in self._part(self._held[AccelSample].accel_flu_mps2)]
        w = [_counts(v, GYRO_SCALE) for v in self._part(gyro.rate_flu_rads)]
        m = [_counts(v / 100.0, MAG_SCALE_GAUSS * asa)
             for v, asa in zip(self._part(self._held[MagSample].field_flu_ut), MAG_ASA)]
        # accel, anglvel (big-endian), magn (little-endian): 18 bytes, padded to 24 for the 8-byte timestamp
        return struct.pack(">3h3h", *a, *w) + struct.pack("<3h", *m) + b"\0" * 6 \
            + struct.pack("<q", round((gyro.t_s + self.timestamp_offset_s) * 1e9))

    def _sampling_instant(self, t_s: float) -> bool:
        """Whether the part samples at ``t_s``: on the period of the ``sampling_frequency`` a reader wrote."""
        if t_s < self._next_scan_s - 1e-6:
            return False
        try:
            rate_hz = float((self.imu_path / "sampling_frequency").read_text())
        except (OSError, ValueError):  # vanished, or half written: keep the part's last rate
            rate_hz = self._rate_hz
        self._rate_hz = rate_hz if rate_hz > 0 else self._rate_hz
        period_s = 1.0 / self._rate_hz
        self._next_scan_s = self._next_scan_s + period_s if self._next_scan_s + period_s > t_s else t_s + period_s
        return True

    def write(self, samples: list[SensorSample]) -> None:
        """Turn one period's SITL samples into file contents and scans."""
        with self._lock:
            self._write(samples)

    def _write(self, samples: list[SensorSample]) -> None:
        imu_live = self.imu_path.exists() and "mpu9250" not in self.frozen
        held = self._held
        scans = []
        for sample in samples:
            held[type(sample)] = sample
            if imu_live and type(sample) is GyroSample and self._sampling_instant(sample.t_s):
                scans.append(self._scan(sample))  # one scan per sampled gyro sample, the others as held
        baro = next((s for s in reversed(samples) if type(s) is BaroSample), None)
        if imu_live and GyroSample in held:
            f = self._imu
            for kind, values, scale in (("accel", self._part(held[AccelSample].accel_flu_mps2), (ACCEL_SCALE,) * 3),
                                        ("anglvel", self._part(held[GyroSample].rate_flu_rads), (GYRO_SCALE,) * 3),
                                        ("magn", self._part(held[MagSample].field_flu_ut) / 100.0,
                                         tuple(MAG_SCALE_GAUSS * a for a in MAG_ASA))):
                for axis, v, sc in zip("xyz", values, scale):
                    f.value(f"in_{kind}_{axis}_raw", str(_counts(v, sc)))
            f.value("in_temp_raw", str(round(self.temperature_c / 0.002995178 - 12420)))
            self._write_scans(scans)
        if baro is not None and self.baro_path.exists() and "bmp280" not in self.frozen:
            pa = round(baro.pressure_hpa * 100.0 * 256.0) / 256.0  # 1/256 Pa steps
            self._baro.value("in_pressure_input", f"{pa / 1000.0:.9f}")

    def _write_scans(self, scans: list[bytes]) -> None:
        if not scans:
            return
        self._open_fifo()
        if self._fifo_fd is None:
            return
        data = b"".join(scans)
        try:
            written = os.write(self._fifo_fd, data)
        except BlockingIOError:
            self.dropped_scans += len(scans)
            return
        except OSError as error:
            if error.errno == errno.EPIPE:  # the reader closed it: wait for the next one
                self._close_fifo()
                return
            raise
        whole = written // 32
        self.scans_written += whole
        self.dropped_scans += len(scans) - whole
        if written % 32:  # never leave half a scan in the FIFO
            rest = data[written:whole * 32 + 32]
            while rest:
                try:
                    rest = rest[os.write(self._fifo_fd, rest):]
                except BlockingIOError:
                    continue
            self.scans_written += 1
            self.dropped_scans -= 1

    def close(self) -> None:
        """Close the FIFO and the files (the tree stays on disk)."""
        self._close_fifo()
        self._imu.close()
        self._baro.close()
