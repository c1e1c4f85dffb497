"""
Node-level fault behaviour of the real graph (processes over Fast DDS).

Non-finite and out-of-range inputs never reach the model and are counted; in real time a silent controller is replaced
by the fail-safe u and the plant resumes when control_input returns.
"""
from __future__ import annotations

import math
import os
import signal

import pytest
import rclpy
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from rclpy.executors import SingleThreadedExecutor
from sensor_msgs.msg import JointState, Temperature

from conftest import CONFIG
from reactor_control.loop.experiment import load_experiment
from reactor_control.loop.ros_names import status_node
from reactor_sim.ros.qos import DIAGNOSTICS_QOS, SAMPLE_QOS
from reactor_sim.tools.node_arguments import format_parameter, node_parameters
from tests.rosgraph import NodeProcess, ros_context, ros_env, wait_until

pytestmark = pytest.mark.ros

DOMAIN_ID = 18
NAMESPACE = "faults_test"


class Watch:
    """Subscribes the plant's temperature and everyone's diagnostics; publishes on the input topics."""

    def __init__(self, context):
        self.node = rclpy.create_node("fault_probe", namespace=f"/{NAMESPACE}", context=context)
        self.executor = SingleThreadedExecutor(context=context)
        self.executor.add_node(self.node)
        self.temperatures, self.status = [], {}
        self.node.create_subscription(Temperature, "temperature", lambda m: self.temperatures.append(m.temperature),
                                      SAMPLE_QOS)
        self.node.create_subscription(DiagnosticArray, "/diagnostics", self.on_diagnostics, DIAGNOSTICS_QOS)
        self.control = self.node.create_publisher(JointState, "control_input", SAMPLE_QOS)
        self.disturbance = self.node.create_publisher(JointState, "disturbance", SAMPLE_QOS)
        self.messages = []

    def on_diagnostics(self, msg):
        for status in msg.status:
            node = status_node(status.name, NAMESPACE)
            if node is None:
                continue
            values = {v.key: v.value for v in status.values}
            self.status[node] = (status.level, status.message, values)
            self.messages.append((node, status.level, status.message))

    def spin(self, seconds):
        self.executor.spin_once(timeout_sec=seconds)

    def count(self, node, key) -> int:
        return int(self.status.get(node, (0, "", {}))[2].get(key, 0))


@pytest.fixture
def realtime_graph():
    experiment = load_experiment(CONFIG / "pid_disturbance.yaml").with_changes(duration=600.0)
    parameters = node_parameters(experiment, "realtime")
    parameters["plant"].update(running=True, controller_timeout=0.5, real_time_factor=2.0)
    env = ros_env(DOMAIN_ID)
    processes = {}
    for name, params in parameters.items():
        command = [name, "--ros-args", "-r", f"__ns:=/{NAMESPACE}", "-r", f"/clock:=/{NAMESPACE}/clock"]
        for key, value in params.items():
            command += ["-p", f"{key}:={format_parameter(value)}"]
        processes[name] = NodeProcess.start(command, env)
    try:
        with ros_context(DOMAIN_ID) as context:
            watch = Watch(context)
            assert wait_until(lambda: len(watch.temperatures) > 10 and "controller" in watch.status, 60,
                              spin=watch.spin), [p.output() for p in processes.values()]
            yield watch, processes
            watch.executor.shutdown()
            watch.node.destroy_node()
    finally:
        for process in processes.values():
            if process.alive():
                os.killpg(process.pid, signal.SIGCONT)
            process.kill_group()


def test_bad_inputs_are_rejected_counted_and_never_integrated(realtime_graph):
    watch, _ = realtime_graph
    for value in (math.nan, math.inf, -math.inf):
        watch.control.publish(JointState(name=["u"], position=[value]))
        watch.disturbance.publish(JointState(name=["d"], position=[value]))
    watch.control.publish(JointState(name=["u"], position=[7.0]))
    watch.control.publish(JointState(name=["u"], position=[]))
    assert wait_until(lambda: watch.count("plant", "rejected_control_input_nonfinite") >= 4
                      and watch.count("plant", "rejected_disturbance_nonfinite") >= 3
                      and watch.count("plant", "clamped_control_input") >= 1, 10, spin=watch.spin), watch.status
    seen = len(watch.temperatures)
    assert wait_until(lambda: len(watch.temperatures) > seen + 20, 10, spin=watch.spin)
    assert all(math.isfinite(t) and 40.0 < t < 60.0 for t in watch.temperatures)


def test_silent_controller_gives_failsafe_and_recovers(realtime_graph):
    watch, processes = realtime_graph
    os.kill(processes["controller"].pid, signal.SIGSTOP)
    assert wait_until(lambda: watch.count("plant", "failsafe_engaged") >= 1, 10, spin=watch.spin), watch.status
    assert any(node == "plant" and level == DiagnosticStatus.WARN and "fail-safe u = 0.0" in message
               for node, level, message in watch.messages)
    start = len(watch.temperatures)
    assert wait_until(lambda: len(watch.temperatures) > start + 20, 10, spin=watch.spin)
    falling = watch.temperatures[start:]
    assert falling[-1] < falling[0], "full cooling (u = 0) lowers T"
    os.kill(processes["controller"].pid, signal.SIGCONT)
    assert wait_until(lambda: watch.status["plant"][0] == DiagnosticStatus.OK and "back" in watch.status["plant"][1],
                      10, spin=watch.spin), watch.status["plant"]
