"""
The assumptions of reactor_sim.ros.rclpy_adapter on the installed rclpy, one test each.

Core-free: rclpy and the adapter only, so that a new rclpy that drops an internal the nodes rely on fails
here by name. Domain 90, localhost discovery.
"""
from __future__ import annotations

import contextlib
import os

import pytest

pytestmark = pytest.mark.ros

DOMAIN_ID = 90


@contextlib.contextmanager
def node_in_context(*args: str, name: str = "adapter_probe", node_class=None):
    """Make a node of ``node_class`` (default rclpy's Node) in a context of its own, started with ``args``."""
    import rclpy
    from rclpy.node import Node

    os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    context = rclpy.Context()
    rclpy.init(args=["probe", "--ros-args", *args] if args else None, context=context, domain_id=DOMAIN_ID)
    node = (node_class or Node)(name, context=context)
    try:
        yield node
    finally:
        node.destroy_node()
        rclpy.try_shutdown(context=context)


def test_rcl_error_is_what_rclpy_init_raises_for_a_broken_params_file(tmp_path):
    import rclpy

    from reactor_sim.ros.rclpy_adapter import RCLError

    broken = tmp_path / "broken.yaml"
    broken.write_text("probe: [this is: not, a params file")
    context = rclpy.Context()
    with pytest.raises(RCLError):
        rclpy.init(args=["probe", "--ros-args", "--params-file", str(broken)], context=context,
                   domain_id=DOMAIN_ID)
    rclpy.try_shutdown(context=context)
    assert issubclass(RCLError, Exception)


def test_events_executor_spins_a_node_once_and_shuts_down():
    from reactor_sim.ros.rclpy_adapter import EventsExecutor

    with node_in_context() as node:
        fired = []
        node.create_timer(0.01, lambda: fired.append(1))
        executor = EventsExecutor(context=node.context)
        executor.add_node(node)
        for _ in range(50):
            executor.spin_once(timeout_sec=0.05)
            if fired:
                break
        executor.shutdown()
        assert fired


def test_parameter_overrides_hold_the_command_line_values_before_any_declaration(tmp_path):
    from reactor_sim.ros.rclpy_adapter import parameter_overrides

    params = tmp_path / "params.yaml"
    params.write_text("adapter_probe:\n  ros__parameters:\n    gain: 2.5\n")
    with node_in_context("-p", "use_sim_time:=true", "--params-file", str(params)) as node:
        overrides = parameter_overrides(node)
        assert overrides["gain"].value == 2.5 and overrides["use_sim_time"].value is True
        assert not node.has_parameter("gain")


def test_declared_parameter_names_are_rclpys_own_and_the_declared_ones_sorted():
    from reactor_sim.ros.rclpy_adapter import declared_parameter_names

    with node_in_context() as node:
        own = declared_parameter_names(node)
        node.declare_parameter("zeta", 1.0)
        node.declare_parameter("alpha", 2.0)
        assert "use_sim_time" in own
        assert declared_parameter_names(node) == sorted([*own, "alpha", "zeta"])


def hooked_probe_class():
    """Return a NodeWithParameterHooks class: it doubles every requested double, refuses negatives, names unknowns."""
    from rclpy.parameter import Parameter

    from reactor_sim.ros.rclpy_adapter import NodeWithParameterHooks

    class Probe(NodeWithParameterHooks):
        def __init__(self, *args, **kwargs):
            self.problems_asked = []
            super().__init__(*args, **kwargs)

        def requested_parameters(self, parameters):
            return [Parameter(p.name, value=2 * p.value) if p.type_ == Parameter.Type.DOUBLE else p
                    for p in parameters]

        def undeclared_parameters(self, names):
            raise KeyError(f"unknown: {names}")

        def set_problem(self, parameter):
            self.problems_asked.append(parameter.name)
            return "negative" if parameter.value < 0 else ""

    return Probe


def test_parameter_hooks_rewrite_refuse_and_name_in_rclpys_set_path():
    from rclpy.parameter import Parameter

    with node_in_context(node_class=hooked_probe_class()) as node:
        node.declare_parameter("gain", 1.0)
        assert node.problems_asked == []                  # a declaration keeps rclpy's check
        result = node.set_parameters([Parameter("gain", value=1.5)])[0]
        assert result.successful and node.get_parameter("gain").value == 3.0
        result = node.set_parameters([Parameter("gain", value=-1.0)])[0]
        assert not result.successful and result.reason == "negative"
        assert node.get_parameter("gain").value == 3.0 and node.problems_asked == ["gain", "gain"]
        with pytest.raises(KeyError, match=r"unknown: \['nope'\]"):
            node.set_parameters([Parameter("nope", value=1.0)])


def test_a_guarded_time_source_takes_only_accepted_ticks_and_subscribes_no_clock_when_told():
    from rosgraph_msgs.msg import Clock

    from reactor_sim.ros.rclpy_adapter import feed_time_source, guard_time_source

    def tick(sec: int) -> Clock:
        msg = Clock()
        msg.clock.sec = sec
        return msg

    with node_in_context("-p", "use_sim_time:=true") as node:
        assert [s.topic_name for s in node.subscriptions] == ["/clock"]   # rclpy's own, at start
        guard_time_source(node, lambda msg: msg.clock.sec < 100, subscribe=False)
        assert [s.topic_name for s in node.subscriptions] == []
        feed_time_source(node, tick(7))
        assert node.get_clock().now().nanoseconds == 7_000_000_000
        feed_time_source(node, tick(200))
        assert node.get_clock().now().nanoseconds == 7_000_000_000


def test_a_guarded_time_source_that_subscribed_at_start_subscribes_again_with_the_guard():
    from rosgraph_msgs.msg import Clock

    from reactor_sim.ros.rclpy_adapter import guard_time_source

    with node_in_context("-p", "use_sim_time:=true") as node:
        guard_time_source(node, lambda msg: msg.clock.sec < 100, subscribe=True)
        (clock,) = [s for s in node.subscriptions if s.topic_name == "/clock"]
        msg = Clock()
        msg.clock.sec = 200
        clock.callback(msg)
        assert node.get_clock().now().nanoseconds == 0
        msg.clock.sec = 5
        clock.callback(msg)
        assert node.get_clock().now().nanoseconds == 5_000_000_000
