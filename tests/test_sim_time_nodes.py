"""
Sim time in the nodes that hold /clock themselves (the plant publishes it, setpoint and disturbance take it).

Their clocks follow /clock through that one endpoint, and rclpy's time source does not read /clock a second time (one
delivery less per lockstep sample each, bench/bench_graph.py).
"""
from __future__ import annotations

import os

import pytest

from tests.rosgraph import NodeProcess, ros_context, ros_env, spin_for, wait_until

pytestmark = pytest.mark.ros

NAMESPACE = f"/sim_time_{os.getpid()}"
DOMAIN = 185


def node_command(name: str, *parameters: str) -> list:
    command = [name, "--ros-args", "-r", f"__ns:={NAMESPACE}", "-r", f"/clock:={NAMESPACE}/clock"]
    for parameter in parameters:
        command += ["-p", parameter]
    return command


def clock_readers(node, name: str) -> int:
    return sum(info.node_name == name for info in node.get_subscriptions_info_by_topic(f"{NAMESPACE}/clock"))


def test_plant_and_profile_nodes_follow_clock_with_one_endpoint_each():
    import rclpy
    import rclpy.executors
    from diagnostic_msgs.msg import DiagnosticArray

    from reactor_control.loop.ros_names import status_node
    from reactor_sim.ros.qos import DIAGNOSTICS_QOS

    env = ros_env(DOMAIN)
    stamps = {}
    with NodeProcess.start(node_command("setpoint"), env) as setpoint, \
            NodeProcess.start(node_command("plant", "lockstep:=false"), env) as plant, \
            ros_context(DOMAIN) as context:
        node = rclpy.create_node("sim_time_probe", namespace=NAMESPACE, context=context)

        def on_diagnostics(msg):
            for status in msg.status:
                stamps.setdefault(status_node(status.name, NAMESPACE), []).append(
                    msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9)

        node.create_subscription(DiagnosticArray, "/diagnostics", on_diagnostics, DIAGNOSTICS_QOS)
        executor = rclpy.executors.SingleThreadedExecutor(context=context)
        executor.add_node(node)
        spin = spin_for(executor)
        # the real-time plant publishes /clock k·h: its own diagnostics are stamped on that axis, not wall time
        assert wait_until(lambda: any(0.0 < t < 1e4 for t in stamps.get("plant", [])), 60.0, spin=spin), \
            (stamps, plant.output())
        assert wait_until(lambda: clock_readers(node, "setpoint") >= 1, 30.0, spin=spin)   # discovered
        spin(1.0)
        assert clock_readers(node, "setpoint") == 1 and clock_readers(node, "plant") == 0
        # the setpoint node's clock follows the (plant's) /clock it takes for its lockstep samples
        assert wait_until(lambda: any(0.0 < t < 1e4 for t in stamps.get("setpoint", [])), 30.0, spin=spin), \
            (stamps, setpoint.output())
        assert setpoint.alive() and plant.alive()
        node.destroy_node()
