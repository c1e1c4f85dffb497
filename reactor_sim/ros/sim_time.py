"""A node's clocks: sim time from /clock by default (use_sim_time), timers on the steady clock."""
from __future__ import annotations

from rclpy.clock import Clock, ClockType
from rclpy.parameter import Parameter

from reactor_sim.ros.rclpy_adapter import feed_time_source, guard_time_source, parameter_overrides
from reactor_sim.ros.stamps import NANOSECONDS


def wall_timer(node, period: float, callback):
    """
    Return a timer on the steady (wall) clock.

    It runs while sim time stands still (use_sim_time, a paused or waiting lockstep loop), where a timer on the node's
    clock would not.
    """
    return node.create_timer(period, callback, clock=Clock(clock_type=ClockType.STEADY_TIME))


def use_sim_time_by_default(node, clock_in_hand: bool = False) -> None:
    """
    use_sim_time := true unless given at start.

    The plant is a simulator and publishes the sim time on /clock in both modes, so every node's clock (stamps,
    diagnostics, `ros2 topic delay --use-sim-time`) is the sim time of the samples. rclpy's TimeSource raises in its
    /clock callback on a tick with negative seconds, which would end the node, and takes a nanosec field >= 1e9 into a
    time whose stamp no longer fits a message; such ticks are dropped before they get there.

    ``clock_in_hand``: the node publishes /clock (the plant) or subscribes to it anyway (setpoint,
    disturbance) and hands every tick to ``feed_sim_time``, so its time source does not subscribe /clock a
    second time: in lockstep that is one delivery (a message taken, ~half a ping-pong round trip of CPU) less
    per sample and node.
    """
    guard_time_source(node, lambda msg: msg.clock.sec >= 0 and msg.clock.nanosec < NANOSECONDS,
                      subscribe=not clock_in_hand)
    if "use_sim_time" not in parameter_overrides(node):
        node.set_parameters([Parameter("use_sim_time", value=True)])


def feed_sim_time(node, msg) -> None:
    """
    Give a /clock tick the node published or took itself to its clock.

    As use_sim_time_by_default and clock_in_hand need.
    """
    feed_time_source(node, msg)
