"""
The floors of the two packages, read from the import graph (every import, also those inside functions).

Each folder stands on one floor (FLOORS, ground first); a module imports modules of its own floor or of the
floors below, never one of a higher floor, and no two folders import each other, directly or around a circle.
A sub-command module never imports another one; the floors up to tuning are the ROS-free core: none of their
modules imports rclpy or a ROS message package, and a test marked `core` imports nothing of ROS (nor of the
ros and nodes floors) either.
"""
from __future__ import annotations

import ast
from pathlib import Path

import pytest

from conftest import ROOT

pytestmark = pytest.mark.core

PACKAGES = ("reactor_sim", "reactor_control")
#: the folders of each floor, the ground first (docs/architecture.md draws them)
FLOORS = (
    ("reactor_sim",),                   # 0 jit, bounded_yaml, errors: import nothing of ours
    ("reactor_sim.plant",),             # 1 the model, its instruments, profiles, metrics
    ("reactor_control.laws",),          # 2 the control laws
    ("reactor_control.loop",),          # 3 the closed loops, the experiment, the interface table
    ("reactor_control.tuning",),        # 4 the tuners
    ("reactor_sim.ros",),               # 5 rclpy helpers
    ("reactor_sim.nodes",),             # 6 the nodes, plant side and controller side
    ("reactor_sim.tools",),             # 7 runner, bags, recorder, reports, gains out
    ("reactor_sim.tools.commands",),    # 8 the `reactor-sim` sub-commands
)
LAYERS = {folder: floor for floor, folders in enumerate(FLOORS) for folder in folders}
#: the highest floor without ROS
CORE_TOP = LAYERS["reactor_control.tuning"]
#: the floors of rclpy helpers and nodes, which a core test never imports (the tools' offline parts it may)
ROS_FLOORS = (LAYERS["reactor_sim.ros"], LAYERS["reactor_sim.nodes"])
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


MODULES = package_modules()
#: the folder of each module of ours; a package's __init__ (a face that holds no code) has none
FOLDER = {name: name.rsplit(".", 1)[0] for name, path in MODULES.items() if path.name != "__init__.py"}
IMPORTS = {name: imported_modules(path) for name, path in MODULES.items()}


def floor(module: str, folder: dict[str, str] = FOLDER) -> int | None:
    return LAYERS.get(folder[module]) if module in folder else None


def upward_imports(imports: dict[str, list[tuple[int, str]]], folder: dict[str, str]) -> list[str]:
    """'module:line: floor F imports floor G target' for every import of a module into a higher floor."""
    upward = []
    for name, found in imports.items():
        for line, target in found:
            if floor(name, folder) is not None and floor(target, folder) is not None \
                    and floor(target, folder) > floor(name, folder):
                upward.append(f"{name}:{line}: floor {floor(name, folder)} imports floor {floor(target, folder)} "
                              f"{target}")
    return upward


def folder_circles(imports: dict[str, list[tuple[int, str]]], folder: dict[str, str]) -> list[list[str]]:
    """Every circle of folders that import each other (as folder lists, each found once from its first folder)."""
    edges: dict[str, set[str]] = {}
    for name, found in imports.items():
        for _, target in found:
            if name in folder and target in folder and folder[name] != folder[target]:
                edges.setdefault(folder[name], set()).add(folder[target])
    circles = []

    def walk(path: list[str]) -> None:
        for following in sorted(edges.get(path[-1], ())):
            if following == path[0]:
                circles.append(path)
            elif following > path[0] and following not in path:
                walk(path + [following])

    for start in sorted(edges):
        walk([start])
    return circles


def test_every_module_of_the_packages_is_on_a_floor():
    assert all(folder in LAYERS for folder in FOLDER.values()), \
        sorted(name for name, folder in FOLDER.items() if folder not in LAYERS)


def test_the_packages_faces_hold_no_imports():
    """A package's __init__ is on no floor, so an import there would be an arrow the floors do not see."""
    faces = [f"{path.relative_to(ROOT)}:{line}: {target}" for name, path in MODULES.items()
             if path.name == "__init__.py" for line, target in IMPORTS[name]]
    assert not faces, "\n".join(faces)


