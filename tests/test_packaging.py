"""The wheel a user installs: its license, its top-level packages, the data files its commands need.

Built from this checkout with pip (``pip wheel``, in pip's own build environment: it fetches the
build backend pyproject.toml names), then read as the zip file it is.
"""

from __future__ import annotations

import email.parser
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

pytestmark = pytest.mark.e2e

ROOT = Path(__file__).resolve().parent.parent


@pytest.fixture(scope="module")
def wheel(tmp_path_factory) -> zipfile.ZipFile:
    out = tmp_path_factory.mktemp("wheel")
    build = subprocess.run([sys.executable, "-m", "pip", "wheel", "--quiet", "--no-deps", "--wheel-dir", str(out),
                            str(ROOT)], capture_output=True, text=True, timeout=600)
    assert build.returncode == 0, build.stderr[-3000:]
    (path,) = out.glob("fcd-*.whl")
    with zipfile.ZipFile(path) as archive:
        yield archive


def test_the_wheel_carries_its_license_as_an_spdx_expression(wheel):
    names = wheel.namelist()
    (metadata,) = [n for n in names if n.endswith(".dist-info/METADATA")]
    headers = email.parser.Parser().parsestr(wheel.read(metadata).decode())
    assert headers["License-Expression"] == "MIT"
    assert any(n.endswith(".dist-info/licenses/LICENSE") for n in names)


def test_the_wheel_installs_only_its_four_packages(wheel):
    """fcd, its ground station, and the plant and benchmarks the README says why are beside it: no tests, docs."""
    top = {name.split("/")[0] for name in wheel.namelist() if not name.split("/")[0].endswith(".dist-info")}
    assert top == {"fcd", "gcs_tui", "sitl", "bench"}


def test_the_data_files_the_commands_read_are_in_the_wheel(wheel):
    names = set(wheel.namelist())
    specs = {p.name for p in (ROOT / "sitl" / "campaign" / "specs").glob("*.toml")}
    assert specs >= {"default.toml", "realistic.toml", "small.toml"}
    assert {f"sitl/campaign/specs/{name}" for name in specs} <= names  # fcd campaign NAME
    assert "gcs_tui/gcs.tcss" in names  # gcs-tui's style sheet


def test_the_core_requirements_name_no_extra_s_package(wheel):
    (metadata,) = [n for n in wheel.namelist() if n.endswith(".dist-info/METADATA")]
    headers = email.parser.Parser().parsestr(wheel.read(metadata).decode())
    core = [r.split(";")[0].strip().lower() for r in headers.get_all("Requires-Dist") if "extra ==" not in r]
    assert not [r for r in core if r.startswith(("textual", "matplotlib", "dask", "mavproxy", "mavsdk", "pytest"))]
