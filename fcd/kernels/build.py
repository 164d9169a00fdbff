"""Build the ahead-of-time kernels module: every entry point, compiled by numba.pycc.

The kernel modules are imported with numba's JIT (their callees are then numba
dispatchers, which pycc compiles into each entry that calls them), every entry
point is exported with its declared signature, and the module is written into a
temporary folder beside its destination and renamed into place: a reader sees
the whole module or none.  A lock file serializes builds of one kernels folder.

An environment without numba (a vehicle's: numba and its LLVM take over 200 MB)
gets it for the build alone: pip installs it into a temporary folder, removed
once the module is written (:func:`fetch_numba`).
"""

from __future__ import annotations

import fcntl
import importlib
import importlib.metadata
import os
import shutil
import subprocess
import sys
import sysconfig
import tempfile
from pathlib import Path

from fcd import kernels

__all__ = ["KEEP_BUILDS", "FETCH_TIMEOUT_S", "BuildError", "destination", "fetch_numba", "build"]

#: Builds kept in a kernels folder, the newest (one per source version, numpy and Python).
KEEP_BUILDS = 3
#: Longest pip may take to fetch numba for a build [s].
FETCH_TIMEOUT_S = 600.0


class BuildError(RuntimeError):
    """The module cannot be built here; the message is the one-line reason."""


def _writable(folder: Path) -> bool:
    while not folder.exists():
        folder = folder.parent
    return os.access(folder, os.W_OK)


def destination() -> Path:
    """Where a build writes by default: the first writable of :func:`fcd.kernels.kernel_dirs`."""
    for folder in kernels.kernel_dirs():
        if _writable(folder):
            return folder
    raise BuildError(f"no writable kernels folder among {', '.join(map(str, kernels.kernel_dirs()))}")


def _check_toolchain() -> None:
    compiler = (sysconfig.get_config_var("CC") or "cc").split()[0]
    if shutil.which(compiler) is None:
        raise BuildError(f"no C compiler ({compiler!r} is not on PATH; Debian: apt-get install gcc)")
    headers = Path(sysconfig.get_paths()["include"]) / "Python.h"
    if not headers.is_file():
        raise BuildError(f"no Python headers ({headers} is missing; Debian: apt-get install python3-dev)")


def fetch_numba() -> Path:
    """numba for this process's build alone: pip installs it into a temporary folder put first on ``sys.path``.

    pip resolves it against this environment's numpy (its version pinned, and a
    ``PIP_CONSTRAINT`` file honoured as pip always does); the numpy copy pip
    brings along is removed, so numba compiles against this environment's own.

    Returns
    -------
    Path
        The folder; the caller removes it when the build is done.

    Raises
    ------
    BuildError
        pip is missing, the package index unreachable, or no numba supports this numpy.
    """
    folder = Path(tempfile.mkdtemp(prefix="fcd-kernels-numba-"))
    command = [sys.executable, "-m", "pip", "install", "--quiet", "--disable-pip-version-check",
               "--no-warn-script-location", "--target", str(folder), "numba",
               f"numpy=={importlib.metadata.version('numpy')}"]
    try:
        completed = subprocess.run(command, capture_output=True, text=True, timeout=FETCH_TIMEOUT_S)
        lines = [line for line in completed.stderr.splitlines() if line.strip()]
        failure = None if completed.returncode == 0 else (lines[-1] if lines else f"exit status {completed.returncode}")
    except (OSError, subprocess.TimeoutExpired) as error:
        failure = str(error)
    if failure is not None:
        shutil.rmtree(folder, ignore_errors=True)
        raise BuildError(f"numba is not installed here and pip could not fetch it for the build: {failure}")
    for numpy in folder.glob("numpy*"):
        shutil.rmtree(numpy) if numpy.is_dir() else numpy.unlink()
    sys.path.insert(0, str(folder))
    importlib.invalidate_caches()
    return folder


def _prune(root: Path) -> None:
    builds = sorted((p for p in root.iterdir() if p.is_dir() and not p.name.startswith(".")),
                    key=lambda p: p.stat().st_mtime, reverse=True)
    for old in builds[KEEP_BUILDS:]:
        shutil.rmtree(old, ignore_errors=True)


def build(into: Path | None = None) -> Path:
    """Build the module for this source (:func:`fcd.kernels.digest`) unless it is there; its path.

    Parameters
    ----------
    into : Path, optional
        The kernels folder to write into; default :func:`destination`.

    Raises
    ------
    BuildError
        No C compiler, no Python headers, no writable folder, no numba to be
        had (:func:`fetch_numba`), or this process already runs the kernels
        ahead of time (build in a fresh one).
    """
    os.environ["FCD_KERNELS"] = "jit"  # before any kernel module defines its kernels
    key = kernels.digest()
    root = Path(into) if into is not None else destination()
    name = kernels.EXTENSION + sysconfig.get_config_var("EXT_SUFFIX")
    if (root / key / name).is_file():
        return root / key / name
    _check_toolchain()
    fetched = None if kernels.numba_installed() else fetch_numba()
    try:
        return _compile(root, key, name)
    finally:
        if fetched is not None:
            sys.path.remove(str(fetched))
            shutil.rmtree(fetched, ignore_errors=True)


def _compile(root: Path, key: str, name: str) -> Path:
    if kernels.mode() != "jit":
        raise BuildError("this process already runs ahead-of-time kernels: build in a fresh process")
    root.mkdir(parents=True, exist_ok=True)
    with open(root / ".lock", "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)  # another build of this folder finishes first
        if (root / key / name).is_file():
            return root / key / name
        for stale in root.glob(".*-*"):  # a build killed midway (none runs: this one holds the lock)
            shutil.rmtree(stale, ignore_errors=True)
        for module in kernels.KERNEL_MODULES:
            importlib.import_module(module)
        from numba.pycc import CC

        staging = Path(tempfile.mkdtemp(prefix=f".{key}-", dir=root))
        try:
            cc = CC(kernels.EXTENSION, source_module=sys.modules[__name__])
            cc.output_dir = str(staging)
            for entry in kernels.entries():
                cc.export(entry.symbol, entry.signature)(entry.function.py_func)
            cc.compile()
            os.chmod(staging, 0o755)  # mkdtemp's 0700 would hide an install's build from the service's user
            os.rename(staging, root / key)
        finally:
            shutil.rmtree(staging, ignore_errors=True)
        _prune(root)
    return root / key / name