def test_no_import_runs_from_a_lower_floor_into_a_higher_one():
    upward = upward_imports(IMPORTS, FOLDER)
    assert not upward, "\n".join(upward)


def test_no_two_folders_import_each_other():
    circles = folder_circles(IMPORTS, FOLDER)
    assert not circles, "\n".join(" -> ".join(circle + circle[:1]) for circle in circles)


def test_an_upward_import_and_a_circle_of_folders_are_caught():
    """The checks above on a made-up house: the plant importing the loop, which imports the plant."""
    folder = {"reactor_sim.plant.model": "reactor_sim.plant", "reactor_control.loop.simulate": "reactor_control.loop"}
    imports = {
        "reactor_sim.plant.model": imports_of(
            "import math\n\ndef f():\n    from reactor_control.loop import simulate\n", "reactor_sim.plant"),
        "reactor_control.loop.simulate": imports_of("from reactor_sim.plant.model import rk4_step\n",
                                                    "reactor_control.loop"),
    }
    assert upward_imports(imports, folder) == [
        "reactor_sim.plant.model:4: floor 1 imports floor 3 reactor_control.loop.simulate"]
    assert folder_circles(imports, folder) == [["reactor_control.loop", "reactor_sim.plant"]]
    del imports["reactor_sim.plant.model"]
    assert upward_imports(imports, folder) == [] and folder_circles(imports, folder) == []


def test_the_controller_side_is_one_band_of_floors():
    """
    reactor_control's floors (laws, loop, tuning) follow each other with no floor of reactor_sim between them.

    So each package is drawn as one block: the plant side's ground and plant below, its ROS floors above.
    """
    control = sorted(LAYERS[folder] for folder in LAYERS if folder.startswith("reactor_control."))
    between = [folder for folder in LAYERS if folder.split(".")[0] == "reactor_sim"
               and control[0] <= LAYERS[folder] <= control[-1]]
    assert control == list(range(control[0], control[-1] + 1)) and not between, (control, between)


def test_no_sub_command_module_imports_another():
    crossing = []
    for name, path in MODULES.items():
        if name.startswith(COMMANDS + "."):
            crossing += [f"{path.relative_to(ROOT)}:{line}: imports {target}" for line, target in IMPORTS[name]
                         if target.startswith(COMMANDS + ".") and target in MODULES and target != name]
    assert not crossing, "\n".join(crossing)


def is_ros(module: str) -> bool:
    top = module.split(".")[0]
    return (top in ("rclpy", "ament_index_python", "launch", "launch_ros") or top.startswith("rosidl")
            or top.endswith(("_msgs", "_srvs", "_interfaces")))


def test_core_modules_never_import_ros():
    found = [f"{MODULES[name].relative_to(ROOT)}:{line}: {target}" for name in FOLDER if floor(name) <= CORE_TOP
             for line, target in IMPORTS[name] if is_ros(target)]
    assert not found, "\n".join(found)


def test_core_tests_import_nothing_of_ros():
    """So that `pytest -m core` runs where rclpy is not installed."""
    found = []
    for path in sorted((ROOT / "tests").glob("test_*.py")):
        source = path.read_text()
        if "pytestmark = pytest.mark.core" not in source:
            continue
        for line, target in imported_modules(path):
            ours = floor(target) in ROS_FLOORS
            if is_ros(target) or ours or target in ROS_TEST_HELPERS:
                found.append(f"{path.relative_to(ROOT)}:{line}: {target}")
    assert not found, "\n".join(found)


def test_the_walk_sees_imports_inside_functions_and_relative_ones():
    source = "import math\n\ndef f():\n    from reactor_sim.tools import runner\n    from ..ros.qos import SAMPLE_QOS\n"
    assert imports_of(source, "reactor_sim.nodes") == [
        (1, "math"), (4, "reactor_sim.tools"), (4, "reactor_sim.tools.runner"), (5, "reactor_sim.ros.qos"),
        (5, "reactor_sim.ros.qos.SAMPLE_QOS")]
