"""`reactor-sim run EXPERIMENT.yaml`: the experiment through the ROS 2 node graph, one process per node.

The runner (no ROS launch needed) loads the experiment file that `reactor-sim simulate` reads, starts
plant, controller, setpoint, disturbance (and, with --bag, recorder) as processes in their own sessions
in the experiment's namespace with their parameters, waits until the graph is connected, starts the
plant (running := true), collects true_temperature (the metrics are on the truth; the controller reads the
sensor on `temperature`), setpoint and control_input by stamp with its own rclpy
node until the experiment's duration, stops every child (SIGINT to its process group, SIGTERM and
SIGKILL after a grace period; also on Ctrl-C and SIGTERM of the runner) and prints the same metrics
as `simulate`. A child that dies, or a plant alarm (diagnostics ERROR), ends the run with exit 1 and
the node's name and reason.
"""
from __future__ import annotations

import contextlib
import json
import math
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from reactor_sim.core import interface
from reactor_sim.core.experiment import Experiment, evaluate, load_experiment
from reactor_sim.core.model import ReactorParameters
from reactor_sim.core.profiles import PAIR_FIELDS, spec_of
from reactor_sim.ros.stamps import sample_stamp_ns
from reactor_sim.ros.discovery import localhost_by_default
from reactor_sim.tools import arguments
from reactor_sim.tools.child_process import launcher
from reactor_sim.tools.shm_cleanup import reclaim_dead_segments

STOP_GRACE_S = 5.0
KILL_GRACE_S = 2.0
RECORDER_DRAIN_S = 4.0
READY_TIMEOUT_S = 60.0
DRAIN_TIMEOUT_S = 30.0
#: how long the runner waits, after the last sample, for the recorder to have written every sample topic
RECORDER_CATCH_UP_S = 60.0
AUXILIARY_WAIT_S = 3.0
SIGNAL_TOPICS = ("temperature", "setpoint", "control_input")
EXIT_FAILED = 1
EXIT_USER_ERROR = 2
#: a node outside the run publishes into the lockstep loop (issue 11, case 6)
EXIT_FOREIGN_PUBLISHER = 4
#: the run ended but its data are not the experiment's alone: fail-safe episodes, samples missing, an incomplete
#: bag (issue 11, case 8); the metrics are printed, with the faults
EXIT_INCOMPLETE = 5
EXIT_INTERRUPTED = 130
#: the loop topics each must have exactly one publisher, the node of the run that owns it (plant: clock;
#: controller: control_input; setpoint; disturbance). A second plant is the plant's own check (it watches
#: temperature and stops with "another plant runs in this namespace", exit 1), so plants count once on clock.
LOOP_TOPICS = ("clock", "control_input", "setpoint", "disturbance")
PUBLISHER_CHECK_S = 0.25
#: how long a restarted node's dead predecessor may stay in the graph (Fast DDS' default lease is 20 s)
STALE_PUBLISHER_S = 30.0
#: how many values a well-formed message of each monitored JointState topic has
JOINT_COUNTS = {"control_input": 1, "disturbance": 1, "controller_state": 6, "concentrations": 2}
#: nodes the runner may restart (--respawn); a restarted plant would lose the reactor's state, so it never is.
RESPAWNABLE = ("controller", "setpoint", "disturbance")
MAX_RESPAWNS = 5
#: the plant's lockstep controller_timeout while respawn is on (unless the experiment sets one): long enough
#: for a restarted controller process to start and answer. In real time the plant keeps its timeout and
#: applies the fail-safe u until the restarted controller answers.
RESPAWN_CONTROLLER_TIMEOUT_S = 20.0
#: before a controller restart the monitor reads control_input until it is quiet this long (at most
#: RESPAWN_DRAIN_MAX_S), so that the u it starts from is the last one the dead controller published.
RESPAWN_DRAIN_QUIET_S = 0.5
RESPAWN_DRAIN_MAX_S = 10.0


class RunError(Exception):
    """The graph failed: a node died, raised an alarm or never connected (exit 1, the message says which)."""

    exit_code = EXIT_FAILED


class ForeignPublisherError(RunError):
    """Lockstep: a loop topic has a publisher that is not the run's node (exit 4)."""

    exit_code = EXIT_FOREIGN_PUBLISHER


