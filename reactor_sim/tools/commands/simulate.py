"""`reactor-sim simulate EXPERIMENT.yaml [--json] [--csv FILE] [--plot FILE.png]`: the offline closed loop."""
from __future__ import annotations

import json
import sys

from reactor_sim.core.experiment import evaluate, load_experiment
from reactor_sim.core.simulate import divergence, run_experiment, step_warnings
from reactor_sim.tools import arguments
from reactor_sim.tools.report import metrics_json, metrics_report, plot_runs, write_csv


def add_arguments(parser) -> None:
    parser.add_argument("experiment", help="experiment YAML file")
    parser.add_argument("--json", action="store_true", help="print machine-readable metrics")
    parser.add_argument("--csv", metavar="FILE", help="write the trajectory as CSV")
    parser.add_argument("--plot", metavar="FILE.png", help="plot y, ys and u against t")


def main(args) -> int:
    if args.csv:
        arguments.output_file(args.csv, "--csv")
    if args.plot:
        arguments.plot_file(args.plot)
    experiment = load_experiment(args.experiment)
    warnings = step_warnings(experiment)
    for warning in warnings:
        print(f"warning: {experiment.name}: {warning}", file=sys.stderr)
    result = run_experiment(experiment)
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
                          "warnings": warnings}, indent=2))
    else:
        print(metrics_report(experiment, metrics, "simulate"))
    if args.csv:
        write_csv(args.csv, result)
    if args.plot:
        plot_runs(args.plot, [(experiment.controller_type, result.t, result.ys, result.y, result.u)], experiment.name)
    return 1 if diverged else 0
