"""
The runner's monitor node.

The samples by stamp and the graph's diagnostics; from those, whether the graph is connected (readiness), whether the
run is complete, and whether only the run's nodes publish into its loop.

It collects true_temperature (the metrics are on the truth; the controller reads the sensor on `temperature`),
setpoint and control_input (with --csv also concentrations, disturbance, controller_state), each only from a
well-formed, finite message (the others are counted in ``malformed``).
"""
from __future__ import annotations

import math
import sys
import time
from dataclasses import dataclass, field

import numpy as np

from reactor_control.loop.experiment import Experiment
from reactor_control.loop.interface import DIAGNOSTICS_TOPIC
from reactor_control.loop.ros_names import status_node
from reactor_sim.errors import ForeignPublisherError

SIGNAL_TOPICS = ("temperature", "setpoint", "control_input")
AUXILIARY_TOPICS = ("concentrations", "disturbance", "controller_state")
#: how many values a well-formed message of each monitored JointState topic has
JOINT_COUNTS = {"control_input": 1, "disturbance": 1, "controller_state": 6, "concentrations": 2}
#: the controller's controller_state [e, p, i, d, u_raw, u]: where u_raw is (the other topics: their last value)
CONTROLLER_U_RAW = 4
#: the nmpc node's controller_state: [solve_time, iterations, fallbacks, u] (its u is within [0, 1] by
#: construction: it is its own u_raw)
NMPC_STATE_COUNT = 4
#: the loop topics each must have exactly one publisher, the node of the run that owns it (plant: clock;
#: controller: control_input; setpoint; disturbance). A second plant is the plant's own check (it watches
#: temperature and stops with "another plant runs in this namespace", exit 1), so plants count once on clock.
LOOP_TOPICS = ("clock", "control_input", "setpoint", "disturbance")
#: how long a restarted node's dead predecessor may stay in the graph (Fast DDS' default lease is 20 s)
STALE_PUBLISHER_S = 30.0
#: before a controller restart the monitor reads control_input until it is quiet this long (at most
#: RESPAWN_DRAIN_MAX_S), so that the u it starts from is the last one the dead controller published.
RESPAWN_DRAIN_QUIET_S = 0.5
RESPAWN_DRAIN_MAX_S = 10.0


@dataclass
class Samples:
    """What the monitor collected, on the sample grid t_k = k·h (NaN where nothing arrived)."""

    t: np.ndarray
    y: np.ndarray
    ys: np.ndarray
    u: np.ndarray
    d: np.ndarray
    u_raw: np.ndarray
    x: np.ndarray = field(default=None)
    arrival: np.ndarray = field(default=None)


