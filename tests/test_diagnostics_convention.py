"""
Issue 14, case 12: diagnostics in the ROS convention.

Every node of every loop publishes on the absolute `/diagnostics` (where diagnostic_aggregator and rqt_robot_monitor
listen), its status named by its fully qualified name, hardware_id the loop's reactor; a reader of one loop takes the
statuses named in its namespace. Real node processes of two hand-started loops.
"""
from __future__ import annotations

import os

import pytest

from reactor_control.loop.ros_names import hardware_id, status_node
from tests.rosgraph import NodeProcess, ros_context, ros_env, wait_until

pytestmark = pytest.mark.ros

DOMAIN_ID = 205


def test_status_node_takes_only_the_nodes_of_its_namespace():
    assert status_node("/r1/plant", "r1") == status_node("/r1/plant", "/r1/") == "plant"
    assert status_node("/r2/plant", "r1") is None and status_node("/r1x/plant", "r1") is None
    assert status_node("/plant", "") == status_node("/plant", "/") == "plant"
    assert status_node("/r1/plant", "") is None and status_node("/r1/sub/plant", "r1") is None
    assert hardware_id("/r1") == "reactor_sim:/r1"


def test_every_node_publishes_on_slash_diagnostics_named_by_its_fully_qualified_name():
    from diagnostic_msgs.msg import DiagnosticArray
    from rclpy.executors import SingleThreadedExecutor

    from reactor_sim.ros.qos import DIAGNOSTICS_QOS

    loops = [f"/dg{os.getpid()}_{i}" for i in (1, 2)]
    env = ros_env(DOMAIN_ID)
    processes = [NodeProcess.start([name, "--ros-args", "-r", f"__ns:={namespace}", *arguments], env)
                 for namespace in loops
                 for name, arguments in (("plant", ["-p", "running:=false"]), ("controller", []), ("setpoint", []))]
    statuses = {}
    try:
        with ros_context(DOMAIN_ID) as context:
            import rclpy

            probe = rclpy.create_node("aggregator", context=context)
            executor = SingleThreadedExecutor(context=context)
            executor.add_node(probe)
            probe.create_subscription(DiagnosticArray, "/diagnostics", lambda m: statuses.update(
                {s.name: s.hardware_id for s in m.status}), DIAGNOSTICS_QOS)
            expected = {f"{namespace}/{name}" for namespace in loops for name in ("plant", "controller", "setpoint")}
            assert wait_until(lambda: expected <= set(statuses), 60,
                              spin=lambda t: executor.spin_once(timeout_sec=t)), \
                (sorted(statuses), [p.output() for p in processes])
            assert probe.count_publishers("/diagnostics") == 6
            assert all(probe.count_publishers(f"{namespace}/diagnostics") == 0 for namespace in loops)
            executor.shutdown()
            probe.destroy_node()
    finally:
        for process in processes:
            process.kill_group()
    assert {name: statuses[name] for name in expected} == {
        name: f"reactor_sim:{name.rsplit('/', 1)[0]}" for name in expected}
    assert {status_node(name, loops[0][1:]) for name in expected} == {"plant", "controller", "setpoint", None}
