"""
Run-time parameters of the real node graph (processes over Fast DDS), as `ros2 param set` sets them.

Through rcl_interfaces SetParameters: a gain change shows in the following samples, a bad value is refused with a reason
and changes nothing, pid → tdof_npid mid-run keeps u continuous, a setpoint change shows in the setpoint samples and a
bad profile value is refused.

The lockstep plant is paused (running := false) around each change so that the sample it lands on is
known exactly.
"""
from __future__ import annotations

import math
import time

import pytest
import rclpy
from rcl_interfaces.msg import Parameter as ParameterMsg
from rcl_interfaces.srv import GetParameters, SetParameters, SetParametersAtomically
from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter import Parameter
from sensor_msgs.msg import JointState, Temperature

from reactor_control.loop.experiment import load_experiment
from reactor_control.loop.interface import LOOKAHEAD
from reactor_sim.ros.qos import SAMPLE_QOS
from reactor_sim.ros.stamps import stamp_ns
from reactor_sim.tools.node_arguments import format_parameter, node_parameters
from tests.rosgraph import NodeProcess, ros_context, ros_env, wait_until
from conftest import CONFIG

pytestmark = pytest.mark.ros

DOMAIN_ID = 16
NAMESPACE = "params_test"
PID = {"kp": 1.7684, "ki": 3.2153, "kd": 0.0702}
TDOF = {"kp": 1.0971, "ki": 0.1237, "kd": 0.6151, "alpha": 0.0046, "beta": 0.0463, "sigma": 2.0}


class Probe:
    """A client node in the test: samples by index k, parameter calls, pause/resume of the plant."""

    def __init__(self, context, h):
        self.node = rclpy.create_node("probe", namespace=f"/{NAMESPACE}", context=context)
        self.executor = SingleThreadedExecutor(context=context)
        self.executor.add_node(self.node)
        self.h = h
        self.state, self.setpoint = {}, {}
        self.node.create_subscription(JointState, "controller_state", self.on_state, SAMPLE_QOS)
        self.node.create_subscription(Temperature, "setpoint", self.on_setpoint, SAMPLE_QOS)
        self.clients = {}

    def index(self, stamp) -> int:
        return round(stamp_ns(stamp) / (self.h * 1e9))

    def on_state(self, msg):
        self.state[self.index(msg.header.stamp)] = dict(zip(msg.name, msg.position))

    def on_setpoint(self, msg):
        self.setpoint[self.index(msg.header.stamp)] = msg.temperature

    def spin(self, seconds):
        self.executor.spin_once(timeout_sec=seconds)

    def call(self, node, service_type, service, request):
        key = (node, service)
        if key not in self.clients:
            self.clients[key] = self.node.create_client(service_type, f"/{NAMESPACE}/{node}/{service}")
        client = self.clients[key]
        assert wait_until(client.service_is_ready, 30, spin=self.spin), f"{node}/{service} not available"
        future = client.call_async(request)
        self.executor.spin_until_future_complete(future, timeout_sec=30)
        assert future.done(), f"{node}/{service} did not answer"
        return future.result()

    def set(self, node, **values):
        """SetParameters, one parameter a call as `ros2 param set` does: the list of results."""
        request = SetParameters.Request(parameters=[Parameter(k, value=v).to_parameter_msg()
                                                    for k, v in values.items()])
        return self.call(node, SetParameters, "set_parameters", request).results

    def set_atomically(self, node, **values):
        request = SetParametersAtomically.Request(
            parameters=[Parameter(k, value=v).to_parameter_msg() for k, v in values.items()])
        return self.call(node, SetParametersAtomically, "set_parameters_atomically", request).result

    def get(self, node, name):
        response = self.call(node, GetParameters, "get_parameters", GetParameters.Request(names=[name]))
        return Parameter.from_parameter_msg(ParameterMsg(name=name, value=response.values[0])).value

    def last(self) -> int:
        return max(self.state, default=-1)

    def run_until(self, k):
        """Resume the plant until sample k has been answered, then pause; the last answered sample."""
        assert self.set("plant", running=True)[0].successful
        assert wait_until(lambda: self.last() >= k, 60, spin=self.spin), f"stuck at sample {self.last()}"
        assert self.set("plant", running=False)[0].successful
        previous = -1
        while self.last() != previous:          # quiet: nothing answered for 0.5 s
            previous = self.last()
            deadline = time.monotonic() + 0.5
            while time.monotonic() < deadline:
                self.spin(0.05)
        return self.last()


