"""The campaign's table: one CSV per campaign, a row appended, flushed and fsynced as each run arrives.

Opening an existing table keeps every complete row and drops a torn last line (a
process killed mid-write); the file is rewritten cleanly before any new row.
Rows are de-duplicated by ``run_id``: a run that arrives twice (a task retried
after its worker died) is written once.  Beside the table, ``campaign.json``
records the spec's token, so a restart with a different spec is refused rather
than mixed in.
"""

from __future__ import annotations

import csv
import io
import json
import os

__all__ = ["ResultStore", "StoreMismatch", "read_rows"]


class StoreMismatch(ValueError):
    """The output folder holds a different campaign's table."""


def read_rows(path: str, columns: list[str] | None = None) -> list[dict[str, str]]:
    """The complete rows of a campaign CSV (a torn last line is dropped)."""
    if not os.path.exists(path):
        return []
    with open(path, newline="") as handle:
        text = handle.read()
    complete = text if text.endswith("\n") else text[: text.rfind("\n") + 1]
    reader = csv.reader(io.StringIO(complete))
    header = next(reader, None)
    if header is None:
        return []
    if columns is not None and header != columns:
        raise StoreMismatch(f"{path} has columns {header}, the spec gives {columns}")
    return [dict(zip(header, fields)) for fields in reader if len(fields) == len(header)]


def _cell(value) -> str:
    if value is None:
        return ""
    if isinstance(value, float):
        return repr(value)
    return str(value)


class ResultStore:
    """Append-only, de-duplicated, crash-safe CSV of one campaign.

    Parameters
    ----------
    out_dir : str
        The campaign's folder (created).
    name : str
        The campaign's name: the table is ``<out_dir>/<name>.csv``.
    columns : list of str
        The header.
    token : str
        The spec's token; a folder holding another token raises :class:`StoreMismatch`.

    Examples
    --------
    >>> import tempfile
    >>> d = tempfile.mkdtemp()
    >>> with ResultStore(d, "demo", ["run_id", "x"], "t0") as store:
    ...     store.write({"run_id": "a", "x": 1.5}), store.write({"run_id": "a", "x": 1.5})
    (True, False)
    >>> ResultStore(d, "demo", ["run_id", "x"], "t0").done
    {'a'}
    """

    def __init__(self, out_dir: str, name: str, columns: list[str], token: str, meta: dict | None = None) -> None:
        os.makedirs(out_dir, exist_ok=True)
        self.path = os.path.join(out_dir, f"{name}.csv")
        self.columns = list(columns)
        meta_path = os.path.join(out_dir, "campaign.json")
        if os.path.exists(meta_path):
            with open(meta_path) as handle:
                recorded = json.load(handle)
            if recorded.get("token") != token or recorded.get("name") != name:
                raise StoreMismatch(f"{out_dir} holds campaign {recorded.get('name')!r} of another spec "
                                    f"(token {recorded.get('token')}, this spec's {token}); use another --out")
        else:
            with open(meta_path, "w") as handle:
                json.dump({"name": name, "token": token, "table": os.path.basename(self.path), **(meta or {})},
                          handle, indent=2, default=str)
                handle.write("\n")
        rows = read_rows(self.path, self.columns)
        self.done: set[str] = set()
        kept = []
        for row in rows:
            if row["run_id"] not in self.done:
                self.done.add(row["run_id"])
                kept.append(row)
        self.failed = sum(1 for r in kept if r.get("status") == "failed")
        # Rewrite cleanly: no torn line, no duplicate, a header.
        tmp = self.path + ".tmp"
        with open(tmp, "w", newline="") as handle:
            writer = csv.writer(handle)
            writer.writerow(self.columns)
            for row in kept:
                writer.writerow([row[c] for c in self.columns])
            handle.flush()
            os.fsync(handle.fileno())
        os.replace(tmp, self.path)
        self._handle = open(self.path, "a", newline="")
        self._writer = csv.writer(self._handle)

    def write(self, row: dict) -> bool:
        """Append ``row`` durably; False (nothing written) if its ``run_id`` is already there."""
        if row["run_id"] in self.done:
            return False
        self._writer.writerow([_cell(row.get(c)) for c in self.columns])
        self._handle.flush()
        os.fsync(self._handle.fileno())
        self.done.add(row["run_id"])
        if row.get("status") == "failed":
            self.failed += 1
        return True

    def close(self) -> None:
        """Close the table."""
        self._handle.close()

    def __enter__(self) -> "ResultStore":
        return self

    def __exit__(self, *exc) -> None:
        self.close()
