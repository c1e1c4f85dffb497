"""
`reactor-sim montecarlo E.yaml... --samples N --seed S`: the experiments over N sampled plants.

Each experiment's `realism` section says what varies (model constants, initial state, sensor noise, valve);
plant i draws from (seed, i) alone. Prints, per experiment, p5/p50/p95/worst of its thesis metrics (setpoint:
Mp, ts, IAE; disturbance: M_peak, t_rcy, IAE) on the true temperature, the valve travel Σ|Δu| and reversals
of u, and the shares of runs beyond the temperature limit (unsafe) and never settling; where some plants
cannot hold the setpoint at all, the same over the others and the excess of the rest over their physical
bound (reactor_control.loop.montecarlo). Bands are at least the sensor's noise floor. ``--runs`` writes
every run (CSV or JSON), ``--plot-dir`` histograms and the p5–p95 envelope of T beside the nominal run.
A run that diverged has no figures: it is counted apart (loop.montecarlo.summarize). ``--json`` is strict
JSON: a non-finite number is null, named under ``non_finite``. A study runs in process on numba's threads, on
an embedded TLS Dask cluster with ``--workers N`` or on a cluster by address (tools/dask_engine.py); a fault of
the cluster is one line, exit 1.
"""
from __future__ import annotations

import csv
import json
import math
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

from reactor_sim.tools.params_file import load_controller_params, tuning_seed
from reactor_control.loop import montecarlo
from reactor_control.loop.experiment import load_experiment
from reactor_control.loop.simulate import DIVERGENCE_LIMIT
from reactor_sim.tools import arguments
from reactor_sim.errors import UserError, one_line
from reactor_sim.tools import dask_engine
from reactor_sim.tools.dask_engine import EngineError, ProgressBar
from reactor_sim.tools.study import (DEFAULT_CHUNK, MAX_SAMPLES, check_temperature_limit, initial_temperature_error,
                                     run_study, temperature_limit_of)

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
    parser.add_argument("--temperature-limit", type=float, metavar="°C",
                        help="|T| beyond this counts as unsafe (default: graph.safety_limit, else 1e7)")
    parser.add_argument("--runs", metavar="FILE.csv|FILE.json", help="write every run's figures")
    parser.add_argument("--plot-dir", metavar="DIR", help="write <name>_histograms.png and <name>_envelope.png")
    parser.add_argument("--json", action="store_true", help="print the summary as JSON")
    parser.add_argument("--quiet", action="store_true", help="no progress bar")
    dask_engine.add_arguments(parser.add_argument_group("where the study runs (reactor_sim/tools/dask_engine.py)"))


def _check(args) -> dask_engine.Connection:
    """Return the options checked before any work (UserError, exit 2); the engine's connection."""
    if not 1 <= args.samples <= MAX_SAMPLES:
        raise UserError(f"--samples must be in [1, {MAX_SAMPLES}] (every run's figures and coarse trajectory are "
                        f"kept, ~3.3 KB a plant), got {args.samples}")
    if not 1 <= args.chunk <= MAX_SAMPLES:
        raise UserError(f"--chunk must be in [1, {MAX_SAMPLES}], got {args.chunk}")
    if args.seed is not None and not 0 <= args.seed < 2 ** 63:
        raise UserError(f"--seed must be in [0, 2**63), got {args.seed}")
    if args.temperature_limit is not None:
        check_temperature_limit(args.temperature_limit)
    if args.plot_dir and not Path(args.plot_dir).is_dir():
        raise UserError(f"--plot-dir {args.plot_dir}: no such directory")
    if args.runs and Path(args.runs).suffix not in (".csv", ".json"):
        raise UserError(f"--runs {args.runs}: expected a .csv or .json file name")
    if args.runs and not Path(args.runs).resolve().parent.is_dir():
        raise UserError(f"--runs {args.runs}: directory {Path(args.runs).parent} does not exist")
    if args.runs:
        arguments.output_file(args.runs, "--runs")
    if args.plot_dir:
        arguments.output_directory(args.plot_dir, "--plot-dir")
    return dask_engine.connection_of(args)


def study_experiments(args):
    """Return the experiments (seed overridden by --seed) with their controller (from --params or the file)."""
    controller = load_controller_params(args.params) if args.params else None
    studied = []
    for path in args.experiments:
        experiment = load_experiment(path)
        if experiment.metric_kind not in montecarlo.THESIS_METRICS:
            raise UserError(f"{path}: a Monte Carlo study needs a setpoint or disturbance test, got metrics.kind "
                            f"{experiment.metric_kind!r}")
        if args.seed is not None:
            experiment = experiment.with_changes(realism=replace(experiment.realism, seed=args.seed))
        if controller and tuning_seed(args.params) == experiment.realism.seed:
            raise UserError(f"{args.params}: tuned on the plants of seed {experiment.realism.seed} (its header), the "
                            f"seed of this study: figures on them measure the fit, not the gains; use another --seed")
        controller_type, gains = controller or (experiment.controller_type, experiment.gains)
        studied.append((experiment, controller_type, gains))
    return studied


