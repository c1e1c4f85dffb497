"""The yield comparison of issue 13, nominal plant, one batch hour each (offline; the graph gives the same
trajectories, tests/test_graph_yield.py):

    python bench/bench_yield_comparison.py [--plot out/yield_comparison.png]

thesis trajectory + TDOF-NPID (config/exponential_trajectory_kelvin.yaml), optimal trajectory + TDOF-NPID
(config/optimal_trajectory_kelvin.yaml), cascade (config/cascade_kelvin.yaml), NMPC (config/nmpc_kelvin.yaml):
final C_B, C_A, max T, valve travel Σ|Δu|, and the controller's computation per sample (the control law
replayed on the run's own inputs, timed per call; the NMPC's solves from its diagnostics: mean per sample and
the longest solve).
"""
import argparse
import time
from pathlib import Path

import numpy as np

from reactor_control.core.cascade import ProductTrim
from reactor_control.core.controllers import Controller
from reactor_sim.core.cascade_simulation import run_cascade
from reactor_sim.core.experiment import load_experiment
from reactor_sim.core.nmpc_simulation import run_nmpc
from reactor_sim.core.simulate import run_experiment

CONFIG = Path(__file__).resolve().parent.parent / "config"
JACKET_OPTIMUM = 0.608454


def law_time_per_sample(experiment, result, cascade: bool) -> float:
    """Wall s per sample of the law alone (Controller.update, plus ProductTrim.update for the cascade)."""
    controller = Controller(experiment.controller_type, experiment.gains, experiment.h,
                            derivative_filter=experiment.derivative_filter, anti_windup=experiment.anti_windup)
    controller.reset(result.ys[0], result.y[0], integral=experiment.initial_output)
    outer = ProductTrim(experiment.cascade, experiment.h) if cascade else None
    ys, y, c_b = result.ys.tolist(), result.y.tolist(), result.x[:, 1].tolist()
    started = time.perf_counter()
    for k in range(len(ys)):
        if outer is not None:
            outer.update(k, c_b[k])
        controller.update(ys[k], y[k])
    return (time.perf_counter() - started) / len(ys)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--plot", metavar="FILE.png")
    args = parser.parse_args()
    rows, runs = [], []
    for label, name in (("thesis trajectory + TDOF-NPID", "exponential_trajectory_kelvin"),
                        ("optimal trajectory + TDOF-NPID", "optimal_trajectory_kelvin"),
                        ("cascade (outer loop on C_B) + TDOF-NPID", "cascade_kelvin"),
                        ("NMPC (shrinking horizon, 60 s moves)", "nmpc_kelvin")):
        experiment = load_experiment(CONFIG / f"{name}.yaml")
        if experiment.nmpc is not None:
            result, controller = run_nmpc(experiment)
            solves = controller.diagnostics.solve_times()
            compute = f"{solves.sum() / len(result.t) * 1e6:.0f} µs mean, {solves.max() * 1e3:.0f} ms max solve"
        else:
            cascade = experiment.cascade is not None
            result = run_cascade(experiment) if cascade else run_experiment(experiment)
            compute = f"{law_time_per_sample(experiment, result, cascade) * 1e6:.0f} µs"
        c_b = result.x[-1, 1]
        rows.append((label, c_b, result.x[-1, 0], result.y.max(), np.abs(np.diff(result.u)).sum(), compute))
        runs.append((label, result))
    print("| strategy | C_B(t_f) | vs jacket optimum | C_A(t_f) | max T °C | valve travel Σ|Δu| | computation per sample |")
    print("|---|---|---|---|---|---|---|")
    for label, c_b, c_a, t_max, travel, compute in rows:
        print(f"| {label} | {c_b:.4f} | {100 * (c_b / JACKET_OPTIMUM - 1):+.2f} % | {c_a:.4f} | {t_max:.1f} | "
              f"{travel:.2f} | {compute} |")
    if args.plot:
        import matplotlib
        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        fig, (ax_t, ax_u, ax_b) = plt.subplots(3, 1, sharex=True, figsize=(9, 9))
        for label, result in runs:
            ax_t.plot(result.t, result.y, label=label)
            ax_u.plot(result.t, result.u, label=label, linewidth=0.8)
            ax_b.plot(result.t, result.x[:, 1], label=label)
        ax_t.set_ylabel("T (°C)")
        ax_u.set_ylabel("u")
        ax_b.set_ylabel("C_B")
        ax_b.set_xlabel("t (s)")
        ax_t.set_title("one batch hour, nominal plant, Kelvin Arrhenius")
        for ax in (ax_t, ax_u, ax_b):
            ax.grid(True)
        ax_b.legend(loc="lower right")
        fig.tight_layout()
        Path(args.plot).parent.mkdir(parents=True, exist_ok=True)
        fig.savefig(args.plot, dpi=110)
        plt.close(fig)


if __name__ == "__main__":
    main()
