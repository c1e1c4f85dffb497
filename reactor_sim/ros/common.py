"""Shared rclpy helpers for the nodes: QoS profiles, sim-time stamps, parameter descriptors, diagnostics.

Every sample of the graph is stamped with its sim time t_k = k·h (docs/architecture.md); stamps are
compared as integer nanoseconds so that a lockstep run pairs samples exactly.
"""
from __future__ import annotations

import math
import signal
import sys
from dataclasses import fields as dataclass_fields

import rclpy
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor, SetParametersResult
from rclpy.event_handler import PublisherEventCallbacks
from rclpy.exceptions import ParameterException
from rclpy.executors import ExternalShutdownException
from rclpy.experimental import EventsExecutor
from rclpy.impl.implementation_singleton import rclpy_implementation
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.signals import SignalHandlerOptions
from rosgraph_msgs.msg import Clock

from reactor_sim.ros import start_checks
from reactor_sim.core.profiles import PAIR_FIELDS, ProfileError, profile_from_spec

RCLError = rclpy_implementation.RCLError
NANOSECONDS = 1_000_000_000
#: Samples a reader may fall behind a writer without losing one. Lockstep does not wait for the runner's
#: monitor or the recorder, which on a loaded machine can lag by thousands of samples; Fast DDS allocates
#: the history as it fills, so the depth costs memory only for samples actually held.
HISTORY_DEPTH = 100_000

#: every stamped sample (temperature, control_input, ...): reliable, KEEP_LAST HISTORY_DEPTH.
SAMPLE_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=HISTORY_DEPTH,
                        reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.VOLATILE)
#: setpoint and disturbance: as SAMPLE_QOS, and a late joiner receives the values already published.
LATCHED_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=HISTORY_DEPTH,
                         reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL)
#: /clock: reliable and as deep as the samples, so that a lagging recorder keeps every tick.
CLOCK_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=HISTORY_DEPTH,
                       reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.VOLATILE)
DIAGNOSTICS_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=100,
                             reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.VOLATILE)

WARN_THROTTLE_S = 5.0
EXIT_USER_ERROR = 2


def stamp_ns(stamp) -> int:
    """builtin_interfaces/Time as integer nanoseconds."""
    return stamp.sec * NANOSECONDS + stamp.nanosec


def set_stamp(stamp, ns: int) -> None:
    """Write integer nanoseconds into a builtin_interfaces/Time in place."""
    stamp.sec, stamp.nanosec = divmod(ns, NANOSECONDS)


def sample_stamp_ns(k: int, h: float) -> int:
    """The stamp of sample k, t_k = k·h, in nanoseconds."""
    return round(k * h * NANOSECONDS)


def sample_time(ns: int, h: float) -> float:
    """Sim time of a stamp: exactly k·h (the offline grid) when the stamp is sample k's, else ns·1e-9."""
    k = round(ns / (h * NANOSECONDS))
    return k * h if sample_stamp_ns(k, h) == ns else ns / NANOSECONDS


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


class Diagnostics:
    """The node's counters and state on `diagnostics` (diagnostic_msgs/DiagnosticArray).

    Besides the counters, each status carries ``subscribers <topic>``: how many readers each watched
    publisher has matched (writer side), published again whenever that changes; the runner starts
    the plant only once every writer reaches every reader it must not miss a sample for.

    ``rejected_parameter_changes`` counts every parameter change refused (rclpy's type, read-only and range
    checks and the node's own): changes requested (pre-set callback) minus changes applied (post-set).
    """

    OK = DiagnosticStatus.OK
    WARN = DiagnosticStatus.WARN
    ERROR = DiagnosticStatus.ERROR

    def __init__(self, node, period: float = 1.0):
        self.node = node
        self.counts: dict[str, int] = {}
        self.level = self.OK
        self.message = "ok"
        self._publisher = node.create_publisher(DiagnosticArray, "diagnostics", DIAGNOSTICS_QOS)
        self._name = node.get_fully_qualified_name()
        self._timer = node.create_timer(period, self.publish)
        self._parameter_changes = {"requested": 0, "applied": 0}
        node.add_pre_set_parameters_callback(self._on_parameter_request)
        node.add_post_set_parameters_callback(self._on_parameter_applied)
        self._watched = []

    def create_publisher(self, msg_type, topic: str, qos):
        """node.create_publisher, its matched reader count reported here (and published when it changes)."""
        publisher = self.node.create_publisher(msg_type, topic, qos, event_callbacks=PublisherEventCallbacks(
            matched=lambda info: self.publish()))
        self._watched.append(publisher)
        return publisher

    def _on_parameter_request(self, parameters):
        self._parameter_changes["requested"] += 1
        return parameters

    def _on_parameter_applied(self, parameters) -> None:
        self._parameter_changes["applied"] += 1

    def count(self, key: str) -> int:
        self.counts[key] = self.counts.get(key, 0) + 1
        return self.counts[key]

    def report(self, level, message: str) -> None:
        """Change the node's state (OK/WARN/ERROR with a message) and publish it at once."""
        self.level, self.message = level, message
        self.publish()

    def publish(self) -> None:
        rejected = self._parameter_changes["requested"] - self._parameter_changes["applied"]
        if rejected:
            self.counts["rejected_parameter_changes"] = rejected
        status = DiagnosticStatus(level=self.level, name=self._name, message=self.message,
                                  hardware_id=self.node.get_name(),
                                  values=[KeyValue(key=k, value=str(v)) for k, v in sorted(self.counts.items())])
        status.values.extend(KeyValue(key=f"subscribers {p.topic_name}", value=str(p.get_subscription_count()))
                             for p in self._watched)
        array = DiagnosticArray(status=[status])
        array.header.stamp = self.node.get_clock().now().to_msg()
        self._publisher.publish(array)