class Monitor:
    """The samples, diagnostics and loop publishers of one run, seen by an rclpy node in its namespace."""

    def __init__(self, experiment: Experiment, mode: str, namespace: str, bag: bool, full_record: bool):
        self.experiment = experiment
        self.mode = mode
        self.namespace = namespace
        self.bag = bag
        self.full_record = full_record
        n = experiment.steps + 1
        self.samples = Samples(t=np.arange(n) * experiment.h, y=np.full(n, np.nan), ys=np.full(n, np.nan),
                               u=np.full(n, np.nan), d=np.full(n, np.nan), u_raw=np.full(n, np.nan),
                               x=np.full((n, 3), np.nan), arrival=np.full(n, np.nan))
        #: what is collected (the lab has no concentrations)
        auxiliary = tuple(t for t in AUXILIARY_TOPICS if t != "concentrations" or experiment.tclab is None)
        self.received = dict.fromkeys(SIGNAL_TOPICS + (auxiliary if full_record else ()), 0)
        self.malformed: dict[str, int] = {}
        self.readers: dict[tuple, int] = {}
        #: (node, topic) -> writers the node's subscription of topic has matched (reader side, from /diagnostics)
        self.writers: dict[tuple, int] = {}
        self.recorder_ready = False
        self.recorded_until_ns = -1
        self.alarm = None
        self.failsafe_engaged = 0
        self.solver_fallbacks = 0
        #: real time: loop topics a second publisher (a value published by hand) wrote to
        self.overrides: list[str] = []
        self.stale_publishers: dict[str, tuple] = {}  # topic -> (allowed until, two publishers seen)
        self.node = None
        self.callbacks_run = 0
        #: the monitor's subscription of each collected topic (by the key of ``received``)
        self.sample_subscriptions: dict = {}
        #: a foxglove node (the live view) reads the loop too; the channels its clients subscribed to
        self.live_view = False
        self.live_view_channels: set[str] = set()
        self.live_view_until_ns = -1

    def create_node(self, context):
        """Return the monitor's rclpy node (no parameter services, no rosout: nothing beyond what it reads)."""
        import rclpy
        from diagnostic_msgs.msg import DiagnosticArray
        from sensor_msgs.msg import JointState, Temperature

        from reactor_sim.ros.qos import DIAGNOSTICS_QOS, SAMPLE_QOS
        from reactor_sim.ros.stamps import stamp_ns

        node = rclpy.create_node("run_monitor", namespace="/" + self.namespace, context=context,
                                 start_parameter_services=False, enable_rosout=False)
        h_ns = self.experiment.h * 1e9
        samples, received, malformed = self.samples, self.received, self.malformed
        size = len(samples.t)
        nmpc = self.experiment.nmpc is not None
        joint_counts = dict(JOINT_COUNTS,
                            controller_state=NMPC_STATE_COUNT if nmpc else JOINT_COUNTS["controller_state"])
        u_raw_at = -1 if nmpc else CONTROLLER_U_RAW

        def index(stamp) -> int:
            k = round(stamp_ns(stamp) / h_ns)
            return k if 0 <= k < size else -1

        def value_of(msg, key):
            """Return the sample's value, or None for a message that is not one (counted)."""
            if isinstance(msg, Temperature):
                value = msg.temperature
            elif len(msg.position) == joint_counts[key]:
                value = msg.position[u_raw_at if key == "controller_state" else -1]
            else:
                value = math.nan
            if not math.isfinite(value):
                malformed[key] = malformed.get(key, 0) + 1
                return None
            return value

        def store(array, key):
            def callback(msg):
                self.callbacks_run += 1
                k = index(msg.header.stamp)
                value = value_of(msg, key) if k >= 0 else None
                if value is not None:
                    if math.isnan(array[k]):
                        received[key] += 1
                    array[k] = value
            return callback

        on_temperature_sample = store(samples.y, "temperature")

        def on_temperature(msg):        # real time: the arrival of each reading too (the benches' jitter)
            k = index(msg.header.stamp)
            if k >= 0 and math.isnan(samples.arrival[k]):
                samples.arrival[k] = time.monotonic()
            on_temperature_sample(msg)

        def on_concentrations(msg):
            self.callbacks_run += 1
            k = index(msg.header.stamp)
            if k >= 0 and value_of(msg, "concentrations") is not None:
                if math.isnan(samples.x[k, 0]):
                    received["concentrations"] += 1
                samples.x[k, 0], samples.x[k, 1] = msg.position[0], msg.position[1]

        subscribe = self.sample_subscriptions
        subscribe["temperature"] = node.create_subscription(
            Temperature, "true_temperature", on_temperature_sample if self.mode == "lockstep" else on_temperature,
            SAMPLE_QOS)
        subscribe["setpoint"] = node.create_subscription(Temperature, "setpoint", store(samples.ys, "setpoint"),
                                                         SAMPLE_QOS)
        subscribe["control_input"] = node.create_subscription(JointState, "control_input",
                                                              store(samples.u, "control_input"), SAMPLE_QOS)
        node.create_subscription(DiagnosticArray, DIAGNOSTICS_TOPIC, self.on_diagnostics, DIAGNOSTICS_QOS)
        if "concentrations" in received:
            subscribe["concentrations"] = node.create_subscription(JointState, "concentrations", on_concentrations,
                                                                   SAMPLE_QOS)
        if self.full_record:
            subscribe["disturbance"] = node.create_subscription(JointState, "disturbance",
                                                                store(samples.d, "disturbance"), SAMPLE_QOS)
            subscribe["controller_state"] = node.create_subscription(
                JointState, "controller_state", store(samples.u_raw, "controller_state"), SAMPLE_QOS)
        self.node = node
        return node

    def on_diagnostics(self, msg) -> None:
        """
        Take the statuses of this run's nodes from /diagnostics (shared by every loop).

        Matched readers of every writer, the recorder's progress, fail-safe episodes, the first ERROR.
        """
        self.callbacks_run += 1
        for status in msg.status:
            node = status_node(status.name, self.namespace)
            if node is None:
                continue
            if node == "recorder" and status.level == status.OK:
                self.recorder_ready = True
                for value in status.values:
                    if value.key == "recorded_until_ns":
                        self.recorded_until_ns = max(self.recorded_until_ns, int(value.value))
            for value in status.values:
                if value.key.startswith("subscribers "):
                    self.readers[(node, value.key.split(" ", 1)[1])] = int(value.value)
                elif value.key.startswith("publishers "):
                    self.writers[(node, value.key.split(" ", 1)[1])] = int(value.value)
                elif value.key.startswith("client_subscribed ") and node == "foxglove":
                    self.live_view_channels.add(value.key.split(" ", 1)[1])
                elif value.key == "forwarded_until_ns" and node == "foxglove":
                    self.live_view_until_ns = max(self.live_view_until_ns, int(value.value))
                elif value.key == "failsafe_engaged" and node == self.experiment.plant_node:
                    self.failsafe_engaged = max(self.failsafe_engaged, int(value.value))
                elif value.key == "solver_fallbacks" and node == "nmpc":
                    self.solver_fallbacks = max(self.solver_fallbacks, int(value.value))
            if status.level == status.ERROR and self.alarm is None:
                self.alarm = f"{status.name}: {status.message}"

    def expected_readers(self) -> dict:
        """
        (node, topic) -> readers its publisher must have matched before the plant starts.

        The monitor, the recorder and the nodes of the loop, so that no reader misses a sample.
        """
        recorder = 1 if self.bag else 0
        full = 1 if self.full_record else 0
        clock = f"/{self.namespace}/clock" if self.namespace else "/clock"
        prefix = f"/{self.namespace}/" if self.namespace else "/"
        cascade = self.experiment.cascade is not None
        controller = "nmpc" if self.experiment.nmpc is not None else "controller"
        plant = self.experiment.plant_node
        readers = {(plant, "temperature"): 1 + recorder, (plant, "true_temperature"): 1 + recorder,
                   (plant, clock): 2 + recorder,
                   ("plant", "concentrations"): recorder + full + cascade + (controller == "nmpc"),
                   (controller, "control_input"): 2 + recorder, (controller, "controller_state"): recorder + full,
                   ("cascade" if cascade else "setpoint", "setpoint"): 1 + recorder + (controller == "controller"),
                   ("disturbance", "disturbance"): 1 + recorder + full}
        if plant == "tclab":        # the lab has no concentrations
            del readers[("plant", "concentrations")]
        if self.live_view:          # the foxglove node reads every topic
            readers = {key: count + 1 for key, count in readers.items()}
        return {(node, topic if topic.startswith("/") else prefix + topic): count
                for (node, topic), count in readers.items()}

    def connected(self) -> bool:
        """
        Both ends of every link have matched, and the recorder (with --bag) reports all topics matched.

        Writer side: every writer has matched its readers (expected_readers). Reader side: every subscription a
        node reports and each of the monitor's own has matched the publishers the graph shows (writers_matched).
        A writer can match a reader before that reader has matched it, and a volatile reader drops what comes
        before: beside two CPU burners the monitor lost setpoint samples 0 ... 0.55 s of a real-time run (exit 5).
        """
        if self.bag and not self.recorder_ready:
            return False
        return all(self.readers.get(key, 0) >= count for key, count in self.expected_readers().items()) and \
            self.writers_matched()

    def writers_matched(self) -> bool:
        """
        Every subscription the loop's nodes report, and each of the monitor's own, has matched its publishers.

        Its publishers: at least one, and every reliable publisher the monitor's graph shows on the topic (a reliable
        reader matches no best-effort writer), since a publisher by hand already there (a real-time override) may be
        the one matched first.
        """
        matched = [(s.topic_name, s.get_publisher_count()) for s in self.sample_subscriptions.values()]
        matched += [(topic, count) for (_, topic), count in self.writers.items()]
        return all(count >= max(1, self.reliable_publishers(topic)) for topic, count in matched)

    def reliable_publishers(self, topic: str) -> int:
        from rclpy.qos import ReliabilityPolicy

        return sum(info.qos_profile.reliability == ReliabilityPolicy.RELIABLE
                   for info in self.node.get_publishers_info_by_topic(topic))

    def controller_topics(self) -> list[str]:
        """Return the controller's topics the monitor reads (control_input; controller_state with --csv)."""
        return [self.loop_topic(name) for name in ("control_input", "controller_state")
                if name in self.sample_subscriptions]

    def publisher_ids(self, topics) -> set:
        """Return the endpoint GIDs of the publishers the graph shows on topics."""
        return {bytes(info.endpoint_gid) for topic in topics for info in self.node.get_publishers_info_by_topic(topic)}

    def matched_new_publishers(self, topics, old_ids: set) -> bool:
        """Each topic shows a publisher not in old_ids (a restarted node's), and the monitor has matched them all."""
        readers = {s.topic_name: s for s in self.sample_subscriptions.values()}
        for topic in topics:
            if not self.publisher_ids([topic]) - old_ids:
                return False
            if readers[topic].get_publisher_count() < max(1, self.reliable_publishers(topic)):
                return False
        return True

    def live_view_watched(self) -> bool:
        """
        Without a live view, or in real time.

        At once; lockstep with one: once a client of the foxglove node has subscribed to temperature (a lockstep run is
        over in seconds: it waits for its viewer).
        """
        return (not self.live_view or self.mode != "lockstep"
                or self.loop_topic("temperature") in self.live_view_channels)

    def missing(self, respawns: dict) -> dict[str, int]:
        """
        Lockstep: topic -> how many of its samples have not arrived.

        A controller killed between its control_input and its controller_state, or whose last control_input reached the
        plant only, takes one of each along: not counted.
        """
        n = len(self.samples.t)
        lost = respawns.get("controller", 0)
        allowed = {"control_input": lost, "controller_state": lost}
        return {topic: n - allowed.get(topic, 0) - count for topic, count in self.received.items()
                if count < n - allowed.get(topic, 0)}

    def complete(self, respawns: dict) -> bool:
        """
        Lockstep: every sample of every collected topic is here; real time: the last sample and its answer are.

        Lockstep counts the auxiliary topics too with --csv; nothing is given up on a clock: a slow publisher is waited
        for, a gone one ends the run, see unmatched.
        """
        if self.mode != "lockstep":
            return not math.isnan(self.samples.y[-1]) and not math.isnan(self.samples.u[-1])
        return not self.missing(respawns)

    def unmatched(self, topics) -> list[str]:
        """Of ``topics`` (keys of ``received``), those whose subscription has no matched publisher now."""
        return [topic for topic in topics if not self.sample_subscriptions[topic].get_publisher_count()]

    def take_ready(self, executor, most_s: float = 0.05) -> None:
        """
        Run the monitor's callbacks that are ready, for at most most_s.

        spin_once runs one callback and returns at once when none is ready; another node event, e.g. a service answer,
        ends the batch early: the rest is taken at the next call.
        """
        deadline = time.monotonic() + most_s
        while time.monotonic() < deadline:
            before = self.callbacks_run
            executor.spin_once(timeout_sec=0)
            if self.callbacks_run == before:
                return

    def drain_control_input(self, executor) -> None:
        """Spin the monitor until no new control_input sample arrives for RESPAWN_DRAIN_QUIET_S."""
        deadline = time.monotonic() + RESPAWN_DRAIN_MAX_S
        seen, since = self.received["control_input"], time.monotonic()
        while time.monotonic() - since < RESPAWN_DRAIN_QUIET_S and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.02)
            if self.received["control_input"] != seen:
                seen, since = self.received["control_input"], time.monotonic()

    def loop_topic(self, name: str) -> str:
        return f"/{self.namespace}/{name}" if self.namespace else f"/{name}"

    def restarting(self, node: str) -> None:
        """Note that a node is being restarted: its dead predecessor may linger as a second publisher on its topics."""
        for name in {"controller": ("control_input",), "setpoint": ("setpoint",),
                     "disturbance": ("disturbance",)}.get(node, ()):
            self.stale_publishers[self.loop_topic(name)] = (time.monotonic() + STALE_PUBLISHER_S, False)

    def check_loop_publishers(self) -> None:
        """
        Check the rule of a lockstep loop (issue 11, case 6).

        It takes samples only from its own members, so each loop topic has exactly one publisher, the run's node. A
        second one (another controller, a hand publisher, a replay) stops a lockstep run (ForeignPublisherError, exit
        4); in real time a value published by hand is a legitimate override: reported, the run goes on. A restarted
        node's dead predecessor may stay in the graph until its lease ends: one more publisher is allowed on its topics
        until the count, having been two, drops back to one (at most STALE_PUBLISHER_S).
        """
        if self.node is None:
            return
        for name in LOOP_TOPICS:
            topic = self.loop_topic(name)
            count = self.node.count_publishers(topic)
            if name == "clock" and count > 1:
                names = [i.node_name for i in self.node.get_publishers_info_by_topic(topic)]
                plant = self.experiment.plant_node
                count = min(1, names.count(plant)) + sum(n != plant for n in names)
            stale = self.stale_publishers.get(topic)
            if stale is not None and (stale[1] and count <= 1 or time.monotonic() > stale[0]):
                del self.stale_publishers[topic]  # the dead node's endpoint is gone (or its lease is over)
                stale = None
            if count <= 1:
                continue
            if stale is not None and count == 2:
                self.stale_publishers[topic] = (stale[0], True)
                continue
            nodes = sorted(f"{i.node_namespace.rstrip('/')}/{i.node_name}"
                           for i in self.node.get_publishers_info_by_topic(topic))
            text = f"{count} publishers on {topic} ({', '.join(nodes)})"
            if self.mode == "lockstep":
                raise ForeignPublisherError(f"{text}: a node outside this run publishes into the lockstep loop; "
                                            f"run stopped (its samples would be taken for the experiment's)")
            if topic not in self.overrides:
                self.overrides.append(topic)
                print(f"reactor-sim run: warning: {text}: a value published by hand overrides the graph's "
                      f"(real time)", file=sys.stderr)
