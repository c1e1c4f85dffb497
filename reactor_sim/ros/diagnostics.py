"""
A node's counters and state on `/diagnostics` (diagnostic_msgs/DiagnosticArray), in the ROS diagnostics convention.

Every node of every loop publishes on the one absolute topic the ROS tools listen on (diagnostic_aggregator,
rqt_robot_monitor), each status named by the node's fully qualified name (``/pid_setpoint/plant``) with the loop as its
hardware_id (``reactor_sim:/pid_setpoint``); a reader of one loop takes the statuses named in its namespace
(reactor_control.loop.ros_names.status_node).
"""
from __future__ import annotations

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rclpy.event_handler import PublisherEventCallbacks, SubscriptionEventCallbacks

from reactor_control.loop.interface import DIAGNOSTICS_TOPIC
from reactor_control.loop.ros_names import hardware_id
from reactor_sim.ros.qos import DIAGNOSTICS_QOS
from reactor_sim.ros.sim_time import wall_timer

#: a repeated warning (a stream of rejected inputs) is logged at most once per this many seconds.
WARN_THROTTLE_S = 5.0


class Diagnostics:
    """
    The node's counters and state on `/diagnostics` (diagnostic_msgs/DiagnosticArray).

    Besides the counters, each status carries ``subscribers <topic>``: how many readers each watched
    publisher has matched (writer side), and ``publishers <topic>``: how many writers each watched
    subscription has matched (reader side), published again whenever either changes. The runner starts
    the plant only once both ends of every link have matched: a writer can match a reader before that reader
    has matched it, and a volatile reader drops what comes before (12 setpoint samples lost at start-up beside
    two CPU burners).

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
        self._publisher = node.create_publisher(DiagnosticArray, DIAGNOSTICS_TOPIC, DIAGNOSTICS_QOS)
        self._name = node.get_fully_qualified_name()
        self._hardware_id = hardware_id(node.get_namespace())
        self._timer = wall_timer(node, period, self.publish)
        self._parameter_changes = {"requested": 0, "applied": 0}
        node.add_pre_set_parameters_callback(self._on_parameter_request)
        node.add_post_set_parameters_callback(self._on_parameter_applied)
        self._watched = []
        self._watched_readers = []

    def create_publisher(self, msg_type, topic: str, qos):
        """node.create_publisher, its matched reader count reported here (and published when it changes)."""
        publisher = self.node.create_publisher(msg_type, topic, qos, event_callbacks=PublisherEventCallbacks(
            matched=lambda info: self.publish()))
        self._watched.append(publisher)
        return publisher

    def create_subscription(self, msg_type, topic: str, callback, qos):
        """node.create_subscription, its matched writer count reported here (and published when it changes)."""
        subscription = self.node.create_subscription(msg_type, topic, callback, qos,
                                                     event_callbacks=SubscriptionEventCallbacks(
                                                         matched=lambda info: self.publish()))
        self._watched_readers.append(subscription)
        return subscription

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
                                  hardware_id=self._hardware_id,
                                  values=[KeyValue(key=k, value=str(v)) for k, v in sorted(self.counts.items())])
        status.values.extend(KeyValue(key=f"subscribers {p.topic_name}", value=str(p.get_subscription_count()))
                             for p in self._watched)
        status.values.extend(KeyValue(key=f"publishers {s.topic_name}", value=str(s.get_publisher_count()))
                             for s in self._watched_readers)
        array = DiagnosticArray(status=[status])
        array.header.stamp = self.node.get_clock().now().to_msg()
        self._publisher.publish(array)
