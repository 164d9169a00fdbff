"""The architecture's boundaries: the control core knows no asyncio, sockets or MAVLink."""

import ast
import pathlib

import pytest

pytestmark = pytest.mark.unit

ROOT = pathlib.Path(__file__).resolve().parent.parent
CORE = ("fcd/models", "fcd/control", "fcd/estimation", "fcd/mixing", "fcd/geodesy", "fcd/identify")
FORBIDDEN = {"asyncio", "socket", "pymavlink", "serial", "selectors"}


def imported_modules(path: pathlib.Path) -> set[str]:
    names = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            names.update(alias.name.split(".")[0] for alias in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module:
            names.add(node.module.split(".")[0])
    return names


@pytest.mark.parametrize("path", sorted(p for folder in CORE for p in (ROOT / folder).glob("*.py")),
                         ids=lambda p: str(p.relative_to(ROOT)))
def test_the_control_core_imports_no_io(path):
    assert not imported_modules(path) & FORBIDDEN


#: The command line offers ``fcd sim``; the tuning procedure reads the scenarios' references, offline;
#: ``fcd run --sitl`` builds the simulated vehicle, and its config checks the ``[sitl]`` section against
#: sitl's own tables (the daemon's code below them never imports sitl).
MAY_IMPORT_SITL = {"fcd/cli.py", "fcd/control/tuning.py", "fcd/daemon/cli.py", "fcd/daemon/config.py"}


def test_fcd_does_not_import_the_plant():
    for path in (ROOT / "fcd").rglob("*.py"):
        if str(path.relative_to(ROOT)) not in MAY_IMPORT_SITL:
            assert "sitl" not in imported_modules(path), path


def test_the_gateway_codec_is_pure():
    """The codec is shared by the daemon's I/O thread, the SITL emulator and the tests: no I/O in it."""
    assert not imported_modules(ROOT / "fcd/gateway/codec.py") & FORBIDDEN


def test_the_ground_station_imports_nothing_of_fcd():
    """gcs-tui speaks MAVLink only, so it flies any ArduCopter-compatible vehicle; --sitl starts fcd as a process."""
    for path in (ROOT / "gcs_tui").rglob("*.py"):
        assert not imported_modules(path) & {"fcd", "sitl", "bench"}, path


#: The ground station's pure parts: the state fold, the map, the sticks, the plots' history.
GCS_PURE = ("gcs_tui/link/state.py", "gcs_tui/map/canvas.py", "gcs_tui/map/local_frame.py",
            "gcs_tui/input/sticks.py", "gcs_tui/history.py")


@pytest.mark.parametrize("name", GCS_PURE)
def test_the_ground_stations_pure_parts_know_no_io_or_screen(name):
    assert not imported_modules(ROOT / name) & (FORBIDDEN | {"textual", "rich", "threading"})
