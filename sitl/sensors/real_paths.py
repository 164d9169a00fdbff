"""SITL through the real sensor paths: the plant writes an IIO tree and a receiver's NMEA; the daemon reads them.

``[sitl] sensor_path = "iio-gpsd"``: the plant still flies, but its samples do
not go to the flight core.  Each period :class:`RealPathSensors`

1. advances the plant (through the simulated gateway, as ``fcd run --sitl``
   always does) and takes the sensor samples due meanwhile;
2. writes the inertial and barometer samples into an IIO tree
   (:class:`sitl.sensors.iio_tree.IioTree`: raw counts in sysfs files, scans into the
   character device's FIFO) and each GNSS fix as the NMEA sentences of one
   receiver epoch (:func:`sitl.sensors.nmea_log.epoch_sentences`) onto a pty;
3. hands the period over (:meth:`RealPathSensors._hand_over`): the simulated
   clock stands still until the daemon's own sources have read back what was
   written, and returns that: the IIO source
   (:class:`fcd.sensors.iio.IioSource`) on the tree, and the gpsd source
   (:class:`fcd.sensors.gnss.gpsd.GpsdSource`) on a real gpsd that reads the pty.

Why gpsd on a pty, not gpsfake
    gpsfake replays a finished log at its own pace, so it cannot follow a plant
    that is flying now, and at ``--speedup`` or ``--lockstep`` its wall-clock
    pacing would not match the simulated time at all.  gpsd started on the
    pty's slave side (``gpsd -N -n -b -S PORT /dev/pts/N``) sees exactly what
    it sees from a USB receiver, a tty delivering NMEA, and its JSON goes to
    the same :class:`~fcd.sensors.gnss.gpsd.GpsdSource` the vehicle uses; the
    plant writes each epoch when the simulated receiver has it.  ``-b`` keeps
    gpsd from reconfiguring the "receiver" (a pty ignores baud rates and
    u-blox configuration messages anyway).
Timing: the hand-over
    The sources stamp samples on the daemon's clock, which is the plant's
    simulated time: the IIO scans carry their own timestamps; sysfs reads and
    gpsd reports are stamped when they arrive.  A real IMU's scans, a
    barometer read and a receiver's fix reach their reader within microseconds
    to milliseconds; in SITL, above all in lockstep, the simulated clock would
    run ahead of the readers' wall-clock scheduling, so each period waits,
    with the clock standing still, until every scan written has been decoded,
    every sysfs read the reader's own schedule has due now is made
    (:class:`fcd.sensors.iio.SysfsSchedule`) and gpsd has reported the epoch
    just written.  What the daemon reads, and when in simulated time, then
    does not depend on the machine's speed.  The readers' clock moves only
    once the tree holds the new instant's values.  Only a hang waits
    :data:`HAND_OVER_TIMEOUT_S`: gpsd is waited for once it reports (its
    first epochs after connecting may go unreported while it identifies the
    "receiver"), and again after such a wait once it reports again; the IIO
    reader's scans likewise once it has caught up again; a sysfs reader that
    missed its reads is not waited for again.  Each such wait is logged.
"""

from __future__ import annotations

import logging
import math
import os
import pty
import shutil
import subprocess
import tempfile
import time
import tty
from datetime import timedelta
from pathlib import Path

from fcd.capabilities import KnowsPlantTruth, ReportsSensorFaults
from fcd.messages import GnssSample, SensorSample
from fcd.sensors.iio import SysfsSchedule
from sitl.sensors.iio_tree import IioTree

__all__ = ["RealPathSensors", "GpsdOnPty", "IIO_DEVICES"]

log = logging.getLogger(__name__)

#: The IIO devices the tree has, the names ``[sensors.iio] devices`` should list.
IIO_DEVICES = ("mpu9250", "bmp280")
#: Longest wall-clock wait for the daemon's readers to take a period's samples [s]: only a hang reaches it.
HAND_OVER_TIMEOUT_S = 10.0
#: How close a gpsd report's time must be to the epoch written [s] (NMEA carries hundredths).
_EPOCH_MATCH_S = 0.005


