"""fcd's optional parts (pyproject's extras) and the refusal of a command whose part is not installed.

``pip install fcd`` is the flight controller alone; the ground station
(``gcs``, checked by ``gcs-tui`` itself, which imports nothing of fcd), the
figures (``plot``: python-control installs matplotlib anyway, so nothing here checks
it) and the campaign engine are extras.  A command that needs one says
which, in one line, instead of failing with an ImportError.
"""

from __future__ import annotations

import importlib.util

__all__ = ["EXTRAS", "MissingExtra", "require"]

#: Extra -> the modules it installs (pyproject.toml names the packages).
EXTRAS: dict[str, tuple[str, ...]] = {
    "campaign": ("dask", "distributed"),
}


class MissingExtra(RuntimeError):
    """A command needs an extra that is not installed; the message says how to install it."""


def require(extra: str, what: str) -> None:
    """Raise :class:`MissingExtra` when a module of ``extra`` is missing; ``what`` names who needs it.

    Examples
    --------
    >>> require("campaign", "fcd campaign")  # dask and distributed are installed here
    """
    missing = [name for name in EXTRAS[extra] if importlib.util.find_spec(name) is None]
    if missing:
        raise MissingExtra(f"{what} needs fcd's {extra!r} extra ({', '.join(missing)} is not installed): "
                           f"pip install 'fcd[{extra}]'")
