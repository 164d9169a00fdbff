"""The installs reproduce what was tested: constraints for every environment, complete and stated.

``constraints/daemon.txt`` and ``constraints/test.txt`` are pip-compile's output
(``make constraints``); the Makefile installs through them, and the README states
the versions the suite was run against.
"""

import re
import tomllib
from pathlib import Path

import pytest
from packaging.requirements import Requirement
from packaging.utils import canonicalize_name

pytestmark = pytest.mark.unit

ROOT = Path(__file__).resolve().parent.parent
CONSTRAINTS = {"daemon": ROOT / "constraints" / "daemon.txt", "test": ROOT / "constraints" / "test.txt"}


def pins(path: Path) -> dict[str, str]:
    """name -> version of every ``name==version`` line of a pip-compile output."""
    found = {}
    for line in path.read_text().splitlines():
        match = re.match(r"^([A-Za-z0-9_.\-]+)==([^\s;#]+)", line)
        if match:
            found[canonicalize_name(match.group(1))] = match.group(2)
    return found


def requirements(extras: tuple[str, ...]) -> list[Requirement]:
    """The core requirements and those of ``extras``; an extra naming fcd's own extras brings theirs."""
    project = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    found, todo = [], [Requirement(text.split("#")[0].strip()) for text in project["dependencies"]]
    for extra in extras:
        todo += [Requirement(text.split("#")[0].strip()) for text in project["optional-dependencies"][extra]]
    while todo:
        requirement = todo.pop(0)
        if canonicalize_name(requirement.name) == "fcd":
            todo += [Requirement(text.split("#")[0].strip()) for extra in sorted(requirement.extras)
                     for text in project["optional-dependencies"][extra]]
        else:
            found.append(requirement)
    return found


#: The extras each constraints file covers: the daemon's is the vehicle's (its kernels' build: jit) and the
#: desk's (make demo, square).
COVERED = {"daemon": ("gcs", "plot", "campaign", "jit"), "test": ("test",)}


@pytest.mark.parametrize("environment", sorted(COVERED))
def test_every_dependency_is_pinned_within_what_pyproject_admits(environment):
    pinned = pins(CONSTRAINTS[environment])
    for requirement in requirements(COVERED[environment]):
        name = canonicalize_name(requirement.name)
        assert name in pinned, f"{name} is not in {CONSTRAINTS[environment].name}: run make constraints"
        assert requirement.specifier.contains(pinned[name], prereleases=True), (name, pinned[name])


def test_the_daemon_pins_are_the_tested_ones():
    tested = pins(CONSTRAINTS["test"])
    for name, version in pins(CONSTRAINTS["daemon"]).items():
        assert tested.get(name) == version, f"{name}: daemon {version}, tested {tested.get(name)}"


def test_the_readme_states_the_tested_versions():
    table = dict(re.findall(r"^\| ([a-z0-9_.\-]+) \| ([0-9][^ |]*) \|$", (ROOT / "README.md").read_text(), re.M))
    assert table, "the README has no version table"
    tested = pins(CONSTRAINTS["test"])
    for name, version in table.items():
        assert tested.get(canonicalize_name(name)) == version, f"README says {name} {version}"


def test_the_makefile_installs_each_environment_through_its_constraints():
    makefile = (ROOT / "Makefile").read_text()
    assert "--constraint constraints/daemon.txt -e .\n" in makefile  # the vehicle's: fcd alone
    assert "--constraint constraints/daemon.txt -e '.[gcs,plot,campaign,jit]'" in makefile
    assert "--constraint constraints/test.txt -e '.[test]'" in makefile
    assert re.search(r"^test: \$\(TEST_ENV\)", makefile, re.M) and re.search(r"^demo: \$\(DESK_ENV\)", makefile, re.M)
