"""
`reactor-sim replay DIR [--rate R] [--clock] [--namespace NS]`: publish a bag's topics with their timing.

Messages go out as recorded (the CDR bytes), at their log times scaled by 1/R of wall time; at the end the
replay waits (at most 10 s) until reliable subscribers have acknowledged every message. With --clock
the replay drives the clock itself: before each message it publishes rosgraph_msgs/Clock = that message's
log time (sim time in our bags) on the bag's clock topic, in place of the recorded clock messages. With
--namespace the recorded experiment namespace is replaced by NS (the topics of another graph).
"""
from __future__ import annotations

import sys
import time

from reactor_control.loop.interface import DIAGNOSTICS_TOPIC
from reactor_sim.tools import arguments
from reactor_sim.tools.bag import EXPERIMENT_KEY, READ_ERRORS, BagError, base_name, custom_data, open_reader
from reactor_control.loop.experiment import ExperimentError, experiment_from_text

CLOCK_TYPE = "rosgraph_msgs/msg/Clock"
ACK_TIMEOUT_S = 10.0
SETTLE_S = 0.5
GRAPH_WIDE_TOPICS = (DIAGNOSTICS_TOPIC, "/rosout", "/parameter_events")


def add_arguments(parser) -> None:
    parser.add_argument("bag", metavar="DIR", help="rosbag2 bag directory")
    parser.add_argument("--rate", type=float, default=1.0, metavar="R", help="speed factor (default 1)")
    parser.add_argument("--clock", action="store_true", help="publish the playback time as the clock")
    parser.add_argument("--namespace", metavar="NS", help="replay into namespace NS instead of the recorded one")
    parser.add_argument("--subscribers", type=int, default=1, metavar="N",
                        help="start once every replayed topic has N matched subscribers (default 1) and no new one "
                             "appeared for 0.5 s")
    parser.add_argument("--delay", type=float, default=5.0, metavar="S",
                        help="start after S wall seconds at the latest, subscribers or not (default 5)")


def recorded_namespace(reader) -> str:
    """Return the experiment's namespace stored in the bag, else the namespace all recorded topics share."""
    text = custom_data(reader).get(EXPERIMENT_KEY)
    if text:
        try:
            namespace = experiment_from_text(text, "stored experiment").namespace
            return "/" + namespace if namespace else ""
        except ExperimentError:
            pass
    prefixes = {c.topic.rsplit("/", 1)[0] for c in reader.connections if c.topic != DIAGNOSTICS_TOPIC}
    return prefixes.pop() if len(prefixes) == 1 else ""


def renamed(topic: str, old: str, new: str) -> str:
    """
    Return topic of the recorded namespace old ('' for the root one) in namespace new.

    The graph-wide topics (/diagnostics, shared by every loop, /rosout, /parameter_events) stay.
    """
    if topic in GRAPH_WIDE_TOPICS:
        return topic
    if not old:
        return new + topic
    if topic == old or topic.startswith(old + "/"):
        return new + topic[len(old):]
    return topic


def replay_qos(connection):
    """Return the recorded publisher's reliability and durability, else the graph's QoS of the topic, else reliable."""
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

    from reactor_sim.ros.qos import HISTORY_DEPTH, TOPIC_QOS

    offered = connection.ext.offered_qos_profiles[:1]
    graph = TOPIC_QOS.get(base_name(connection.topic))
    if offered:
        best_effort = offered[0].reliability.name == "BEST_EFFORT"
        durable = offered[0].durability.name == "TRANSIENT_LOCAL"
    else:
        best_effort = graph is not None and graph.reliability == ReliabilityPolicy.BEST_EFFORT
        durable = graph is not None and graph.durability == DurabilityPolicy.TRANSIENT_LOCAL
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=HISTORY_DEPTH,
                      reliability=ReliabilityPolicy.BEST_EFFORT if best_effort else ReliabilityPolicy.RELIABLE,
                      durability=DurabilityPolicy.TRANSIENT_LOCAL if durable else DurabilityPolicy.VOLATILE)


