"""
Nodes of a run that the runner does not start: another host runs them (issue 19, two hosts).

`reactor-sim run EXP --external plant` starts every node but the plant and waits for a plant started elsewhere
(the monitor's readiness is the same: the plant's diagnostics report its matched readers); `reactor-sim run EXP
--node-command plant` prints the command line that starts it there with the run's parameters (the plant with
running := false: the runner starts it once the graph is connected).
"""
from __future__ import annotations

import shlex

from reactor_control.loop.experiment import Experiment
from reactor_sim.tools.node_arguments import node_parameters, ros_arguments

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
