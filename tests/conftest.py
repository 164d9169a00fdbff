"""Test-wide settings."""

import logging
import os
import sys

import pytest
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


#: The test layers (README, "Tests"), cheapest first, as pyproject.toml registers them.
LAYERS = ("unit", "scenario", "e2e")


def layer_marks(node) -> list:
    """The layer marks a collection node carries itself (a module's ``pytestmark``, a class's, a test's)."""
    return [mark for mark in node.own_markers if mark.name in LAYERS]


@pytest.hookimpl(tryfirst=True)
def pytest_collection_modifyitems(config, items):
    """Give each test the one layer nearest to it, before ``-m`` selects on the layers.

    A file declares its layer once (``pytestmark``) and marks a test of another layer
    on the test itself; that test then carries its own layer only, so ``-m unit`` leaves
    out the end-to-end test of a unit file.
    """
    holders = set()
    for item in items:
        chain = item.listchain()
        nearest = next((marks for node in reversed(chain) if (marks := layer_marks(node))), [])
        for node in chain[:-1]:
            if layer_marks(node):
                holders.add(node)
        item.own_markers[:] = [mark for mark in item.own_markers if mark.name not in LAYERS] + nearest[:1]
    for node in holders:
        node.own_markers[:] = [mark for mark in node.own_markers if mark.name not in LAYERS]

