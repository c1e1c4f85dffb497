"""`reactor-sim montecarlo E.yaml... --samples N --seed S`: the experiments over N sampled plants, on Dask.

Each experiment's `realism` section says what varies (model constants, initial state, sensor noise, valve);
plant i draws from (seed, i) alone. Prints, per experiment, p5/p50/p95/worst of its thesis metrics (setpoint:
Mp, ts, IAE; disturbance: M_peak, t_rcy, IAE) on the true temperature, the valve travel Σ|Δu| and reversals
of u, and the shares of runs beyond the temperature limit (unsafe) and never settling; where some plants
cannot hold the setpoint at all, the same over the others and the excess of the rest over their physical
bound (reactor_sim.core.montecarlo). Bands are at least the sensor's noise floor. ``--runs`` writes
every run (CSV or JSON), ``--plot-dir`` histograms and the p5–p95 envelope of T beside the nominal run.
"""
from __future__ import annotations

import csv
import json
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

from reactor_control.tools.params_file import load_controller_params
from reactor_sim.core import montecarlo
from reactor_sim.core.experiment import load_experiment
from reactor_sim.tools.errors import UserError
from reactor_sim.tools.dask_engine import ProgressBar, engine
from reactor_sim.tools.study import DEFAULT_CHUNK, run_study, temperature_limit_of

LABELS = {"Mp": "Mp (%)", "ts": "ts (s)", "IAE": "IAE", "M_peak": "M_peak (°C)", "t_rcy": "t_rcy (s)",
          "travel": "travel Σ|Δu|", "reversals": "reversals of u"}


def add_arguments(parser) -> None:
    parser.add_argument("experiments", nargs="+", metavar="E.yaml", help="experiment files (with a realism section)")
    parser.add_argument("--samples", type=int, default=100, help="sampled plants per experiment (default 100)")
    parser.add_argument("--seed", type=int, help="seed of the draws (default: the file's realism.seed)")
    parser.add_argument("--params", metavar="FILE.yaml", help="controller params file (e.g. config/"
                        "tuned_tdof_npid.params.yaml) instead of each file's controller")
    parser.add_argument("--chunk", type=int, default=DEFAULT_CHUNK,
                        help=f"plants per task (default {DEFAULT_CHUNK}); the result does not depend on it "
                             "being split over workers, only on this size")
    parser.add_argument("--scheduler", metavar="tcp://HOST:8786", help="run on this Dask cluster "
                        "(default: an embedded cluster on this machine's cores)")
    parser.add_argument("--workers", type=int, help="worker processes of the embedded cluster (default: cores)")
    parser.add_argument("--temperature-limit", type=float, metavar="°C",
                        help="|T| beyond this counts as unsafe (default: graph.safety_limit, else 1e7)")
    parser.add_argument("--runs", metavar="FILE.csv|FILE.json", help="write every run's figures")
    parser.add_argument("--plot-dir", metavar="DIR", help="write <name>_histograms.png and <name>_envelope.png")
    parser.add_argument("--json", action="store_true", help="print the summary as JSON")
    parser.add_argument("--quiet", action="store_true", help="no progress bar")


def _check(args) -> None:
    if args.samples < 1:
        raise UserError(f"--samples must be >= 1, got {args.samples}")
    if args.chunk < 1:
        raise UserError(f"--chunk must be >= 1, got {args.chunk}")
    if args.seed is not None and args.seed < 0:
        raise UserError(f"--seed must be >= 0, got {args.seed}")
    if args.workers is not None and args.workers < 1:
        raise UserError(f"--workers must be >= 1, got {args.workers}")
    if args.scheduler and args.workers:
        raise UserError("--workers sizes the embedded cluster; a --scheduler's cluster has its own workers")
    if args.plot_dir and not Path(args.plot_dir).is_dir():
        raise UserError(f"--plot-dir {args.plot_dir}: no such directory")
    if args.runs and Path(args.runs).suffix not in (".csv", ".json"):
        raise UserError(f"--runs {args.runs}: expected a .csv or .json file name")
    if args.runs and not Path(args.runs).resolve().parent.is_dir():
        raise UserError(f"--runs {args.runs}: directory {Path(args.runs).parent} does not exist")


def study_experiments(args):
    """The experiments (seed overridden by --seed) with their controller (from --params or the file)."""
    controller = load_controller_params(args.params) if args.params else None
    studied = []
    for path in args.experiments:
        experiment = load_experiment(path)
        if experiment.metric_kind not in montecarlo.THESIS_METRICS:
            raise UserError(f"{path}: a Monte Carlo study needs a setpoint or disturbance test, got metrics.kind "
                            f"{experiment.metric_kind!r}")
        if args.seed is not None:
            experiment = experiment.with_changes(realism=replace(experiment.realism, seed=args.seed))
        controller_type, gains = controller or (experiment.controller_type, experiment.gains)
        studied.append((experiment, controller_type, gains))
    return studied


def run(args, log=None) -> list[dict]:
    """Every experiment's study; a list of {experiment, summary, study, ...} in the order given."""
    _check(args)
    studied = study_experiments(args)
    reports = []
    with engine(args.scheduler, args.workers) as client:
        for experiment, controller_type, gains in studied:
            limit = args.temperature_limit if args.temperature_limit is not None else temperature_limit_of(experiment)
            bar = None if args.quiet else ProgressBar(experiment.name, "plants")
            started = time.perf_counter()
            study = run_study(client, experiment, gains, controller_type, args.samples, args.chunk, limit, bar)
            wall = time.perf_counter() - started
            reports.append({"experiment": experiment, "controller_type": controller_type, "gains": gains,
                            "study": study, "summary": montecarlo.summarize(experiment, study), "wall_time_s": wall,
                            "plant_steps_per_s": args.samples * (experiment.steps + 1) / wall,
                            "temperature_limit": limit})
    return reports


