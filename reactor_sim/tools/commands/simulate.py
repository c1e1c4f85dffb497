"""`reactor-sim simulate EXPERIMENT.yaml [--json] [--csv FILE] [--plot FILE.png]`: the offline closed loop.

metrics_report / metrics_json format one run's metrics; `run` and `analyze` print through them too, so
the three commands print the same thing for the same experiment.
"""
from __future__ import annotations

import csv
import json

import numpy as np

from reactor_sim.core.experiment import Experiment, evaluate, load_experiment
from reactor_sim.core.simulate import run_experiment

METRIC_LABELS = {"Mp": "Mp (%)", "ts": "ts (s)", "M_peak": "M_peak (°C)", "t_rcy": "t_rcy (s)", "IAE": "IAE",
                 "IAEU": "IAEU", "max_abs_error": "max |e| (°C)", "final_error": "final e (°C)",
                 "C_A_final": "C_A end", "C_B_final": "C_B end", "yield_B": "yield C_B/C_A0"}


def metrics_json(experiment: Experiment, metrics: dict, source: str) -> dict:
    """Machine-readable metrics of one run (None where a metric is undefined, with the reason)."""
    return {"experiment": experiment.name, "controller": experiment.controller_type, "kind": experiment.metric_kind,
            "source": source, "metrics": {k: v for k, v in metrics.items() if k != "undefined"},
            "undefined": metrics.get("undefined", {})}


def format_value(value, reason: str | None = None) -> str:
    if value is None:
        return f"undefined ({reason})" if reason else "undefined"
    return f"{value:.4g}" if abs(value) < 1e4 else f"{value:.6g}"


def metrics_report(experiment: Experiment, metrics: dict, source: str) -> str:
    """Human-readable metrics of one run, one metric a line."""
    undefined = metrics.get("undefined", {})
    lines = [f"{experiment.name} ({experiment.controller_type}, {experiment.metric_kind} test, {source})"]
    for key, value in metrics.items():
        if key == "undefined":
            continue
        lines.append(f"  {METRIC_LABELS.get(key, key):<14} {format_value(value, undefined.get(key))}")
    return "\n".join(lines)


def write_csv(path, result) -> None:
    """t, C_A, C_B, T, ys, d, u, u_raw per sample (scalar runs)."""
    with open(path, "w", newline="") as handle:
        writer = csv.writer(handle)
        writer.writerow(["t", "C_A", "C_B", "T", "ys", "d", "u", "u_raw"])
        for row in zip(result.t, result.x[:, 0], result.x[:, 1], result.x[:, 2], result.ys, result.d, result.u,
                       result.u_raw):
            writer.writerow([repr(float(v)) for v in row])


def plot_runs(path, runs, title: str) -> None:
    """y and ys (top) and u (bottom) against t, one curve per (label, t, ys, y, u) run."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (ax_y, ax_u) = plt.subplots(2, 1, sharex=True, figsize=(8, 6))
    for label, t, ys, y, u in runs:
        ax_y.plot(t, y, label=label)
        ax_u.plot(t, u, label=label)
    first = runs[0]
    ax_y.plot(first[1], first[2], "k--", linewidth=1, label="setpoint")
    ax_y.set_ylabel("y (°C)")
    ax_u.set_ylabel("u")
    ax_u.set_xlabel("t (s)")
    ax_y.set_title(title)
    ax_y.legend()
    ax_y.grid(True)
    ax_u.grid(True)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def add_arguments(parser) -> None:
    parser.add_argument("experiment", help="experiment YAML file")
    parser.add_argument("--json", action="store_true", help="print machine-readable metrics")
    parser.add_argument("--csv", metavar="FILE", help="write the trajectory as CSV")
    parser.add_argument("--plot", metavar="FILE.png", help="plot y, ys and u against t")


def main(args) -> int:
    experiment = load_experiment(args.experiment)
    result = run_experiment(experiment)
    if bool(np.any(result.diverged)):
        print(f"warning: {experiment.name}: |T| exceeded 1e7, the run diverged")
    metrics = evaluate(experiment, result.t, result.ys, result.y, result.u, result.x[:, :2])
    if args.json:
        print(json.dumps(metrics_json(experiment, metrics, "simulate"), indent=2))
    else:
        print(metrics_report(experiment, metrics, "simulate"))
    if args.csv:
        write_csv(args.csv, result)
    if args.plot:
        plot_runs(args.plot, [(experiment.controller_type, result.t, result.ys, result.y, result.u)], experiment.name)
    return 0