@pytest.fixture(scope="module")
def probe():
    experiment = load_experiment(CONFIG / "pid_setpoint.yaml").with_changes(duration=1000.0)
    env = ros_env(DOMAIN_ID)
    processes = []
    for name, parameters in node_parameters(experiment, "lockstep").items():
        command = [name, "--ros-args", "-r", f"__ns:=/{NAMESPACE}", "-r", f"/clock:=/{NAMESPACE}/clock"]
        for key, value in parameters.items():
            command += ["-p", f"{key}:={format_parameter(value)}"]
        processes.append(NodeProcess.start(command, env))
    try:
        with ros_context(DOMAIN_ID) as context:
            probe = Probe(context, experiment.h)
            assert wait_until(lambda: probe.node.count_publishers("controller_state") == 1
                              and probe.node.count_publishers("setpoint") == 1, 30, spin=probe.spin)
            yield probe
            probe.executor.shutdown()
            probe.node.destroy_node()
    finally:
        outputs = [p.output() for p in processes]
        for process in processes:
            process.kill_group()
        assert all(p.popen.returncode in (0, -2) for p in processes), outputs


def proportional_gain(sample) -> float:
    return sample["p"] / sample["e"]


def test_gain_change_rejection_and_type_switch(probe):
    k0 = probe.run_until(200)
    assert probe.set("controller", kp=3.0)[0].successful
    k1 = probe.run_until(k0 + 100)
    before = [proportional_gain(probe.state[k]) for k in range(k0 - 50, k0 + 1) if abs(probe.state[k]["e"]) > 1e-3]
    after = [proportional_gain(probe.state[k]) for k in range(k0 + 1, k1 + 1) if abs(probe.state[k]["e"]) > 1e-3]
    assert before and after
    assert max(abs(g - PID["kp"]) for g in before) < 1e-9
    assert max(abs(g - 3.0) for g in after) < 1e-9
    assert abs(probe.state[k0 + 1]["u"] - probe.state[k0]["u"]) < 0.05, "gain change bumped u"

    for name, value, expect in (("kp", -1.0, "kp"), ("ki", math.nan, "ki"), ("n", 0.0, "n"),
                                ("sigma", 0.0, "sigma"), ("controller_type", "bogus", "pid"),
                                ("alpha", 2.0, "alpha")):
        result = probe.set("controller", **{name: value})[0]
        assert not result.successful, name
        assert expect in result.reason and result.reason, (name, result.reason)
    assert probe.get("controller", "kp") == 3.0
    assert probe.get("controller", "controller_type") == "pid"
    k2 = probe.run_until(k1 + 50)
    kept = [proportional_gain(probe.state[k]) for k in range(k1 + 1, k2 + 1) if abs(probe.state[k]["e"]) > 1e-3]
    assert kept and max(abs(g - 3.0) for g in kept) < 1e-9

    steps_before = [abs(probe.state[k]["u"] - probe.state[k - 1]["u"]) for k in range(k2 - 20, k2 + 1)]
    assert probe.set_atomically("controller", controller_type="tdof_npid", **TDOF).successful
    k3 = probe.run_until(k2 + 100)
    jump = abs(probe.state[k2 + 1]["u"] - probe.state[k2]["u"])
    assert jump <= max(2.0 * max(steps_before), 1e-3), (jump, steps_before)
    for k in range(k2 + 1, k3 + 1):      # the tdof law from the next sample on: P = Kp((1-α)ys - y), eq. 4.10
        sample = probe.state[k]
        ys, y = probe.setpoint[k], probe.setpoint[k] - sample["e"]
        assert sample["p"] == pytest.approx(TDOF["kp"] * ((1 - TDOF["alpha"]) * ys - y), abs=1e-9)


def test_setpoint_change_and_rejected_profile_values(probe):
    k0 = probe.run_until(probe.last() + 10)
    assert probe.set("setpoint", final=60.0)[0].successful
    k1 = probe.run_until(k0 + LOOKAHEAD + 20)
    switched = min(k for k in range(k0, k1 + 1) if probe.setpoint[k] == 60.0)
    assert k0 < switched <= k0 + LOOKAHEAD + 1      # from the first sample not yet sent (the tick's window)
    assert all(probe.setpoint[k] == 50.0 for k in range(k0, switched))
    assert all(probe.setpoint[k] == 60.0 for k in range(switched, k1 + 1))
    for values, expect in (({"profile": "bogus"}, "expected one of"), ({"steps": [1.0, 2.0, 3.0]}, "pairs"),
                           ({"final": math.nan}, "finite")):
        result = probe.set("setpoint", **values)[0]
        assert not result.successful and expect in result.reason, (values, result.reason)
    assert not probe.set_atomically("disturbance", profile="sine", period=-1.0).successful
    assert probe.get("setpoint", "final") == 60.0
    assert probe.get("disturbance", "profile") == "constant"
