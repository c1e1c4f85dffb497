"""The ament_python layout: `colcon build` (colcon from PyPI) gives a proper install/ tree."""
import os
import shutil
import subprocess
import sys

import pytest

from conftest import ROOT

pytestmark = pytest.mark.ros

PACKAGE_FILES = ["package.xml", "setup.py", "setup.cfg", "resource", "config", "launch", "reactor_sim",
                 "reactor_control"]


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
    for name in ("plant", "controller", "setpoint", "disturbance", "recorder", "tclab", "foxglove", "reactor-sim"):
        executable = install / "lib/reactor_sim" / name
        assert executable.is_file() and os.access(executable, os.X_OK), name


def test_config_installed_and_found_through_the_ament_index(install, tmp_path):
    assert (install / "share/reactor_sim/config/pid_setpoint.yaml").is_file()
    assert (install / "share/reactor_sim/config/foxglove_layout.json").is_file()
    assert (install / "share/reactor_sim/launch/experiment.launch.py").is_file()
    for node in ("plant", "controller", "setpoint", "disturbance"):
        assert (install / f"share/reactor_sim/config/{node}.params.yaml").is_file()
    site = next(install.glob("lib/python3*/site-packages"))
    env = dict(os.environ, PYTHONPATH=str(site), AMENT_PREFIX_PATH=f"{install}{os.pathsep}{sys.prefix}")
    result = subprocess.run([str(install / "lib/reactor_sim/reactor-sim"), "reproduce", "--json", "--out",
                             str(tmp_path)], cwd=tmp_path, env=env, capture_output=True, text=True, check=True)
    assert '"controller": "pid"' in result.stdout
    assert str(site) in subprocess.run(
        [sys.executable, "-c", "import reactor_sim; print(reactor_sim.__file__)"], env=env, cwd=tmp_path,
        capture_output=True, text=True, check=True).stdout


def test_runner_from_the_colcon_install_starts_the_install_trees_nodes(install, tmp_path):
    """
    `ros2 run reactor_sim reactor-sim run` of a colcon workspace finds the nodes and gives the offline metrics.

    `ros2 run reactor_sim reactor-sim run $(ros2 pkg prefix --share reactor_sim)/config/pid_setpoint.yaml` of a colcon
    workspace: the runner finds the nodes through the ament index in <prefix>/lib/reactor_sim (issue 14, case 1) and the
    lockstep run gives the offline metrics.
    """
    from tests.rosgraph import NodeProcess, processes_with, ros_env, wait_until

    site = next(install.glob("lib/python3*/site-packages"))
    env = ros_env(167, PYTHONPATH=str(site), AMENT_PREFIX_PATH=f"{install}{os.pathsep}{sys.prefix}")
    plant = str(install / "lib/reactor_sim/plant")
    runner = NodeProcess.start([str(install / "lib/reactor_sim/reactor-sim"), "run",
                                str(install / "share/reactor_sim/config/pid_setpoint.yaml"), "--json"],
                               env, cwd=tmp_path)
    try:
        assert wait_until(lambda: processes_with(plant) or not runner.alive(), 120), runner.output()
        assert runner.wait(timeout=300) == 0, runner.output()
    finally:
        runner.kill_group()
    import json

    from reactor_control.loop.experiment import evaluate, load_experiment
    from reactor_control.loop.simulate import run_experiment

    experiment = load_experiment(ROOT / "config" / "pid_setpoint.yaml")
    offline = run_experiment(experiment)
    expected = evaluate(experiment, offline.t, offline.ys, offline.x[:, 2], offline.u)
    report = json.loads(next(line for line in runner.output().splitlines() if line.startswith("{")))
    assert report["metrics"]["IAE"] == pytest.approx(expected["IAE"], abs=1e-9), report
