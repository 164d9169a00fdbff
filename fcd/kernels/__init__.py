"""How the compiled kernels run: numba's JIT, or one module numba compiled ahead of time.

Every kernel is written once, in numba's subset of Python, under :func:`kernel`.
``@kernel("signature")`` marks an entry point (called from Python, with the
one signature its callers use, in numba's notation); a bare ``@kernel`` (or
``@kernel(inline="always")``) marks a callee, only ever called from compiled code.

The mode comes from ``FCD_KERNELS``:

``auto`` (the default)
    The ahead-of-time module if one is built for exactly these kernel sources,
    this numpy and Python and this platform (:func:`digest`); numba's JIT
    otherwise, where numba is installed (the ``jit`` extra), or
    :class:`KernelsUnavailable` where it is not.
``jit``
    numba's dispatchers with ``cache=True``, compiled on first call.
``aot``
    The ahead-of-time module, or :class:`KernelsUnavailable` at the first import
    of a kernel module.

A vehicle's install has no numba: the module, once built, needs only numpy, and
its build (:mod:`fcd.kernels.build`) fetches numba into a temporary folder when
the environment lacks it.

The ahead-of-time module's functions take what their declared types allow and
do not check it: an array of the wrong layout or dtype would be read as the
declared one.  ``FCD_KERNELS_CHECK=1`` (the test suite sets it) wraps each entry
point in a check of every argument against its declaration, which refuses such a
call with a :class:`TypeError`; flights run without it (a microsecond or more a
call).  ``tests/test_kernels.py`` proves that a flight passes exactly the declared
types.

With the ahead-of-time module, importing a kernel module imports neither numba
nor llvmlite (their LLVM alone maps about 110 MB): entry points are the
extension's functions and callees stay plain Python functions.  The module is
built by ``python -m fcd.kernels build`` (numba.pycc: a C compiler and Python's
headers) into ``<digest>/`` of a kernels folder: ``$FCD_KERNELS_DIR`` if set,
else the first of ``<sys.prefix>/share/fcd/kernels`` (an install's, written by
``make``) and ``$XDG_CACHE_HOME/fcd/kernels`` (the user's, written on demand by
``fcd run``, :func:`ensure_built`) that holds it.
"""

from __future__ import annotations

import functools
import hashlib
import importlib.machinery
import importlib.metadata
import importlib.util
import logging
import os
import platform
import re
import subprocess
import sys
import sysconfig
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

__all__ = ["MODES", "KERNEL_MODULES", "EXTENSION", "BUILD_TIMEOUT_S", "KernelsUnavailable", "Entry", "kernel",
           "requested_mode", "numba_installed", "mode", "entries", "digest", "kernel_dirs", "built_module",
           "ensure_built"]

MODES = ("auto", "jit", "aot")
#: Every module that defines kernels, callees before their callers.  The SITL plant's and
#: sensors' are here too: a SITL flight runs them, and the build only names them.
KERNEL_MODULES = ("fcd.models.rigid_body", "fcd.models.thrust", "fcd.estimation.measurements",
                  "fcd.estimation.kalman_kernels", "fcd.estimation.ahrs", "fcd.control.runtime", "fcd.mixing.mixer",
                  "sitl.plant.dynamics", "sitl.sensors.suite")
#: The extension module's name (its file: this plus the interpreter's extension suffix).
EXTENSION = "_fcd_kernels"
#: Longest a build may take when ``fcd run`` starts one [s].
BUILD_TIMEOUT_S = 900.0


class KernelsUnavailable(RuntimeError):
    """``FCD_KERNELS`` is not a mode, or no module is built and ``aot`` was asked for or numba is missing."""


@dataclass(frozen=True)
class Entry:
    """An entry point: where it is defined, its declared signature, and what runs it in this process."""

    module: str
    name: str
    signature: str
    function: Callable

    @property
    def symbol(self) -> str:
        """Its name in the ahead-of-time module."""
        return f"{self.module.replace('.', '_')}__{self.name}"


_entries: list[Entry] = []
_resolved: dict = {}


def requested_mode() -> str:
    """``FCD_KERNELS``'s mode (default ``'auto'``); :class:`KernelsUnavailable` if it names none."""
    requested = os.environ.get("FCD_KERNELS", "auto") or "auto"
    if requested not in MODES:
        raise KernelsUnavailable(f"FCD_KERNELS={requested!r}: expected one of {', '.join(MODES)}")
    return requested


