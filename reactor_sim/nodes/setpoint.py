"""
setpoint node: the setpoint ys(t) on `setpoint` (sensor_msgs/Temperature, °C), from reactor_sim.plant.profiles.

Profiles: constant, step, schedule of steps, the exponential trajectory of eq. 3.20; every field is a
ROS parameter changeable at run time (see reactor_sim.ros.profile_node.ProfileNode).
"""
from __future__ import annotations

from sensor_msgs.msg import Temperature

from reactor_control.loop.node_defaults import SETPOINT_FIELDS
from reactor_sim.plant.profiles import SETPOINT_PROFILES
from reactor_sim.ros.node_runtime import run_node
from reactor_sim.ros.profile_node import ProfileNode


class SetpointNode(ProfileNode):
    NODE_NAME = "setpoint"
    KINDS = SETPOINT_PROFILES
    FIELDS = SETPOINT_FIELDS
    TOPIC = "setpoint"

    def make_message(self):
        return Temperature()

    def set_value(self, value: float) -> None:
        self.msg.temperature = value


def main(args=None) -> int:
    return run_node(SetpointNode, args)
