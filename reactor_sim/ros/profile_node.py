"""ProfileNode: the base of the setpoint and disturbance nodes (a core profile as ROS parameters)."""
from __future__ import annotations

import math
from dataclasses import fields as dataclass_fields

from rcl_interfaces.msg import IntegerRange, ParameterDescriptor
from rclpy.node import Node
from rclpy.parameter import Parameter
from rosgraph_msgs.msg import Clock

from reactor_sim.core.profiles import PAIR_FIELDS, ProfileError, profile_from_spec
from reactor_sim.ros.diagnostics import Diagnostics
from reactor_sim.ros.node_runtime import NodeStartError
from reactor_sim.ros.parameters import ACCEPTED, descriptor, float_descriptor, rejected
from reactor_sim.ros.qos import CLOCK_QOS, LATCHED_QOS
from reactor_sim.ros.stamps import NANOSECONDS, sample_stamp_ns, sample_time, set_stamp, stamp_ns


class ProfileNode(Node):
    """Base of the setpoint and disturbance nodes: a reactor_sim.core.profiles profile as ROS parameters.

    Parameters: ``profile`` (its name) and every field of every profile in ``KINDS``, each unset unless
    given (a schedule's ``steps``, a table's ``points`` flattened to [t0, v0, t1, v1, ...]); the profile is built with
    profile_from_spec from ``profile`` and the fields it has, so a value it rejects is rejected here
    with the same reason. Lockstep: on each /clock tick t_k the values up to t_(k+lookahead), each stamped
    with its sample time (docs/architecture.md, lockstep protocol step 2). Real time:
    every h wall seconds the value at the newest /clock time (time since start without a /clock).
    Published with LATCHED_QOS, so a late joiner receives the current value.
    """

    NODE_NAME = ""
    KINDS: dict = {}
    TOPIC = ""

    def __init__(self):
        super().__init__(self.NODE_NAME)
        self.exit_code = None
        self.field_types = {}
        for cls in self.KINDS.values():
            for f in dataclass_fields(cls):
                self.field_types[f.name] = (Parameter.Type.DOUBLE_ARRAY if f.name in PAIR_FIELDS else
                                            Parameter.Type.INTEGER if isinstance(f.default, int)
                                            and not isinstance(f.default, bool) else Parameter.Type.DOUBLE)
        self.declare_parameter("profile", "constant", descriptor(
            f"{self.TOPIC} profile", additional_constraints=f"one of {sorted(self.KINDS)}"))
        for name, kind in sorted(self.field_types.items()):
            users = sorted(k for k, cls in self.KINDS.items() if name in {f.name for f in dataclass_fields(cls)})
            text = f"field {name} of the profiles {users}" + (" as [t0, v0, t1, v1, ...]" if name in PAIR_FIELDS else "")
            self.declare_parameter(name, kind, descriptor(text))
        self.declare_parameter("h", 0.05, float_descriptor("sample time, s", 1e-6, None, read_only=True))
        self.declare_parameter("lockstep", True, descriptor("publish on each /clock tick (else every h s)",
                                                            read_only=True))
        self.declare_parameter("lookahead", 1, ParameterDescriptor(
            description="lockstep: on /clock t_k publish up to t_(k+lookahead), so that the value is there "
                        "before the plant's sample (a run-time change applies from the first sample not yet sent)",
            read_only=True, integer_range=[IntegerRange(from_value=0, to_value=100, step=1)]))
        self.declare_own_parameters()
        self.h = self.get_parameter("h").value
        self.lookahead = self.get_parameter("lookahead").value
        self.sent: dict[int, float] = {}
        self.clock_k = -1
        self.lockstep = self.get_parameter("lockstep").value
        values = self.profile_values()
        try:
            self.profile = self.build(values)
        except ProfileError as error:
            raise NodeStartError(str(error)) from None
        self.clock_ns = None
        self.started = self.get_clock().now().nanoseconds
        self.msg = self.make_message()
        self.diagnostics = Diagnostics(self)
        self.publisher = self.diagnostics.create_publisher(type(self.msg), self.TOPIC, LATCHED_QOS)
        self.create_subscription(Clock, "/clock", self.on_clock, CLOCK_QOS)
        if not self.lockstep:
            self.create_timer(self.h, self.on_timer)
        self.add_on_set_parameters_callback(self.on_set_parameters)

    def declare_own_parameters(self) -> None:
        """A subclass's further parameters, declared before the parameter callbacks are attached."""

    def make_message(self):
        raise NotImplementedError

    def set_value(self, value: float) -> None:
        raise NotImplementedError

    def profile_values(self) -> dict:
        """profile and every field parameter (None where unset)."""
        return {name: self.get_parameter_or(name).value for name in ("profile", *self.field_types)}

    def build(self, values: dict):
        """The profile of ``values`` (parameter name -> value, None where unset)."""
        name = values["profile"]
        spec = {"profile": name}
        cls = self.KINDS.get(name)
        for f in dataclass_fields(cls) if cls else ():
            value = values.get(f.name)
            if value is None:
                continue
            if not all(math.isfinite(v) for v in (value if f.name in PAIR_FIELDS else [value])):
                raise ProfileError(f"{self.TOPIC}.{f.name}: expected finite numbers, got {value!r}")
            if f.name in PAIR_FIELDS:
                if len(value) % 2:
                    raise ProfileError(f"{self.TOPIC}.{f.name}: expected pairs [t0, v0, t1, v1, ...], got "
                                       f"{list(value)}")
                value = [[value[i], value[i + 1]] for i in range(0, len(value), 2)]
            spec[f.name] = value
        return profile_from_spec(spec, self.KINDS, self.TOPIC)

    def on_set_parameters(self, parameters):
        changes = {p.name: p.value for p in parameters}
        for name in changes:
            if name != "profile" and name not in self.field_types:
                return rejected(name, changes[name], "cannot be changed while the node runs")
        values = self.profile_values()
        values.update(changes)
        used = {f.name for f in dataclass_fields(self.KINDS[values["profile"]])} \
            if values["profile"] in self.KINDS else set()
        for name in changes:
            if name != "profile" and name not in used:
                return rejected(name, changes[name], f"not a field of profile {values['profile']!r} "
                                                     f"(fields: {sorted(used)})")
        try:
            profile = self.build(values)
        except ProfileError as error:
            name = next(iter(changes))
            return rejected(name, changes[name], str(error))
        self.profile = profile
        return ACCEPTED

    def on_clock(self, msg) -> None:
        """Lockstep: on /clock t_k publish the samples up to t_{k+lookahead} not yet sent; when t_k repeats
        (the plant re-publishes a sample whose inputs were lost) send the same values again."""
        self.clock_ns = stamp_ns(msg.clock)
        if not self.lockstep:
            return
        k = round(self.clock_ns / (self.h * NANOSECONDS))
        if sample_stamp_ns(k, self.h) != self.clock_ns:
            self.publish(self.clock_ns)
            return
        repeated = k <= self.clock_k
        self.clock_k = k
        for j in range(k, k + self.lookahead + 1):
            if j not in self.sent:
                self.sent[j] = self.publish(sample_stamp_ns(j, self.h))
            elif repeated:
                self.publish(sample_stamp_ns(j, self.h), self.sent[j])
        self.sent.pop(k - 1, None)

    def on_timer(self) -> None:
        self.publish(self.clock_ns if self.clock_ns is not None
                     else self.get_clock().now().nanoseconds - self.started)

    def publish(self, ns: int, value: float | None = None) -> float:
        """The profile's value at the sim time of stamp ns (or the given value), stamped ns; returns it."""
        if value is None:
            value = float(self.profile(sample_time(ns, self.h)))
        self.set_value(value)
        set_stamp(self.msg.header.stamp, ns)
        self.publisher.publish(self.msg)
        return value
