"""The hand-over between a source's reader (a thread, the MAVLink I/O loop) and the control period.

A bounded deque: the reader appends, :meth:`SampleQueue.drain` in the period takes
everything; both are single deque operations, atomic in CPython, so no lock is
held by either side.  A queue nobody drains keeps the newest ``max_samples`` and
counts the rest in :attr:`SampleQueue.dropped`.
"""

from __future__ import annotations

from collections import deque

__all__ = ["SampleQueue"]


class SampleQueue:
    """Samples handed from a reader to the control period, oldest first.

    Parameters
    ----------
    max_samples : int
        How many are kept for the next drain, >= 1.

    Examples
    --------
    >>> q = SampleQueue(2)
    >>> q.put([1, 2, 3]); q.drain(), q.dropped
    ([2, 3], 1)
    >>> q.drain()
    []
    """

    def __init__(self, max_samples: int) -> None:
        if max_samples < 1:
            raise ValueError(f"max_samples {max_samples!r}: >= 1")
        self.max_samples = max_samples
        self.dropped = 0
        self._deque: deque = deque()

    def put(self, samples) -> None:
        """Append ``samples`` (the reader's side)."""
        queue = self._deque
        for sample in samples:
            if len(queue) >= self.max_samples:
                queue.popleft()
                self.dropped += 1
            queue.append(sample)

    def drain(self) -> list:
        """Everything queued, oldest first (the period's side; never blocks)."""
        queue = self._deque
        out = []
        while queue:
            out.append(queue.popleft())
        return out