class GpsdOnPty:
    """A real gpsd reading NMEA that this process writes to a pty.

    Parameters
    ----------
    port : int
        gpsd's TCP port (a free one: :func:`sitl.loopback.free_port`).
    """

    def __init__(self, port: int) -> None:
        gpsd = shutil.which("gpsd") or ("/usr/sbin/gpsd" if os.path.exists("/usr/sbin/gpsd") else None)
        if gpsd is None:
            raise RuntimeError("gpsd missing: install the Debian packages gpsd and gpsd-clients")
        self.port = port
        self._master, slave = pty.openpty()
        tty.setraw(slave)
        self.device = os.ttyname(slave)
        os.chmod(self.device, 0o666)  # gpsd drops root for its own user before it opens devices
        self._slave = slave
        os.set_blocking(self._master, False)
        self.process = subprocess.Popen([gpsd, "-N", "-n", "-b", "-S", str(port), self.device],
                                        stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL,
                                        stderr=subprocess.DEVNULL, start_new_session=True)
        self.dropped_bytes = 0

    def write(self, text: str) -> None:
        """Send NMEA to gpsd (what does not fit in the pty now is dropped, as a UART overrun would)."""
        data = text.encode("ascii")
        try:
            written = os.write(self._master, data)
        except BlockingIOError:
            written = 0
        self.dropped_bytes += len(data) - written

    def close(self) -> None:
        if self.process.poll() is None:
            self.process.terminate()
            try:
                self.process.wait(timeout=5.0)
            except subprocess.TimeoutExpired:
                self.process.kill()
                self.process.wait()
        for fd in (self._master, self._slave):
            try:
                os.close(fd)
            except OSError:
                pass


