"""Parameter descriptors and the answers of a node's parameter callback."""
from __future__ import annotations

import math

from rcl_interfaces.msg import FloatingPointRange, ParameterDescriptor, SetParametersResult


def float_descriptor(description: str, low: float | None = None, high: float | None = None,
                     read_only: bool = False) -> ParameterDescriptor:
    """A double parameter's descriptor, with a FloatingPointRange [low, high] when given."""
    descriptor = ParameterDescriptor(description=description, read_only=read_only)
    if low is not None or high is not None:
        descriptor.floating_point_range = [FloatingPointRange(
            from_value=-math.inf if low is None else float(low),
            to_value=math.inf if high is None else float(high), step=0.0)]
    return descriptor


def descriptor(description: str, read_only: bool = False, additional_constraints: str = "") -> ParameterDescriptor:
    return ParameterDescriptor(description=description, read_only=read_only,
                               additional_constraints=additional_constraints)


def rejected(name: str, value, why: str) -> SetParametersResult:
    """The answer to a bad parameter value: '<name>=<value>: <why>'."""
    return SetParametersResult(successful=False, reason=f"{name}={value!r}: {why}")


ACCEPTED = SetParametersResult(successful=True)

#: parameters rclpy declares on every node and the node lets change at run time
RCLPY_PARAMETERS = ("use_sim_time",)
