"""A node's parameters from the interface table: declarations with descriptors, start checks, run-time answers.

One rule per parameter (reactor_sim.core.interface.Parameter): at start, a value given with ``-p`` or a
params file is checked against its entry before it is declared (run_node prints the refusal in one line
naming the file, exit 2); at run time rclpy checks the type, read-only and the descriptor's range before
the node's callback, and ``refusal`` adds what the descriptor cannot say (choices, open bounds, finiteness).
"""
from __future__ import annotations

from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor, SetParametersResult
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
    overrides = node._parameter_overrides  # the -p and --params-file values rclpy applies at declaration
    for entry in entries:
        if entry.name in overrides:
            problem = entry.problem(overrides[entry.name].value)
            if problem:
                raise NodeStartError(problem, entry.name)
    for entry in entries:
        initial = Parameter.Type[entry.type.upper()] if entry.default is None else entry.default
        node.declare_parameter(entry.name, initial, descriptor(entry))


def refusal(entries, parameters) -> SetParametersResult | None:
    """The table's answer to a run-time change rclpy let through: the first value an entry's rule refuses
    (None: the table accepts every one; the node's own checks follow)."""
    by_name = {entry.name: entry for entry in entries}
    for parameter in parameters:
        entry = by_name.get(parameter.name)
        problem = entry.problem(parameter.value) if entry is not None else None
        if problem:
            return SetParametersResult(successful=False, reason=problem)
    return None


def rejected(name: str, value, why: str) -> SetParametersResult:
    """A node's own refusal of a value (beyond the table's rules): '<name>=<value>: <why>'."""
    return SetParametersResult(successful=False, reason=f"{name}={value!r}: {why}")
