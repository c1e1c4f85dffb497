"""
foxglove node: the loop live in Foxglove, through a foxglove-sdk WebSocket server (issue 21).

The node subscribes to every topic of the loop (the interface table's, resolved in its namespace; raw, the CDR
bytes as published) and logs each message, unchanged, on a channel of the SDK's server named by its topic, with
its ROS 2 schema: message encoding "cdr", schema encoding "ros2msg", the message definition with its
dependencies as rosbags generates it for ROS 2 Jazzy (what Foxglove decodes; the bags carry the same). A
stamped message is logged at its own stamp (its sim time), so Foxglove plots a lockstep run on its time axis.

Parameters: the server has the protocol's parameter capability. The parameters of the loop's nodes (`nodes`,
relative to the namespace) are the client's as ``/NS/NODE.NAME``; a get is the nodes' own get_parameters, a
set goes to the node's set_parameters (with the node's type: a whole number given for a double is sent as a
double) and so through the node's own parameter callback. A refused value keeps the node's value and the
refusal is sent to the client as an error status in the node's words ("/NS/NODE.NAME: <reason>").

Diagnostics: OK once a client subscribes (value `client_subscribed <topic>` for each channel), WARN before;
`forwarded_until_ns`: the sample time every sample topic heard from has reached on the server (the runner stops a
run's nodes only once it is the last sample's, as for the recorder, so that a lagging view misses no sample);
`reactor-sim run --foxglove` starts a lockstep loop once a client has subscribed to `temperature`.

foxglove-sdk is imported only here and only when the node starts (`pip install foxglove-sdk`).
"""
from __future__ import annotations

import threading
import time

from rcl_interfaces.msg import Parameter as ParameterMsg
from rcl_interfaces.msg import ParameterType, ParameterValue
from rcl_interfaces.srv import GetParameters, ListParameters, SetParameters
from rclpy.parameter import Parameter as RclpyParameter
from rclpy.parameter import parameter_value_to_python

from reactor_control.loop import interface
from reactor_control.loop.interface import value_type
from reactor_sim.ros.diagnostics import Diagnostics
from reactor_sim.ros.node_runtime import NodeStartError, run_node
from reactor_sim.ros.parameters import TableNode, declare
from reactor_sim.ros.qos import TOPIC_QOS
from reactor_sim.tools.bag import TYPESTORE, base_name, topic_type
from reactor_sim.tools.recorder import cdr_stamp_ns, message_class

#: messages the server holds per client before it drops the oldest: a lockstep run's burst, every sample kept
MESSAGE_BACKLOG = 1 << 18
#: how long a parameter request waits for a node's parameter service, s
SERVICE_TIMEOUT_S = 5.0
#: the parameter types rclpy sends, by ParameterValue field
VALUE_FIELDS = {ParameterType.PARAMETER_BOOL: "bool_value", ParameterType.PARAMETER_INTEGER: "integer_value",
                ParameterType.PARAMETER_DOUBLE: "double_value", ParameterType.PARAMETER_STRING: "string_value",
                ParameterType.PARAMETER_BOOL_ARRAY: "bool_array_value",
                ParameterType.PARAMETER_INTEGER_ARRAY: "integer_array_value",
                ParameterType.PARAMETER_DOUBLE_ARRAY: "double_array_value",
                ParameterType.PARAMETER_STRING_ARRAY: "string_array_value"}


def ros2msg_schema(msgtype: str):
    """Return the foxglove Schema of a ROS 2 message type: its definition and dependencies (ros2msg)."""
    import foxglove

    text, _ = TYPESTORE.generate_msgdef(msgtype, ros_version=2)
    return foxglove.Schema(name=msgtype, encoding="ros2msg", data=text.encode())


