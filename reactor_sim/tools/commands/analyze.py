"""
`reactor-sim analyze DIR... [--json] [--plot FILE.png]`: the experiment's metrics from recorded bags.

Each bag's temperature y, setpoint ys and control_input u are matched by header stamp on the sim-time axis
(reactor_sim.tools.bag.read_run) and evaluated with reactor_control.loop.experiment.evaluate, as `simulate` does, and
printed through the same formatting. A bag that lacks samples of its experiment's grid (t_k = k·h, k = 0 ..
steps) is named with what it lacks, exit 5. Several bags of one kind of test also give the thesis' comparison
table (Table 5.4 / 5.5); the plot shows y, ys and u against sim time, one curve per bag (Figures 5.7/5.8).
"""
from __future__ import annotations

import json
import sys

from reactor_sim.tools import arguments
from reactor_sim.tools.bag import read_run
from reactor_sim.errors import UserError
from reactor_control.loop.experiment import evaluate, load_experiment
from reactor_sim.tools.report import format_table, metrics_json, metrics_report, plot_runs
from reactor_sim.tools.thesis import CONTROLLER_LABELS, TESTS

#: a bag that lacks samples of its experiment (a recorder started late, stopped early, or starved): the metrics
#: are printed, and why they cannot be trusted (the same code as `run`'s incomplete run)
EXIT_INCOMPLETE = 5


def add_arguments(parser) -> None:
    parser.add_argument("bags", nargs="+", metavar="DIR", help="rosbag2 bag directories")
    parser.add_argument("--json", action="store_true", help="print machine-readable metrics")
    parser.add_argument("--plot", metavar="FILE.png", help="plot y, ys and u against sim time, one curve per bag")
    parser.add_argument("--experiment", metavar="FILE", action="append",
                        help="experiment file of the bags (default: the one the recorder stored in each bag); "
                             "once for all bags, or once per bag in their order")
    parser.add_argument("--namespace", metavar="NS", help="the experiment namespace, if a bag holds several")


def main(args) -> int:
    if args.plot:
        arguments.plot_file(args.plot)
    arguments.namespace(args.namespace)
    files = args.experiment or []
    if len(files) not in (0, 1, len(args.bags)):
        raise UserError(f"--experiment: given {len(files)} times for {len(args.bags)} bags; "
                        "give it once for all bags or once per bag")
    experiments = [load_experiment(f) for f in files] or [None]
    if len(experiments) == 1:
        experiments *= len(args.bags)
    runs = [read_run(path, experiment, args.namespace) for path, experiment in zip(args.bags, experiments)]
    results = []
    for run in runs:
        for note in run.notes:
            print(f"note: {note}", file=sys.stderr)
        results.append((run, evaluate(run.experiment, run.t, run.ys, run.y, run.u)))
    if args.json:
        report = [dict(metrics_json(run.experiment, metrics, f"bag {run.path}"), complete=not run.gaps,
                       faults=run.gaps) for run, metrics in results]
        print(json.dumps(report[0] if len(report) == 1 else report, indent=2))
    else:
        print("\n".join(metrics_report(run.experiment, metrics, f"bag {run.path}") for run, metrics in results))
        kinds = {run.experiment.metric_kind for run in runs}
        if len(runs) > 1 and len(kinds) == 1 and next(iter(kinds)) in TESTS:
            title, keys, _, _ = TESTS[next(iter(kinds))]
            rows = [{"controller": run.experiment.controller_type, "thesis": run.experiment.reference,
                     "ours": metrics} for run, metrics in results]
            print()
            print(format_table(f"{title} (recorded bags)", keys, rows))
    if args.plot:
        curves = [(f"{CONTROLLER_LABELS.get(run.experiment.controller_type, run.experiment.controller_type)}"
                   f" ({run.path.name})", run.t, run.ys, run.y, run.u) for run in runs]
        with arguments.written(args.plot, "--plot") as target:
            plot_runs(target, curves, ", ".join(dict.fromkeys(run.experiment.name for run in runs)))
        if not args.json:
            print(f"written: {args.plot}")
    incomplete = [run for run in runs if run.gaps]
    for run in incomplete:
        print(f"reactor-sim analyze: error: {run.path}: incomplete bag, the metrics are not the experiment's: "
              f"{'; '.join(run.gaps)}", file=sys.stderr)
    return EXIT_INCOMPLETE if incomplete else 0