def run(args, log=None) -> list[dict]:
    """Every experiment's study; a list of {experiment, summary, study, ...} in the order given."""
    connection = _check(args)
    studied = study_experiments(args)
    limits = [args.temperature_limit if args.temperature_limit is not None else temperature_limit_of(experiment)
              for experiment, _, _ in studied]
    for (experiment, _, _), limit in zip(studied, limits):
        error = initial_temperature_error(experiment, limit)
        if error:
            raise UserError(error)
    reports = []
    with dask_engine.engine(connection) as engine:
        for (experiment, controller_type, gains), limit in zip(studied, limits):
            bar = None if args.quiet else ProgressBar(experiment.name, "plants")
            started = time.perf_counter()
            study = run_study(engine, experiment, gains, controller_type, args.samples, args.chunk, limit, bar)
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
             f"  {'':<16}{'p5':>11}{'p50':>11}{'± SE':>9}{'p95':>11}{'± SE':>9}{'worst':>11}"]
    lines += _rows(summary["metrics"])
    if summary["band_floor"] > 0:
        lines.append(f"  settling/recovery band at least {summary['band_floor']:g} °C (2σ of the sensor's reading "
                     "error), on the true temperature")
    if summary["diverged_share"] > 0:
        lines.append(f"  diverged: {summary['diverged_share']:.1%} of the runs (a non-finite state or |T| beyond "
                     f"{DIVERGENCE_LIMIT:g} °C; frozen there: no figures, not in the percentiles, which are of the "
                     f"other {summary['runs_measured']})")
    unsettled = "undefined" if summary["unsettled_share"] is None else f"{summary['unsettled_share']:.1%}"
    lines.append(f"  unsafe (|T| > {report['temperature_limit']:g} °C or diverged): {summary['unsafe_share']:.1%};"
                 f"  never settle: {unsettled}")
    closed = summary.get("unholdable_share_closed_form")
    if closed is not None:
        lines.append(f"  cannot hold the setpoint with u in [0, 1] (physics): {closed:.2%} of all such plants "
                     f"(closed form; {summary['unholdable_share']:.2%} of these {summary['runs']})")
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
    """One line per metric: p5, p50 ± its bootstrap SE, p95 ± SE, worst."""
    def cell(values, q, width):
        value = values.get(q)
        blank = "" if q.endswith("_se") else "undefined"      # an undefined percentile has no SE to print
        return f"{blank if value is None else format(value, '.4g'):>{width}}"
    return [f"  {LABELS.get(key, key):<16}" + "".join(cell(values, q, 9 if q.endswith("_se") else 11)
                                                      for q in ("p5", "p50", "p50_se", "p95", "p95_se", "worst"))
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
        with arguments.written(path, "--runs") as target:
            target.write_text(json.dumps(strict_json(rows, {}), indent=1, allow_nan=False))
        return
    with arguments.written(path, "--runs") as target, open(target, "w", newline="") as handle:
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
        values = study.figures[key][~np.isnan(study.figures[key]) & ~study.figures["diverged"]]
        ax.hist(values, bins=40)
        ax.set_title(LABELS[key])
    fig.suptitle(f"{experiment.name}: {len(study.indices)} sampled plants")
    fig.tight_layout()
    histograms = Path(directory) / f"{experiment.name}_histograms.png"
    with arguments.written(histograms, "--plot-dir") as target:
        fig.savefig(target, dpi=110)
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
    with arguments.written(envelope_path, "--plot-dir") as target:
        fig.savefig(target, dpi=110)
    plt.close(fig)
    return [str(histograms), str(envelope_path)]


def strict_json(value, notes: dict, path: str = ""):
    """
    Return ``value`` with every non-finite number replaced by null, each recorded in ``notes``.

    JSON has none: JSON.parse refuses NaN and Infinity; ``notes`` holds each under its path ("gains.sigma": "inf").
    """
    if isinstance(value, dict):
        return {key: strict_json(item, notes, f"{path}.{key}" if path else str(key)) for key, item in value.items()}
    if isinstance(value, (list, tuple)):
        return [strict_json(item, notes, f"{path}[{i}]") for i, item in enumerate(value)]
    if isinstance(value, (float, np.floating)) and not math.isfinite(value):
        notes[path] = str(float(value))
        return None
    return value


def main(args) -> int:
    try:
        reports = run(args)
    except EngineError as error:
        print(f"reactor-sim montecarlo: error: {one_line(error)}", file=sys.stderr)
        return 1
    if args.runs:
        write_runs(args.runs, reports)
    written = [path for report in reports for path in (plot(args.plot_dir, report) if args.plot_dir else [])]
    if args.json:
        summaries = []
        for report in reports:
            notes = {}
            summary = strict_json(summary_json(report), notes)
            summaries.append(summary | ({"non_finite": notes} if notes else {}))
        print(json.dumps(summaries, indent=2, allow_nan=False))
    else:
        print("\n".join(format_summary(r) for r in reports))
        for path in ([args.runs] if args.runs else []) + written:
            print(f"written: {path}")
    return 0
