"""Every test file declares its layer (README, "Tests"), and every test runs in exactly one."""

import ast
import tomllib
from pathlib import Path

import pytest

from conftest import LAYERS

pytestmark = pytest.mark.unit

TESTS = Path(__file__).parent


def _layers_named(node: ast.AST) -> list[str]:
    """The layers an expression names as ``pytest.mark.<layer>``."""
    return [n.attr for n in ast.walk(node)
            if isinstance(n, ast.Attribute) and n.attr in LAYERS
            and isinstance(n.value, ast.Attribute) and n.value.attr == "mark"]


def _module_layers(tree: ast.Module) -> list[str]:
    return [layer for n in tree.body if isinstance(n, ast.Assign)
            and any(isinstance(t, ast.Name) and t.id == "pytestmark" for t in n.targets)
            for layer in _layers_named(n.value)]


def test_the_layers_are_the_registered_markers():
    options = tomllib.loads((TESTS.parent / "pyproject.toml").read_text())["tool"]["pytest"]["ini_options"]
    assert [line.split(":")[0] for line in options["markers"]][:len(LAYERS)] == list(LAYERS)
    assert "--strict-markers" in options["addopts"].split()  # a misspelt layer is an error, not a new marker


@pytest.mark.parametrize("path", sorted(TESTS.glob("test_*.py")), ids=lambda p: p.name)
def test_each_file_declares_one_layer_and_marks_only_its_odd_tests(path):
    tree = ast.parse(path.read_text())
    declared = _module_layers(tree)
    assert len(declared) == 1, f"{path.name}: declare its layer once, e.g. `pytestmark = pytest.mark.unit`"
    for node in ast.walk(tree):
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef)):
            own = [layer for d in node.decorator_list for layer in _layers_named(d)]
            assert len(own) <= 1 and declared[0] not in own, \
                f"{path.name}::{node.name}: mark only a test of another layer than the file's, once"


def test_every_collected_test_carries_exactly_one_layer(request):
    """What ``-m`` selects on: a test marked apart from its file is in its own layer only."""
    items = request.session.items
    assert items
    for item in items:
        assert len([m for m in item.iter_markers() if m.name in LAYERS]) == 1, item.nodeid
