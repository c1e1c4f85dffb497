"""
The node graph of one experiment run, along the lockstep protocol (docs/architecture.md).

Graph.run: start each node as a process in its own session, tied to the runner, with the experiment's
parameters (node_arguments; the plant with running = false), wait until the monitor sees every writer
matched to its readers (monitor.Monitor.connected), start the plant (running := true), collect the samples
until the run is complete, stop every child (Supervisor, the run's processes; also on Ctrl-C and SIGTERM of the
runner). A child that dies (unless respawned), an ERROR diagnostic or a foreign publisher in a lockstep loop
ends the run with RunError naming it; what makes the data other than the experiment's is kept in ``faults``.
The command line around it is reactor_sim.tools.commands.run.
"""
from __future__ import annotations

import contextlib
import math
import os
import signal
import sys
import threading
import time
from pathlib import Path

import numpy as np

from reactor_control.loop import interface
from reactor_control.loop.experiment import Experiment
from reactor_sim.errors import RunError
from reactor_sim.ros.discovery import localhost_by_default
from reactor_sim.ros.stamps import sample_stamp_ns
from reactor_sim.tools.discovery_server import LoopDiscovery, run_loop
from reactor_sim.tools.monitor import Monitor, Samples
from reactor_sim.tools.node_arguments import node_parameters, ros_arguments
from reactor_sim.tools.processes import STOP_GRACE_S, NodeProcess, find_executable, graph_environment, stop_processes
from reactor_sim.tools.progress import Progress
from reactor_sim.tools.shm_cleanup import reclaim_dead_segments, start_reaper

READY_TIMEOUT_S = 60.0
#: lockstep with a live view: how long the runner waits for a Foxglove client to subscribe to temperature
LIVE_VIEW_TIMEOUT_S = 600.0
#: real time: how long the runner waits, after the last sample, for the recorder to have written every sample
#: topic (lockstep waits as long as the recorder lives)
RECORDER_CATCH_UP_S = 60.0
#: wall seconds the runner's own node may take to tear down (after the results are out)
TEARDOWN_S = 15.0
#: lockstep: a recorder without progress, awake and using less than IDLE_CPU_SHARE of a core for RECORDER_IDLE_S,
#: receives nothing (a slow one works, a stopped one is waited for): the bag ends there (a fault, exit 5)
RECORDER_IDLE_S = 20.0
IDLE_CPU_SHARE = 0.02
#: lockstep: wall seconds without progress before the runner says that it waits, and for what
STALL_REPORT_S = 5.0
PUBLISHER_CHECK_S = 0.25
LOCKSTEP_POLL_S = 0.01
#: the plant's lockstep controller_timeout while respawn is on (unless the experiment sets one): long enough
#: for a restarted controller process to start and answer. In real time the plant keeps its timeout and
#: applies the fail-safe u until the restarted controller answers.
RESPAWN_CONTROLLER_TIMEOUT_S = 20.0
#: nodes the runner may restart (--respawn); a restarted plant would lose the reactor's state, so it never is.
RESPAWNABLE = ("controller", "setpoint", "disturbance")
MAX_RESPAWNS = 5
#: a release of a held restarted controller not answered within this is sent again (it may have gone to the dead one)
RELEASE_RETRY_S = 1.0
RECORDER_DRAIN_S = 4.0
CLOCK_TICKS = os.sysconf("SC_CLK_TCK")


def process_stat(pid: int) -> list[str]:
    """Return the fields of /proc/PID/stat after the command name (state first), [] if there is none."""
    try:
        return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    except (OSError, IndexError):
        return []


