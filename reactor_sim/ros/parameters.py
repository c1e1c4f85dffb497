"""
A node's parameters from the interface table: declarations with descriptors, start checks, run-time answers.

One rule per parameter (reactor_control.loop.interface.Parameter), in the same words at start and at run time:
at start, a value given with ``-p`` or a params file is checked against its entry before it is declared
(run_node prints the refusal in one line naming the file, exit 2); at run time a TableNode checks every
change against its entry where rclpy checks the descriptor (read-only, type, range), before the node's
callback: the entry's words replace rclpy's, and what the descriptor cannot say (choices, open bounds,
finiteness) is refused there too.
"""
from __future__ import annotations

import math

import yaml
from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor, SetParametersResult
from rclpy.exceptions import ParameterNotDeclaredException
from rclpy.parameter import Parameter

from reactor_sim.ros.node_runtime import NodeStartError
from reactor_sim.ros.rclpy_adapter import NodeWithParameterHooks, declared_parameter_names, parameter_overrides

ACCEPTED = SetParametersResult(successful=True)

#: parameters rclpy declares on every node and the node lets change at run time
RCLPY_PARAMETERS = ("use_sim_time",)
#: a non-finite double as `ros2 param set` and `ros2 param load` send it: they read str(value) back as YAML,
#: where 'inf' is no number, so a dumped .inf arrives as the string 'inf'
NON_FINITE_WORDS = {"inf": math.inf, "+inf": math.inf, "-inf": -math.inf, ".inf": math.inf, "-.inf": -math.inf,
                    "nan": math.nan, ".nan": math.nan}


def number_from_words(kind: str, text: str):
    """
    Return the double (or list of doubles) a string of the ros2 CLI stands for; None when it stands for none.

    A list of doubles for ``kind`` 'double_array'; inf and nan are words.
    """
    def number(value):
        if isinstance(value, str):
            return NON_FINITE_WORDS.get(value.strip().lower())
        return float(value) if isinstance(value, (int, float)) and not isinstance(value, bool) else None
    if kind == "double":
        return NON_FINITE_WORDS.get(text.strip().lower())
    try:
        values = yaml.safe_load(text)
    except yaml.YAMLError:
        return None
    numbers = [number(v) for v in values] if isinstance(values, list) and values else [None]
    return None if None in numbers else numbers


def descriptor(entry) -> ParameterDescriptor:
    """Return the ParameterDescriptor of a table entry: description, read-only, its closed range, the rest in words."""
    result = ParameterDescriptor(description=entry.description, read_only=entry.read_only,
                                 additional_constraints=entry.constraints)
    bounds = entry.descriptor_range
    if bounds is not None and entry.type == "double":
        result.floating_point_range = [FloatingPointRange(from_value=bounds[0], to_value=bounds[1], step=0.0)]
    elif bounds is not None:
        result.integer_range = [IntegerRange(from_value=bounds[0], to_value=bounds[1], step=1)]
    return result


def declare(node, entries) -> None:
    """
    Declare a node's parameters from its table entries.

    A start value an entry refuses raises NodeStartError (naming the parameter, so that the line names the params file
    that gave it).
    """
    node.parameter_entries = {entry.name: entry for entry in entries}
    overrides = parameter_overrides(node)
    for entry in entries:
        if entry.name in overrides:
            problem = entry.problem(overrides[entry.name].value)
            if problem:
                raise NodeStartError(problem, entry.name)
    for entry in entries:
        initial = Parameter.Type[entry.type.upper()] if entry.default is None else entry.default
        node.declare_parameter(entry.name, initial, descriptor(entry))


class TableNode(NodeWithParameterHooks):
    """
    An rclpy Node whose parameters are declared from the interface table (``declare``).

    A run-time change is checked by its entry where rclpy checks the descriptor (before any on-set callback):
    a value the entry refuses gets the entry's words (the ones it gets at start) instead of rclpy's ('Wrong
    parameter type ...', 'Parameter kp out of range ...'), and the entry's rule beyond the descriptor
    (choices, open bounds, finiteness) refuses it there too. Declarations and read-only parameters keep
    rclpy's check as it is. The hooks are rclpy_adapter.NodeWithParameterHooks'.
    """

    parameter_entries: dict = {}

    def requested_parameters(self, parameters: list) -> list:
        """Read a double given as the string 'inf' (what `ros2 param load` makes of a dump) as the number."""
        result = []
        for parameter in parameters:
            entry = self.parameter_entries.get(parameter.name)
            if entry is not None and entry.type in ("double", "double_array") \
                    and parameter.type_ == Parameter.Type.STRING:
                number = number_from_words(entry.type, parameter.value)
                parameter = parameter if number is None else Parameter(parameter.name, value=number)
            result.append(parameter)
        return result

    def undeclared_parameters(self, names: list[str]) -> None:
        """Refuse as rclpy does, naming the unknown names (rclpy's own message lists none: '... parameter(s): []')."""
        declared = declared_parameter_names(self)
        raise ParameterNotDeclaredException(f"{names} (no parameter of node {self.get_name()}; expected one of "
                                            f"{declared})")

    def set_problem(self, parameter) -> str:
        """Return the entry's refusal of a set value ('' when it takes it, or the parameter is read-only)."""
        entry = self.parameter_entries.get(parameter.name)
        if entry is None or entry.read_only:
            return ""
        value = list(parameter.value) if parameter.type_.name.endswith("_ARRAY") else parameter.value
        return entry.problem(value) or ""


def live_changes(parameters, live: dict, problem=None) -> tuple[dict, SetParametersResult | None]:
    """
    Return the changes a set request makes to a node's live settings ``live`` (rclpy's own parameters passed over).

    Returns (changes, None), or ({}, the refusal) for a parameter that is not live or that ``problem(name,
    value)`` refuses (its words, '' taking it).
    """
    changes = {}
    for parameter in parameters:
        if parameter.name in RCLPY_PARAMETERS:
            continue
        if parameter.name not in live:
            return {}, rejected(parameter.name, parameter.value, "cannot be changed while the node runs")
        why = problem(parameter.name, parameter.value) if problem else ""
        if why:
            return {}, rejected(parameter.name, parameter.value, why)
        changes[parameter.name] = parameter.value
    return changes, None


def rejected(name: str, value, why: str) -> SetParametersResult:
    """
    Return a node's own refusal of a value (beyond its table entry's rule).

    '<name>=<value>: <why>' (a long value cut to its first characters and its length).
    """
    text = repr(value)
    if len(text) > 80:
        text = f"{text[:60]}... ({len(value)} values)" if hasattr(value, "__len__") else f"{text[:60]}..."
    return SetParametersResult(successful=False, reason=f"{name}={text}: {why}")