def ros_value(kind: int, value) -> ParameterValue:
    """
    Return a client's value as the ParameterValue of the node's type (an int for a double becomes a double).

    For a name the node does not have, of the value's own type (the node's refusal then says so).
    """
    if kind == ParameterType.PARAMETER_NOT_SET:
        return RclpyParameter("value", value=value).get_parameter_value() if value_type(value) else None
    if kind == ParameterType.PARAMETER_DOUBLE and isinstance(value, int) and not isinstance(value, bool):
        value = float(value)
    if kind == ParameterType.PARAMETER_DOUBLE_ARRAY and isinstance(value, list):
        value = [float(v) if isinstance(v, int) and not isinstance(v, bool) else v for v in value]
    result = ParameterValue(type=kind)
    try:
        setattr(result, VALUE_FIELDS[kind], value)
    except (AssertionError, TypeError, ValueError, KeyError):
        return None
    return result


class LiveViewNode(TableNode):
    NODE_NAME = "foxglove"

    def __init__(self):
        super().__init__(self.NODE_NAME)
        self.exit_code = None
        self.server = None
        declare(self, interface.FOXGLOVE)
        try:
            import foxglove
        except ImportError:
            raise NodeStartError("foxglove-sdk is not installed (pip install foxglove-sdk): no live view") from None
        self.foxglove = foxglove
        host, port = self.get_parameter("host").value, self.get_parameter("port").value
        self.diagnostics = Diagnostics(self)
        self.lock = threading.Lock()
        self.channels = {}
        self.latest_stamp: dict[str, int] = {}     # sample topic -> the newest stamp forwarded
        for name in self.get_parameter("topics").value:
            topic = self.resolve_topic_name(name)
            msgtype = topic_type(topic)
            if msgtype is None:
                raise NodeStartError(f"topics: {name!r} is not a topic of the interface table")
            channel = foxglove.Channel(topic, message_encoding="cdr", schema=ros2msg_schema(msgtype))
            self.channels[topic] = channel
            self.create_subscription(message_class(msgtype), topic, self.forwarder(channel, name),
                                     TOPIC_QOS[base_name(topic)], raw=True)
        namespace = self.get_namespace().rstrip("/")
        self.nodes = {f"{namespace}/{name}": name for name in self.get_parameter("nodes").value}
        self.clients_of = {
            node: {kind: self.create_client(kind, f"{node}/{service}")
                   for kind, service in ((ListParameters, "list_parameters"), (GetParameters, "get_parameters"),
                                         (SetParameters, "set_parameters"))}
            for node in self.nodes}
        try:
            self.server = foxglove.start_server(
                name=f"reactor_sim {namespace or '/'}", host=host, port=port, server_listener=self,
                capabilities=[foxglove.Capability.Parameters], supported_encodings=["cdr"],
                message_backlog_size=MESSAGE_BACKLOG)
        except RuntimeError as error:
            raise NodeStartError(f"port={port}: the WebSocket server cannot listen on {host}:{port}: {error}") \
                from None
        self.url = f"ws://{host}:{self.server.port}"
        self.get_logger().info(f"Foxglove: open {self.url} (Foxglove app: Open connection, Foxglove WebSocket)")
        self.diagnostics.report(Diagnostics.WARN, f"no client subscribed yet on {self.url}")

    def forwarder(self, channel, name: str):
        if base_name(name) not in interface.SAMPLE_TOPICS:
            return lambda data: channel.log(data)

        def forward(data: bytes) -> None:
            stamp = cdr_stamp_ns(data) if len(data) >= 12 else None
            channel.log(data, log_time=stamp)
            if stamp is not None and stamp > self.latest_stamp.get(name, -1):
                self.latest_stamp[name] = stamp
                self.diagnostics.counts["forwarded_until_ns"] = min(self.latest_stamp.values())
        return forward

    # the SDK's server listener (called on the server's threads) -------------------------------------------
    def on_subscribe(self, client, channel) -> None:
        with self.lock:
            self.diagnostics.counts[f"client_subscribed {channel.topic}"] = 1
            self.diagnostics.report(Diagnostics.OK, f"a client subscribed on {self.url}")

    def on_unsubscribe(self, client, channel) -> None:
        return None

    def on_get_parameters(self, client, param_names, request_id=None):
        """Return the nodes' parameters (all of them when no name is given), as /NS/NODE.NAME."""
        wanted = self.by_node(param_names)
        return [parameter for node in self.nodes if not param_names or node in wanted
                for parameter in self.node_parameters(node, wanted.get(node))]

    def on_set_parameters(self, client, parameters, request_id=None):
        """Each value through its node's set_parameters; refusals as an error status in the node's words."""
        values = {p.name: p.get_value() for p in parameters}
        wanted = self.by_node(list(values))
        answers = []
        for node, names in wanted.items():
            kinds = self.types(node, names)
            request = SetParameters.Request()
            for name in names:
                value = ros_value(kinds.get(name, ParameterType.PARAMETER_NOT_SET), values[f"{node}.{name}"])
                if value is None:
                    self.refuse(f"{node}.{name}", f"{values[f'{node}.{name}']!r} is not a value of its type",
                                request_id)
                    continue
                request.parameters.append(ParameterMsg(name=name, value=value))
            result = self.call(node, SetParameters, request)
            for parameter, outcome in zip(request.parameters, result.results if result else []):
                if not outcome.successful:
                    self.refuse(f"{node}.{parameter.name}", outcome.reason, request_id)
            if result is None:
                self.refuse(node, "its set_parameters service did not answer", request_id)
            answers += self.node_parameters(node, names)
        return answers

    # --------------------------------------------------------------------------------------------------------
    def refuse(self, name: str, reason: str, request_id) -> None:
        self.server.publish_status(f"{name}: {reason}", self.foxglove.StatusLevel.Error, id=request_id)

    def by_node(self, names) -> dict[str, list[str]]:
        """/NS/NODE.NAME -> {node: [NAME, ...]} for the nodes this view serves (others ignored)."""
        wanted: dict[str, list[str]] = {}
        for full in names:
            node, _, name = full.rpartition(".")
            if node in self.nodes and name:
                wanted.setdefault(node, []).append(name)
        return wanted

    def call(self, node: str, kind, request):
        """Return a parameter service of a node, waited for from the server's thread (the node's executor answers)."""
        client = self.clients_of[node][kind]
        deadline = time.monotonic() + SERVICE_TIMEOUT_S
        while not client.service_is_ready():
            if time.monotonic() > deadline:
                return None
            time.sleep(0.01)
        future = client.call_async(request)
        while not future.done():
            if time.monotonic() > deadline:
                client.remove_pending_request(future)
                return None
            time.sleep(0.001)
        return future.result()

    def types(self, node: str, names) -> dict[str, int]:
        result = self.call(node, GetParameters, GetParameters.Request(names=list(names)))
        return {} if result is None else {name: value.type for name, value in zip(names, result.values)}

    def node_parameters(self, node: str, names=None) -> list:
        """Return a node's parameters (all when names is None) as foxglove Parameters (doubles typed as such)."""
        if names is None:
            listed = self.call(node, ListParameters, ListParameters.Request())
            names = [] if listed is None else list(listed.result.names)
        result = self.call(node, GetParameters, GetParameters.Request(names=list(names))) if names else None
        if result is None:
            return []
        types = self.foxglove.ParameterType
        hints = {ParameterType.PARAMETER_DOUBLE: types.Float64,
                 ParameterType.PARAMETER_DOUBLE_ARRAY: types.Float64Array}
        parameters = []
        for name, value in zip(names, result.values):
            if value.type == ParameterType.PARAMETER_NOT_SET:
                continue
            native = parameter_value_to_python(value)
            native = list(native) if not isinstance(native, (bool, int, float, str)) else native
            parameters.append(self.foxglove.Parameter(f"{node}.{name}", value=native, type=hints.get(value.type)))
        return parameters

    def destroy_node(self):
        if self.server is not None:
            self.server.stop()
            self.server = None
        return super().destroy_node()


def main(args=None) -> int:
    return run_node(LiveViewNode, args)
