"""
`reactor-sim simulate EXPERIMENT.yaml [--json] [--csv FILE] [--plot FILE.png]`: the offline closed loop.

The loop the experiment describes: the controller over lanes (reactor_control.loop.simulate), the cascade's outer
loop around it (cascade_simulation.py) or the NMPC in its place (nmpc_simulation.py), as `run` runs the graph. A
run with NMPC fallbacks prints its metrics and the fault, exit 5 (as `run`).
"""
from __future__ import annotations

import json
import sys

from reactor_control.loop.experiment import evaluate, load_experiment
from reactor_control.loop.simulate import divergence, run_experiment, step_warnings
from reactor_sim.tools import arguments
from reactor_sim.tools.report import metrics_json, metrics_report, plot_runs, write_csv


def add_arguments(parser) -> None:
    parser.add_argument("experiment", help="experiment YAML file")
    parser.add_argument("--json", action="store_true", help="print machine-readable metrics")
    parser.add_argument("--csv", metavar="FILE", help="write the trajectory as CSV")
    parser.add_argument("--plot", metavar="FILE.png", help="plot y, ys and u against t")


#: the run ended but is not the experiment's controller alone (run.py's code for the same)
EXIT_INCOMPLETE = 5


def offline_run(experiment):
    """Return (result, faults) of the experiment's loop: plain, cascade or NMPC; faults name NMPC fallbacks."""
    if experiment.cascade is not None:      # the cascade's and the NMPC's loops: imported by their experiments only
        from reactor_control.loop.cascade_simulation import run_cascade

        return run_cascade(experiment), []
    if experiment.nmpc is not None:
        from reactor_control.loop.nmpc_simulation import run_nmpc

        result, controller = run_nmpc(experiment)
        failures = controller.diagnostics.failures
        return result, [f"the NMPC fell back {failures} time(s) (a solve failed: the last plan's move or safe_u "
                        f"applied): not the NMPC's optimum"] if failures else []
    return run_experiment(experiment), []


def main(args) -> int:
    if args.csv:
        arguments.output_file(args.csv, "--csv")
    if args.plot:
        arguments.plot_file(args.plot)
    experiment = load_experiment(args.experiment)
    if experiment.tclab is not None:
        raise ValueError(f"{args.experiment}: the plant is the Temperature Control Lab (tclab section), not the "
                         "reactor model: run it with `reactor-sim run` or tune on its emulator with "
                         "`reactor-sim lab-tune`")
    warnings = step_warnings(experiment)
    for warning in warnings:
        print(f"warning: {experiment.name}: {warning}", file=sys.stderr)
    result, faults = offline_run(experiment)
    diverged = divergence(experiment, result)
    metrics = evaluate(experiment, result.t, result.ys, result.y, result.u, result.x[:, :2])
    if diverged:
        print(f"reactor-sim simulate: error: {experiment.name}: the run diverged at t = {diverged['time']:g} s: "
              f"{diverged['cause']}; no metric is defined", file=sys.stderr)
        reason = f"the run diverged at t = {diverged['time']:g} s"
        names = [k for k in metrics if k not in ("undefined", "steps")]
        metrics = {**dict.fromkeys(names), "undefined": dict.fromkeys(names, reason)}
    if args.json:
        print(json.dumps({**metrics_json(experiment, metrics, "simulate"), "diverged": diverged,
                          "warnings": warnings, "complete": not faults, "faults": faults}, indent=2))
    else:
        print(metrics_report(experiment, metrics, "simulate"))
    if args.csv:
        with arguments.written(args.csv, "--csv") as path:
            write_csv(path, result)
    if args.plot:
        with arguments.written(args.plot, "--plot") as path:
            plot_runs(path, [(experiment.controller_name, result.t, result.ys, result.y, result.u)], experiment.name)
    for fault in faults:
        print(f"reactor-sim simulate: error: {fault}", file=sys.stderr)
    return 1 if diverged else EXIT_INCOMPLETE if faults else 0
