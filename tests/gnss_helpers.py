"""What the GNSS source tests share: waiting on a running source, a clock that moves only when told, a
re-pluggable pty."""

import os
import time

__all__ = ["wait_status", "SteppedClock", "Receiver"]


def wait_status(source, condition, timeout_s: float, clock=time.monotonic):
    """Poll ``source`` until ``condition(status)``; (that status, every sample polled meanwhile).

    The status is taken before the poll: a source counts a sample in its status only once it is
    queued, so the samples returned include every one the status counted.  ``clock`` gives the
    statuses' ``now_s``: the clock the source stamps its samples with.
    """
    deadline = time.monotonic() + timeout_s
    samples = []
    while time.monotonic() < deadline:
        status = source.status(clock())
        samples += source.poll(clock())
        if condition(status):
            return status, samples
        time.sleep(0.02)
    raise AssertionError(f"timed out after {timeout_s} s; last status {source.status(clock())}")


class SteppedClock:
    """A clock that stands still until a test sets :attr:`t_s`: a source stamps what arrives with it, and its
    statuses are judged at instants the test names, so no stall of the test machine moves either.

    Examples
    --------
    >>> clock = SteppedClock(100.0)
    >>> clock(), clock()
    (100.0, 100.0)
    """

    def __init__(self, t_s: float = 100.0) -> None:
        self.t_s = t_s

    def __call__(self) -> float:
        return self.t_s


class Receiver:
    """A serial receiver on a pty, behind a stable link like /dev/serial/by-id: unplug and plug again.

    Parameters
    ----------
    link : Path
        The path the source opens; it points at the current pty's slave.
    """

    def __init__(self, link) -> None:
        self.link = link
        self._fds: tuple[int, int] | None = None
        self.plug()

    def plug(self) -> None:
        master, slave = os.openpty()
        self._fds = (master, slave)
        temporary = self.link.with_name(self.link.name + ".new")
        os.symlink(os.ttyname(slave), temporary)
        os.replace(temporary, self.link)

    def read(self, size: int, timeout_s: float) -> bytes:
        """What the source wrote to the receiver: ``size`` bytes, or fewer after ``timeout_s``."""
        import select

        data = b""
        deadline = time.monotonic() + timeout_s
        while len(data) < size and time.monotonic() < deadline:
            if select.select([self._fds[0]], [], [], 0.05)[0]:
                data += os.read(self._fds[0], size - len(data))
        return data

    def write(self, data: bytes) -> None:
        view = memoryview(data)
        while view:
            view = view[os.write(self._fds[0], view):]

    def unplug(self) -> None:
        for fd in self._fds or ():
            os.close(fd)
        self._fds = None
