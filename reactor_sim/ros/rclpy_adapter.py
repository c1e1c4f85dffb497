"""
Every use of rclpy's internals (private attributes, the C implementation, experimental API) in one module.

Checked against rclpy 7.1.5 as the ros-jazzy-rclpy 7.1.6 wheel ships it (ROS 2 Jazzy; `pip show
ros-jazzy-rclpy` says 7.1.6, the rclpy it installs says 7.1.5 in its package.xml and egg-info).
tests/test_rclpy_adapter.py asserts each assumption below on the installed rclpy, so a new rclpy that drops
one fails there, by name, rather than deep inside a node. What each use relies on:

- ``RCLError``: ``rclpy.impl.implementation_singleton.rclpy_implementation.RCLError``, the exception rclpy.init
  raises for a broken params file (and a publisher for a failed wait); rclpy exports it nowhere public.
- ``EventsExecutor``: ``rclpy.experimental.EventsExecutor(*, context=None)`` (experimental API), a factory of
  the C++ events executor, an rclpy Executor (``add_node``, ``spin_once(timeout_sec=...)``, ``shutdown``).
- ``parameter_overrides``: ``Node._parameter_overrides``, the dict name -> Parameter of the ``-p`` and
  ``--params-file`` values rclpy applies at declaration, filled in Node.__init__ before any declaration.
- ``declared_parameter_names``: ``Node._parameters``, the dict name -> Parameter of the declared parameters.
- ``NodeWithParameterHooks``: three methods of Node's set path, overridden. ``Node._set_parameters_atomically``
  calls ``_call_pre_set_parameters_callback(list)`` (the pre-set callbacks' lists concatenated, or None
  without one), then ``_check_undeclared_parameters(list)`` (raises ParameterNotDeclaredException), then
  ``_apply_descriptor(parameter, descriptor, check_read_only)`` per parameter (check_read_only False for a
  declaration, True for a set), before any on-set callback.
- ``guard_time_source`` / ``feed_time_source``: ``Node._time_source`` (a TimeSource); its
  ``_subscribe_to_clock_topic()``, called by the ``ros_time_is_active`` setter when sim time turns on, which
  subscribes /clock with ``self.clock_callback`` looked up on the instance (so an instance attribute replaces
  it); ``clock_callback(msg)`` sets the time of the node's clocks.
"""
from __future__ import annotations

from typing import Callable

from rcl_interfaces.msg import SetParametersResult
from rclpy.experimental import EventsExecutor
from rclpy.impl.implementation_singleton import rclpy_implementation
from rclpy.node import Node
from rclpy.parameter import Parameter

__all__ = ("EventsExecutor", "NodeWithParameterHooks", "RCLError", "declared_parameter_names",
           "feed_time_source", "guard_time_source", "parameter_overrides")

#: what rclpy.init raises for a broken params file (rclpy exports it nowhere public)
RCLError = rclpy_implementation.RCLError


def parameter_overrides(node: Node) -> dict[str, Parameter]:
    """Return the ``-p`` and ``--params-file`` values rclpy applies to ``node``'s parameters at declaration."""
    return node._parameter_overrides


def declared_parameter_names(node: Node) -> list[str]:
    """Return the names of ``node``'s declared parameters, sorted."""
    return sorted(node._parameters)


class NodeWithParameterHooks(Node):
    """
    An rclpy Node with three hooks into its parameter-set path, where rclpy offers none.

    ``requested_parameters`` rewrites a request after the pre-set callbacks (one more pre-set callback would
    double the request: rclpy concatenates their lists); ``undeclared_parameters`` may raise for names no
    parameter is declared for (before rclpy's own check); ``set_problem`` refuses a set in its own words
    where rclpy checks the descriptor, before any on-set callback ('' keeps rclpy's answer). Declarations keep
    rclpy's checks as they are.
    """

    def requested_parameters(self, parameters: list[Parameter]) -> list[Parameter]:
        """Rewrite the parameters of a set request, after the pre-set callbacks (kept as they are by default)."""
        return parameters

    def undeclared_parameters(self, names: list[str]) -> None:
        """Refuse names of a set request no parameter is declared for by raising (called only when there are some)."""

    def set_problem(self, parameter: Parameter) -> str:
        """Return why a set of ``parameter`` is refused ('': rclpy's descriptor check answers)."""
        return ""

    def _call_pre_set_parameters_callback(self, parameter_list):
        modified = super()._call_pre_set_parameters_callback(parameter_list)
        return self.requested_parameters(parameter_list if modified is None else modified)

    def _check_undeclared_parameters(self, parameter_list):
        unknown = [parameter.name for parameter in parameter_list if parameter.name not in self._parameters]
        if unknown:
            self.undeclared_parameters(unknown)
        super()._check_undeclared_parameters(parameter_list)

    def _apply_descriptor(self, parameter, descriptor=None, check_read_only=True):
        result = super()._apply_descriptor(parameter, descriptor, check_read_only)
        if not check_read_only:
            return result
        problem = self.set_problem(parameter)
        return SetParametersResult(successful=False, reason=problem) if problem else result


def guard_time_source(node: Node, accept: Callable[[object], bool], subscribe: bool) -> None:
    """
    Let a /clock tick reach ``node``'s clocks only when ``accept(msg)``.

    ``subscribe`` False: the time source never subscribes /clock itself (the node hands it every tick with
    ``feed_time_source``). A time source that subscribed at start (use_sim_time given) subscribes again,
    guarded.
    """
    source = node._time_source
    if not subscribe:
        source._subscribe_to_clock_topic = lambda: None
    take = source.clock_callback

    def clock_callback(msg) -> None:
        if accept(msg):
            take(msg)

    source.clock_callback = clock_callback
    if source.ros_time_is_active:
        source.ros_time_is_active = False
        source.ros_time_is_active = True


def feed_time_source(node: Node, msg) -> None:
    """Hand a /clock tick to ``node``'s clocks (through the guard of ``guard_time_source``)."""
    node._time_source.clock_callback(msg)