def _source_path(module: str) -> Path:
    """The source file of ``module``, found without importing it (or its package)."""
    top, *rest = module.split(".")
    spec = importlib.util.find_spec(top)
    return Path(next(iter(spec.submodule_search_locations))).joinpath(*rest[:-1], rest[-1] + ".py")


def digest() -> str:
    """What an ahead-of-time module must be built from to be used: a hex digest.

    It hashes the kernel modules' and this package's sources, numpy's version,
    Python's version and ABI, and the platform.  Not numba's: the module does not
    use numba once built, and the vehicle that flies it has none.
    """
    h = hashlib.sha256()
    here = Path(__file__).parent
    for path in [*(_source_path(m) for m in KERNEL_MODULES), here / "__init__.py", here / "build.py"]:
        h.update(path.name.encode() + b"\0" + path.read_bytes() + b"\0")
    h.update(f"numpy={importlib.metadata.version('numpy')}\0".encode())
    h.update(f"{sys.version}\0{sys.implementation.cache_tag}\0{sysconfig.get_config_var('EXT_SUFFIX')}\0"
             f"{sysconfig.get_platform()}\0{platform.machine()}".encode())
    return h.hexdigest()[:20]


def kernel_dirs() -> list[Path]:
    """The kernels folders searched, in order (module docstring)."""
    if os.environ.get("FCD_KERNELS_DIR"):
        return [Path(os.environ["FCD_KERNELS_DIR"])]
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return [Path(sys.prefix) / "share" / "fcd" / "kernels", Path(base) / "fcd" / "kernels"]


def built_module(key: str | None = None) -> Path | None:
    """The ahead-of-time module's file built for ``key`` (default :func:`digest`), or None."""
    key = key or digest()
    name = EXTENSION + sysconfig.get_config_var("EXT_SUFFIX")
    for folder in kernel_dirs():
        if (folder / key / name).is_file():
            return folder / key / name
    return None


def _load(path: Path):
    loader = importlib.machinery.ExtensionFileLoader(EXTENSION, str(path))
    spec = importlib.util.spec_from_file_location(EXTENSION, path, loader=loader)
    module = importlib.util.module_from_spec(spec)
    loader.exec_module(module)
    return module


def numba_installed() -> bool:
    """Whether numba can be imported here (found without importing it)."""
    return importlib.util.find_spec("numba") is not None


def _resolve() -> dict:
    """Decide the mode, once per process, at the first kernel defined."""
    if not _resolved:
        requested = requested_mode()
        path = None if requested == "jit" else built_module()
        if requested == "jit" and not numba_installed():
            raise KernelsUnavailable("FCD_KERNELS=jit: numba is not installed (pip install 'fcd[jit]')")
        if path is None and (requested == "aot" or not numba_installed()):
            unbuilt = f"no ahead-of-time kernels built for this source (digest {digest()})"
            build = "build them with: python -m fcd.kernels build"
            raise KernelsUnavailable(f"FCD_KERNELS=aot: {unbuilt}; {build}" if requested == "aot"
                                     else f"{unbuilt}, and no numba for the JIT; {build}")
        _resolved.update(mode="aot" if path else "jit", module=_load(path) if path else None, path=path)
    return _resolved


def mode() -> str:
    """The mode this process runs its kernels in: ``'aot'`` or ``'jit'``."""
    return _resolve()["mode"]


def entries() -> list[Entry]:
    """The entry points defined so far (every one, once :data:`KERNEL_MODULES` are imported)."""
    return list(_entries)


#: The argument types the check knows: numba's notation for the scalars and C-contiguous arrays entries take.
_ARGUMENT = re.compile(r"^(f8|i8|b1)(\[(?::, )*::1\])?$")


def _parameters(signature: str) -> list[str]:
    """The parameter types of ``"ret(a, b, ...)"``, as written."""
    depth = 0
    for start in range(len(signature) - 1, -1, -1):
        depth += {")": 1, "(": -1}.get(signature[start], 0)
        if depth == 0:
            break
    parameters, depth, current = [], 0, ""
    for char in signature[start + 1:-1]:
        depth += {"[": 1, "(": 1, "]": -1, ")": -1}.get(char, 0)
        if char == "," and depth == 0:
            parameters.append(current.strip())
            current = ""
        else:
            current += char
    return parameters + ([current.strip()] if current.strip() else [])


