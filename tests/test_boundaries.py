"""The architecture's boundaries: the control core knows no asyncio, sockets or MAVLink."""

import ast
import pathlib

import pytest

pytestmark = pytest.mark.unit

ROOT = pathlib.Path(__file__).resolve().parent.parent
CORE = ("fcd/models", "fcd/control", "fcd/estimation", "fcd/mixing", "fcd/geodesy", "fcd/identify", "fcd/flight")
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


def _fcd_modules_imported(path: pathlib.Path) -> set[str]:
    """Every ``fcd.*`` module ``path`` imports, at any depth of the file."""
    names = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            names.update(alias.name for alias in node.names if alias.name.startswith("fcd."))
        elif isinstance(node, ast.ImportFrom) and node.module and node.module.startswith("fcd."):
            names.add(node.module)
    return names


@pytest.mark.parametrize("path", sorted((ROOT / "fcd" / "flight").glob("*.py")), ids=lambda p: p.name)
def test_the_flight_core_imports_nothing_of_its_shell_or_its_links(path):
    """fcd.flight is what runs every period; the process around it (fcd.daemon), the MAVLink links and the
    gateway's serial driver are above it."""
    above = ("fcd.daemon", "fcd.mavlink", "fcd.gateway", "fcd.cli", "fcd.parameter_table")
    assert not {name for name in _fcd_modules_imported(path) if name.startswith(above)}


#: The simulation entry points, the only fcd modules that import sitl (lazily): the command line offers
#: ``fcd sim`` and ``fcd campaign``; ``fcd run --sitl`` builds the simulated vehicle and checks the config's
#: ``[sitl]`` names against sitl's tables.  The daemon's code below them never imports sitl: what it needs
#: of the simulation (its truth, its sensor faults) comes through :mod:`fcd.capabilities`.
SIMULATION_ENTRY_POINTS = {"fcd/cli.py", "fcd/daemon/cli.py"}


def test_no_fcd_module_but_the_simulation_entry_points_imports_sitl():
    importers = sorted(str(path.relative_to(ROOT)) for path in (ROOT / "fcd").rglob("*.py")
                       if "sitl" in imported_modules(path))
    assert set(importers) <= SIMULATION_ENTRY_POINTS, importers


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


#: The packages whose imports among themselves must form no cycle.
PACKAGES = ("fcd", "sitl", "gcs_tui", "bench")


def module_files(packages=PACKAGES) -> dict[str, pathlib.Path]:
    """Every module of ``packages`` by dotted name (a package by its own name)."""
    modules = {}
    for package in packages:
        for path in (ROOT / package).rglob("*.py"):
            parts = list(path.relative_to(ROOT).with_suffix("").parts)
            modules[".".join(parts[:-1] if parts[-1] == "__init__" else parts)] = path
    return modules


def import_graph(modules: dict[str, pathlib.Path]) -> dict[str, set[str]]:
    """Which of ``modules`` each imports, at module level or inside a function alike.

    ``from a.b import c`` imports ``a.b.c`` when that is a module, else ``a.b``; relative
    imports count from the module's package; a module's import of its own enclosing
    package (which Python runs first anyway) is not an edge.
    """
    def known(name: str) -> str | None:
        while name and name not in modules:
            name = name.rpartition(".")[0]
        return name or None

    graph = {}
    for name, path in modules.items():
        package = name if path.name == "__init__.py" else name.rpartition(".")[0]
        targets = []
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.Import):
                targets += [alias.name for alias in node.names]
            elif isinstance(node, ast.ImportFrom):
                base = node.module or ""
                if node.level:
                    parts = package.split(".")[:len(package.split(".")) - (node.level - 1)]
                    base = ".".join(parts + ([base] if base else []))
                targets += [base] + [f"{base}.{alias.name}" for alias in node.names]
        graph[name] = {target for target in map(known, targets) if target is not None and target != name
                       and not (modules[target].name == "__init__.py" and name.startswith(target + "."))}
    return graph


def import_cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected sets of more than one module (Tarjan's algorithm, without recursion)."""
    index, low, on_stack, stack, cycles = {}, {}, set(), [], []
    for root in graph:
        if root in index:
            continue
        work = [(root, iter(sorted(graph[root])))]
        index[root] = low[root] = len(index)
        stack.append(root)
        on_stack.add(root)
        while work:
            node, successors = work[-1]
            for successor in successors:
                if successor not in index:
                    index[successor] = low[successor] = len(index)
                    stack.append(successor)
                    on_stack.add(successor)
                    work.append((successor, iter(sorted(graph[successor]))))
                    break
                if successor in on_stack:
                    low[node] = min(low[node], index[successor])
            else:
                work.pop()
                if work:
                    low[work[-1][0]] = min(low[work[-1][0]], low[node])
                if low[node] == index[node]:
                    component = []
                    while True:
                        member = stack.pop()
                        on_stack.discard(member)
                        component.append(member)
                        if member == node:
                            break
                    if len(component) > 1:
                        cycles.append(sorted(component))
    return cycles


def test_the_cycle_finder_finds_a_cycle_and_only_cycles():
    graph = {"a": {"b"}, "b": {"c"}, "c": {"a", "d"}, "d": {"e"}, "e": set(), "f": {"f"}}
    assert import_cycles(graph) == [["a", "b", "c"]]


def test_no_import_cycle_anywhere():
    """Lower layers never import higher ones, so no set of modules imports itself round (function-level
    imports too: a cycle there is the same tangle, only deferred)."""
    cycles = import_cycles(import_graph(module_files()))
    assert not cycles, "; ".join(f"{len(c)} modules: {', '.join(c)}" for c in cycles)


#: What optional hardware and sensor sources may do, each a typed protocol (fcd.capabilities, fcd.sensors.source).
CAPABILITY_MEMBERS = {"truth", "sensor_faults", "faults", "kinds"}


def test_optional_capabilities_are_typed_protocols_not_attribute_probes():
    probes = []
    for path in (ROOT / "fcd").rglob("*.py"):
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.Call) and isinstance(node.func, ast.Name) and node.func.id in ("getattr", "hasattr") \
                    and len(node.args) > 1 and isinstance(node.args[1], ast.Constant) \
                    and node.args[1].value in CAPABILITY_MEMBERS:
                probes.append(f"{path.relative_to(ROOT)}:{node.lineno}")
    assert not probes, probes


def test_the_simulated_hardware_implements_the_capabilities_the_loop_reads():
    from fcd.capabilities import KnowsPlantTruth, ReportsSensorFaults, has_capability
    from fcd.flight.core import FlightCore
    from fcd.flight.period import run_period
    from fcd.parameter_table import vehicle_parameters
    from fcd.sensors.hub import SourceHub
    from sitl.sensors.real_paths import RealPathSensors
    from sitl.vehicle import make_sitl_vehicle

    core = FlightCore(vehicle_parameters())
    hardware = make_sitl_vehicle(core.vehicle, core.period_s)
    assert has_capability(hardware, KnowsPlantTruth) and not has_capability(hardware, ReportsSensorFaults)
    out = run_period(core, hardware)
    assert out.sim_truth is not None and out.sim_truth == hardware.truth()  # the plant's truth reaches the log
    assert issubclass(RealPathSensors, KnowsPlantTruth) and issubclass(RealPathSensors, ReportsSensorFaults)
    assert has_capability(SourceHub([]), ReportsSensorFaults) and SourceHub([]).sensor_faults() == {}
