"""An on-disk cache of controller designs, keyed by a hash of everything they depend on.

The key hashes the mode, the controller kind, every physical parameter a design
depends on (fields marked ``design_input = False`` are left out), the
weights, the sample time, :data:`DESIGN_VERSION`, the source of the design code
itself (:data:`DESIGN_SOURCES`) and the versions of the numerical libraries, so a
change to any of them is a miss.  Entries are written atomically
(temporary file in the same folder, fsync, rename, fsync of the folder): a crash
leaves either the old entry, the new one, or none, never a torn one, and a failed
design writes nothing.  An unreadable entry is treated as a miss and replaced.

The folder is ``$FCD_CACHE_DIR``, else ``$XDG_CACHE_HOME/fcd/designs``, else
``~/.cache/fcd/designs``.
"""

from __future__ import annotations

import dataclasses
import functools
import hashlib
import importlib.metadata
import importlib.util
import json
import os
import zipfile
from pathlib import Path
from typing import Callable

import numpy as np
import scipy

from fcd.atomic_file import atomic_write
from fcd.control.design import ControllerDesign

__all__ = ["DESIGN_VERSION", "cache_dir", "design_key", "cached_entry", "cached_design"]

#: Bump when a change to the design code changes its results.
DESIGN_VERSION = 4


def cache_dir() -> Path:
    """The cache folder (created on first write)."""
    if os.environ.get("FCD_CACHE_DIR"):
        return Path(os.environ["FCD_CACHE_DIR"])
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return Path(base) / "fcd" / "designs"


def _plain(value):
    if dataclasses.is_dataclass(value):
        # Fields marked design_input = False (the CG offset, which only the plant sees) do not
        # decide a design: leaving them out keeps the keys, and the cache, of designs made before them.
        return {f.name: _plain(getattr(value, f.name)) for f in dataclasses.fields(value)
                if f.metadata.get("design_input", True)}
    if isinstance(value, dict):
        return {str(k): _plain(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_plain(v) for v in value]
    if isinstance(value, float):
        return repr(value)  # exact
    return value


#: The modules whose code decides a design's result.
DESIGN_SOURCES = ("fcd.control.design", "fcd.control.lqi", "fcd.control.hinf", "fcd.control.hinf_synthesis",
                  "fcd.control.hinf_mixed_sensitivity", "fcd.control.hinf_two_dof", "fcd.models.reduced",
                  "fcd.models.linearization", "fcd.models.state", "fcd.models.rigid_body")


@functools.lru_cache(maxsize=1)
def _source_digest() -> str:
    digest = hashlib.sha256()
    for name in DESIGN_SOURCES:
        digest.update(Path(importlib.util.find_spec(name).origin).read_bytes())
    return digest.hexdigest()


def design_key(**inputs) -> str:
    """SHA-256 over the canonical JSON of the design's inputs, the design code and the library versions."""
    document = {
        "inputs": _plain(inputs),
        "design_version": DESIGN_VERSION,
        "design_sources": _source_digest(),
        # python-control's version from its metadata: the daemon computes keys without importing it.
        "libraries": {"control": importlib.metadata.version("control"), "numpy": np.__version__,
                      "scipy": scipy.__version__},
    }
    return hashlib.sha256(json.dumps(document, sort_keys=True).encode()).hexdigest()


def _load(path: Path) -> ControllerDesign | None:
    try:
        with np.load(path, allow_pickle=False) as data:
            meta = json.loads(str(data["meta"]))
            return ControllerDesign(
                mode=meta["mode"], controller=meta["controller"],
                a_c=data["a_c"], b_c=data["b_c"], c_c=data["c_c"], d_c=data["d_c"], f_c=data["f_c"],
                integration_band=data["integration_band"], reference_lead_s=data["reference_lead_s"],
                sample_time_s=meta["sample_time_s"], state_names=tuple(meta["state_names"]),
                output_names=tuple(meta["output_names"]), report=meta["report"])
    except (OSError, KeyError, ValueError, zipfile.BadZipFile, json.JSONDecodeError):
        return None


def _store(path: Path, design: ControllerDesign) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    meta = {
        "mode": design.mode, "controller": design.controller, "sample_time_s": design.sample_time_s,
        "state_names": list(design.state_names), "output_names": list(design.output_names),
        "report": design.report,
    }
    atomic_write(path, lambda handle: np.savez(handle, meta=np.array(json.dumps(meta)), **design.arrays()))


def cached_entry(key: str) -> ControllerDesign | None:
    """The design the cache holds for ``key``; None when it holds none (or an unreadable one)."""
    path = cache_dir() / f"{key}.npz"
    return _load(path) if path.exists() else None


def cached_design(key: str, compute: Callable[[], ControllerDesign], use_cache: bool = True) -> tuple[ControllerDesign, bool]:
    """The design for ``key`` from the cache, or computed (and stored) by ``compute``.

    Returns the design and whether it came from the cache.  ``compute`` raising
    (a failed design) propagates and stores nothing.
    """
    design = cached_entry(key) if use_cache else None
    if design is not None:
        return design, True
    design = compute()
    if use_cache:
        _store(cache_dir() / f"{key}.npz", design)
    return design, False
