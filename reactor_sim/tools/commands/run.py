"""
`reactor-sim run EXPERIMENT.yaml`: the experiment through the ROS 2 node graph, one process per node.

The runner (no ROS launch needed) loads the experiment file that `reactor-sim simulate` reads, runs it in
the graph (reactor_sim.tools.runner.Graph: the nodes in the experiment's namespace, connected, the plant
started, the samples collected, every node stopped; also on Ctrl-C and SIGTERM) and prints the same metrics
as `simulate`. A child that dies, or a plant alarm (diagnostics ERROR), ends the run with exit 1 and the
node's name and reason; a foreign publisher in a lockstep loop with exit 4; a run whose data are not the
experiment's alone (fail-safe episodes, lost samples, an incomplete bag) prints its metrics and its faults
and exits 5. Discovery: simple, or a Fast DDS discovery server (reactor_sim.tools.discovery_server.run_loop);
`--external NODE` leaves a node to another host, `--node-command NODE` prints its command line there
(reactor_sim.tools.node_arguments).
"""
from __future__ import annotations

import json
import math
import os
import sys
from pathlib import Path

import numpy as np

from reactor_control.loop import interface
from reactor_control.loop.experiment import evaluate, load_experiment
from reactor_sim.tools import arguments, discovery_server, node_arguments
from reactor_sim.tools.monitor import Samples
from reactor_sim.tools.runner import Graph
from reactor_sim.errors import RunError

#: the run ended but its data are not the experiment's alone: fail-safe episodes, samples missing, an incomplete
#: bag (issue 11, case 8); the metrics are printed, with the faults
EXIT_INCOMPLETE = 5
EXIT_INTERRUPTED = 130


def add_arguments(parser) -> None:
    parser.add_argument("experiment", help="experiment YAML file (the same as for `reactor-sim simulate`)")
    parser.add_argument("--mode", choices=interface.MODES,
                        help="lockstep (deterministic, as fast as the graph allows) or "
                             "realtime (1/h Hz of wall clock); default: the file's graph.mode")
    parser.add_argument("--json", action="store_true", help="print machine-readable metrics")
    parser.add_argument("--bag", metavar="DIR", help="record the experiment's topics into a rosbag2 in DIR")
    parser.add_argument("--namespace", metavar="NS", help="ROS namespace of the graph (default: graph.namespace)")
    parser.add_argument("--domain-id", type=int, metavar="N", help="ROS_DOMAIN_ID of the graph (default: the "
                                                                   "environment's)")
    parser.add_argument("--csv", metavar="FILE", help="write the collected samples (the columns of simulate --csv)")
    parser.add_argument("--foxglove", nargs="?", const="127.0.0.1:8765", metavar="HOST:PORT",
                        help="live view: the foxglove node's WebSocket server on HOST:PORT (default 127.0.0.1:8765) "
                             "with every topic and the nodes' parameters; a lockstep run starts once a Foxglove "
                             "client subscribes to temperature (needs foxglove-sdk)")
    parser.add_argument("--respawn", action="store_true",
                        help="restart a controller, setpoint or disturbance node that dies (as launch's respawn); "
                             "the restarted controller starts bumplessly from the last u and the plant's current "
                             "sample (default: graph.respawn)")
    parser.add_argument("--discovery-server", choices=discovery_server.CHOICES, default="auto",
                        help="auto: the environment's ROS_DISCOVERY_SERVER if set, else simple discovery if the loop "
                             "fits in its participant limit (a discovery server of its own if not), and a loop that "
                             "hits the limit all the same runs once more through one; always: a discovery server of "
                             "the run's own (fastdds discovery on 127.0.0.1); never: the participant limit is an "
                             "error (default: auto)")
    parser.add_argument("--external", action="append", default=[], choices=node_arguments.EXTERNAL_NODES,
                        metavar="NODE", help="a node another host runs (started there with the command "
                                             "--node-command NODE prints): not started here, waited for (repeatable)")
    parser.add_argument("--node-command", choices=node_arguments.EXTERNAL_NODES, metavar="NODE",
                        help="print the command line that starts NODE elsewhere with this run's parameters, and exit")


def filled(values: np.ndarray) -> np.ndarray:
    """Hold the last value over samples that did not arrive (real time only; lockstep has every sample)."""
    values = values.copy()
    for k in range(1, len(values)):
        if math.isnan(values[k]):
            values[k] = values[k - 1]
    return values


