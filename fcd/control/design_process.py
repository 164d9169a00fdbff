"""Controller designs in a short-lived process of their own.

The daemon asks for its designs through :func:`design_isolated`: what the cache
holds is read with numpy alone (:func:`fcd.control.designer.cached_designs`);
what it lacks is designed here,
in ``python -m fcd.control.design_process``, which imports python-control,
slycot, scipy.signal (and, through python-control, matplotlib), designs, stores
each result in the cache, hands the designs back and exits.  The flight
controller's process never holds those libraries, and a design that crashes or
exhausts memory takes down the design process, not the vehicle.  Where no
process can be started (the interpreter cannot be executed, no process slots)
the designs are made here after all, with a warning: a vehicle is never left
without its controllers for the sake of memory.

The protocol is the pickle of ``(requests, use_cache)`` on the child's standard
input and the pickle of its designs, or of the exception that stopped it, on the
descriptor that was its standard output (the child points its own standard
output at standard error first, so that nothing a library prints can corrupt
the answer).  Both ends are this package at the same version: the pickles never
cross a trust boundary.
"""

from __future__ import annotations

import logging
import os
import pickle
import subprocess
import sys
from typing import Sequence

from fcd.control.design import ControllerDesign, DesignError
from fcd.control.designer import DesignRequest, cached_designs, design_controllers

__all__ = ["DESIGN_PROCESS_TIMEOUT_S", "design_isolated", "design_in_process", "main"]

log = logging.getLogger(__name__)

#: The longest a design process may take before it is killed and the designs refused [s]
#: (the six tuned designs take about 10 s on this project's 2-core machine, cold).
DESIGN_PROCESS_TIMEOUT_S = 600.0


def design_isolated(requests: Sequence[DesignRequest], use_cache: bool = True) -> list[ControllerDesign]:
    """Every request's design, in order: from the cache, or made in one child process (:func:`design_in_process`).

    Raises
    ------
    fcd.errors.ParameterError, fcd.control.design.DesignError
        As :func:`fcd.control.designer.design_controller`, for the first request that fails.
    """
    found = cached_designs(requests, use_cache)
    designed = iter(design_in_process([r for r, d in zip(requests, found) if d is None], use_cache))
    return [next(designed) if d is None else d for d in found]


def design_in_process(requests: Sequence[DesignRequest], use_cache: bool = True) -> list[ControllerDesign]:
    """The designs of ``requests``, made in a child process.

    Raises
    ------
    fcd.errors.ParameterError, fcd.control.design.DesignError
        The first request's failure, as the child raised it; a child that dies, or
        runs past :data:`DESIGN_PROCESS_TIMEOUT_S`, is a ``DesignError`` naming its
        exit status and the last line it wrote.  A child that cannot be started is
        no error: the designs are made in this process.
    """
    if not requests:
        return []
    first = requests[0]
    try:
        done = subprocess.run([sys.executable, "-m", "fcd.control.design_process"],
                              input=pickle.dumps((list(requests), use_cache)), capture_output=True,
                              timeout=DESIGN_PROCESS_TIMEOUT_S, check=False)
    except subprocess.TimeoutExpired:
        raise DesignError(first.mode, first.controller,
                          f"the design process ran past {DESIGN_PROCESS_TIMEOUT_S:g} s") from None
    except OSError as error:
        log.warning("the design process did not start (%s): designing in this process", error)
        return design_controllers(requests, use_cache)
    lines = done.stderr.decode(errors="replace").strip().splitlines()
    try:
        answer = pickle.loads(done.stdout)
    except Exception:  # noqa: BLE001 - a dead child's answer is missing or torn, whatever the error
        last = lines[-1] if lines else "no output"
        raise DesignError(first.mode, first.controller,
                          f"the design process exited with status {done.returncode}: {last}") from None
    if isinstance(answer, BaseException):
        raise answer
    return answer


def main() -> int:
    """The child: read the requests, design each (the cache first), answer, exit 0."""
    answer_fd = os.dup(1)
    os.dup2(2, 1)  # what a library prints goes to standard error, not into the answer
    requests, use_cache = pickle.loads(sys.stdin.buffer.read())
    try:
        answer = design_controllers(requests, use_cache)
    except Exception as error:  # noqa: BLE001 - every failure goes back to the parent, which decides
        answer = error
    with os.fdopen(answer_fd, "wb") as out:
        out.write(pickle.dumps(answer))
    return 0


if __name__ == "__main__":
    sys.exit(main())
