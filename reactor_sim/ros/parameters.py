"""A node's parameters from the interface table: declarations with descriptors, start checks, run-time answers.

One rule per parameter (reactor_sim.core.interface.Parameter), in the same words at start and at run time:
at start, a value given with ``-p`` or a params file is checked against its entry before it is declared
(run_node prints the refusal in one line naming the file, exit 2); at run time a TableNode checks every
change against its entry where rclpy checks the descriptor (read-only, type, range), before the node's
callback: the entry's words replace rclpy's, and what the descriptor cannot say (choices, open bounds,
finiteness) is refused there too.
"""
from __future__ import annotations

from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor, SetParametersResult
from rclpy.node import Node
from rclpy.parameter import Parameter

from reactor_sim.ros.node_runtime import NodeStartError

ACCEPTED = SetParametersResult(successful=True)

#: parameters rclpy declares on every node and the node lets change at run time
RCLPY_PARAMETERS = ("use_sim_time",)


def descriptor(entry) -> ParameterDescriptor:
    """The ParameterDescriptor of a table entry: description, read-only, its closed range, the rest in words."""
    result = ParameterDescriptor(description=entry.description, read_only=entry.read_only,
                                 additional_constraints=entry.constraints)
    bounds = entry.descriptor_range
    if bounds is not None and entry.type == "double":
        result.floating_point_range = [FloatingPointRange(from_value=bounds[0], to_value=bounds[1], step=0.0)]
    elif bounds is not None:
        result.integer_range = [IntegerRange(from_value=bounds[0], to_value=bounds[1], step=1)]
    return result


def declare(node, entries) -> None:
    """Declare a node's parameters from its table entries; a start value an entry refuses raises NodeStartError
    (naming the parameter, so that the line names the params file that gave it)."""
    node.parameter_entries = {entry.name: entry for entry in entries}
    overrides = node._parameter_overrides  # the -p and --params-file values rclpy applies at declaration
    for entry in entries:
        if entry.name in overrides:
            problem = entry.problem(overrides[entry.name].value)
            if problem:
                raise NodeStartError(problem, entry.name)
    for entry in entries:
        initial = Parameter.Type[entry.type.upper()] if entry.default is None else entry.default
        node.declare_parameter(entry.name, initial, descriptor(entry))


class TableNode(Node):
    """An rclpy Node whose parameters are declared from the interface table (``declare``).

    A run-time change is checked by its entry in rclpy's descriptor check (``Node._apply_descriptor``, which
    runs before any on-set callback): a value the entry refuses gets the entry's words (the ones it gets at
    start) instead of rclpy's ('Wrong parameter type ...', 'Parameter kp out of range ...'), and the entry's
    rule beyond the descriptor (choices, open bounds, finiteness) refuses it there too. Declarations and
    read-only parameters keep rclpy's check as it is.
    """

    parameter_entries: dict = {}

    def _apply_descriptor(self, parameter, descriptor=None, check_read_only=True):
        result = super()._apply_descriptor(parameter, descriptor, check_read_only)
        entry = self.parameter_entries.get(parameter.name)
        if not check_read_only or entry is None or entry.read_only:
            return result
        value = list(parameter.value) if parameter.type_.name.endswith("_ARRAY") else parameter.value
        problem = entry.problem(value)
        return SetParametersResult(successful=False, reason=problem) if problem else result


def rejected(name: str, value, why: str) -> SetParametersResult:
    """A node's own refusal of a value (beyond its table entry's rule): '<name>=<value>: <why>' (a long value cut
    to its first characters and its length)."""
    text = repr(value)
    if len(text) > 80:
        text = f"{text[:60]}... ({len(value)} values)" if hasattr(value, "__len__") else f"{text[:60]}..."
    return SetParametersResult(successful=False, reason=f"{name}={text}: {why}")
