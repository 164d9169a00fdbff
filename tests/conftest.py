"""Test-wide settings."""

import subprocess
import sys

from hypothesis import settings

from fcd import kernels

# The compiled kernels (numba) are built on first use: the first example of a property
# may take a second, which is no defect of the code under test.
settings.register_profile("fcd", deadline=None)
settings.load_profile("fcd")


def pytest_configure(config):
    """Build the ahead-of-time kernels once per session (before any test imports a kernel), unless built.

    The tests then run what a vehicle runs; the daemons they start find the same build.
    xdist's workers start after the controller has built them.
    """
    if hasattr(config, "workerinput") or kernels.requested_mode() != "auto" or kernels.built_module():
        return
    build = subprocess.run([sys.executable, "-m", "fcd.kernels", "build"], capture_output=True, text=True)
    if build.returncode != 0:
        print(f"conftest: no ahead-of-time kernels, the tests run numba's JIT: {build.stderr.strip()[-500:]}",
              file=sys.stderr)