def add_arguments(parser) -> None:
    parser.add_argument("experiment", help="experiment YAML file (the same as for `reactor-sim simulate`)")
    parser.add_argument("--mode", choices=interface.MODES, help="lockstep (deterministic, as fast as the graph allows) or "
                                                      "realtime (1/h Hz of wall clock); default: the file's graph.mode")
    parser.add_argument("--json", action="store_true", help="print machine-readable metrics")
    parser.add_argument("--bag", metavar="DIR", help="record the experiment's topics into a rosbag2 in DIR")
    parser.add_argument("--namespace", metavar="NS", help="ROS namespace of the graph (default: graph.namespace)")
    parser.add_argument("--domain-id", type=int, metavar="N", help="ROS_DOMAIN_ID of the graph (default: the "
                                                                   "environment's)")
    parser.add_argument("--csv", metavar="FILE", help="write the collected samples (the columns of simulate --csv)")
    parser.add_argument("--respawn", action="store_true",
                        help="restart a controller, setpoint or disturbance node that dies (as launch's respawn); "
                             "the restarted controller starts bumplessly from the last u and the plant's current "
                             "sample (default: graph.respawn)")


def format_parameter(value) -> str:
    """A value as the YAML of `--ros-args -p name:=value` (floats keep every bit: repr round-trips)."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        if math.isnan(value):
            return ".nan"
        if math.isinf(value):
            return ".inf" if value > 0 else "-.inf"
        text = repr(value)
        return text if any(c in text for c in ".en") else text + ".0"
    if isinstance(value, (list, tuple)):
        return "[" + ",".join(format_parameter(v) for v in value) + "]"
    return json.dumps(str(value))


def typed(entry, value):
    """A value as the type its interface-table entry declares (a YAML integer given for a double, say)."""
    if entry.type == "double":
        return float(value)
    if entry.type == "double_array":
        return [float(v) for v in value]
    return value


def profile_parameters(profile) -> dict:
    """A profile as the setpoint/disturbance node's parameters (steps, points flattened to [t0, v0, ...])."""
    spec = spec_of(profile)
    for name in PAIR_FIELDS:
        if name in spec:
            spec[name] = [float(v) for pair in spec[name] for v in pair]
            if not spec[name]:
                del spec[name]
    return spec


def node_parameters(experiment: Experiment, mode: str) -> dict[str, dict]:
    """Each node's ROS parameters for the experiment (the plant starts with running = false)."""
    lockstep = mode == "lockstep"
    reactor = experiment.reactor
    plant = {"h": experiment.h, "initial_state": list(experiment.initial_state),
             "arrhenius_unit": reactor.arrhenius_unit, "lockstep": lockstep,
             "real_time_factor": experiment.real_time_factor, "end_time": experiment.duration, "running": False}
    plant.update({name: float(getattr(reactor, name)) for name in ReactorParameters.field_names()
                  if name != "arrhenius_unit"})
    for key in ("safety_limit", "controller_timeout"):
        if key in experiment.graph:
            plant[key] = float(experiment.graph[key])
    realism = experiment.realism
    plant.update({"noise_std": realism.noise_std, "quantization": realism.quantization, "delay": realism.delay,
                  "noise_seed": realism.seed, "lag": realism.lag, "rate_limit": realism.rate_limit,
                  "initial_valve": min(max(float(experiment.initial_output), 0.0), 1.0)})
    controller = {"controller_type": experiment.controller_type, "h": experiment.h, "lockstep": lockstep,
                  "derivative_filter": experiment.derivative_filter, "anti_windup": experiment.anti_windup,
                  "initial_output": experiment.initial_output}
    controller.update({name: float(value) for name, value in experiment.gains.as_dict().items()})
    setpoint = {"h": experiment.h, "lockstep": lockstep, **profile_parameters(experiment.setpoint)}
    disturbance = {"h": experiment.h, "lockstep": lockstep, **profile_parameters(experiment.disturbance)}
    if experiment.cascade is not None:
        return {"plant": plant, "controller": controller, "cascade": {**setpoint, **cascade_parameters(experiment)},
                "disturbance": disturbance}
    if experiment.nmpc is not None:
        return {"plant": plant, "nmpc": nmpc_parameters(experiment, lockstep), "setpoint": setpoint,
                "disturbance": disturbance}
    return {"plant": plant, "controller": controller, "setpoint": setpoint, "disturbance": disturbance}


