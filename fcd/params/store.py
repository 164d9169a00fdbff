"""The parameter store on disk, replaced atomically.

Only values that differ from their defaults are written, so a new release's
better default reaches every vehicle that never changed it.  A write goes to a
temporary file, renamed over the store and fsynced (:mod:`fcd.atomic_file`): a
crash or a power loss leaves either the old store or the new one, never a torn
file (and at most a temporary file, removed at the next load).  A store that
cannot be read (bad JSON, wrong shape, a value out of range) is moved aside to
``<store>.corrupt-<UTC time>`` and reported; the daemon then flies on the
defaults, and a value that is merely out of range or unknown is reported and
skipped on its own.
"""

from __future__ import annotations

import json
import os
import time
from dataclasses import dataclass, field
from pathlib import Path

from fcd.atomic_file import atomic_write_text, stale_temporaries
from fcd.errors import ParameterError
from fcd.params.registry import ParameterSet

__all__ = ["LoadReport", "load_parameters", "save_parameters", "STORE_FORMAT"]

STORE_FORMAT = "fcd-parameters/1"


@dataclass
class LoadReport:
    """What :func:`load_parameters` found.

    Attributes
    ----------
    loaded : int
        Values taken from the store.
    problems : list of str
        One line per value skipped or per store rejected.
    moved_aside_to : Path or None
        Where an unreadable store went.
    """

    loaded: int = 0
    problems: list[str] = field(default_factory=list)
    moved_aside_to: Path | None = None


def save_parameters(params: ParameterSet, path: Path | str) -> None:
    """Write the values that differ from their defaults, atomically."""
    document = {"format": STORE_FORMAT, "values": params.changed_from_defaults()}
    atomic_write_text(path, json.dumps(document, indent=1, sort_keys=True) + "\n")


def load_parameters(path: Path | str, params: ParameterSet) -> LoadReport:
    """Read the store at ``path`` into ``params``; a missing store is not a problem.

    Examples
    --------
    >>> import tempfile, pathlib
    >>> store = pathlib.Path(tempfile.mkdtemp()) / "params.json"
    >>> from fcd.parameter_table import vehicle_parameters
    >>> p = vehicle_parameters(); _ = p.set("RTL_ALT", 30.0); save_parameters(p, store)
    >>> fresh = vehicle_parameters(); load_parameters(store, fresh).loaded, fresh["RTL_ALT"]
    (1, 30.0)
    """
    path = Path(path)
    report = LoadReport()
    try:
        for stale in stale_temporaries(path):  # a write that a crash interrupted
            stale.unlink(missing_ok=True)
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        return report
    except OSError as error:  # not a directory, permission denied: say so and fly the defaults
        report.problems.append(f"parameter store {path} cannot be read ({error.strerror or error}); using defaults")
        return report
    try:
        document = json.loads(text)
        if not isinstance(document, dict) or document.get("format") != STORE_FORMAT \
                or not isinstance(document.get("values"), dict):
            raise ValueError(f"not an {STORE_FORMAT} document")
    except ValueError as error:  # json.JSONDecodeError is a ValueError
        aside = path.with_name(f"{path.name}.corrupt-{time.strftime('%Y%m%dT%H%M%SZ', time.gmtime())}")
        os.replace(path, aside)
        report.moved_aside_to = aside
        report.problems.append(f"parameter store {path.name} is unreadable ({error}); moved to {aside.name}, "
                               f"using defaults")
        return report
    for name, value in document["values"].items():
        try:
            params.set(name, value)
            report.loaded += 1
        except ParameterError as error:
            report.problems.append(f"parameter store: {error}; default kept")
    return report