class Supervisor:
    """
    The node processes of a run by name.

    ``restart_command(name)`` gives a respawned node's command and a note for the warning.
    """

    def __init__(self, respawn: bool, restart_command):
        self.env: dict = {}
        self.respawn = respawn
        self.restart_command = restart_command
        self.commands: dict[str, list] = {}
        self.children: list[NodeProcess] = []
        self.respawns: dict[str, int] = {}
        self.reaper = None

    def start(self, commands: dict[str, list], env: dict) -> None:
        self.commands, self.env = commands, env
        self.reaper = start_reaper()
        self.children = [self.started(NodeProcess.start(command, env, name=name, tied=True))
                         for name, command in commands.items()]

    def started(self, child: NodeProcess) -> NodeProcess:
        """Tell the reaper (reactor_sim.tools.shm_cleanup) of a new child; it cleans up if this process dies."""
        try:
            self.reaper.stdin.write(f"{child.pid}\n".encode())
            self.reaper.stdin.flush()
        except OSError:
            pass  # the reaper is gone: the runner's own reclaims remain
        return child

    def check(self) -> None:
        """
        Respawn a child that exited (if allowed), else raise RunError naming it with its last output.

        A dead child's Fast DDS shared-memory files are reclaimed.
        """
        for index, child in enumerate(self.children):
            code = child.popen.poll()
            if code is None:
                continue
            reclaim_dead_segments()
            if self.respawn and child.name in RESPAWNABLE and self.respawns.get(child.name, 0) < MAX_RESPAWNS:
                command, note = self.restart_command(child.name)
                self.respawns[child.name] = self.respawns.get(child.name, 0) + 1
                print(f"reactor-sim run: warning: node {child.name!r} exited with code {code}; respawned "
                      f"({self.respawns[child.name]}/{MAX_RESPAWNS}{note})", file=sys.stderr)
                child.log.close()
                self.children[index] = self.started(NodeProcess.start(command, self.env, name=child.name,
                                                                      tied=True))
            else:
                tail = child.tail()
                raise RunError(f"node {child.name!r} exited with code {code} during the experiment"
                               + (f":\n{tail}" if tail else ""))

    def release_reaper(self) -> None:
        """Tell the reaper that the run ended and cleaned up itself: it may reap (the stopped children) and exit."""
        if self.reaper is not None:
            with contextlib.suppress(OSError):
                self.reaper.stdin.close()

    def stopped(self) -> list[str]:
        """List the children in state T or t in /proc/PID/stat (Linux): stopped by SIGSTOP or a debugger."""
        return [child.name for child in self.children if process_stat(child.pid)[:1] in (["T"], ["t"])]

    def cpu_seconds(self, name: str) -> float | None:
        """CPU time (user + system) the child has used so far, None if it is gone."""
        child = next((c for c in self.children if c.name == name), None)
        fields = process_stat(child.pid) if child is not None else []
        return (int(fields[11]) + int(fields[12])) / CLOCK_TICKS if len(fields) > 12 else None

    def returncode(self, name: str) -> int | None:
        return next((child.popen.returncode for child in self.children if child.name == name), None)

    def stop(self) -> list[str]:
        """
        Stop every child; the names of those forced past SIGINT.

        The recorder goes first, while the publishers are still alive to deliver what it has not yet received (it writes
        until its input is quiet, then closes the bag).
        """
        recorder = [c for c in self.children if c.name == "recorder"]
        others = [c for c in self.children if c.name != "recorder"]
        forced = stop_processes(recorder, STOP_GRACE_S + RECORDER_DRAIN_S) + stop_processes(others, STOP_GRACE_S)
        for child in self.children:
            child.log.close()
        return forced


def set_bool_request(name: str, value: bool):
    """Return a SetParameters request setting one bool parameter."""
    from rcl_interfaces.msg import Parameter as ParameterMsg
    from rcl_interfaces.msg import ParameterType, ParameterValue
    from rcl_interfaces.srv import SetParameters

    return SetParameters.Request(parameters=[ParameterMsg(name=name, value=ParameterValue(
        type=ParameterType.PARAMETER_BOOL, bool_value=value))])


class HeldController:
    """
    A restarted controller started with hold_output := true, released once the monitor's readers have matched it.

    The monitor's readers are volatile: a sample its new publishers send before the reader has matched them is
    dropped, although the publishers (min_readers, writer side) have matched the reader (2 controller_state samples
    lost where one is allowed per restart, beside two CPU burners).
    """

    def __init__(self, monitor):
        from rcl_interfaces.srv import SetParameters

        self.topics = monitor.controller_topics()
        self.old_ids = monitor.publisher_ids(self.topics)     # the dead predecessor's, while still in the graph
        self.client = monitor.node.create_client(SetParameters, "controller/set_parameters")
        self.future = None
        self.sent_at = 0.0

    def release(self, monitor) -> bool:
        """Send hold_output := false once its publishers are matched (again each RELEASE_RETRY_S); True when done."""
        if self.future is not None and self.future.done():
            result = self.future.result()
            if result is not None and result.results[0].successful:
                return True
            raise RunError(f"the restarted controller refused hold_output := false: {result.results[0].reason}"
                           if result is not None else "the restarted controller did not answer hold_output := false")
        if self.future is not None and time.monotonic() - self.sent_at < RELEASE_RETRY_S:
            return False
        if not monitor.matched_new_publishers(self.topics, self.old_ids) or not self.client.service_is_ready():
            return False
        self.future = self.client.call_async(set_bool_request("hold_output", False))
        self.sent_at = time.monotonic()
        return False


