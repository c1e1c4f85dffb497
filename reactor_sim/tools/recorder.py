"""
recorder node: writes the experiment's topics to a rosbag2 bag (reactor_sim.tools.bag), as published.

ROS parameters (reactor_control.loop.interface.RECORDER):
- ``bag_dir`` (string, required): the new bag directory; an existing one is never overwritten;
- ``topics`` (string array): names relative to the node's namespace (default
  reactor_control.loop.interface.RECORDED_TOPICS; ``/clock`` follows the runner's remapping to ``<ns>/clock``;
  ``/diagnostics`` is every loop's, as published);
- ``experiment_file`` (string, optional): the experiment file, stored in the bag for `reactor-sim analyze`;
- ``flush_period`` (double, s of wall time, default 1.0): how often the pending chunk goes to disk.

Subscriptions are raw (the CDR bytes as published) and KEEP_ALL, with the reliability and durability the
publishers offer (those already in the graph, else the graph's own QoS of our topics, reactor_sim.ros.qos.TOPIC_QOS), so
no sample is dropped and a latched value published before the recorder joined is kept. Types of our topics are known
(reactor_control.loop.interface.TOPIC_TYPES); other topics are subscribed once a publisher shows their type in the
graph.
No parameter services and no QoS event handlers: each adds to the wait set every message costs.
Log times follow reactor_sim.tools.bag: a sample's stamp, else the latest sample time seen (one sim-time axis).
On ``/diagnostics`` the recorder reports WARN "waiting for publishers on ..." until every topic has a matched
publisher, then OK (again on every flush and whenever value ``recorded_until_ns`` advances, at most at 10 Hz):
a runner starts the experiment once it reads OK, and stops the graph once recorded_until_ns reaches the
last sample's stamp (the sample time every sample topic heard from has reached in the bag). SIGINT or
SIGTERM: the messages already delivered are written and the bag is closed.
"""
from __future__ import annotations

import importlib
import signal
import struct
import sys
import time

import rclpy
from rclpy.event_handler import SubscriptionEventCallbacks
from rclpy.exceptions import InvalidTopicNameException, ParameterException
from rclpy.executors import SingleThreadedExecutor
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.signals import SignalHandlerOptions

from reactor_control.loop import interface
from reactor_control.loop.experiment import ExperimentError, experiment_from_dict, read_experiment_text
from reactor_control.loop.interface import DIAGNOSTICS_TOPIC, SAMPLE_TOPICS
from reactor_control.loop.ros_names import hardware_id
from reactor_sim.ros.discovery import localhost_by_default
from reactor_sim.ros.node_runtime import NodeStartError
from reactor_sim.ros.parameters import TableNode, declare
from reactor_sim.ros.qos import DIAGNOSTICS_QOS, TOPIC_QOS
from reactor_sim.tools.bag import EXPERIMENT_FILE_KEY, EXPERIMENT_KEY, BagError, BagWriter, base_name, topic_type
STAMP_LE, STAMP_BE = struct.Struct("<iI"), struct.Struct(">iI")
DRAIN_IDLE_S = 0.3
DRAIN_MAX_S = 4.0
DISCOVERY_PERIOD_S = 0.5
STATUS_PERIOD_S = 0.1


def message_class(msgtype: str):
    """'sensor_msgs/msg/Temperature' -> the rclpy message class."""
    package, _, name = msgtype.partition("/msg/")
    try:
        return getattr(importlib.import_module(f"{package}.msg"), name)
    except (ImportError, AttributeError, ValueError):
        raise BagError(f"message type {msgtype} is not installed here") from None


def cdr_stamp_ns(data: bytes) -> int:
    """
    Return the stamp of a serialized stamped message (header.stamp, or Clock.clock), in ns, without decoding it.

    After the 4-byte CDR encapsulation header (byte 1: 1 little-endian, 0 big-endian) the first field of every such type
    is builtin_interfaces/Time, int32 sec then uint32 nanosec.
    """
    sec, nanosec = STAMP_LE.unpack_from(data, 4) if data[1] & 1 else STAMP_BE.unpack_from(data, 4)
    return sec * 1_000_000_000 + nanosec