def _checked(compiled: Callable, entry: Entry) -> Callable:
    """``compiled`` behind a check of every argument against ``entry``'s declared signature."""
    import numpy as np

    scalars = {"f8": (float, int, np.floating, np.integer), "i8": (int, np.integer), "b1": (bool, np.bool_)}
    dtypes = {"f8": np.dtype(np.float64), "i8": np.dtype(np.int64)}
    declared = _parameters(entry.signature)
    specs = []
    for text in declared:
        match = _ARGUMENT.match(text)
        if match is None:
            raise ValueError(f"{entry.module}.{entry.name}: cannot check an argument declared {text!r}")
        specs.append((match.group(1), text.count(",") + 1 if match.group(2) else 0))

    def checked(*args):
        if len(args) != len(specs):
            raise TypeError(f"{entry.module}.{entry.name}: {len(args)} arguments, declared {len(specs)}")
        for i, (value, (kind, ndim)) in enumerate(zip(args, specs)):
            if ndim:
                ok = (isinstance(value, np.ndarray) and value.dtype == dtypes[kind] and value.ndim == ndim
                      and value.flags.c_contiguous and value.flags.writeable)
            else:
                ok = isinstance(value, scalars[kind])
            if not ok:
                got = (f"{value.dtype}[{value.ndim}d, {'C' if value.flags.c_contiguous else 'strided'}"
                       f"{'' if value.flags.writeable else ', read-only'}]" if isinstance(value, np.ndarray)
                       else type(value).__name__)
                raise TypeError(f"{entry.module}.{entry.name}: argument {i + 1} is {got}, declared {declared[i]}")
        return compiled(*args)

    return functools.update_wrapper(checked, entry.function)  # the kernel's name, docstring and parameters


def _define(function: Callable, signature: str | None, options: dict):
    resolved = _resolve()
    if resolved["mode"] == "aot":
        compiled = function
        if signature is not None:
            entry = Entry(function.__module__, function.__name__, signature, function)
            compiled = getattr(resolved["module"], entry.symbol)
            if os.environ.get("FCD_KERNELS_CHECK", "") not in ("", "0"):
                compiled = _checked(compiled, entry)
    else:
        from numba import njit

        compiled = njit(cache=True, **options)(function)
    if signature is not None:
        _entries.append(Entry(function.__module__, function.__name__, signature, compiled))
    return compiled


def kernel(signature=None, **options):
    """Mark a kernel: ``@kernel`` a callee, ``@kernel("signature")`` an entry point (module docstring).

    Parameters
    ----------
    signature : str, optional
        The entry point's signature in numba's notation, return type included,
        e.g. ``"void(i8, f8[::1])"``: exactly the types its callers pass (a
        C-contiguous float64 vector is ``f8[::1]``, a matrix ``f8[:, ::1]``).
    **options
        numba options for the JIT (``inline="always"``); the ahead-of-time
        module was compiled with the same ones.
    """
    if callable(signature):
        return _define(signature, None, options)
    return lambda function: _define(function, signature, options)


def _build_failure(completed: subprocess.CompletedProcess) -> str:
    lines = [line for line in (completed.stderr or "").strip().splitlines() if line.strip()]
    return lines[-1].removeprefix("fcd.kernels build: ") if lines else f"exit status {completed.returncode}"


def ensure_built(before_build: Callable[[], None] | None = None) -> tuple[int, str] | None:
    """In ``auto`` mode, build the ahead-of-time module if it is missing, in a short-lived process.

    Call it before any kernel module is imported.  Where numba is installed, a
    build that fails (no C compiler, no Python headers) leaves the kernels to
    numba's JIT.  Where it is not (a vehicle's install), nothing is built here
    (the daemon installs no packages): :class:`KernelsUnavailable` names the
    build command, as it does for ``aot`` without a module or an unknown mode.

    Parameters
    ----------
    before_build : callable, optional
        Called when a build starts (the daemon extends systemd's start timeout).

    Returns
    -------
    tuple of (int, str) or None
        What to log about it, as (logging level, message); None when nothing was to be done.
    """
    requested = requested_mode()
    if requested != "jit" and built_module() is not None:
        return None
    if requested == "aot" or not numba_installed():
        _resolve()  # raises, naming the build command or the jit extra
    if requested == "jit":
        return None
    if before_build is not None:
        before_build()
    started = time.monotonic()
    try:
        completed = subprocess.run([sys.executable, "-m", "fcd.kernels", "build"], capture_output=True, text=True,
                                   timeout=BUILD_TIMEOUT_S)
        failure = None if completed.returncode == 0 else _build_failure(completed)
    except (OSError, subprocess.TimeoutExpired) as error:
        failure = str(error)
    if failure is None and built_module() is not None:
        return logging.INFO, f"kernels: built the ahead-of-time module in {time.monotonic() - started:.1f} s"
    return logging.WARNING, f"kernels: no ahead-of-time module ({failure or 'not found'}): flying with numba's JIT"
