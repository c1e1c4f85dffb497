"""
Issue 14, the parameters as `ros2 param` shows them (real node processes, rclpy clients doing what the CLI does).

Every parameter of every node has a value; `ros2 param dump` -> `--params-file` restores a node exactly, run-time
changes included; a `-p` name the node does not have is refused at start.
"""
from __future__ import annotations

import os
import subprocess

import pytest
import yaml

from tests.ros_cli import Cli
from tests.rosgraph import NodeProcess, executable, ros_context, ros_env

pytestmark = pytest.mark.ros

DOMAIN_ID = 163
CHANGES = {"plant": {"safety_limit": 120.0, "failsafe_u": 0.25, "running": False},
           "controller": {"controller_type": "tdof_npid", "kp": 1.0971, "sigma": 2.0, "beta": 0.0463},
           "setpoint": {"steps": [10.0, 40.0, 50.0, 45.0], "profile": "schedule"},
           "disturbance": {"amplitude": 0.5, "period": 20.0, "profile": "sine"}}


def start(namespace: str, name: str, env: dict, *extra) -> NodeProcess:
    return NodeProcess.start([name, "--ros-args", "-r", f"__ns:=/{namespace}", *extra], env)


def test_dump_then_params_file_restores_every_node_exactly(tmp_path):
    namespace = f"dump_{os.getpid()}"
    env = ros_env(DOMAIN_ID)
    first = {name: start(namespace, name, env) for name in CHANGES}
    with ros_context(DOMAIN_ID) as context:
        cli = Cli(context)
        try:
            dumps = {}
            for name, changes in CHANGES.items():
                fqn = f"/{namespace}/{name}"
                assert all(r.successful for r in cli.param_set(fqn, **changes)), name
                values = cli.param_values(fqn)
                assert None not in values.values(), (name, [k for k, v in values.items() if v is None])
                assert all(values[key] == value for key, value in changes.items()), (name, values)
                dumps[name] = cli.param_dump(fqn)
                (tmp_path / f"{name}.yaml").write_text(dumps[name])
            for process in first.values():
                process.kill_group()
            second = {name: start(namespace, name, env, "--params-file", str(tmp_path / f"{name}.yaml"))
                      for name in CHANGES}
            try:
                for name in CHANGES:
                    assert cli.param_dump(f"/{namespace}/{name}") == dumps[name], name
            finally:
                for process in second.values():
                    process.kill_group()
        finally:
            cli.close()
    plant = yaml.safe_load(dumps["plant"])[f"/{namespace}/plant"]["ros__parameters"]
    assert plant["use_sim_time"] is True and plant["end_time"] == 200.0


def test_unknown_command_line_parameter_is_refused_in_one_line():
    result = subprocess.run([executable("controller"), "--ros-args",
                             "-p", "kpp:=1.0"], env=ros_env(DOMAIN_ID), capture_output=True, text=True, timeout=300)
    assert result.returncode == 2, result.stderr
    lines = result.stderr.strip().splitlines()
    assert lines == [lines[0]] and lines[0].startswith(
        "controller: error: -p kpp: unknown parameter of node controller; expected one of ["), result.stderr


def test_params_file_as_launch_ros_writes_it_is_read(tmp_path):
    """
    The plant takes initial_state from launch_ros's Node(parameters=[dict]), a list dumped as `!!python/tuple`.

    launch_ros writes the dict with yaml.dump, a list as `!!python/tuple` (rcl reads it as a sequence); issue 14, case
    14: the launch file's plant exited 2.
    """
    namespace = f"launch_params_{os.getpid()}"
    path = tmp_path / "launch_params_plant"
    path.write_text(yaml.dump({"/**": {"ros__parameters": {"initial_state": (0.0, 0.0, 30.0), "running": False}}},
                              default_flow_style=False))
    assert "!!python/tuple" in path.read_text()
    plant = start(namespace, "plant", ros_env(DOMAIN_ID), "--params-file", str(path))
    try:
        with ros_context(DOMAIN_ID) as context:
            cli = Cli(context)
            try:
                values = cli.param_values(f"/{namespace}/plant")
            finally:
                cli.close()
        assert values["initial_state"] == [0.0, 0.0, 30.0] and values["running"] is False
        assert plant.alive(), plant.output()
    finally:
        plant.kill_group()