class NodeStartError(Exception):
    """A parameter value given at start that the node cannot run with (reported in one line, exit 2)."""


STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM)
#: how often the spin loop of a node looks at the stop flag set by SIGINT/SIGTERM (s)
STOP_POLL_S = 0.1


def ignore_stop_signals() -> None:
    """SIGINT and SIGTERM ignored for the rest of the process (a node already stopping)."""
    for sig in STOP_SIGNALS:
        signal.signal(sig, signal.SIG_IGN)


def run_node(node_class, args=None) -> int:
    """main() of every node: init, spin until shutdown, return the exit code.

    The executor is rclpy's EventsExecutor (C++ event queue, one thread like SingleThreadedExecutor):
    on this graph it needs about a third of the CPU time per sample of SingleThreadedExecutor, whose
    Python wait-set rebuild on every wake-up dominates a node's cost (bench/bench_graph.py).

    A node ends the spin by setting ``node.exit_code``. SIGINT and SIGTERM, once or several times in a row
    (Ctrl-C pressed twice, `ros2 launch` forwarding a SIGINT the node already got), only set a stop flag
    that the spin loop reads every STOP_POLL_S; once the loop ends both are ignored (SIG_IGN, which the
    interpreter keeps through its finalization, where it would restore the default, fatal action): no
    KeyboardInterrupt is ever raised, so none can hit rclpy's teardown (a second one there aborts the
    process), and the node exits 0. A NodeStartError (bad
    start parameter) prints one line and returns 2; so do a broken params file, a start value of the
    wrong type or out of range and a params-file key the node does not have
    (reactor_sim.ros.start_checks: the line names the file, the key and the expectation).
    """
    arguments = sys.argv if args is None else args
    stop = []
    for sig in STOP_SIGNALS:
        signal.signal(sig, lambda number, frame: stop.append(number))
    broken = start_checks.params_file_error(arguments)
    if broken:
        print(f"{node_class.NODE_NAME}: error: {broken}", file=sys.stderr)
        return EXIT_USER_ERROR
    try:
        rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    except RCLError as error:
        print(f"{node_class.NODE_NAME}: error: {start_checks.init_error(error, arguments)}", file=sys.stderr)
        return EXIT_USER_ERROR
    executor = EventsExecutor()
    node = None
    try:
        try:
            node = node_class()
        except ParameterException as error:
            raise NodeStartError(start_checks.declare_error(error, arguments, node_class.NODE_NAME)) from None
        unknown = start_checks.unknown_parameter_error(node, arguments)
        if unknown:
            raise NodeStartError(unknown)
        executor.add_node(node)
        while not stop and rclpy.ok() and node.exit_code is None:
            executor.spin_once(timeout_sec=STOP_POLL_S)
    except NodeStartError as error:
        print(f"{node_class.NODE_NAME}: error: {start_checks.start_error(str(error), arguments, node_class.NODE_NAME)}",
              file=sys.stderr)
        return EXIT_USER_ERROR
    except ExternalShutdownException:
        pass
    finally:
        ignore_stop_signals()
        executor.shutdown()
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
    return 0 if node is None or node.exit_code is None else node.exit_code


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