class Recorder(TableNode):
    """Subscribes to the topics and streams their messages into a BagWriter."""

    def __init__(self, **node_options):
        super().__init__("recorder", start_parameter_services=False, **node_options)
        declare(self, interface.RECORDER)
        bag_dir, topics, experiment_file, self.flush_period = (
            self.get_parameter(name).value for name in ("bag_dir", "topics", "experiment_file", "flush_period"))
        if not bag_dir:
            raise BagError("parameter bag_dir: expected the new bag directory, got nothing")
        resolved = []
        for name in topics:
            try:
                resolved.append(self.resolve_topic_name(name))
            except (InvalidTopicNameException, RuntimeError):
                raise BagError(f"parameter topics: {name!r} is not a valid topic name") from None
        experiment_text = None
        if experiment_file:
            experiment_text, data = read_experiment_text(experiment_file)
            experiment_from_dict(data, source=str(experiment_file))
        self.bag = BagWriter(bag_dir)
        if experiment_text is not None:
            self.bag.set_custom_data(EXPERIMENT_KEY, experiment_text)
            self.bag.set_custom_data(EXPERIMENT_FILE_KEY, str(experiment_file))
        self.received = 0
        self.bad_stamps = 0
        self.write_error = None
        self.on_sample_axis = any(base_name(name) in SAMPLE_TOPICS for name in topics)
        self.sim_now = 0
        self.latest_stamp = {}
        self._status_publisher = self.create_publisher(DiagnosticArray, DIAGNOSTICS_TOPIC, DIAGNOSTICS_QOS)
        self._status = None
        self._subscriptions_by_topic = {}
        self._pending = resolved
        self._subscribe_known()
        self._last_discovery = time.monotonic()
        self.get_logger().info(f"recording {len(self._subscriptions_by_topic)} topics to {bag_dir}"
                               + (f" (waiting for {self._pending})" if self._pending else ""))

    def _subscribe_known(self) -> None:
        unknown = any(topic_type(t) is None for t in self._pending)
        graph_types = dict(self.get_topic_names_and_types()) if unknown else {}
        still_pending = []
        for topic in self._pending:
            msgtype = topic_type(topic) or next(iter(graph_types.get(topic, [])), None)
            if msgtype is None:
                still_pending.append(topic)
                continue
            try:
                self._subscribe(topic, msgtype)
            except BagError as error:
                self.get_logger().error(f"not recording {topic}: {error}")
        self._pending = still_pending

    def _subscribe(self, topic: str, msgtype: str) -> None:
        cls = message_class(msgtype)
        offered = [info.qos_profile for info in self.get_publishers_info_by_topic(topic)]
        profiles = offered or ([TOPIC_QOS[base_name(topic)]] if base_name(topic) in TOPIC_QOS else [])
        durable = bool(profiles) and all(q.durability == DurabilityPolicy.TRANSIENT_LOCAL for q in profiles)
        best_effort = any(q.reliability == ReliabilityPolicy.BEST_EFFORT for q in profiles)
        qos = QoSProfile(history=HistoryPolicy.KEEP_ALL,
                         reliability=ReliabilityPolicy.BEST_EFFORT if best_effort else ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.TRANSIENT_LOCAL if durable else DurabilityPolicy.VOLATILE)
        self.bag.add_topic(topic, msgtype, profiles[:1])
        if base_name(topic) in SAMPLE_TOPICS and (hasattr(cls, "header") or hasattr(cls, "clock")):
            def on_message(data: bytes) -> None:
                stamp = cdr_stamp_ns(data) if len(data) >= 12 else -1
                if stamp < 0:
                    self.bad_stamps += 1
                    self.write(topic, self.sim_now, data)
                    return
                self.sim_now = max(self.sim_now, stamp)
                self.latest_stamp[topic] = max(self.latest_stamp.get(topic, stamp), stamp)
                self.write(topic, stamp, data)
        else:
            def on_message(data: bytes) -> None:
                self.write(topic, self.sim_now if self.on_sample_axis else self.get_clock().now().nanoseconds, data)

        self._subscriptions_by_topic[topic] = self.create_subscription(
            cls, topic, on_message, qos, raw=True,
            event_callbacks=SubscriptionEventCallbacks(use_default_callbacks=False))

    def write(self, topic: str, log_time_ns: int, data: bytes) -> None:
        """
        One message into the bag.

        The stamp rule: a sample's log time is its stamp; a stamp before the sim time axis starts (negative, which an
        MCAP log time cannot be) is logged at the latest sample time seen and counted (bad_stamps). A write that fails
        (disk full) stops the recording with an ERROR; the recorder then exits 1 after closing what it can.
        """
        if self.write_error is not None:
            return
        try:
            self.bag.write(topic, log_time_ns, data)
        except OSError as error:
            self.write_error = (f"{self.bag.path}: cannot write the bag ({error.strerror or error}): recording "
                                f"stopped at sim time {self.sim_now * 1e-9:g} s after {self.bag.message_count} "
                                f"messages")
            self.get_logger().error(self.write_error)
            self.publish_status(force=True)
            return
        self.received += 1

    def flush(self) -> None:
        """Write the pending chunk to disk; a failure (disk full) stops the recording as a failed write does."""
        if self.write_error is None:
            try:
                self.bag.flush()
            except OSError as error:
                self.write_error = (f"{self.bag.path}: cannot write the bag ({error.strerror or error}): "
                                    f"recording stopped at sim time {self.sim_now * 1e-9:g} s")
                self.get_logger().error(self.write_error)
                self.publish_status(force=True)

    def close(self) -> bool:
        """Write the MCAP summary and metadata.yaml; False (the reason logged) if the disk refuses them."""
        try:
            self.bag.close()
            return True
        except OSError as error:
            self.get_logger().error(f"{self.bag.path}: cannot close the bag: {error.strerror or error}")
            self.write_error = self.write_error or f"{self.bag.path}: cannot close the bag: {error.strerror or error}"
            return False

    def unmatched(self) -> list[str]:
        """Topics not yet subscribed (type unknown) or whose subscription has no matched publisher."""
        return self._pending + [t for t, s in self._subscriptions_by_topic.items() if s.get_publisher_count() == 0]

    def recorded_until_ns(self) -> int:
        """Return the latest sample time every sample topic that has sent anything has reached (-1 before any)."""
        return min(self.latest_stamp.values(), default=-1)

    def publish_status(self, force: bool = False) -> None:
        """
        On `/diagnostics`.

        OK once every topic has a matched publisher (the runner may start then), else WARN; value recorded_until_ns says
        how far the bag has every sample topic (the runner may stop the graph once it reaches the last sample).
        """
        unmatched = self.unmatched()
        status = ((DiagnosticStatus.ERROR, self.write_error) if self.write_error else
                  (DiagnosticStatus.WARN, f"waiting for publishers on {', '.join(unmatched)}") if unmatched else
                  (DiagnosticStatus.OK, f"recording: all {len(self._subscriptions_by_topic)} topics matched"),
                  self.recorded_until_ns(), self.bad_stamps)
        if status == self._status and not force:
            return
        self._status = status
        (level, message), recorded_until, bad_stamps = status
        array = DiagnosticArray(status=[DiagnosticStatus(
            level=level, name=self.get_fully_qualified_name(), message=message,
            hardware_id=hardware_id(self.get_namespace()),
            values=[KeyValue(key="bag", value=str(self.bag.path)), KeyValue(key="messages", value=str(self.received)),
                    KeyValue(key="unmatched_topics", value=str(len(unmatched))),
                    KeyValue(key="recorded_until_ns", value=str(recorded_until)),
                    KeyValue(key="bad_stamps", value=str(bad_stamps))])])
        array.header.stamp = self.get_clock().now().to_msg()
        self._status_publisher.publish(array)

    def discover(self) -> None:
        """Subscribe to topics of unknown type once the graph shows them (called from the spin loop)."""
        if self._pending and time.monotonic() - self._last_discovery >= DISCOVERY_PERIOD_S:
            self._last_discovery = time.monotonic()
            self._subscribe_known()


