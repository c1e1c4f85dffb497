"""
Experiment → node parameters: each node's ROS parameters for a run, as a `--ros-args` command line.

The values come from the experiment; their names and types from the interface table
(reactor_control.loop.interface), so a parameter no node declares is a KeyError here, not a silent no-op.

Nodes another host runs (issue 19, two hosts): `reactor-sim run EXP --external plant` starts every node but
the plant and waits for a plant started elsewhere (the monitor's readiness is the same: the plant's
diagnostics report its matched readers); `reactor-sim run EXP --node-command plant` prints the command line
that starts it there with the run's parameters (the plant with running := false: the runner starts it once
the graph is connected).
"""
from __future__ import annotations

import json
import math
import shlex

from reactor_control.loop import interface
from reactor_control.loop.experiment import Experiment
from reactor_sim.plant.model import ReactorParameters
from reactor_sim.plant.profiles import PAIR_FIELDS, spec_of


def format_parameter(value) -> str:
    """Return a value as the YAML of `--ros-args -p name:=value` (floats keep every bit: repr round-trips)."""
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
    """Return a value as the type its interface-table entry declares (a YAML integer given for a double, say)."""
    if entry.type == "double":
        return float(value)
    if entry.type == "double_array":
        return [float(v) for v in value]
    return value


def profile_parameters(profile) -> dict:
    """Return a profile as the setpoint/disturbance node's parameters (steps, points flattened to [t0, v0, ...])."""
    spec = spec_of(profile)
    for name in PAIR_FIELDS:
        if name in spec:
            spec[name] = [float(v) for pair in spec[name] for v in pair]
            if not spec[name]:
                del spec[name]
    return spec


def node_parameters(experiment: Experiment, mode: str) -> dict[str, dict]:
    """
    Each node's ROS parameters for the experiment (the plant starts with running = false).

    A mode other than lockstep or realtime is a ValueError (`ros2 launch ... mode:=fast` ran real time).
    """
    mode_entry = next(entry for entry in interface.GRAPH if entry.name == "mode")
    if mode_entry.problem(mode):
        raise ValueError(f"mode {mode!r}: expected {mode_entry.expectation()}")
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
                  "deadband": realism.deadband,
                  "initial_valve": min(max(float(experiment.initial_output), 0.0), 1.0)})
    controller = {"controller_type": experiment.controller_type, "h": experiment.h, "lockstep": lockstep,
                  "derivative_filter": experiment.derivative_filter, "anti_windup": experiment.anti_windup,
                  "initial_output": experiment.initial_output}
    if experiment.bumpless:
        controller.update({"track_output": True, "initial_setpoint": experiment.setpoint_before})
    controller.update({name: float(value) for name, value in experiment.gains.as_dict().items()})
    setpoint = {"h": experiment.h, "lockstep": lockstep, **profile_parameters(experiment.setpoint)}
    if experiment.tclab is not None:
        plant = tclab_parameters(experiment, lockstep)
    disturbance = {"h": experiment.h, "lockstep": lockstep, **profile_parameters(experiment.disturbance)}
    if experiment.cascade is not None:
        return {"plant": plant, "controller": controller, "cascade": {**setpoint, **cascade_parameters(experiment)},
                "disturbance": disturbance}
    if experiment.nmpc is not None:
        return {"plant": plant, "nmpc": nmpc_parameters(experiment, lockstep), "setpoint": setpoint,
                "disturbance": disturbance}
    return {experiment.plant_node: plant, "controller": controller, "setpoint": setpoint,
            "disturbance": disturbance}


def tclab_parameters(experiment: Experiment, lockstep: bool) -> dict:
    """Return the tclab node's parameters (the lab in the plant's place; it starts with running = false)."""
    values = {"h": experiment.h, "lockstep": lockstep, "end_time": experiment.duration, "running": False,
              **vars(experiment.tclab)}
    values.update({key: float(experiment.graph[key]) for key in ("safety_limit", "controller_timeout")
                   if key in experiment.graph})
    return values


def nmpc_parameters(experiment: Experiment, lockstep: bool) -> dict:
    """Return the nmpc node's parameters (it answers temperature and concentrations in the controller's place)."""
    reactor = experiment.reactor
    values = {name: getattr(experiment.nmpc, name) for name in ("period", "batch_end", "t_max", "rate_limit",
                                                                "max_iterations", "max_solve_time", "safe_u")}
    values.update({name: float(getattr(reactor, name)) for name in ReactorParameters.field_names()
                   if name != "arrhenius_unit"})
    return {**values, "arrhenius_unit": reactor.arrhenius_unit, "h": experiment.h, "lockstep": lockstep,
            "initial_output": experiment.initial_output}


def cascade_parameters(experiment: Experiment) -> dict:
    """Return the cascade node's outer-loop parameters (it publishes `setpoint` in the setpoint node's place)."""
    settings = experiment.cascade
    return {"product_reference": [float(v) for pair in settings.product_reference for v in pair],
            "gain": settings.gain, "max_trim": settings.max_trim, "analyser_period": settings.analyser_period,
            "analyser_delay": settings.analyser_delay, "analyser_noise": settings.analyser_noise,
            "seed": settings.seed}


def ros_arguments(node: str, parameters: dict, namespace: str) -> list[str]:
    """
    `--ros-args` for one node of a run.

    Its namespace (and /clock remapped into it), each parameter typed by the node's table entry.
    """
    arguments = ["--ros-args"]
    if namespace:
        arguments += ["-r", f"__ns:=/{namespace}", "-r", f"/clock:=/{namespace}/clock"]
    for name, value in parameters.items():
        arguments += ["-p", f"{name}:={format_parameter(typed(interface.parameter(node, name), value))}"]
    return arguments


#: the nodes another host may run (a recorder beside them is started by hand too: `reactor-sim record`)
EXTERNAL_NODES = ("plant", "controller", "nmpc", "setpoint", "cascade", "disturbance")


def checked_nodes(experiment: Experiment, mode: str, nodes, option: str) -> list[str]:
    """``nodes``, each one of the experiment's; else ValueError in one line naming the option."""
    runs = list(node_parameters(experiment, mode))
    for node in nodes:
        if node not in runs:
            raise ValueError(f"{option} {node}: this experiment runs the nodes {', '.join(runs)}")
    return list(nodes)


def node_command(experiment: Experiment, mode: str, namespace: str, node: str) -> list[str]:
    """`ros2 run reactor_sim NODE --ros-args ...` with the parameters the runner would give NODE."""
    checked_nodes(experiment, mode, [node], "--node-command")
    parameters = node_parameters(experiment, mode)[node]
    return ["ros2", "run", "reactor_sim", node, *ros_arguments(node, parameters, namespace.strip("/"))]


def command_text(command: list[str]) -> str:
    return shlex.join(command)
