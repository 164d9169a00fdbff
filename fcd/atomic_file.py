"""Atomic file replacement: readers see the old file or the new one, never a torn mix.

Write a temporary file beside the target, fsync it, rename it over the target
(atomic on POSIX file systems), then fsync the directory so the rename itself
survives a power cut.  A write interrupted before the rename leaves the target
untouched and at most a temporary ``.<name>.<random>.tmp`` beside it, which
:func:`stale_temporaries` finds.  Used by the parameter store and the design cache.
"""

from __future__ import annotations

import contextlib
import os
import tempfile
from pathlib import Path
from typing import BinaryIO, Callable

__all__ = ["atomic_write", "atomic_write_text", "stale_temporaries"]


def atomic_write(path: Path | str, write: Callable[[BinaryIO], None]) -> None:
    """Replace ``path`` with what ``write(handle)`` writes to a binary handle."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as handle:
            write(handle)
            handle.flush()
            os.fsync(handle.fileno())
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        raise
    directory = os.open(path.parent, os.O_RDONLY)
    try:
        os.fsync(directory)
    finally:
        os.close(directory)


def atomic_write_text(path: Path | str, text: str) -> None:
    """Replace ``path`` with ``text`` (UTF-8)."""
    atomic_write(path, lambda handle: handle.write(text.encode("utf-8")))


def stale_temporaries(path: Path | str) -> list[Path]:
    """Temporaries that an interrupted write of ``path`` left beside it."""
    path = Path(path)
    return sorted(path.parent.glob(f".{path.name}.*.tmp"))