def format_summary(report: dict) -> str:
    experiment, summary = report["experiment"], report["summary"]
    realism = experiment.realism
    lines = [f"{experiment.name} ({report['controller_type']}, {experiment.metric_kind} test): {summary['runs']} "
             f"plants, seed {realism.seed}, noise σ = {realism.noise_std:g} °C, valve lag {realism.lag:g} s, "
             f"{len(realism.uncertainty)} uncertain entries ({report['wall_time_s']:.1f} s)",
             f"  {'':<16}{'p5':>11}{'p50':>11}{'p95':>11}{'worst':>11}"]
    lines += _rows(summary["metrics"])
    if summary["band_floor"] > 0:
        lines.append(f"  settling/recovery band at least {summary['band_floor']:g} °C (2σ of the sensor's reading "
                     "error), on the true temperature")
    lines.append(f"  unsafe (|T| > {report['temperature_limit']:g} °C or diverged): {summary['unsafe_share']:.1%};"
                 f"  never settle: {summary['unsettled_share']:.1%}")
    if summary["unholdable_share"] > 0:
        lines.append(f"  {summary['unholdable_share']:.1%} of the plants cannot hold the setpoint with u in [0, 1] "
                     "(physics); over the others:")
        lines += _rows(summary["metrics_holdable"] or {})
        if summary["unsettled_share_holdable"] is not None:
            lines.append(f"  never settle, of the holdable plants: {summary['unsettled_share_holdable']:.1%}")
        if summary.get("unholdable_above_bound"):
            lines.append("  the unholdable plants, above the bound no controller can beat (valve held at its limit):")
            lines += _rows({f"{key} − bound": values for key, values in summary["unholdable_above_bound"].items()})
    return "\n".join(lines)


def _rows(metrics: dict) -> list[str]:
    return [f"  {LABELS.get(key, key):<16}" + "".join(
        f"{'undefined' if values[q] is None else format(values[q], '.4g'):>11}" for q in ("p5", "p50", "p95", "worst"))
        for key, values in metrics.items()]


def summary_json(report: dict) -> dict:
    experiment = report["experiment"]
    return {"experiment": experiment.name, "source": experiment.source, "controller_type": report["controller_type"],
            "gains": {k: float(v) for k, v in report["gains"].as_dict().items()},
            "realism": experiment.realism.spec(), "wall_time_s": report["wall_time_s"],
            "temperature_limit": report["temperature_limit"], **report["summary"]}


def write_runs(path, reports) -> None:
    """One row per (experiment, plant): the sample index and every figure (NaN: undefined)."""
    rows = []
    for report in reports:
        study = report["study"]
        keys = list(study.figures)
        for j, index in enumerate(study.indices):
            rows.append({"experiment": report["experiment"].name, "sample": int(index),
                         **{k: _plain(study.figures[k][j]) for k in keys}})
    if Path(path).suffix == ".json":
        Path(path).write_text(json.dumps(rows, indent=1))
        return
    with open(path, "w", newline="") as handle:
        writer = csv.DictWriter(handle, fieldnames=list(dict.fromkeys(key for row in rows for key in row)))
        writer.writeheader()
        writer.writerows(rows)


def _plain(value):
    if isinstance(value, (bool, np.bool_)):
        return bool(value)
    value = float(value)
    return None if np.isnan(value) else value


def plot(directory, report) -> list[str]:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    experiment, study = report["experiment"], report["study"]
    keys = list(report["summary"]["metrics"])
    fig, axes = plt.subplots(1, len(keys), figsize=(3.2 * len(keys), 3))
    for ax, key in zip(axes, keys):
        values = study.figures[key][~np.isnan(study.figures[key])]
        ax.hist(values, bins=40)
        ax.set_title(LABELS[key])
    fig.suptitle(f"{experiment.name}: {len(study.indices)} sampled plants")
    fig.tight_layout()
    histograms = Path(directory) / f"{experiment.name}_histograms.png"
    fig.savefig(histograms, dpi=110)
    plt.close(fig)

    band = montecarlo.envelope(study)
    nominal = montecarlo.nominal_run(experiment, report["gains"], report["controller_type"])
    fig, ax = plt.subplots(figsize=(8, 4.5))
    ax.fill_between(band["t"], band["p5"], band["p95"], alpha=0.35, label="p5–p95 of the sampled plants")
    ax.plot(band["t"], band["p50"], linewidth=1, label="p50")
    ax.plot(nominal.t, nominal.y, "k", linewidth=1, label="nominal plant, no noise")
    ax.plot(nominal.t, nominal.ys, "k--", linewidth=0.8, label="setpoint")
    ax.set_xlabel("t (s)")
    ax.set_ylabel("true T (°C)")
    ax.set_title(f"{experiment.name} ({report['controller_type']})")
    ax.grid(True)
    ax.legend()
    fig.tight_layout()
    envelope_path = Path(directory) / f"{experiment.name}_envelope.png"
    fig.savefig(envelope_path, dpi=110)
    plt.close(fig)
    return [str(histograms), str(envelope_path)]


def main(args) -> int:
    reports = run(args)
    if args.runs:
        write_runs(args.runs, reports)
    written = [path for report in reports for path in (plot(args.plot_dir, report) if args.plot_dir else [])]
    if args.json:
        print(json.dumps([summary_json(r) for r in reports], indent=2))
    else:
        print("\n".join(format_summary(r) for r in reports))
        for path in ([args.runs] if args.runs else []) + written:
            print(f"written: {path}")
    return 0
