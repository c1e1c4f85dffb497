"""`reactor-sim reproduce [--out DIR] [--json] [--graph]`: the thesis' comparison of the three controllers.

Runs the six experiments of config/ (setpoint 25 → 50 °C and d = 1 at 50 °C, PID-TL / NPID / TDOF-NPID with
the Table 5.3 gains), prints Tables 5.4 and 5.5 with the thesis' figures beside ours, and writes the
comparison plots of Figures 5.7 and 5.8 (y and u against t, one curve per controller) as PNG.
"""
from __future__ import annotations

import json
from pathlib import Path

from reactor_control.core.controllers import DERIVATIVE_FILTERS
from reactor_sim.tools.commands.simulate import format_value, plot_runs
from reactor_sim.core.experiment import evaluate, load_experiment
from reactor_sim.core.simulate import run_experiment

CONTROLLERS = ("tdof_npid", "npid", "pid")
CONTROLLER_LABELS = {"tdof_npid": "TDOF-NPID", "npid": "NPID", "pid": "PID"}
TESTS = {
    "setpoint": ("Table 5.4 Setpoint tracking performance", ("Mp", "ts", "IAE"), "figure_5_7_setpoint.png",
                 "Figure 5.7: step responses, 25 → 50 °C"),
    "disturbance": ("Table 5.5 Disturbance rejection performance", ("M_peak", "t_rcy", "IAE"),
                    "figure_5_8_disturbance.png", "Figure 5.8: disturbance rejection, d = 1 at 50 °C"),
}


def config_dir() -> Path:
    """The installed share/reactor_sim/config, or the source tree's config/ (editable installs)."""
    source = Path(__file__).resolve().parents[3] / "config"
    if source.is_dir():
        return source
    from ament_index_python.packages import get_package_share_directory
    return Path(get_package_share_directory("reactor_sim")) / "config"


def thesis_experiments(test: str, derivative_filter: str | None = None):
    experiments = [load_experiment(config_dir() / f"{controller}_{test}.yaml") for controller in CONTROLLERS]
    if derivative_filter:
        experiments = [e.with_changes(derivative_filter=derivative_filter) for e in experiments]
    return experiments


def run_offline(experiment):
    result = run_experiment(experiment)
    return result.t, result.ys, result.y, result.u


def run_graph(experiment):
    from reactor_sim.tools.cli import UserError
    from reactor_sim.tools.runner import RunError, run_in_graph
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


def format_table(title: str, keys, rows) -> str:
    """The thesis' table with our figure and the difference beside each of its figures."""
    header = f"{'Controller':<11}" + "".join(f"{k + ' thesis':>14}{k + ' ours':>12}{'Δ%':>8}" for k in keys)
    lines, notes = [title, header, "-" * len(header)], []
    for row in rows:
        cells = f"{CONTROLLER_LABELS[row['controller']]:<11}"
        for key in keys:
            thesis, ours = row["thesis"].get(key), row["ours"].get(key)
            if ours is None:
                notes.append(f"  * {CONTROLLER_LABELS[row['controller']]} {key}: {row['ours']['undefined'][key]}")
            delta = f"{100.0 * (ours - thesis) / thesis:+.1f}" if ours is not None and thesis else "n/a"
            cells += f"{format_value(thesis):>14}{format_value(ours) if ours is not None else 'undefined*':>12}{delta:>8}"
        lines.append(cells)
    return "\n".join(lines + notes)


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