def nmpc_parameters(experiment: Experiment, lockstep: bool) -> dict:
    """The nmpc node's parameters (it answers temperature and concentrations in the controller's place)."""
    reactor = experiment.reactor
    values = {name: getattr(experiment.nmpc, name) for name in ("period", "batch_end", "t_max", "rate_limit",
                                                                 "max_iterations", "max_solve_time", "safe_u")}
    values.update({name: float(getattr(reactor, name)) for name in ReactorParameters.field_names()
                   if name != "arrhenius_unit"})
    return {**values, "arrhenius_unit": reactor.arrhenius_unit, "h": experiment.h, "lockstep": lockstep,
            "initial_output": experiment.initial_output}


def cascade_parameters(experiment: Experiment) -> dict:
    """The cascade node's outer-loop parameters (it publishes `setpoint` in the setpoint node's place)."""
    settings = experiment.cascade
    return {"product_reference": [float(v) for pair in settings.product_reference for v in pair],
            "gain": settings.gain, "max_trim": settings.max_trim, "analyser_period": settings.analyser_period,
            "analyser_delay": settings.analyser_delay, "analyser_noise": settings.analyser_noise,
            "seed": settings.seed}


def package_prefixes() -> list[Path]:
    """The ament prefixes (AMENT_PREFIX_PATH) whose resource index holds reactor_sim: a colcon install
    (install/reactor_sim) or an apt install (/opt/ros/jazzy), where ament_python puts the node executables
    in <prefix>/lib/reactor_sim."""
    from ament_index_python import get_search_paths

    return [Path(prefix) for prefix in get_search_paths()
            if (Path(prefix) / "share" / "ament_index" / "resource_index" / "packages" / "reactor_sim").is_file()]


def find_executable(name: str) -> str:
    """A node executable of the installation this runner belongs to: <prefix>/lib/reactor_sim/<name> of the
    ament prefix that holds this module, else the console script beside this Python (a venv), else the
    first ament prefix that has it, else PATH."""
    here = Path(__file__).resolve()
    prefixes = package_prefixes()
    own = [prefix for prefix in prefixes if here.is_relative_to(prefix.resolve())]
    python = Path(sys.prefix)
    candidates = [prefix / "lib" / "reactor_sim" / name for prefix in own]
    candidates += [python / "bin" / name, python / "lib" / "reactor_sim" / name]
    candidates += [prefix / "lib" / "reactor_sim" / name for prefix in prefixes]
    for candidate in candidates:
        if candidate.is_file():
            return str(candidate)
    found = shutil.which(name)
    if found is None:
        raise FileNotFoundError(f"node executable {name!r} not found in {[str(c.parent) for c in candidates]} "
                                f"or on PATH (is reactor_sim installed, its setup.bash sourced?)")
    return found


def graph_environment(domain_id: int | None) -> dict:
    """The children's environment: localhost discovery unless the user chose a range, the ament prefix."""
    env = dict(os.environ)
    localhost_by_default(env)
    if domain_id is not None:
        env["ROS_DOMAIN_ID"] = str(domain_id)
    prefixes = [p for p in env.get("AMENT_PREFIX_PATH", "").split(os.pathsep) if p]
    if sys.prefix not in prefixes:
        env["AMENT_PREFIX_PATH"] = os.pathsep.join([sys.prefix, *prefixes])
    env["PYTHONUNBUFFERED"] = "1"
    return env


@dataclass
class Child:
    """One node process in its own process group; its output is kept in a temporary file."""

    name: str
    popen: subprocess.Popen
    log: object

    def tail(self, lines: int = 5) -> str:
        self.log.flush()
        self.log.seek(0)
        text = self.log.read().decode(errors="replace").strip().splitlines()
        return "\n".join(text[-lines:])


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


