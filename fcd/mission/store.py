"""The mission, the geofence and the rally points on disk, each replaced atomically, so that they survive a restart.

The same discipline as the parameter store (:mod:`fcd.params.store`): a write
goes through :func:`fcd.atomic_file.atomic_write_text`, so a crash leaves the
old mission or the new one, never a torn file.  A store that cannot be read,
or holds a mission that no longer validates, is moved aside to
``<store>.corrupt-<UTC time>`` and reported; the daemon then starts with no
mission.  The geofence and the rally points are kept the same way, each in a
store of its own beside the mission's (:func:`list_store_path`:
``mission.fence.json`` and ``mission.rally.json`` beside ``mission.json``),
checked by their own validation (:mod:`fcd.mission.fence`); a corrupt one is
moved aside and reported the same way, and the daemon starts without it.
"""

from __future__ import annotations

import json
import os
import time
from dataclasses import asdict, fields
from pathlib import Path
from typing import Callable

from fcd.mission.items import MissionError, MissionItem, validate_mission
from fcd.atomic_file import atomic_write_text, stale_temporaries

__all__ = ["MISSION_FORMAT", "save_mission", "load_mission", "list_store_path"]

MISSION_FORMAT = "fcd-mission/2"
#: The first format, before items kept their frame and autocontinue: still read, with their defaults.
_FORMAT_1 = "fcd-mission/1"
_FIELDS = tuple(f.name for f in fields(MissionItem))
_FIELDS_1 = tuple(name for name in _FIELDS if name not in ("frame", "autocontinue"))
_INTEGERS = {"command", "frame", "autocontinue"}


def save_mission(items: list[MissionItem], path: Path | str) -> None:
    """Write ``items`` (item 0 is home) atomically."""
    document = {"format": MISSION_FORMAT,
                "items": [{**asdict(item), "command": int(item.command)} for item in items]}
    atomic_write_text(path, json.dumps(document, indent=1) + "\n")


def list_store_path(mission_path: Path | str, name: str) -> Path:
    """Where list ``name`` ('fence', 'rally') is kept beside the mission store ``mission_path``.

    Examples
    --------
    >>> list_store_path("/var/lib/fcd/mission.json", "fence").name
    'mission.fence.json'
    """
    path = Path(mission_path)
    return path.with_name(f"{path.stem}.{name}{path.suffix or '.json'}")


def load_mission(path: Path | str, validate: Callable[[list[MissionItem]], None] = validate_mission,
                 name: str = "mission") -> tuple[list[MissionItem], list[str]]:
    """The stored list and the problems found (a missing store is an empty list, no problem).

    ``validate`` checks the list (raising MissionError): the mission's by default,
    :func:`fcd.mission.fence.validate_fence` or ``validate_rally`` for the others,
    which ``name`` names in the problems.

    Examples
    --------
    >>> import tempfile, pathlib
    >>> store = pathlib.Path(tempfile.mkdtemp()) / "mission.json"
    >>> save_mission([MissionItem(16), MissionItem(22, alt_rel_m=5.0)], store)
    >>> items, problems = load_mission(store)
    >>> items[1].alt_rel_m, problems
    (5.0, [])
    """
    path = Path(path)
    try:
        for stale in stale_temporaries(path):  # a write that a crash interrupted
            stale.unlink(missing_ok=True)
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        return [], []
    except OSError as error:  # not a directory, permission denied: say so and start empty
        return [], [f"{name} store {path} cannot be read ({error.strerror or error}); starting empty"]
    try:
        document = json.loads(text)
        if not isinstance(document, dict) or document.get("format") not in (MISSION_FORMAT, _FORMAT_1) \
                or not isinstance(document.get("items"), list):
            raise ValueError(f"not an {MISSION_FORMAT} document")
        names = _FIELDS if document["format"] == MISSION_FORMAT else _FIELDS_1
        items = []
        for entry in document["items"]:
            if not isinstance(entry, dict) or set(entry) != set(names):
                raise ValueError("an item does not have the fields " + ", ".join(names))
            if not all(_is_number(entry[name]) or (name == "frame" and entry[name] is None) for name in names):
                raise ValueError("an item has a field that is not a number")
            items.append(MissionItem(**{name: (entry[name] if entry[name] is None else
                                               int(entry[name]) if name in _INTEGERS else
                                               float(entry[name])) for name in names}))
        validate(items)
    except (ValueError, MissionError) as error:  # json.JSONDecodeError is a ValueError
        aside = path.with_name(f"{path.name}.corrupt-{time.strftime('%Y%m%dT%H%M%SZ', time.gmtime())}")
        os.replace(path, aside)
        return [], [f"{name} store {path.name} is unreadable ({error}); moved to {aside.name}, starting empty"]
    return items, []


def _is_number(value) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool)
