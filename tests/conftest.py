"""Test-wide settings."""

import logging
import os
import sys

from hypothesis import settings

from fcd import kernels

# Every call of an ahead-of-time kernel checked against its declared types, here and in
# the daemons the tests start (read as the kernel modules are imported, after this): a call
# whose arrays a flight's kernel would misread fails its test.
os.environ.setdefault("FCD_KERNELS_CHECK", "1")

# The compiled kernels (numba) are built on first use: the first example of a property
# may take a second, which is no defect of the code under test.
settings.register_profile("fcd", deadline=None)
settings.load_profile("fcd")


def pytest_configure(config):
    """Build the ahead-of-time kernels once per session, before any test imports a kernel, as ``fcd run`` would.

    The tests then run what a vehicle runs; the daemons they start find the same build.
    xdist's workers start after the controller has built them.
    """
    if hasattr(config, "workerinput") or kernels.requested_mode() != "auto":
        return
    note = kernels.ensure_built()
    if note and note[0] >= logging.WARNING:
        print(f"conftest: {note[1]}", file=sys.stderr)