def main(args) -> int:
    arguments.domain_id(args.domain_id)
    arguments.namespace(args.namespace)
    if args.csv:
        arguments.output_file(args.csv, "--csv")
    live_view = None if args.foxglove is None else arguments.host_port(args.foxglove, "--foxglove")
    if args.bag and Path(args.bag).exists():
        raise ValueError(f"--bag {args.bag}: exists already; not overwriting it (choose a new bag directory)")
    experiment = load_experiment(args.experiment)
    mode = args.mode or experiment.mode
    namespace = args.namespace if args.namespace is not None else (experiment.namespace or experiment.name)
    node_arguments.checked_nodes(experiment, mode, args.external, "--external")
    if args.node_command:
        print(node_arguments.command_text(node_arguments.node_command(experiment, mode, namespace, args.node_command)))
        return 0
    from reactor_sim.tools.report import metrics_json, metrics_report, write_csv

    respawn = experiment.graph.get("respawn", False)
    graphs, exit_code = [], []

    def make_graph(discovery):
        graphs.append(Graph(experiment, mode, namespace, args.domain_id, bag=args.bag, full_record=bool(args.csv),
                            respawn=args.respawn or respawn, discovery=discovery, external=args.external,
                            live_view=live_view))
        return graphs[-1]

    def write_results(graph) -> None:
        """Metrics, --csv and --json from what the monitor collected, before the runner's own teardown."""
        samples = graph.samples
        lost = np.flatnonzero(np.isnan(samples.u))
        if mode == "lockstep" and lost.size and graph.supervisor.respawns.get("controller"):
            print(f"reactor-sim run: warning: control_input of t = {', '.join(f'{t:g}' for t in samples.t[lost])} "
                  f"s lost with the killed controller: the previous u is held there", file=sys.stderr)
            samples.u, samples.u_raw = filled(samples.u), filled(samples.u_raw)
        if mode == "realtime":
            x = samples.x.copy()
            x[:, 0], x[:, 1] = filled(x[:, 0]), filled(x[:, 1])
            samples = Samples(t=samples.t, y=filled(samples.y), ys=filled(samples.ys), u=filled(samples.u),
                              d=filled(samples.d), u_raw=filled(samples.u_raw), x=x)
        graph.faults.extend(missing_samples(samples, bool(args.csv), lab=experiment.tclab is not None))
        metrics = evaluate(experiment, samples.t, samples.ys, samples.y, samples.u)
        source = f"ROS graph, {mode}"
        if args.csv:
            samples.x[:, 2] = samples.y
            with arguments.written(args.csv, "--csv") as path:
                write_csv(path, samples)
        if graph.monitor.failsafe_engaged:
            graph.faults.insert(0, f"the plant applied the fail-safe u {graph.monitor.failsafe_engaged} time(s) "
                                   f"(controller silent longer than controller_timeout): not the experiment's "
                                   f"controller")
        if graph.monitor.solver_fallbacks:
            graph.faults.insert(0, f"the NMPC fell back {graph.monitor.solver_fallbacks} time(s) (a solve failed: "
                                   f"the last plan's move or safe_u applied): not the NMPC's optimum")
        if args.json:
            report = metrics_json(experiment, metrics, source)
            report.update(complete=not graph.faults, faults=graph.faults, overrides=graph.monitor.overrides,
                          malformed_messages=graph.monitor.malformed)
            print(json.dumps(report), flush=True)
        else:
            print(metrics_report(experiment, metrics, source), flush=True)
        for fault in graph.faults:
            print(f"reactor-sim run: error: {fault}", file=sys.stderr, flush=True)
        exit_code.append(EXIT_INCOMPLETE if graph.faults else 0)

    try:
        discovery_server.run_loop(make_graph, args.discovery_server, args.domain_id, on_collected=write_results)
        code = exit_code[0]
    except RunError as error:
        print(f"reactor-sim run: error: {error}", file=sys.stderr)
        code = error.exit_code
    except KeyboardInterrupt:
        print("reactor-sim run: interrupted: every node stopped", file=sys.stderr)
        code = EXIT_INTERRUPTED
    if graphs and graphs[-1].teardown_abandoned:   # a thread blocked in Fast DDS would hold the interpreter's exit
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(code)
    return code


def missing_samples(samples: Samples, full_record: bool, lab: bool = False) -> list[str]:
    """
    Return a fault for each collected signal with samples that never arrived (NaN after the gap filling).

    The metrics or the CSV would hold them as NaN (the lab, ``lab``, has no concentrations).
    """
    columns = {"true_temperature": samples.y, "setpoint": samples.ys, "control_input": samples.u}
    if full_record:
        columns.update(disturbance=samples.d, controller_state=samples.u_raw)
    if full_record and not lab:
        columns.update(concentrations=samples.x[:, 0])
    faults = []
    for topic, values in columns.items():
        gaps = np.flatnonzero(np.isnan(values))
        if gaps.size:
            faults.append(f"{gaps.size} sample(s) of {topic} never arrived (t = {samples.t[gaps[0]]:g} s"
                          + (f" ... {samples.t[gaps[-1]]:g} s" if gaps.size > 1 else "") + "): the runner's "
                          "monitor missed them")
    return faults