class Graph:
    """The node processes and the runner's monitor node of one experiment run."""

    def __init__(self, experiment: Experiment, mode: str, namespace: str, domain_id: int | None,
                 bag: str | None = None, full_record: bool = False, respawn: bool = False):
        self.respawn = respawn
        self.respawns: dict[str, int] = {}
        self.commands: dict[str, list] = {}
        self.experiment = experiment
        self.mode = mode
        self.namespace = namespace.strip("/")
        self.domain_id = domain_id
        self.bag = bag
        self.full_record = full_record
        self.children: list[Child] = []
        self.stop_requested = None
        self.alarm = None
        n = experiment.steps + 1
        self.samples = Samples(t=np.arange(n) * experiment.h, y=np.full(n, np.nan), ys=np.full(n, np.nan),
                               u=np.full(n, np.nan), d=np.full(n, np.nan), u_raw=np.full(n, np.nan),
                               x=np.full((n, 3), np.nan), arrival=np.full(n, np.nan))
        self.started_at = self.finished_at = None
        self.readers: dict[tuple, int] = {}
        self.recorder_ready = False
        self.recorded_until_ns = -1
        self.signals_complete_at = None
        self.received = dict.fromkeys(SIGNAL_TOPICS + (
            ("concentrations", "disturbance", "controller_state") if full_record else ()), 0)
        #: what makes the run's data other than the experiment's (reported, exit EXIT_INCOMPLETE)
        self.faults: list[str] = []
        #: real time: loop topics a second publisher (a value published by hand) wrote to
        self.overrides: list[str] = []
        self.malformed: dict[str, int] = {}
        self.failsafe_engaged = 0
        self.stale_publishers: dict[str, tuple] = {}  # topic -> (allowed until, two publishers seen)
        self.publishers_checked_at = 0.0
        self.recorder_code = None
        self.monitor = None

    # children ---------------------------------------------------------------------------------------
    def ros_arguments(self, node: str, parameters: dict) -> list[str]:
        arguments = ["--ros-args"]
        if self.namespace:
            arguments += ["-r", f"__ns:=/{self.namespace}", "-r", f"/clock:=/{self.namespace}/clock"]
        for name, value in parameters.items():
            arguments += ["-p", f"{name}:={format_parameter(typed(interface.parameter(node, name), value))}"]
        return arguments

    def start_children(self) -> None:
        env = graph_environment(self.domain_id)
        parameters = node_parameters(self.experiment, self.mode)
        if self.respawn and self.mode == "lockstep" and "controller_timeout" not in self.experiment.graph:
            parameters["plant"]["controller_timeout"] = RESPAWN_CONTROLLER_TIMEOUT_S
        self.parameters = parameters
        commands = {name: [find_executable(name), *self.ros_arguments(name, values)]
                    for name, values in parameters.items()}
        if self.bag:
            commands["recorder"] = [find_executable("recorder"), *self.ros_arguments("recorder", {
                "bag_dir": str(self.bag), "topics": list(interface.RECORDED_TOPICS),
                "experiment_file": str(Path(self.experiment.source).resolve())})]
        self.commands = commands
        for name, command in commands.items():
            self.children.append(self.spawn(name, command, env))

    @staticmethod
    def spawn(name: str, command: list, env: dict) -> Child:
        log = tempfile.TemporaryFile()
        popen = subprocess.Popen(launcher(command), env=env, stdin=subprocess.DEVNULL, stdout=log,
                                 stderr=subprocess.STDOUT, start_new_session=True)
        return Child(name, popen, log)

    def drain_control_input(self, executor) -> None:
        """Spin the monitor until no new control_input sample arrives for RESPAWN_DRAIN_QUIET_S."""
        deadline = time.monotonic() + RESPAWN_DRAIN_MAX_S
        seen, since = self.received["control_input"], time.monotonic()
        while time.monotonic() - since < RESPAWN_DRAIN_QUIET_S and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.02)
            if self.received["control_input"] != seen:
                seen, since = self.received["control_input"], time.monotonic()

    def restart(self, index: int, code: int, executor=None) -> None:
        """Respawn a dead child; a controller starts from the last u on control_input (Controller.track at the
        plant's current sample, so its first output continues from that u: bumpless)."""
        child = self.children[index]
        if child.name == "controller" and executor is not None:
            self.drain_control_input(executor)
        self.respawns[child.name] = self.respawns.get(child.name, 0) + 1
        for name in {"controller": ("control_input",), "setpoint": ("setpoint",),
                     "disturbance": ("disturbance",)}.get(child.name, ()):
            self.stale_publishers[self.loop_topic(name)] = (time.monotonic() + STALE_PUBLISHER_S, False)
        command = self.commands[child.name]
        note = ""
        if child.name == "controller":
            answered = np.flatnonzero(~np.isnan(self.samples.u))
            u = float(self.samples.u[answered[-1]]) if answered.size else self.experiment.initial_output
            readers = self.expected_readers()
            prefix = f"/{self.namespace}/" if self.namespace else "/"
            values = dict(self.parameters["controller"], initial_output=u, track_output=True,
                          min_readers=[readers[("controller", prefix + "control_input")],
                                       readers[("controller", prefix + "controller_state")]])
            command = [find_executable("controller"), *self.ros_arguments("controller", values)]
            note = f", bumpless from u = {u:.6g}"
        print(f"reactor-sim run: warning: node {child.name!r} exited with code {code}; respawned "
              f"({self.respawns[child.name]}/{MAX_RESPAWNS}{note})", file=sys.stderr)
        child.log.close()
        self.children[index] = self.spawn(child.name, command, graph_environment(self.domain_id))

    def check_children(self, executor=None) -> None:
        for index, child in enumerate(self.children):
            code = child.popen.poll()
            if code is not None:
                reclaim_dead_segments()
            if code is not None and self.respawn and child.name in RESPAWNABLE \
                    and self.respawns.get(child.name, 0) < MAX_RESPAWNS:
                self.restart(index, code, executor)
            elif code is not None:
                raise RunError(f"node {child.name!r} exited with code {code} during the experiment"
                               + (f":\n{child.tail()}" if child.tail() else ""))

    def stop_children(self) -> list[str]:
        """SIGINT to every child's group, then SIGTERM and SIGKILL after grace periods; the names of the forced.

        The recorder goes first, while the publishers are still alive to deliver what it has not yet
        received (it writes until its input is quiet, then closes the bag)."""
        recorder = [c for c in self.children if c.name == "recorder"]
        others = [c for c in self.children if c.name != "recorder"]
        return self._stop(recorder, STOP_GRACE_S + RECORDER_DRAIN_S) + self._stop(others, STOP_GRACE_S)

    def _stop(self, children: list[Child], grace_s: float) -> list[str]:
        forced = []
        for sig, grace in ((signal.SIGINT, grace_s), (signal.SIGTERM, KILL_GRACE_S), (signal.SIGKILL, KILL_GRACE_S)):
            running = [c for c in children if c.popen.poll() is None]
            if not running:
                break
            if sig != signal.SIGINT:
                forced += [c.name for c in running]
            for child in running:
                with contextlib.suppress(ProcessLookupError):
                    os.killpg(child.popen.pid, sig)
                    os.killpg(child.popen.pid, signal.SIGCONT)  # a stopped (SIGSTOP) node handles it now
            deadline = time.monotonic() + grace
            while time.monotonic() < deadline and any(c.popen.poll() is None for c in running):
                time.sleep(0.02)
        for child in children:
            with contextlib.suppress(ProcessLookupError):
                os.killpg(child.popen.pid, signal.SIGKILL)
            child.popen.wait()
            child.log.close()
        return sorted(set(forced))

    # monitor ----------------------------------------------------------------------------------------
    def create_monitor(self, context):
        import rclpy
        from diagnostic_msgs.msg import DiagnosticArray
        from sensor_msgs.msg import JointState, Temperature

        from reactor_sim.ros.qos import DIAGNOSTICS_QOS, SAMPLE_QOS
        from reactor_sim.ros.stamps import stamp_ns

        node = rclpy.create_node("run_monitor", namespace="/" + self.namespace, context=context,
                                 start_parameter_services=False, enable_rosout=False)
        h_ns = self.experiment.h * 1e9
        size = len(self.samples.t)
        samples, received = self.samples, self.received

        def index(stamp) -> int:
            k = round(stamp_ns(stamp) / h_ns)
            return k if 0 <= k < size else -1

        malformed = self.malformed

        def value_of(msg, key):
            """The sample's value, or None for a message that is not one (counted): the monitor takes a value
            only from a well-formed, finite message (a JointState of the topic's length)."""
            if isinstance(msg, Temperature):
                value = msg.temperature
            elif len(msg.position) == JOINT_COUNTS[key]:
                value = msg.position[-1]
            else:
                value = math.nan
            if not math.isfinite(value):
                malformed[key] = malformed.get(key, 0) + 1
                return None
            return value

        def store(array, key):
            def callback(msg):
                k = index(msg.header.stamp)
                value = value_of(msg, key) if k >= 0 else None
                if value is not None:
                    if math.isnan(array[k]):
                        received[key] += 1
                    array[k] = value
            return callback

        on_temperature_sample = store(samples.y, "temperature")

        def on_temperature(msg):
            k = index(msg.header.stamp)
            if k >= 0 and math.isnan(samples.arrival[k]):
                samples.arrival[k] = time.monotonic()
            on_temperature_sample(msg)

        def on_concentrations(msg):
            k = index(msg.header.stamp)
            if k >= 0 and value_of(msg, "concentrations") is not None:
                if math.isnan(samples.x[k, 0]):
                    received["concentrations"] += 1
                samples.x[k, 0], samples.x[k, 1] = msg.position[0], msg.position[1]

        def on_diagnostics(msg):
            for status in msg.status:
                if status.hardware_id == "recorder" and status.level == status.OK:
                    self.recorder_ready = True
                    for value in status.values:
                        if value.key == "recorded_until_ns":
                            self.recorded_until_ns = max(self.recorded_until_ns, int(value.value))
                for value in status.values:
                    if value.key.startswith("subscribers "):
                        self.readers[(status.hardware_id, value.key.split(" ", 1)[1])] = int(value.value)
                    elif value.key == "failsafe_engaged" and status.hardware_id == "plant":
                        self.failsafe_engaged = max(self.failsafe_engaged, int(value.value))
                if status.level == status.ERROR and self.alarm is None:
                    self.alarm = f"{status.name}: {status.message}"

        node.create_subscription(Temperature, "true_temperature", on_temperature, SAMPLE_QOS)
        node.create_subscription(Temperature, "setpoint", store(samples.ys, "setpoint"), SAMPLE_QOS)
        node.create_subscription(JointState, "control_input", store(samples.u, "control_input"), SAMPLE_QOS)
        node.create_subscription(DiagnosticArray, "diagnostics", on_diagnostics, DIAGNOSTICS_QOS)
        if self.full_record:
            node.create_subscription(JointState, "concentrations", on_concentrations, SAMPLE_QOS)
            node.create_subscription(JointState, "disturbance", store(samples.d, "disturbance"), SAMPLE_QOS)
            node.create_subscription(JointState, "controller_state", store(samples.u_raw, "controller_state"), SAMPLE_QOS)
        return node

    def expected_readers(self) -> dict:
        """(node, topic) -> readers its publisher must have matched before the plant starts: the monitor,
        the recorder and the nodes of the loop, so that no reader misses a sample."""
        recorder = 1 if self.bag else 0
        full = 1 if self.full_record else 0
        clock = f"/{self.namespace}/clock" if self.namespace else "/clock"
        prefix = f"/{self.namespace}/" if self.namespace else "/"
        cascade = self.experiment.cascade is not None
        controller = "nmpc" if self.experiment.nmpc is not None else "controller"
        readers = {("plant", "temperature"): 1 + recorder, ("plant", "true_temperature"): 1 + recorder,
                   ("plant", clock): 2 + recorder,
                   ("plant", "concentrations"): recorder + full + cascade + (controller == "nmpc"),
                   (controller, "control_input"): 2 + recorder, (controller, "controller_state"): recorder + full,
                   ("cascade" if cascade else "setpoint", "setpoint"): 1 + recorder + (controller == "controller"),
                   ("disturbance", "disturbance"): 1 + recorder + full}
        return {(node, topic if topic.startswith("/") else prefix + topic): count
                for (node, topic), count in readers.items()}

    def connected(self) -> bool:
        """Every writer has matched its readers, and the recorder (with --bag) reports all topics matched."""
        if self.bag and not self.recorder_ready:
            return False
        return all(self.readers.get(key, 0) >= count for key, count in self.expected_readers().items())

    def complete(self) -> bool:
        """Lockstep: every sample of temperature, setpoint and control_input is here (and, for --csv, of the
        other topics, or AUXILIARY_WAIT_S have passed: a controller killed between its control_input and its
        controller_state leaves that one sample NaN). Real time: the last sample and its answer are here."""
        n = len(self.samples.t)
        if self.mode != "lockstep":
            return not math.isnan(self.samples.y[-1]) and not math.isnan(self.samples.u[-1])
        # the control_input a controller published as it was killed may have reached the plant only
        lost = {"control_input": self.respawns.get("controller", 0)}
        if any(self.received[topic] < n - lost.get(topic, 0) for topic in SIGNAL_TOPICS):
            return False
        if all(count >= n for count in self.received.values()):
            return True
        if self.signals_complete_at is None:
            self.signals_complete_at = time.monotonic()
        return time.monotonic() - self.signals_complete_at > AUXILIARY_WAIT_S

    def run(self) -> Samples:
        """Start, connect, run to the end, stop; raises RunError, or returns the samples."""
        import rclpy
        from rcl_interfaces.msg import Parameter as ParameterMsg
        from rcl_interfaces.msg import ParameterType, ParameterValue
        from rcl_interfaces.srv import SetParameters
        from rclpy.experimental import EventsExecutor
        from rclpy.signals import SignalHandlerOptions

        localhost_by_default()
        context = rclpy.Context()
        init = {"domain_id": self.domain_id} if self.domain_id is not None else {}
        rclpy.init(context=context, signal_handler_options=SignalHandlerOptions.NO, **init)
        previous = {sig: signal.signal(sig, self.on_signal) for sig in (signal.SIGINT, signal.SIGTERM)}
        executor = EventsExecutor(context=context)
        node = None
        try:
            node = self.monitor = self.create_monitor(context)
            executor.add_node(node)
            self.start_children()
            deadline = time.monotonic() + READY_TIMEOUT_S
            while not self.connected():
                self.poll(executor)
                if time.monotonic() > deadline:
                    raise RunError(f"the graph did not connect within {READY_TIMEOUT_S:g} s")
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
            if not future.result().results[0].successful:
                raise RunError(f"the plant refused to start: {future.result().results[0].reason}")
            print(f"reactor-sim run: {self.experiment.name}: graph connected in /{self.namespace}, {self.mode} run "
                  f"started", file=sys.stderr, flush=True)
            wall_limit = None if self.mode == "lockstep" else \
                time.monotonic() + self.experiment.duration / self.experiment.real_time_factor + 30.0
            last_seen = None
            while not self.complete():
                self.poll(executor)
                if self.alarm:
                    raise RunError(f"alarm from {self.alarm}")
                if wall_limit is not None and time.monotonic() > wall_limit:
                    raise RunError("real-time run did not reach its end time")
                if last_seen is None and not math.isnan(self.samples.y[-1]):
                    last_seen = time.monotonic()
                if last_seen is not None and time.monotonic() - last_seen > DRAIN_TIMEOUT_S:
                    missing = {topic: len(self.samples.t) - count for topic, count in self.received.items()
                               if count < len(self.samples.t)}
                    raise RunError(f"the plant reached the end time but samples never arrived: {missing}")
            self.finished_at = time.monotonic()
            if self.bag:
                self.wait_for_recorder(executor)
            return self.samples
        finally:
            forced = self.stop_children()
            self.monitor = None
            recorder = [c for c in self.children if c.name == "recorder"]
            if recorder and self.finished_at is not None:
                self.recorder_code = recorder[0].popen.returncode
                if self.recorder_code != 0:
                    self.faults.append(f"the recorder exited with code {self.recorder_code}: the bag is incomplete")
                elif not (Path(self.bag) / "metadata.yaml").is_file():
                    self.faults.append(f"the bag {self.bag} has no metadata.yaml")
            if forced:
                print(f"reactor-sim run: warning: {', '.join(forced)} did not stop on SIGINT", file=sys.stderr)
            executor.shutdown()
            if node is not None:
                node.destroy_node()
            rclpy.try_shutdown(context=context)
            for sig, handler in previous.items():
                signal.signal(sig, handler)
            reclaim_dead_segments(orphan_ports=True)

    def wait_for_recorder(self, executor) -> None:
        """Let a recorder that lags behind the graph write every sample topic up to the last sample."""
        last_stamp = sample_stamp_ns(self.experiment.steps, self.experiment.h)
        deadline = time.monotonic() + RECORDER_CATCH_UP_S
        while self.recorded_until_ns < last_stamp:
            self.poll(executor)
            if time.monotonic() > deadline:
                self.faults.append(f"the recorder had the samples up to {max(self.recorded_until_ns, 0) * 1e-9:g} s "
                                   f"only after {RECORDER_CATCH_UP_S:g} s (stalled?): the bag ends there")
                return

    def poll(self, executor) -> None:
        executor.spin_once(timeout_sec=0.05)
        if self.stop_requested is not None:
            raise KeyboardInterrupt
        self.check_children(executor)
        if time.monotonic() - self.publishers_checked_at >= PUBLISHER_CHECK_S:
            self.publishers_checked_at = time.monotonic()
            self.check_loop_publishers()

    def loop_topic(self, name: str) -> str:
        return f"/{self.namespace}/{name}" if self.namespace else f"/{name}"

    def check_loop_publishers(self) -> None:
        """The rule of a lockstep loop (issue 11, case 6): it takes samples only from its own members, so each
        loop topic has exactly one publisher, the run's node. A second one (another controller, a hand
        publisher, a replay) stops a lockstep run (ForeignPublisherError, exit 4); in real time a value
        published by hand is a legitimate override: reported, the run goes on. A restarted node's dead
        predecessor may stay in the graph until its lease ends: one more publisher is allowed on its topics
        until the count, having been two, drops back to one (at most STALE_PUBLISHER_S)."""
        if self.monitor is None:
            return
        for name in LOOP_TOPICS:
            topic = self.loop_topic(name)
            count = self.monitor.count_publishers(topic)
            if name == "clock" and count > 1:
                names = [i.node_name for i in self.monitor.get_publishers_info_by_topic(topic)]
                count = min(1, names.count("plant")) + sum(n != "plant" for n in names)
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
                           for i in self.monitor.get_publishers_info_by_topic(topic))
            text = f"{count} publishers on {topic} ({', '.join(nodes)})"
            if self.mode == "lockstep":
                raise ForeignPublisherError(f"{text}: a node outside this run publishes into the lockstep loop; "
                                            f"run stopped (its samples would be taken for the experiment's)")
            if topic not in self.overrides:
                self.overrides.append(topic)
                print(f"reactor-sim run: warning: {text}: a value published by hand overrides the graph's "
                      f"(real time)", file=sys.stderr)

    def on_signal(self, signum, frame) -> None:
        self.stop_requested = signum