class RealPathSensors(KnowsPlantTruth, ReportsSensorFaults):
    """A SITL plant source whose samples reach the daemon through IIO and gpsd (module docstring).

    Parameters
    ----------
    plant : sitl.gateway.plant._PlantSource
        The plant behind its simulated gateway; its ``read`` advances it one period.
    sensors : dict
        The ``[sensors]`` config: ``iio`` (its ``devices``, ``rotation``, ...) and ``gnss`` (``port``:
        where gpsd listens); ``iio.root`` and ``iio.dev_root`` are replaced by the tree's.
    workdir : path, optional
        Where the tree goes (default a new temporary directory, removed on close).
    mount_matrix : str
        The simulated board's mount matrix (:class:`sitl.sensors.iio_tree.IioTree`).
    """

    def __init__(self, plant, sensors: dict, workdir: str | os.PathLike | None = None,
                 mount_matrix: str = "1, 0, 0; 0, 1, 0; 0, 0, 1") -> None:
        from fcd.sensors.hub import SourceHub, make_sources
        from sitl.sensors.nmea_log import DEFAULT_START_UTC

        self.plant = plant
        self.simulation = plant.simulation
        self._own_workdir = workdir is None
        self.workdir = Path(workdir or tempfile.mkdtemp(prefix="fcd-sitl-iio-"))
        self.tree = IioTree(self.workdir, mount_matrix=mount_matrix)
        self.gpsd = None
        config = dict(sensors)
        if config["gnss"]["kind"] != "none":
            self.gpsd = GpsdOnPty(config["gnss"]["port"])
            config["gnss"] = dict(config["gnss"], kind="gpsd", host="127.0.0.1")
        self._start_utc = DEFAULT_START_UTC
        self._readers_now_s = plant.now_s()  # the sources' clock: the plant's, once the tree holds it
        sources = make_sources(config, clock=self._readers_clock, simulated_clock=True,
                               iio_root=str(self.tree.devices_dir), iio_dev_root=str(self.tree.dev_dir))
        self.hub = SourceHub(sources, clock=self._readers_clock)
        from fcd.sensors.gnss.gpsd import GpsdSource
        from fcd.sensors.iio import IioSource

        self._iio = next((s for s in sources if isinstance(s, IioSource)), None)
        self._gpsd = next((s for s in sources if isinstance(s, GpsdSource)), None)
        self._gpsd_in_step = False  # gpsd reports each epoch: wait for it
        self._scans_in_step = True  # the IIO reader takes each scan written: wait for it
        self._schedules: dict[str, SysfsSchedule] = {}
        self._pending: list[SensorSample] = []  # read back before the first period
        self.hub.start()
        if self._iio is not None:
            # The sysfs readers read once as they start, at this instant: their schedules start there.
            schedules = self.tree.sysfs_schedules(self._iio, self._readers_now_s)
            if self._wait(lambda: all(self._reads(kind) >= 1 for kind in schedules), self._pending):
                self._schedules = schedules
            else:
                log.warning("sitl: the IIO sysfs readers did not start in %g s: not waited for", HAND_OVER_TIMEOUT_S)

    @property
    def gateway(self):
        return self.plant.gateway

    @property
    def failed_sensors(self):
        return self.plant.failed_sensors

    def now_s(self) -> float:
        return self.plant.now_s()

    def truth(self):
        return self.plant.truth()

    def _readers_clock(self) -> float:
        return self._readers_now_s

    def _write_gnss(self, sample: GnssSample) -> float | None:
        """Write one receiver epoch to gpsd; its UTC [s, UNIX], or None when nothing was written."""
        from sitl.sensors.nmea_log import epoch_sentences

        if self.gpsd is None or not (sample.fix_type >= 3):
            return None
        velocity = self.simulation.plant.truth().velocity_enu_mps
        utc = self._start_utc + timedelta(seconds=sample.t_s)
        self.gpsd.write("".join(epoch_sentences(sample, utc, (velocity[0], velocity[1]))))
        return utc.replace(microsecond=utc.microsecond // 10000 * 10000).timestamp()  # as the NMEA has it

    def read(self) -> list[SensorSample]:
        samples = self.plant.read()
        self.tree.write(samples)
        self._readers_now_s = self.plant.now_s()  # before the NMEA: gpsd answers within a millisecond
        epochs = [utc for s in samples if type(s) is GnssSample and (utc := self._write_gnss(s)) is not None]
        return self._hand_over(epochs[-1] if epochs else None)

    def _reads(self, kind: str) -> int:
        """Sysfs reads of ``kind`` the IIO source has polled, plausible or dropped."""
        return sum(self._iio.monitor.counts(kind))

    def _wait(self, condition, out: list[SensorSample]) -> bool:
        """Read the sources into ``out`` until ``condition()`` holds (True) or :data:`HAND_OVER_TIMEOUT_S` passed."""
        deadline = time.monotonic() + HAND_OVER_TIMEOUT_S
        while True:
            out += self.hub.read()
            if condition():
                return True
            if time.monotonic() >= deadline:
                return False
            time.sleep(0.0001)

    def _hand_over(self, epoch_utc_s: float | None) -> list[SensorSample]:
        """This period's samples as the daemon's sources read them back, once they have all been read (module
        docstring, Timing); ``epoch_utc_s``: the GNSS epoch written this period, if any."""
        out, self._pending = self._pending, []
        iio, now_s = self._iio, self._readers_now_s
        due = {kind: schedule.reads_done(now_s) for kind, schedule in self._schedules.items()}
        wait_epoch = epoch_utc_s is not None and self._gpsd is not None and self._gpsd_in_step

        def gnss_reported() -> bool:
            return any(type(s) is GnssSample and abs(s.time_utc_s - epoch_utc_s) <= _EPOCH_MATCH_S for s in out)

        def scans_taken() -> bool:
            return iio is None or iio.scans_read >= self.tree.scans_written

        def taken() -> bool:
            return (not self._scans_in_step or scans_taken()) \
                and all(self._reads(kind) >= n for kind, n in due.items()) and (not wait_epoch or gnss_reported())

        if not self._wait(taken, out):
            if self._scans_in_step and not scans_taken():
                log.warning("sitl: the IIO reader left scans unread for %g s: waited for again once it catches up",
                            HAND_OVER_TIMEOUT_S)
                self._scans_in_step = False
            if any(self._reads(kind) < n for kind, n in due.items()):
                log.warning("sitl: an IIO sysfs reader missed its reads for %g s: no longer waited for",
                            HAND_OVER_TIMEOUT_S)
                self._schedules = {}
            if wait_epoch and not gnss_reported():
                log.warning("sitl: gpsd did not report an epoch in %g s: waited for again once it reports",
                            HAND_OVER_TIMEOUT_S)
                self._gpsd_in_step = False
        if scans_taken():
            self._scans_in_step = True
        if any(type(s) is GnssSample and s.fix_type >= 2 and math.isfinite(s.time_utc_s) for s in out):
            self._gpsd_in_step = True  # gpsd reports the epochs: from the next one on, each is waited for
        return out

    def sensor_faults(self) -> dict[str, str]:
        return self.hub.sensor_faults()

    def close(self) -> None:
        try:
            self.hub.close()
            self.tree.close()
            if self.gpsd is not None:
                self.gpsd.close()
        finally:
            self.plant.close()
            if self._own_workdir:
                shutil.rmtree(self.workdir, ignore_errors=True)
