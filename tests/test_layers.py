"""The layers of the two packages, read from the import graph (every import, also those inside functions).

core (no ROS) < ros (rclpy helpers and nodes) < tools (runner, bags, recorder, CLI sub-commands): a module
never imports a module of a higher layer, a sub-command module never imports another one, a core module
never imports rclpy or a ROS message package, and a test marked `core` imports nothing of ROS either.
"""
from __future__ import annotations

import ast
from pathlib import Path

import pytest

from conftest import ROOT

pytestmark = pytest.mark.core

PACKAGES = ("reactor_sim", "reactor_control")
LAYERS = {"core": 0, "ros": 1, "tools": 2}
#: the folder of each package that holds each layer (nodes/ is the ros layer)
LAYER_OF_FOLDER = {"core": "core", "ros": "ros", "nodes": "ros", "tools": "tools"}
COMMANDS = "reactor_sim.tools.commands"
#: the test helpers that start ROS processes or contexts
ROS_TEST_HELPERS = ("rosgraph", "tests.rosgraph")


def module_name(path: Path) -> str:
    parts = path.relative_to(ROOT).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def imported_modules(path: Path) -> list[tuple[int, str]]:
    """(line, module) of every import in the file, at any depth; `from a import b` gives a.b and a."""
    name = module_name(path)
    return imports_of(path.read_text(), name if path.name == "__init__.py" else name.rsplit(".", 1)[0])


def imports_of(source: str, package: str) -> list[tuple[int, str]]:
    """(line, module) of every import statement of ``source``, a module of ``package``."""
    tree = ast.parse(source)
    found = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            found += [(node.lineno, alias.name) for alias in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                anchor = package.split(".")[:len(package.split(".")) - node.level + 1]
                base = ".".join(anchor + ([base] if base else []))
            found.append((node.lineno, base))
            found += [(node.lineno, f"{base}.{alias.name}") for alias in node.names]
    return found


def package_modules() -> dict[str, Path]:
    return {module_name(path): path for package in PACKAGES for path in sorted((ROOT / package).rglob("*.py"))}


def layer(module: str) -> str | None:
    """The layer of a module of ours (None for a package's own __init__, which holds no code)."""
    parts = module.split(".")
    return LAYER_OF_FOLDER[parts[1]] if len(parts) > 1 else None


def is_ros(module: str) -> bool:
    top = module.split(".")[0]
    return (top in ("rclpy", "ament_index_python", "launch", "launch_ros") or top.startswith("rosidl")
            or top.endswith(("_msgs", "_srvs", "_interfaces")))


MODULES = package_modules()


def test_every_module_of_the_packages_is_in_a_layer():
    assert all(layer(name) in LAYERS for name in MODULES if "." in name), \
        sorted(name for name in MODULES if "." in name and layer(name) not in LAYERS)


def test_no_import_runs_from_a_lower_layer_into_a_higher_one():
    upward = []
    for name, path in MODULES.items():
        for line, target in imported_modules(path):
            if target in MODULES and layer(name) and layer(target) \
                    and LAYERS[layer(target)] > LAYERS[layer(name)]:
                upward.append(f"{path.relative_to(ROOT)}:{line}: {layer(name)} imports {layer(target)} {target}")
    assert not upward, "\n".join(upward)


def test_no_sub_command_module_imports_another():
    crossing = []
    for name, path in MODULES.items():
        if name.startswith(COMMANDS + "."):
            crossing += [f"{path.relative_to(ROOT)}:{line}: imports {target}" for line, target in imported_modules(path)
                         if target.startswith(COMMANDS + ".") and target in MODULES and target != name]
    assert not crossing, "\n".join(crossing)


def test_core_modules_never_import_ros():
    found = [f"{path.relative_to(ROOT)}:{line}: {target}" for name, path in MODULES.items() if layer(name) == "core"
             for line, target in imported_modules(path) if is_ros(target)]
    assert not found, "\n".join(found)


def test_core_tests_import_nothing_of_ros():
    """So that `pytest -m core` runs where rclpy is not installed."""
    found = []
    for path in sorted((ROOT / "tests").glob("test_*.py")):
        source = path.read_text()
        if "pytestmark = pytest.mark.core" not in source:
            continue
        for line, target in imported_modules(path):
            ours = target in MODULES and layer(target) == "ros"
            if is_ros(target) or ours or target in ROS_TEST_HELPERS:
                found.append(f"{path.relative_to(ROOT)}:{line}: {target}")
    assert not found, "\n".join(found)


def test_the_walk_sees_imports_inside_functions_and_relative_ones():
    source = "import math\n\ndef f():\n    from reactor_sim.tools import runner\n    from ..ros.qos import SAMPLE_QOS\n"
    assert imports_of(source, "reactor_sim.core") == [
        (1, "math"), (4, "reactor_sim.tools"), (4, "reactor_sim.tools.runner"), (5, "reactor_sim.ros.qos"),
        (5, "reactor_sim.ros.qos.SAMPLE_QOS")]
