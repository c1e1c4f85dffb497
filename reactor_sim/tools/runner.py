"""The node graph of one experiment run, along the lockstep protocol (docs/architecture.md).

Graph.run: start each node as a process in its own session, tied to the runner, with the experiment's
parameters (node_arguments; the plant with running = false), wait until the monitor sees every writer
matched to its readers (monitor.Monitor.connected), start the plant (running := true), collect the samples
until the run is complete, stop every child (supervision.Supervisor; also on Ctrl-C and SIGTERM of the
runner). A child that dies (unless respawned), an ERROR diagnostic or a foreign publisher in a lockstep loop
ends the run with RunError naming it; what makes the data other than the experiment's is kept in ``faults``.
The command line around it is reactor_sim.tools.commands.run.
"""
from __future__ import annotations

import math
import os
import signal
import sys
import time
from pathlib import Path

import numpy as np

from reactor_sim.core import interface
from reactor_sim.core.experiment import Experiment
from reactor_sim.ros.discovery import localhost_by_default
from reactor_sim.ros.stamps import sample_stamp_ns
from reactor_sim.tools.discovery_server import LoopDiscovery, run_loop
from reactor_sim.tools.monitor import Monitor, Samples
from reactor_sim.tools.node_arguments import node_parameters, ros_arguments
from reactor_sim.tools.processes import find_executable, graph_environment
from reactor_sim.tools.shm_cleanup import reclaim_dead_segments
from reactor_sim.tools.supervision import RunError, Supervisor

READY_TIMEOUT_S = 60.0
DRAIN_TIMEOUT_S = 30.0
#: how long the runner waits, after the last sample, for the recorder to have written every sample topic
RECORDER_CATCH_UP_S = 60.0
PUBLISHER_CHECK_S = 0.25
LOCKSTEP_POLL_S = 0.01
#: the plant's lockstep controller_timeout while respawn is on (unless the experiment sets one): long enough
#: for a restarted controller process to start and answer. In real time the plant keeps its timeout and
#: applies the fail-safe u until the restarted controller answers.
RESPAWN_CONTROLLER_TIMEOUT_S = 20.0