def filled(values: np.ndarray) -> np.ndarray:
    """Hold the last value over samples that did not arrive (real time only; lockstep has every sample)."""
    values = values.copy()
    for k in range(1, len(values)):
        if math.isnan(values[k]):
            values[k] = values[k - 1]
    return values


def run_in_graph(experiment: Experiment, mode: str = "lockstep", domain_id: int | None = None):
    """Run one experiment through the node graph: (t, ys, y, u) on the sample grid, as simulate gives them."""
    samples = Graph(experiment, mode, experiment.namespace or experiment.name, domain_id).run()
    return samples.t, samples.ys, samples.y, samples.u


def main(args) -> int:
    arguments.domain_id(args.domain_id)
    arguments.namespace(args.namespace)
    if args.csv:
        arguments.output_file(args.csv, "--csv")
    if args.bag and Path(args.bag).exists():
        raise ValueError(f"--bag {args.bag}: exists already; not overwriting it (choose a new bag directory)")
    experiment = load_experiment(args.experiment)
    mode = args.mode or experiment.mode
    namespace = args.namespace if args.namespace is not None else (experiment.namespace or experiment.name)
    from reactor_sim.tools.report import metrics_json, metrics_report, write_csv

    respawn = experiment.graph.get("respawn", False)
    graph = Graph(experiment, mode, namespace, args.domain_id, bag=args.bag, full_record=bool(args.csv),
                  respawn=args.respawn or respawn)
    try:
        samples = graph.run()
    except RunError as error:
        print(f"reactor-sim run: error: {error}", file=sys.stderr)
        return error.exit_code
    except KeyboardInterrupt:
        print("reactor-sim run: interrupted: every node stopped", file=sys.stderr)
        return EXIT_INTERRUPTED
    lost = np.flatnonzero(np.isnan(samples.u))
    if mode == "lockstep" and lost.size:
        print(f"reactor-sim run: warning: control_input of t = {', '.join(f'{t:g}' for t in samples.t[lost])} s "
              f"lost with the killed controller: the previous u is held there", file=sys.stderr)
        samples.u = filled(samples.u)
    if mode == "realtime":
        samples = Samples(t=samples.t, y=filled(samples.y), ys=filled(samples.ys), u=filled(samples.u),
                          d=filled(samples.d), u_raw=filled(samples.u_raw), x=samples.x)
    metrics = evaluate(experiment, samples.t, samples.ys, samples.y, samples.u)
    source = f"ROS graph, {mode}"
    if args.csv:
        samples.x[:, 2] = samples.y
        write_csv(args.csv, samples)
    if graph.failsafe_engaged:
        graph.faults.insert(0, f"the plant applied the fail-safe u {graph.failsafe_engaged} time(s) (controller "
                               f"silent longer than controller_timeout): not the experiment's controller")
    if args.json:
        report = metrics_json(experiment, metrics, source)
        report.update(complete=not graph.faults, faults=graph.faults, overrides=graph.overrides,
                      malformed_messages=graph.malformed)
        print(json.dumps(report))
    else:
        print(metrics_report(experiment, metrics, source))
    for fault in graph.faults:
        print(f"reactor-sim run: error: {fault}", file=sys.stderr)
    return EXIT_INCOMPLETE if graph.faults else 0
