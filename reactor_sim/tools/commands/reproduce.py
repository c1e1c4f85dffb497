"""
`reactor-sim reproduce [--out DIR] [--json] [--graph]`: the thesis' comparison of the three controllers.

Runs the six experiments of config/ (setpoint 25 → 50 °C and d = 1 at 50 °C, PID-TL / NPID / TDOF-NPID with
the Table 5.3 gains), prints Tables 5.4 and 5.5 with the thesis' figures beside ours, and writes the
comparison plots of Figures 5.7 and 5.8 (y and u against t, one curve per controller) as PNG.
"""
from __future__ import annotations

import json
from pathlib import Path

from reactor_control.laws.controllers import DERIVATIVE_FILTERS
from reactor_control.loop.experiment import evaluate, load_experiment
from reactor_control.loop.simulate import run_experiment
from reactor_sim.tools.report import format_table, plot_runs
from reactor_sim.tools.thesis import CONTROLLER_LABELS, CONTROLLERS, TESTS, thesis_experiment_path


def thesis_experiments(test: str, derivative_filter: str | None = None):
    experiments = [load_experiment(thesis_experiment_path(controller, test)) for controller in CONTROLLERS]
    if derivative_filter:
        experiments = [e.with_changes(derivative_filter=derivative_filter) for e in experiments]
    return experiments


def run_offline(experiment):
    result = run_experiment(experiment)
    return result.t, result.ys, result.y, result.u


def run_graph(experiment):
    from reactor_sim.errors import UserError
    from reactor_sim.tools.runner import run_in_graph
    from reactor_sim.errors import RunError
    try:
        return run_in_graph(experiment)
    except RunError as error:
        raise UserError(f"{experiment.name}: {error}") from None


def comparison_rows(test: str, runner, derivative_filter: str | None = None) -> list[dict]:
    """One row per controller: our metrics, the thesis' figures and the trajectories."""
    rows = []
    for experiment in thesis_experiments(test, derivative_filter):
        t, ys, y, u = runner(experiment)
        rows.append({"controller": experiment.controller_type, "experiment": experiment.name,
                     "ours": evaluate(experiment, t, ys, y, u), "thesis": experiment.reference,
                     "trajectory": (t, ys, y, u)})
    return rows


def add_arguments(parser) -> None:
    parser.add_argument("--out", default="out", help="directory for the figures (default: out)")
    parser.add_argument("--json", action="store_true", help="print machine-readable metrics")
    parser.add_argument("--graph", action="store_true",
                        help="run each experiment through the ROS 2 node graph in lockstep instead of offline")
    parser.add_argument("--derivative-filter", choices=DERIVATIVE_FILTERS,
                        help="override the experiments' derivative filter form (default: as in the files, "
                             "'coefficient'; 'time_constant' is eq. 4.1b as printed)")


def main(args) -> int:
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    runner = run_graph if args.graph else run_offline
    source = "graph (lockstep)" if args.graph else "offline"
    report = {}
    for test, (title, keys, figure, figure_title) in TESTS.items():
        rows = comparison_rows(test, runner, args.derivative_filter)
        plot_runs(out / figure, [(CONTROLLER_LABELS[r["controller"]],) + r["trajectory"] for r in rows], figure_title)
        report[test] = [{k: r[k] for k in ("controller", "experiment", "ours", "thesis")} for r in rows]
        if not args.json:
            print(format_table(f"{title} ({source})", keys, rows))
            print(f"written: {out / figure}\n")
    if args.json:
        print(json.dumps({"source": source, "tables": report,
                          "figures": [str(out / spec[2]) for spec in TESTS.values()]}, indent=2))
    return 0
