"""
disturbance node: d(t) added to dT/dt (°C/s) on `disturbance` (sensor_msgs/JointState, name [d]).

Profiles: constant, step, schedule, pulse, ramp, sine, seeded noise from reactor_sim.plant.profiles; every
field is a ROS parameter changeable at run time (see reactor_sim.ros.profile_node.ProfileNode).
"""
from __future__ import annotations

from sensor_msgs.msg import JointState

from reactor_control.loop.node_defaults import DISTURBANCE_FIELDS
from reactor_sim.plant.profiles import DISTURBANCE_PROFILES
from reactor_sim.ros.node_runtime import run_node
from reactor_sim.ros.profile_node import ProfileNode


class DisturbanceNode(ProfileNode):
    NODE_NAME = "disturbance"
    KINDS = DISTURBANCE_PROFILES
    FIELDS = DISTURBANCE_FIELDS
    TOPIC = "disturbance"

    def make_message(self):
        return JointState(name=["d"], position=[0.0])

    def set_value(self, value: float) -> None:
        self.msg.position[0] = value


def main(args=None) -> int:
    return run_node(DisturbanceNode, args)