def record(node_options: dict) -> int:
    """
    Run a Recorder until SIGINT/SIGTERM, then write the messages still arriving and close the bag.

    Messages are written until 0.3 s pass without one, at most 4 s.
    """
    stop = []
    previous = {sig: signal.signal(sig, lambda number, frame: stop.append(number))
                for sig in (signal.SIGINT, signal.SIGTERM)}
    try:
        recorder = Recorder(**node_options)
    except (BagError, ExperimentError, OSError, NodeStartError, ParameterException) as error:
        print(f"recorder: error: {error}", file=sys.stderr)
        return 2
    executor = SingleThreadedExecutor()
    executor.add_node(recorder)
    closed = False
    try:
        last_flush = last_status = time.monotonic()
        while not stop and recorder.write_error is None:
            executor.spin_once(timeout_sec=0.1)
            now = time.monotonic()
            if now - last_status >= STATUS_PERIOD_S:
                recorder.discover()
                recorder.publish_status()
                last_status = now
            if now - last_flush >= recorder.flush_period:
                recorder.flush()
                recorder.publish_status(force=True)
                last_flush = now
        idle_since = stopped_at = time.monotonic()
        while recorder.write_error is None and time.monotonic() - idle_since < DRAIN_IDLE_S \
                and time.monotonic() - stopped_at < DRAIN_MAX_S:
            before = recorder.received
            executor.spin_once(timeout_sec=0.05)
            if recorder.received != before:
                idle_since = time.monotonic()
    finally:
        closed = recorder.close()
        for sig, handler in previous.items():
            signal.signal(sig, handler)
    executor.remove_node(recorder)
    recorder.destroy_node()
    if recorder.write_error is not None:
        print(f"recorder: error: {recorder.write_error}" + ("" if closed else "; the bag could not be closed "
                                                            "(no metadata.yaml)"), file=sys.stderr)
        return 1
    print(f"recorder: closed {recorder.bag.path} with {recorder.bag.message_count} messages", file=sys.stderr)
    return 0


def main(argv=None) -> int:
    localhost_by_default()
    rclpy.init(args=sys.argv if argv is None else argv, signal_handler_options=SignalHandlerOptions.NO)
    try:
        return record({})
    finally:
        rclpy.try_shutdown()


def run_standalone(bag_dir: str, topics, namespace: str, experiment_file: str | None) -> int:
    """`reactor-sim record`: a Recorder in this process, its parameters from the command line."""
    namespace = "/" + namespace.strip("/") if namespace.strip("/") else ""
    overrides = [Parameter("bag_dir", value=str(bag_dir)), Parameter("topics", value=list(topics))]
    if experiment_file:
        overrides.append(Parameter("experiment_file", value=str(experiment_file)))
    cli_args = ["--ros-args", "-r", f"/clock:={namespace}/clock"] if namespace else []
    localhost_by_default()
    rclpy.init(args=[], signal_handler_options=SignalHandlerOptions.NO)
    try:
        return record({"namespace": namespace or "/", "parameter_overrides": overrides, "cli_args": cli_args})
    finally:
        rclpy.try_shutdown()


if __name__ == "__main__":
    sys.exit(main())
