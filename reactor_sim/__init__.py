"""
reactor_sim: the plant side of the batch-reactor temperature-control system.

ROS-free: :mod:`reactor_sim.plant` (model, instruments, profiles, metrics). Over the controller side
(:mod:`reactor_control`): the rclpy helpers :mod:`reactor_sim.ros`, every node :mod:`reactor_sim.nodes`, the
runner and the commands :mod:`reactor_sim.tools`.
"""
