"""
DDS discovery stays on this machine unless the user chose otherwise (issue 11, case 12).

Every process of ours that starts rclpy (the nodes, the runner's monitor, recorder, replay, --apply) calls
localhost_by_default() before rclpy.init: with none of ROS_AUTOMATIC_DISCOVERY_RANGE, ROS_STATIC_PEERS or
the deprecated ROS_LOCALHOST_ONLY set, it sets ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST, so a node started
alone (`ros2 run reactor_sim plant`) does not multicast discovery on the network. To open it up, set the
range yourself (`export ROS_AUTOMATIC_DISCOVERY_RANGE=SUBNET`, or ROS_STATIC_PEERS for given hosts).
"""
from __future__ import annotations

import os

#: the variables by which a user chooses how far discovery reaches (any of them set: we leave it alone).
USER_CHOICES = ("ROS_AUTOMATIC_DISCOVERY_RANGE", "ROS_STATIC_PEERS", "ROS_LOCALHOST_ONLY")


def localhost_by_default(environ=None) -> str:
    """
    Set ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST unless the user chose a discovery setting.

    The variable is set in ``environ`` (default os.environ); returns the range in effect ('' when the user's
    ROS_STATIC_PEERS/ROS_LOCALHOST_ONLY decide).
    """
    environ = os.environ if environ is None else environ
    if not any(environ.get(name) for name in USER_CHOICES):
        environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    return environ.get("ROS_AUTOMATIC_DISCOVERY_RANGE", "")
