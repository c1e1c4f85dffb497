"""The ament_python layout: `colcon build` (colcon from PyPI) gives a proper install/ tree."""
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from conftest import ROOT

pytestmark = pytest.mark.ros

PACKAGE_FILES = ["package.xml", "setup.py", "setup.cfg", "resource", "config", "reactor_sim", "reactor_control"]


@pytest.fixture(scope="module")
def install(tmp_path_factory):
    if shutil.which("colcon") is None:
        pytest.fail("colcon is not installed: run tools/install.sh")
    workspace = tmp_path_factory.mktemp("ws")
    source = workspace / "src" / "reactor_sim"
    source.mkdir(parents=True)
    for name in PACKAGE_FILES:
        path = ROOT / name
        (shutil.copytree(path, source / name, ignore=shutil.ignore_patterns("__pycache__")) if path.is_dir()
         else shutil.copy(path, source / name))
    subprocess.run(["colcon", "build", "--base-paths", "src"], cwd=workspace, check=True, capture_output=True)
    return workspace / "install" / "reactor_sim"


def test_ament_index_marker_and_manifest(install):
    assert (install / "share/ament_index/resource_index/packages/reactor_sim").is_file()
    assert (install / "share/reactor_sim/package.xml").is_file()


def test_executables_under_lib(install):
    for name in ("plant", "controller", "setpoint", "disturbance", "recorder", "reactor-sim"):
        executable = install / "lib/reactor_sim" / name
        assert executable.is_file() and os.access(executable, os.X_OK), name


def test_config_installed_and_found_through_the_ament_index(install, tmp_path):
    assert (install / "share/reactor_sim/config/pid_setpoint.yaml").is_file()
    site = next(install.glob("lib/python3*/site-packages"))
    env = dict(os.environ, PYTHONPATH=str(site), AMENT_PREFIX_PATH=f"{install}{os.pathsep}{sys.prefix}")
    result = subprocess.run([str(install / "lib/reactor_sim/reactor-sim"), "reproduce", "--json", "--out",
                             str(tmp_path)], cwd=tmp_path, env=env, capture_output=True, text=True, check=True)
    assert '"controller": "pid"' in result.stdout
    assert str(site) in subprocess.run(
        [sys.executable, "-c", "import reactor_sim; print(reactor_sim.__file__)"], env=env, cwd=tmp_path,
        capture_output=True, text=True, check=True).stdout
