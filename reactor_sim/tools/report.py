"""
What the commands print and write about a run: metrics (text, JSON), the thesis table, CSV, plots.

`simulate`, `run`, `analyze` and `reproduce` print through these, so they print the same thing for the
same experiment.
"""
from __future__ import annotations

import csv

from reactor_control.loop.experiment import Experiment
from reactor_sim.tools.thesis import CONTROLLER_LABELS

METRIC_LABELS = {"Mp": "Mp (%)", "ts": "ts (s)", "M_peak": "M_peak (°C)", "t_rcy": "t_rcy (s)", "IAE": "IAE",
                 "IAEU": "IAEU", "max_abs_error": "max |e| (°C)", "final_error": "final e (°C)",
                 "C_A_final": "C_A end", "C_B_final": "C_B end", "yield_B": "yield C_B/C_A0"}


def metrics_json(experiment: Experiment, metrics: dict, source: str) -> dict:
    """Machine-readable metrics of one run (None where a metric is undefined, with the reason)."""
    return {"experiment": experiment.name, "controller": experiment.controller_name, "kind": experiment.metric_kind,
            "source": source, "metrics": {k: v for k, v in metrics.items() if k not in ("undefined", "steps")},
            "undefined": metrics.get("undefined", {}), **({"steps": metrics["steps"]} if "steps" in metrics else {})}


def format_value(value, reason: str | None = None) -> str:
    if value is None:
        return f"undefined ({reason})" if reason else "undefined"
    return f"{value:.4g}" if abs(value) < 1e4 else f"{value:.6g}"


def metrics_report(experiment: Experiment, metrics: dict, source: str) -> str:
    """Human-readable metrics of one run, one metric a line."""
    undefined = metrics.get("undefined", {})
    lines = [f"{experiment.name} ({experiment.controller_name}, {experiment.metric_kind} test, {source})"]
    for key, value in metrics.items():
        if key == "undefined":
            continue
        if key == "steps":
            lines += [f"  step at t = {s['t']:g} s, {s['from']:.4g} -> {s['to']:.4g} °C: Mp {format_value(s['Mp'])} %, "
                      f"ts {format_value(s['ts'], 'never settles')} s" for s in value]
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
    """Plot y and ys (top) and u (bottom) against t, one curve per (label, t, ys, y, u) run."""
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


def format_table(title: str, keys, rows) -> str:
    """Return the thesis' table with our figure and the difference beside each of its figures."""
    header = f"{'Controller':<11}" + "".join(f"{k + ' thesis':>14}{k + ' ours':>12}{'Δ%':>8}" for k in keys)
    lines, notes = [title, header, "-" * len(header)], []
    for row in rows:
        cells = f"{CONTROLLER_LABELS[row['controller']]:<11}"
        for key in keys:
            thesis, ours = row["thesis"].get(key), row["ours"].get(key)
            if ours is None:
                notes.append(f"  * {CONTROLLER_LABELS[row['controller']]} {key}: {row['ours']['undefined'][key]}")
            delta = f"{100.0 * (ours - thesis) / thesis:+.1f}" if ours is not None and thesis else "n/a"
            ours_cell = format_value(ours) if ours is not None else 'undefined*'
            cells += f"{format_value(thesis):>14}{ours_cell:>12}{delta:>8}"
        lines.append(cells)
    return "\n".join(lines + notes)