class Graph:
    """The node processes and the runner's monitor node of one experiment run (MONITOR: the monitor's class)."""

    MONITOR = Monitor

    def __init__(self, experiment: Experiment, mode: str, namespace: str, domain_id: int | None,
                 bag: str | None = None, full_record: bool = False, respawn: bool = False,
                 discovery: LoopDiscovery | None = None, external: tuple = ()):
        self.experiment = experiment
        self.mode = mode
        self.namespace = namespace.strip("/")
        self.domain_id = domain_id
        self.bag = bag
        self.respawn = respawn
        #: simple discovery or a discovery server (discovery_server.run_loop chooses)
        self.discovery = discovery or LoopDiscovery.from_environment()
        #: nodes another host runs (external_nodes): not started, not watched, expected in the graph all the same
        self.external = tuple(external)
        self.supervisor = Supervisor(respawn, self.restart_command)
        self.monitor = self.MONITOR(experiment, mode, self.namespace, bool(bag), full_record)
        self.samples: Samples = self.monitor.samples
        self.parameters: dict[str, dict] = {}
        self.executor = None
        self.stop_requested = None
        self.started_at = self.finished_at = None
        self.publishers_checked_at = 0.0
        #: what makes the run's data other than the experiment's (reported, exit 5)
        self.faults: list[str] = []

    @property
    def children(self):
        return self.supervisor.children

    # children ---------------------------------------------------------------------------------------
    def start_children(self) -> None:
        parameters = node_parameters(self.experiment, self.mode)
        if self.respawn and self.mode == "lockstep" and "controller_timeout" not in self.experiment.graph:
            parameters["plant"]["controller_timeout"] = RESPAWN_CONTROLLER_TIMEOUT_S
        self.parameters = parameters
        commands = {name: [find_executable(name), *ros_arguments(name, values, self.namespace)]
                    for name, values in parameters.items() if name not in self.external}
        if self.bag:
            commands["recorder"] = [find_executable("recorder"), *ros_arguments("recorder", {
                "bag_dir": str(self.bag), "topics": list(interface.RECORDED_TOPICS),
                "experiment_file": str(Path(self.experiment.source).resolve())}, self.namespace)]
        env = graph_environment(self.domain_id)
        self.discovery.apply(env)
        self.supervisor.start(commands, env)

    def restart_command(self, name: str) -> tuple[list, str]:
        """A respawned node's command; a controller starts from the last u on control_input (Controller.track at
        the plant's current sample, so its first output continues from that u: bumpless)."""
        if name == "controller" and self.executor is not None:
            self.monitor.drain_control_input(self.executor)
        self.monitor.restarting(name)
        if name != "controller":
            return self.supervisor.commands[name], ""
        answered = np.flatnonzero(~np.isnan(self.samples.u))
        u = float(self.samples.u[answered[-1]]) if answered.size else self.experiment.initial_output
        readers = self.monitor.expected_readers()
        values = dict(self.parameters["controller"], initial_output=u, track_output=True, initial_setpoint=math.nan,
                      min_readers=[readers[("controller", self.monitor.loop_topic("control_input"))],
                                   readers[("controller", self.monitor.loop_topic("controller_state"))]])
        return [find_executable("controller"), *ros_arguments("controller", values, self.namespace)], \
            f", bumpless from u = {u:.6g}"

    # the run ----------------------------------------------------------------------------------------
    def complete(self) -> bool:
        return self.monitor.complete(self.supervisor.respawns)

    def run(self) -> Samples:
        """Start, connect, run to the end, stop; raises RunError, or returns the samples."""
        import rclpy
        from rclpy.experimental import EventsExecutor
        from rclpy.signals import SignalHandlerOptions

        localhost_by_default()
        self.discovery.apply(os.environ, super_client=True)
        context = rclpy.Context()
        init = {"domain_id": self.domain_id} if self.domain_id is not None else {}
        rclpy.init(context=context, signal_handler_options=SignalHandlerOptions.NO, **init)
        previous = {sig: signal.signal(sig, self.on_signal) for sig in (signal.SIGINT, signal.SIGTERM)}
        executor = self.executor = EventsExecutor(context=context)
        node = None
        try:
            node = self.monitor.create_node(context)
            executor.add_node(node)
            self.start_children()
            self.connect_and_start_the_plant(node, executor)
            print(f"reactor-sim run: {self.experiment.name}: graph connected in /{self.namespace}, {self.mode} run "
                  f"started", file=sys.stderr, flush=True)
            self.wait_until_complete(executor)
            self.finished_at = time.monotonic()
            if self.bag:
                self.wait_for_recorder(executor)
            return self.samples
        finally:
            forced = self.supervisor.stop()
            self.monitor.node = None
            if self.bag and self.finished_at is not None:
                self.check_the_bag()
            if forced:
                print(f"reactor-sim run: warning: {', '.join(forced)} did not stop on SIGINT", file=sys.stderr)
            executor.shutdown()
            if node is not None:
                node.destroy_node()
            rclpy.try_shutdown(context=context)
            for sig, handler in previous.items():
                signal.signal(sig, handler)
            reclaim_dead_segments(orphan_ports=True)

    def connect_and_start_the_plant(self, node, executor) -> None:
        """Protocol step 0: once every writer has matched its readers, running := true on the plant."""
        from rcl_interfaces.msg import Parameter as ParameterMsg
        from rcl_interfaces.msg import ParameterType, ParameterValue
        from rcl_interfaces.srv import SetParameters

        started = time.monotonic()
        domain = self.domain_id if self.domain_id is not None else int(os.environ.get("ROS_DOMAIN_ID") or 0)
        while not self.monitor.connected():
            self.poll(executor)
            self.discovery.check(domain, [os.getpid(), *(child.pid for child in self.children)], node)
            if time.monotonic() > self.discovery.connect_deadline(started, READY_TIMEOUT_S):
                raise RunError(f"the graph did not connect: nothing more discovered for {READY_TIMEOUT_S:g} s after "
                               f"its processes had started")
        deadline = time.monotonic() + READY_TIMEOUT_S
        client = node.create_client(SetParameters, "plant/set_parameters")
        while not client.service_is_ready():
            self.poll(executor)
            if time.monotonic() > deadline:
                raise RunError("the plant's set_parameters service did not appear")
        start = SetParameters.Request(parameters=[ParameterMsg(name="running", value=ParameterValue(
            type=ParameterType.PARAMETER_BOOL, bool_value=True))])
        self.started_at = time.monotonic()
        future = client.call_async(start)
        while not future.done():
            self.poll(executor)
            if self.monitor.received["temperature"] >= 2:
                return      # the plant runs: its answer went to a reader it had not matched yet (volatile: lost)
        if not future.result().results[0].successful:
            raise RunError(f"the plant refused to start: {future.result().results[0].reason}")

    def wait_until_complete(self, executor) -> None:
        """Collect until the run is complete; an alarm, a real-time run past its end or samples that never
        arrive end it with RunError."""
        wall_limit = None if self.mode == "lockstep" else \
            time.monotonic() + self.experiment.duration / self.experiment.real_time_factor + 30.0
        last_seen = None
        while not self.complete():
            self.poll(executor)
            if self.monitor.alarm:
                raise RunError(f"alarm from {self.monitor.alarm}")
            if wall_limit is not None and time.monotonic() > wall_limit:
                raise RunError("real-time run did not reach its end time")
            if last_seen is None and not math.isnan(self.samples.y[-1]):
                last_seen = time.monotonic()
            if last_seen is not None and time.monotonic() - last_seen > DRAIN_TIMEOUT_S:
                missing = {topic: len(self.samples.t) - count for topic, count in self.monitor.received.items()
                           if count < len(self.samples.t)}
                raise RunError(f"the plant reached the end time but samples never arrived: {missing}")

    def wait_for_recorder(self, executor) -> None:
        """Let a recorder that lags behind the graph write every sample topic up to the last sample."""
        last_stamp = sample_stamp_ns(self.experiment.steps, self.experiment.h)
        deadline = time.monotonic() + RECORDER_CATCH_UP_S
        while self.monitor.recorded_until_ns < last_stamp:
            self.poll(executor)
            if time.monotonic() > deadline:
                self.faults.append(f"the recorder had the samples up to "
                                   f"{max(self.monitor.recorded_until_ns, 0) * 1e-9:g} s only after "
                                   f"{RECORDER_CATCH_UP_S:g} s (stalled?): the bag ends there")
                return

    def check_the_bag(self) -> None:
        """A recorder that failed, or a bag without metadata, is a fault of the run."""
        code = self.supervisor.returncode("recorder")
        if code != 0:
            self.faults.append(f"the recorder exited with code {code}: the bag is incomplete")
        elif not (Path(self.bag) / "metadata.yaml").is_file():
            self.faults.append(f"the bag {self.bag} has no metadata.yaml")

    def poll(self, executor) -> None:
        """Run the monitor's callbacks, then the checks of the run. Lockstep: every LOCKSTEP_POLL_S, all the
        callbacks ready by then in one go; waking for each message, and checking after each, doubled the
        monitor's CPU per sample on a graph that is CPU-bound on 2 cores (the monitor only observes: nothing
        waits for it). Real time: at each message, so that the arrival times it notes are the messages'."""
        if self.mode == "lockstep":
            time.sleep(LOCKSTEP_POLL_S)
            self.monitor.take_ready(executor)
        else:
            executor.spin_once(timeout_sec=0.05)
        if self.stop_requested is not None:
            raise KeyboardInterrupt
        self.supervisor.check()
        if time.monotonic() - self.publishers_checked_at >= PUBLISHER_CHECK_S:
            self.publishers_checked_at = time.monotonic()
            self.monitor.check_loop_publishers()

    def on_signal(self, signum, frame) -> None:
        self.stop_requested = signum


def run_in_graph(experiment: Experiment, mode: str = "lockstep", domain_id: int | None = None):
    """Run one experiment through the node graph: (t, ys, y, u) on the sample grid, as simulate gives them."""
    _, samples = run_loop(lambda discovery: Graph(experiment, mode, experiment.namespace or experiment.name,
                                                  domain_id, discovery=discovery), domain_id=domain_id)
    return samples.t, samples.ys, samples.y, samples.u
