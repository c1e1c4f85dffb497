"""
Tuned gains reach a real controller node.

Its params file loads, and `reactor-sim tune --apply NODE` sets the gains through SetParametersAtomically over Fast DDS
(localhost, own domain id); rejections are reported.
"""
import json
import subprocess
import sys

import pytest
import yaml

from conftest import CONFIG, ROOT
from rosgraph import NodeProcess, ros_context, ros_env, wait_until

pytestmark = pytest.mark.ros

DOMAIN_ID = 51
NAMESPACE = "/tune_apply"
NODE = f"{NAMESPACE}/controller"
NAMES = ["controller_type", "kp", "ki", "kd", "alpha", "beta", "n", "sigma", "tf"]


def node_parameters(context, names=NAMES) -> dict:
    import rclpy
    from rcl_interfaces.msg import ParameterType
    from rcl_interfaces.srv import GetParameters

    node = rclpy.create_node("tune_apply_probe", context=context)
    executor = rclpy.executors.SingleThreadedExecutor(context=context)
    executor.add_node(node)
    try:
        client = node.create_client(GetParameters, f"{NODE}/get_parameters")
        assert client.wait_for_service(timeout_sec=20.0), "controller node did not come up"
        future = client.call_async(GetParameters.Request(names=names))
        executor.spin_until_future_complete(future, timeout_sec=10.0)
        values = future.result().values
        return {name: (v.string_value if v.type == ParameterType.PARAMETER_STRING else v.double_value)
                for name, v in zip(names, values)}
    finally:
        executor.shutdown()
        node.destroy_node()


@pytest.fixture(scope="module")
def controller():
    params = CONFIG / "tuned_tdof_npid.params.yaml"
    with NodeProcess.start(["controller", "--ros-args", "--params-file", str(params),
                            "-r", f"__ns:={NAMESPACE}"], ros_env(DOMAIN_ID)) as process:
        yield process


def test_params_file_loads_into_the_controller_node(controller):
    expected = yaml.safe_load((CONFIG / "tuned_tdof_npid.params.yaml").read_text())["/**"]["ros__parameters"]
    with ros_context(DOMAIN_ID) as context:
        assert node_parameters(context) == expected
    assert controller.alive(), controller.output()


def test_tune_apply_sets_the_gains_on_the_running_node(controller):
    command = [sys.executable, "-m", "reactor_sim.tools.cli", "tune", "--swarm", "4", "--iterations", "2",
               "--seed", "5", "--tune-sigma", "--quiet", "--json", "--apply", NODE]
    done = subprocess.run(command, env=ros_env(DOMAIN_ID), cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    report = json.loads(done.stdout)
    assert report["applied"] == "ok"
    with ros_context(DOMAIN_ID) as context:
        values = node_parameters(context, ["controller_type", *report["gains"]])
    assert values == {"controller_type": "tdof_npid"} | report["gains"]
    assert controller.alive(), controller.output()


def test_rejected_gain_and_missing_node_are_reported(controller, monkeypatch):
    from reactor_sim.tools.apply import apply_gains
    from reactor_sim.errors import UserError

    monkeypatch.setenv("ROS_DOMAIN_ID", str(DOMAIN_ID))
    good = {"kp": 1.0, "ki": 0.5, "kd": 0.1, "alpha": 0.0, "beta": 0.0, "n": 10.0}
    with ros_context(DOMAIN_ID) as context:
        before = node_parameters(context)
    with pytest.raises(UserError, match=f"{NODE} rejected the gains, none applied: .*sigma"):
        apply_gains(NODE, "tdof_npid", good | {"sigma": -1.0})
    with ros_context(DOMAIN_ID) as context:
        assert node_parameters(context) == before
    with pytest.raises(UserError, match="no service /nobody/controller/set_parameters_atomically within 1 s"):
        apply_gains("/nobody/controller", "tdof_npid", good | {"sigma": 1.0}, timeout=1.0)
    assert wait_until(controller.alive, 0.1)
