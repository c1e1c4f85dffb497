"""
The plant's parts in the tclab node (reactor_sim.ros.lockstep, failsafe, safety; plant.inputs).

The tclab node runs the lockstep protocol as the plant does: a slow controller whose publisher is matched is
waited for (WARN), a gone one ends the run (ERROR, exit 3); its inputs get the plant's checks. The node is not
spun: its callbacks are called directly. Domain 91.
"""
from __future__ import annotations

import os
import time

import pytest

from tests.rosgraph import wait_until

pytestmark = pytest.mark.ros

DOMAIN = 91
NAMESPACE = f"/lockstep_parts_{os.getpid()}"
TIMEOUT_S = 0.3


def joint(name: str, value: float, stamp_ns: int = 0):
    from sensor_msgs.msg import JointState

    msg = JointState(name=[name], position=[value])
    msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(stamp_ns, 1_000_000_000)
    return msg


@pytest.fixture
def tclab_node():
    import rclpy

    from reactor_sim.nodes.tclab import TCLabNode

    os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    rclpy.init(args=["tclab", "--ros-args", "-r", f"__ns:={NAMESPACE}", "-p", "lockstep:=true",
                     "-p", f"controller_timeout:={TIMEOUT_S}", "-p", "retry_interval:=0.05"], domain_id=DOMAIN)
    try:
        node = TCLabNode()
        yield node
        node.destroy_node()
    finally:
        rclpy.try_shutdown()


def test_the_tclab_node_steps_on_both_inputs_of_the_sample_and_checks_them_as_the_plant(tclab_node):
    node = tclab_node
    node.on_control_input(joint("u", 0.5))
    assert node.samples.k == 0                               # the disturbance of sample 0 is missing
    node.on_disturbance(joint("d", 0.0))
    assert node.samples.k == 1 and node.samples.stamp == 1_000_000_000
    node.on_control_input(joint("x", 0.5, 1_000_000_000))
    node.on_control_input(joint("u", float("nan"), 1_000_000_000))
    node.on_disturbance(joint("d", 7.0, 1_000_000_000))       # clamped to 1
    assert node.samples.k == 1 and node.samples.disturbances == {1_000_000_000: 1.0}
    node.on_control_input(joint("u", -2.0, 1_000_000_000))    # clamped to 0
    assert node.samples.k == 2
    counts = node.diagnostics.counts
    assert (counts["rejected_control_input_misnamed"], counts["rejected_control_input_nonfinite"],
            counts["clamped_disturbance"], counts["clamped_control_input"]) == (1, 1, 1, 1)


def test_the_tclab_node_waits_for_a_slow_controller_and_stops_only_for_a_gone_one(tclab_node):
    from diagnostic_msgs.msg import DiagnosticStatus
    from rclpy.node import Node
    from sensor_msgs.msg import JointState

    from reactor_sim.ros.lockstep import EXIT_INPUT_GONE
    from reactor_sim.ros.qos import SAMPLE_QOS

    node = tclab_node
    node.on_control_input(joint("u", 0.5))
    node.on_disturbance(joint("d", 0.0))
    assert node.samples.k == 1 and node.samples.stepped
    peer = Node("slow_controller", namespace=NAMESPACE)
    publishers = [peer.create_publisher(JointState, topic, SAMPLE_QOS) for topic in ("control_input", "disturbance")]
    inputs = node.samples.inputs.values()
    assert wait_until(lambda: all(s.get_publisher_count() == 1 for s in inputs), 10)
    time.sleep(2 * TIMEOUT_S)
    node.samples.watch()
    node.samples.watch()
    assert node.exit_code is None and node.diagnostics.level == DiagnosticStatus.WARN
    assert node.diagnostics.message.startswith("waiting for control_input and disturbance of sample t = 1 s for ")
    assert node.diagnostics.counts["republished_samples"] >= 1
    for publisher in publishers:
        peer.destroy_publisher(publisher)
    assert wait_until(lambda: all(s.get_publisher_count() == 0 for s in inputs), 10)
    node.samples.watch()                                     # unmatched from now on
    assert node.exit_code is None
    time.sleep(2 * TIMEOUT_S)
    node.samples.watch()
    assert node.exit_code == EXIT_INPUT_GONE and node.diagnostics.level == DiagnosticStatus.ERROR
    assert node.diagnostics.message == (
        f"lockstep: no control_input and no disturbance for sample t = 1 s, and no publisher of it matched for "
        f"controller_timeout {TIMEOUT_S} s (its node is gone): experiment stopped")
    peer.destroy_node()
