"""Changing a parameter in flight: checked, re-designed off the control path, stored atomically.

:meth:`ParameterService.set` checks the value against its declaration; a value of
group ``design`` (physical parameters, weights) re-designs every controller on a
worker thread with the new value, and only if all of them pass their checks
(:func:`fcd.control.design.check_design`) are they swapped into the flight core
(bumplessly, from the next period) and the value kept; otherwise the value is
refused with the design's reason and nothing changes.  Every change is
written to the store atomically (:mod:`fcd.params.store`) before it is applied: a
store that cannot be written (a full card) refuses the change, which the vehicle
then does not fly either.  A store the core asks for (after a calibration) that
fails is reported as an event (STATUSTEXT), never raised.
"""

from __future__ import annotations

import asyncio
import concurrent.futures
import logging
from pathlib import Path

from fcd.control.design import DesignError
from fcd.flight.commands import Outcome, Severity
from fcd.flight.core import design_bank
from fcd.errors import ParameterError
from fcd.params.store import save_parameters

__all__ = ["ParameterService"]

log = logging.getLogger(__name__)


class ParameterService:
    """Parameter changes for a running daemon.

    Parameters
    ----------
    daemon : Daemon
    store_path : Path or None
        Where kept changes are written (None: not stored).
    """

    def __init__(self, daemon, store_path: Path | None) -> None:
        self.daemon = daemon
        self.store_path = store_path
        self._designer = concurrent.futures.ThreadPoolExecutor(1, thread_name_prefix="fcd-design")
        self._lock = asyncio.Lock()
        try:
            self._loop: asyncio.AbstractEventLoop | None = asyncio.get_running_loop()
        except RuntimeError:  # made outside the event loop (tests): saved only through set()
            self._loop = None

    async def set(self, name: str, value) -> Outcome:
        """Set ``name`` to ``value``; returns the outcome (DENIED with the reason when refused)."""
        params = self.daemon.core.params
        try:
            value = params.check(name, value)
        except ParameterError as error:
            return Outcome.denied(str(error))
        async with self._lock:
            if params[name] == value:
                return Outcome.accepted()
            parameter = params.parameter(name)
            loop = asyncio.get_running_loop()
            trial = params.copy()
            trial.set(name, value)
            bank = None
            if parameter.group == "design":
                try:
                    bank = await loop.run_in_executor(self._designer, design_bank, trial)
                except (DesignError, ParameterError) as error:
                    log.warning("parameter %s = %r refused: %s", name, value, error)
                    return Outcome.denied(f"{name} refused: {error}")
            if self.store_path is not None:
                try:
                    await loop.run_in_executor(None, save_parameters, trial, self.store_path)
                except OSError as error:
                    log.error("parameter %s = %r not stored in %s: %s", name, value, self.store_path, error)
                    return Outcome.denied(f"{name} not stored: {error.strerror or error}")

            def apply():
                params.set(name, value)
                if bank is not None:
                    self.daemon.core.swap_bank(bank)

            await asyncio.wrap_future(self.daemon.call(apply))
            if parameter.group == "restart":
                log.info("parameter %s takes effect at the next start", name)
            return Outcome.accepted()

    def store_soon(self) -> None:
        """Save the parameters soon, off the calling thread (the control thread, after a calibration)."""
        if self.store_path is None or self._loop is None:
            return
        try:
            self._loop.call_soon_threadsafe(self._loop.run_in_executor, None, self._store)
        except RuntimeError:  # the loop closed: the daemon is on its way out
            log.warning("parameters not stored: the daemon is stopping")

    def _store(self) -> None:
        """Write the store (on a worker thread); a failure becomes an event for the ground station."""
        try:
            save_parameters(self.daemon.core.params, self.store_path)
        except OSError as error:
            log.error("parameter store %s: %s", self.store_path, error)
            self.daemon.call(self.daemon.core.event, Severity.ERROR,
                             f"parameters not stored: {error.strerror or error}")

    def close(self) -> None:
        self._designer.shutdown(wait=False, cancel_futures=True)