def clock_qos():
    """Return the replay's own clock: reliable and deep, so a subscriber lagging behind misses no tick."""
    from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy

    from reactor_sim.ros.qos import HISTORY_DEPTH

    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=HISTORY_DEPTH, reliability=ReliabilityPolicy.RELIABLE)


def wait_for_subscribers(publishers, minimum: int, timeout: float) -> None:
    """
    Wait until every publisher is matched with at least minimum subscribers, or timeout s of wall time.

    The matches must also not have changed for SETTLE_S (the graph's subscribers are discovered).
    """
    deadline = time.monotonic() + max(0.0, timeout)
    counts, since = None, time.monotonic()
    while time.monotonic() < deadline:
        now_counts = [p.get_subscription_count() for p in publishers]
        if now_counts != counts:
            counts, since = now_counts, time.monotonic()
        elif min(counts, default=minimum) >= minimum and time.monotonic() - since >= SETTLE_S:
            return
        time.sleep(0.05)


def main(args) -> int:
    if not args.rate > 0:
        raise BagError(f"--rate: expected a positive speed factor, got {args.rate}")
    if args.subscribers < 0 or not args.delay >= 0:
        raise BagError("--subscribers and --delay: expected non-negative numbers")
    arguments.namespace(args.namespace)
    reader = open_reader(args.bag)
    try:
        return _replay(reader, args)
    except READ_ERRORS as error:
        raise BagError(f"{args.bag}: truncated or corrupt bag: {' '.join(str(error).split())}") from None
    finally:
        reader.close()


def _replay(reader, args) -> int:
    import rclpy
    from rclpy.duration import Duration
    from rclpy.signals import SignalHandlerOptions
    from rosgraph_msgs.msg import Clock

    from reactor_sim.ros.discovery import localhost_by_default
    from reactor_sim.tools.recorder import message_class

    old = recorded_namespace(reader)
    new = "/" + args.namespace.strip("/") if args.namespace is not None else old
    new = "" if new == "/" else new
    clock_topics = [c.topic for c in reader.connections if c.msgtype == CLOCK_TYPE]
    clock_topic = renamed(clock_topics[0], old, new) if clock_topics else "/clock"
    localhost_by_default()
    rclpy.init(args=[], signal_handler_options=SignalHandlerOptions.NO)
    try:
        node = rclpy.create_node("replay")
        publishers = {}
        for connection in reader.connections:
            if args.clock and connection.msgtype == CLOCK_TYPE:
                continue
            topic = renamed(connection.topic, old, new)
            publishers[connection.id] = node.create_publisher(message_class(connection.msgtype), topic,
                                                              replay_qos(connection))
        clock_publisher = node.create_publisher(Clock, clock_topic, clock_qos()) if args.clock else None
        wait_for_subscribers(list(publishers.values()) + ([clock_publisher] if clock_publisher else []),
                             args.subscribers, args.delay)
        start_wall, start_log, last_clock, count = time.monotonic(), None, None, 0
        for connection, log_time, data in reader.messages():
            publisher = publishers.get(connection.id)
            if publisher is None:
                continue
            start_log = log_time if start_log is None else start_log
            delay = start_wall + (log_time - start_log) / 1e9 / args.rate - time.monotonic()
            if delay > 0:
                time.sleep(delay)
            if clock_publisher is not None and log_time != last_clock:
                message = Clock()
                message.clock.sec, message.clock.nanosec = divmod(log_time, 10**9)
                clock_publisher.publish(message)
                last_clock = log_time
            publisher.publish(data)
            count += 1
        deadline = time.monotonic() + ACK_TIMEOUT_S
        for publisher in list(publishers.values()) + ([clock_publisher] if clock_publisher else []):
            publisher.wait_for_all_acked(Duration(seconds=max(0.0, deadline - time.monotonic())))
        print(f"replayed {count} messages from {args.bag}", file=sys.stderr)
        node.destroy_node()
    finally:
        rclpy.try_shutdown()
    return 0