class Graph:
    """The node processes and the runner's monitor node of one experiment run (MONITOR: the monitor's class)."""

    MONITOR = Monitor

    def __init__(self, experiment: Experiment, mode: str, namespace: str, domain_id: int | None,
                 bag: str | None = None, full_record: bool = False, respawn: bool = False,
                 discovery: LoopDiscovery | None = None, external: tuple = (),
                 live_view: tuple[str, int] | None = None):
        self.experiment = experiment
        self.mode = mode
        self.namespace = namespace.strip("/")
        self.domain_id = domain_id
        self.bag = bag
        self.respawn = respawn
        #: simple discovery or a discovery server (discovery_server.run_loop chooses)
        self.discovery = discovery or LoopDiscovery.from_environment()
        #: nodes another host runs (node_arguments.EXTERNAL_NODES): not started or watched, expected in the graph
        self.external = tuple(external)
        self.supervisor = Supervisor(respawn, self.restart_command)
        self.monitor = self.MONITOR(experiment, mode, self.namespace, bool(bag), full_record)
        self.live_view = live_view            # (host, port) of the foxglove node's server, or None
        self.monitor.live_view = live_view is not None
        self.samples: Samples = self.monitor.samples
        self.parameters: dict[str, dict] = {}
        self.executor = None
        #: a restarted controller not yet released (restart_command)
        self.held: HeldController | None = None
        self.stop_requested = None
        self.started_at = self.finished_at = None
        #: the runner's own ROS teardown passed TEARDOWN_S and was left behind (the process must end itself)
        self.teardown_abandoned = False
        self.publishers_checked_at = self.liveness_checked_at = 0.0
        self.unmatched_since: dict[str, float] = {}
        self.progress, self.progress_since, self.stall_reported = None, time.monotonic(), None
        #: what makes the run's data other than the experiment's (reported, exit 5)
        self.faults: list[str] = []

    @property
    def children(self):
        return self.supervisor.children

    # children ---------------------------------------------------------------------------------------
    def start_children(self) -> None:
        parameters = node_parameters(self.experiment, self.mode)
        if self.respawn and self.mode == "lockstep" and "controller_timeout" not in self.experiment.graph:
            parameters[self.experiment.plant_node]["controller_timeout"] = RESPAWN_CONTROLLER_TIMEOUT_S
        self.parameters = parameters
        commands = {name: [find_executable(name), *ros_arguments(name, values, self.namespace)]
                    for name, values in parameters.items() if name not in self.external}
        if self.bag:
            commands["recorder"] = [find_executable("recorder"), *ros_arguments("recorder", {
                "bag_dir": str(self.bag), "topics": list(interface.RECORDED_TOPICS),
                "experiment_file": str(Path(self.experiment.source).resolve())}, self.namespace)]
        if self.live_view:
            host, port = self.live_view
            commands["foxglove"] = [find_executable("foxglove"), *ros_arguments("foxglove", {
                "host": host, "port": port, "nodes": list(parameters)}, self.namespace)]
            print(f"reactor-sim run: live view on ws://{host}:{port}"
                  + (" (the lockstep run starts once a Foxglove client subscribes to temperature)"
                     if self.mode == "lockstep" else ""), file=sys.stderr, flush=True)
        env = graph_environment(self.domain_id)
        self.discovery.apply(env)
        self.supervisor.start(commands, env)

    def restart_command(self, name: str) -> tuple[list, str]:
        """
        Return a respawned node's command.

        A controller starts from the last u on control_input (Controller.track at the plant's current sample, so its
        first output continues from that u: bumpless), held (hold_output) until the monitor's readers have matched its
        publishers (HeldController).
        """
        if name == "controller" and self.executor is not None:
            self.monitor.drain_control_input(self.executor)
        self.monitor.restarting(name)
        if name != "controller":
            return self.supervisor.commands[name], ""
        if self.held is not None:
            self.monitor.node.destroy_client(self.held.client)
        self.held = HeldController(self.monitor)
        answered = np.flatnonzero(~np.isnan(self.samples.u))
        u = float(self.samples.u[answered[-1]]) if answered.size else self.experiment.initial_output
        readers = self.monitor.expected_readers()
        values = dict(self.parameters["controller"], initial_output=u, track_output=True, initial_setpoint=math.nan,
                      hold_output=True,
                      min_readers=[readers[("controller", self.monitor.loop_topic("control_input"))],
                                   readers[("controller", self.monitor.loop_topic("controller_state"))]])
        return [find_executable("controller"), *ros_arguments("controller", values, self.namespace)], \
            f", bumpless from u = {u:.6g}"

    # the run ----------------------------------------------------------------------------------------
    def complete(self) -> bool:
        return self.monitor.complete(self.supervisor.respawns)

    def run(self, on_collected=None) -> Samples:
        """
        Start, connect, run to the end, stop the children.

        Raises RunError, or returns the samples. on_collected(graph), if given, writes the results once the children are
        stopped and the bag checked, before the runner's own node is torn down (which Fast DDS may never finish: see
        tear_down).
        """
        import rclpy
        from rclpy.signals import SignalHandlerOptions

        from reactor_sim.ros.rclpy_adapter import EventsExecutor

        localhost_by_default()
        self.discovery.apply(os.environ, super_client=True)
        context = rclpy.Context()
        init = {"domain_id": self.domain_id} if self.domain_id is not None else {}
        rclpy.init(context=context, signal_handler_options=SignalHandlerOptions.NO, **init)
        previous = {sig: signal.signal(sig, self.on_signal) for sig in (signal.SIGINT, signal.SIGTERM)}
        executor = self.executor = EventsExecutor(context=context)
        node = None
        try:
            try:
                node = self.monitor.create_node(context)
                executor.add_node(node)
                self.start_children()
                self.connect_and_start_the_plant(node, executor)
                print(f"reactor-sim run: {self.experiment.name}: graph connected in /{self.namespace}, {self.mode} "
                      f"run started", file=sys.stderr, flush=True)
                with Progress(f"run {self.experiment.name}", len(self.samples.t), "samples",
                              enabled=None if self.mode == "lockstep" else False) as progress:
                    self.wait_until_complete(executor, progress)
                self.finished_at = time.monotonic()
                if self.bag:
                    self.wait_for_recorder(executor)
                if self.live_view:
                    self.wait_for_live_view(executor)
            finally:
                forced = self.supervisor.stop()
                self.monitor.node = None
                if self.bag and self.finished_at is not None:
                    self.check_the_bag()
                if forced:
                    print(f"reactor-sim run: warning: {', '.join(forced)} did not stop on SIGINT (killed)",
                          file=sys.stderr)
            if on_collected is not None:
                on_collected(self)
            return self.samples
        finally:
            self.tear_down(executor, node, context)
            for sig, handler in previous.items():
                signal.signal(sig, handler)
            reclaim_dead_segments(orphan_ports=True)
            if not self.teardown_abandoned:   # else the reaper cleans up once this process has ended
                self.supervisor.release_reaper()

    def tear_down(self, executor, node, context) -> None:
        """
        Tear down the runner's own executor, node and context, in a thread given TEARDOWN_S.

        node.destroy_node() can block for ever in Fast DDS (eProsima/Fast-DDS issue 6502; seen at load 20-75). Past the
        deadline the thread is abandoned (``teardown_abandoned``): the command ends its process without waiting for it.
        """
        import rclpy

        def tear() -> None:
            executor.shutdown()
            if node is not None:
                node.destroy_node()
            rclpy.try_shutdown(context=context)

        thread = threading.Thread(target=tear, name="runner teardown", daemon=True)
        thread.start()
        thread.join(TEARDOWN_S)
        if thread.is_alive():
            self.teardown_abandoned = True
            print(f"reactor-sim run: warning: the runner's own ROS node did not tear down within {TEARDOWN_S:g} s "
                  f"(Fast DDS can block in destroy_node): left behind; every node process is stopped",
                  file=sys.stderr, flush=True)

    def connect_and_start_the_plant(self, node, executor) -> None:
        """Protocol step 0: once both ends of every link have matched, running := true on the plant."""
        from rcl_interfaces.srv import SetParameters

        started = time.monotonic()
        domain = self.domain_id if self.domain_id is not None else int(os.environ.get("ROS_DOMAIN_ID") or 0)
        while not self.monitor.connected():
            self.poll(executor)
            self.discovery.check(domain, [os.getpid(), *(child.pid for child in self.children)], node)
            if time.monotonic() > self.discovery.connect_deadline(started, READY_TIMEOUT_S):
                raise RunError(f"the graph did not connect: nothing more discovered for {READY_TIMEOUT_S:g} s after "
                               f"its processes had started")
        deadline = time.monotonic() + LIVE_VIEW_TIMEOUT_S
        while not self.monitor.live_view_watched():
            self.poll(executor)
            if time.monotonic() > deadline:
                raise RunError(f"no Foxglove client subscribed to temperature within {LIVE_VIEW_TIMEOUT_S:g} s")
        deadline = time.monotonic() + READY_TIMEOUT_S
        client = node.create_client(SetParameters, f"{self.experiment.plant_node}/set_parameters")
        while not client.service_is_ready():
            self.poll(executor)
            if time.monotonic() > deadline:
                raise RunError("the plant's set_parameters service did not appear")
        self.started_at = time.monotonic()
        future = client.call_async(set_bool_request("running", True))
        while not future.done():
            self.poll(executor)
            if self.monitor.received["temperature"] >= 2:
                return      # the plant runs: its answer went to a reader it had not matched yet (volatile: lost)
        if not future.result().results[0].successful:
            raise RunError(f"the plant refused to start: {future.result().results[0].reason}")

    def wait_until_complete(self, executor, progress=None) -> None:
        """
        Collect until the run is complete (the temperature samples in, on ``progress``).

        An alarm, a real-time run past its end, or (lockstep) a topic whose publisher is gone end it with RunError.
        Lockstep waits for a slow node however long (sim time does not depend on wall time), saying so when the loop
        stalls.
        """
        wall_limit = None if self.mode == "lockstep" else \
            time.monotonic() + self.experiment.duration / self.experiment.real_time_factor + 30.0
        while not self.complete():
            self.poll(executor)
            if progress is not None:
                progress.update(self.monitor.received["temperature"])
            if self.monitor.alarm:
                raise RunError(f"alarm from {self.monitor.alarm}")
            if wall_limit is not None and time.monotonic() > wall_limit:
                raise RunError("real-time run did not reach its end time")
            if self.mode == "lockstep" and time.monotonic() - self.liveness_checked_at >= PUBLISHER_CHECK_S:
                self.liveness_checked_at = time.monotonic()   # (every poll would cost the CPU-bound graph)
                self.check_publishers_present()
                self.report_a_stall(self.stalled_at(sum(self.monitor.received.values())))

    def gone_after_s(self) -> float:
        """
        How long a collected topic may have no matched publisher before its node counts as gone.

        The plant's controller_timeout (the same rule as the plant's for its inputs).
        """
        return float(self.parameters.get(self.experiment.plant_node, {}).get(
            "controller_timeout", interface.parameter("plant", "controller_timeout").default))

    def check_publishers_present(self) -> None:
        """
        Lockstep: end the run on a topic still missing samples whose publisher has been unmatched for gone_after_s.

        Its node left the graph (a dead process is the supervisor's); the error names the topic and where it stopped.
        """
        now = time.monotonic()
        unmatched = set(self.monitor.unmatched(self.monitor.missing(self.supervisor.respawns)))
        for topic in list(self.unmatched_since):
            if topic not in unmatched:
                del self.unmatched_since[topic]
        for topic in unmatched:
            if now - self.unmatched_since.setdefault(topic, now) > self.gone_after_s():
                have = self.monitor.received[topic]
                raise RunError(f"samples of {topic} stopped after {have} of {len(self.samples.t)}: no publisher of "
                               f"{self.monitor.loop_topic(topic)} matched for {self.gone_after_s():g} s (its node "
                               f"left the graph)")

    def stalled_at(self, progress) -> float | None:
        """Since when (monotonic) ``progress`` has not changed, or None while it moves."""
        now = time.monotonic()
        if progress != self.progress:
            self.progress, self.progress_since = progress, now
            return None
        return self.progress_since

    def report_a_stall(self, since: float | None, waiting_for: str = "the loop") -> None:
        """
        Lockstep: say once per stall (no progress for STALL_REPORT_S) that the run waits, and when it moves again.

        The line names the stopped node processes (SIGSTOP, a debugger).
        """
        if since is None:
            if self.stall_reported is not None:
                print(f"reactor-sim run: {waiting_for} advances again after "
                      f"{time.monotonic() - self.stall_reported:.3g} s", file=sys.stderr, flush=True)
                self.stall_reported = None
            return
        if self.stall_reported is None and time.monotonic() - since > STALL_REPORT_S:
            self.stall_reported = since
            stopped = self.supervisor.stopped()
            print(f"reactor-sim run: warning: {waiting_for} has not advanced for {STALL_REPORT_S:g} s "
                  f"(lockstep waits for a slow node; a gone one ends the run)"
                  + (f"; stopped process(es): {', '.join(stopped)}" if stopped else ""), file=sys.stderr, flush=True)

    def wait_for_recorder(self, executor) -> None:
        """
        Let a recorder that lags behind the graph write every sample topic up to the last sample.

        Lockstep: as long as the recorder lives (a stopped one is named); real time: at most RECORDER_CATCH_UP_S.
        """
        last_stamp = sample_stamp_ns(self.experiment.steps, self.experiment.h)
        deadline = time.monotonic() + RECORDER_CATCH_UP_S
        idle = None
        while self.monitor.recorded_until_ns < last_stamp:
            self.poll(executor)
            if self.mode == "lockstep":
                since = self.stalled_at(self.monitor.recorded_until_ns)
                self.report_a_stall(since, "the recorder")
                idle = self.recorder_idle_since(since, idle)
                if idle is not None and time.monotonic() - idle[0] > RECORDER_IDLE_S:
                    self.faults.append(f"the recorder had the samples up to "
                                       f"{max(self.monitor.recorded_until_ns, 0) * 1e-9:g} s and then received "
                                       f"nothing for {RECORDER_IDLE_S:g} s while awake and idle (its input was "
                                       f"lost in delivery, e.g. after it was stopped): the bag ends there")
                    return
            elif time.monotonic() > deadline:
                self.faults.append(f"the recorder had the samples up to "
                                   f"{max(self.monitor.recorded_until_ns, 0) * 1e-9:g} s only after "
                                   f"{RECORDER_CATCH_UP_S:g} s (stalled?): the bag ends there")
                return

    def recorder_idle_since(self, stalled_since, idle):
        """
        (since when, CPU seconds then) the stalled recorder has been awake and idle, or None.

        Idle: it used less than IDLE_CPU_SHARE of a core; a slow recorder uses CPU, a stopped one is waited for.
        """
        cpu = self.supervisor.cpu_seconds("recorder")
        now = time.monotonic()
        if stalled_since is None or cpu is None or self.supervisor.stopped().count("recorder"):
            return None
        if idle is None or cpu - idle[1] > IDLE_CPU_SHARE * (now - idle[0]):
            return (now, cpu)
        return idle

    def wait_for_live_view(self, executor) -> None:
        """Let the foxglove node forward every sample topic up to the last sample before the nodes stop."""
        last_stamp = sample_stamp_ns(self.experiment.steps, self.experiment.h)
        deadline = time.monotonic() + RECORDER_CATCH_UP_S
        while self.monitor.live_view_until_ns < last_stamp:
            self.poll(executor)
            if time.monotonic() > deadline:
                print(f"reactor-sim run: warning: the live view had the samples up to "
                      f"{max(self.monitor.live_view_until_ns, 0) * 1e-9:g} s only after {RECORDER_CATCH_UP_S:g} s",
                      file=sys.stderr)
                return

    def check_the_bag(self) -> None:
        """Count a recorder that failed, or a bag without metadata, as a fault of the run."""
        code = self.supervisor.returncode("recorder")
        if code != 0:
            self.faults.append(f"the recorder exited with code {code}: the bag is incomplete")
        elif not (Path(self.bag) / "metadata.yaml").is_file():
            self.faults.append(f"the bag {self.bag} has no metadata.yaml")

    def poll(self, executor) -> None:
        """
        Run the monitor's callbacks, then the checks of the run.

        Lockstep: every LOCKSTEP_POLL_S, all the callbacks ready by then in one go; waking for each message, and
        checking after each, doubled the monitor's CPU per sample on a graph that is CPU-bound on 2 cores (the monitor
        only observes: nothing waits for it). Real time: at each message, so that the arrival times it notes are the
        messages'.
        """
        if self.mode == "lockstep":
            time.sleep(LOCKSTEP_POLL_S)
            self.monitor.take_ready(executor)
        else:
            executor.spin_once(timeout_sec=0.05)
        if self.stop_requested is not None:
            raise KeyboardInterrupt
        self.supervisor.check()
        if self.held is not None and self.held.release(self.monitor):
            self.monitor.node.destroy_client(self.held.client)
            self.held = None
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
