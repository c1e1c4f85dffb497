"""
The yield comparison of issue 13, one batch hour each, offline, on the nominal and on uncertain plants.

Offline (the graph gives the same trajectories, tests/test_graph_yield.py), on the nominal plant and over the uncertain,
noisy plants of issue 12:

    python bench/bench_yield_comparison.py [--plot out/yield_comparison.png]
    python bench/bench_yield_comparison.py --plants 20 [--workers 2] [--plot out/yield_comparison_uncertain.png]

thesis trajectory + TDOF-NPID (config/exponential_trajectory_kelvin.yaml), optimal trajectory + TDOF-NPID
(config/optimal_trajectory_kelvin.yaml), the same with issue 12's robust-tuned gains
(config/robust_tdof_npid.params.yaml, measurement filter tf included), cascade (config/cascade_kelvin.yaml; also
with the robust-tuned inner gains), NMPC (config/nmpc_kelvin.yaml):
final C_B, C_A, max T, valve travel Σ|Δu|, and the controller's computation per sample (the control law
replayed on the run's own inputs, timed per call; the NMPC's solves from its diagnostics: mean per sample and
the longest solve).

``--plants N``: plants 0..N-1 of issue 12's held-fixed realism (±10 % uniform on a10, a20, γ1, γ2, α1, α2, β1,
β2; sensor noise σ = 0.05 °C; valve lag 0.5 s; seed 0) added to each file, the same plant i (constants, noise
stream, valve) for every strategy (reactor_control.loop.sampled_plant); the controllers keep the nominal model and
plan. Each plant's own jacket optimum (optimal_jacket on its true constants, 120 intervals) is what a
controller knowing the plant could make; the table gives p5/p50/p95 over the plants of C_B(t_f), of its
shortfall against that plant's optimum, C_A(t_f), max T and valve travel; the NMPC's solve times over all
plants (p50, p99, max) and its fallbacks. The plants run as tasks on the embedded Dask cluster.
"""
import argparse
import time
from pathlib import Path

import numpy as np

from reactor_control.laws.cascade import ProductTrim
from reactor_control.laws.controllers import Controller
from reactor_sim.tools.params_file import load_controller_params
from reactor_control.loop import montecarlo
from reactor_control.loop.cascade_simulation import run_cascade
from reactor_control.loop.experiment import load_experiment
from reactor_control.loop.nmpc_simulation import run_nmpc
from reactor_sim.plant.optimal_control import optimal_jacket
from reactor_sim.plant.realism import realism_from_spec
from reactor_control.loop.sampled_plant import SampledPlant
from reactor_control.loop.simulate import SimulationResult, run_experiment

CONFIG = Path(__file__).resolve().parent.parent / "config"
JACKET_OPTIMUM = 0.608454
STRATEGIES = (("thesis trajectory + TDOF-NPID", "exponential_trajectory_kelvin"),
              ("optimal trajectory + TDOF-NPID", "optimal_trajectory_kelvin"),
              ("optimal trajectory + robust-tuned TDOF-NPID", "optimal_trajectory_kelvin+robust"),
              ("cascade (outer loop on C_B) + TDOF-NPID", "cascade_kelvin"),
              ("cascade + robust-tuned TDOF-NPID", "cascade_kelvin+robust"),
              ("NMPC (shrinking horizon, 60 s moves)", "nmpc_kelvin"))
EIGHT = ("a10", "a20", "gamma1", "gamma2", "alpha1", "alpha2", "beta1", "beta2")
ISSUE_12_REALISM = {"seed": 0, "sensor": {"noise_std": 0.05}, "actuator": {"lag": 0.5},
                    "uncertainty": {key: {"distribution": "uniform", "fraction": 0.1} for key in EIGHT}}


def law_time_per_sample(experiment, result, cascade: bool) -> float:
    """Wall s per sample of the law alone (Controller.update, plus ProductTrim.update for the cascade)."""
    controller = Controller(experiment.controller_type, experiment.gains, experiment.h,
                            derivative_filter=experiment.derivative_filter, anti_windup=experiment.anti_windup)
    readings = result.y if result.y_measured is None else result.y_measured
    controller.reset(result.ys[0], readings[0], integral=experiment.initial_output)
    outer = ProductTrim(experiment.cascade, experiment.h) if cascade else None
    ys, y, c_b = result.ys.tolist(), readings.tolist(), result.x[:, 1].tolist()
    started = time.perf_counter()
    for k in range(len(ys)):
        if outer is not None:
            outer.update(k, c_b[k])
        controller.update(ys[k], y[k])
    return (time.perf_counter() - started) / len(ys)


def experiment_of(name: str, uncertain: bool):
    """
    Return the strategy's experiment file, with issue 12's realism when ``uncertain``.

    "FILE+robust": with config/robust_tdof_npid.params.yaml's controller.
    """
    file, _, gains = name.partition("+")
    experiment = load_experiment(CONFIG / f"{file}.yaml")
    if gains:
        controller_type, robust = load_controller_params(CONFIG / f"{gains}_tdof_npid.params.yaml")
        experiment = experiment.with_changes(controller_type=controller_type, gains=robust)
    if uncertain:
        experiment = experiment.with_changes(realism=realism_from_spec(ISSUE_12_REALISM, experiment.reactor,
                                                                       experiment.initial_state))
    return experiment


def run_strategy(name: str, sample: int | None, timed: bool) -> dict:
    """One strategy on the nominal plant (sample None) or on sampled plant ``sample``: its figures."""
    experiment = experiment_of(name, sample is not None)
    figures = {}
    if experiment.nmpc is not None:
        result, controller = run_nmpc(experiment, sample=sample)
        figures["solve_times"] = controller.diagnostics.solve_times()
        figures["fallbacks"] = controller.diagnostics.failures
        figures["compute"] = figures["solve_times"].sum() / len(result.t)
    else:
        cascade = experiment.cascade is not None
        if cascade:
            result = run_cascade(experiment, sample)
        elif sample is None:
            result = run_experiment(experiment)
        else:
            lanes = montecarlo.simulate_scenarios(experiment, experiment.gains, experiment.controller_type, [sample])
            result = SimulationResult(t=lanes.t, x=lanes.x[0], ys=lanes.ys, d=lanes.d, u=lanes.u[0],
                                      u_raw=lanes.u_raw[0], u0=lanes.u0, diverged=lanes.diverged[0],
                                      y_measured=lanes.y_measured[0], valve=lanes.valve[0])
        figures["compute"] = law_time_per_sample(experiment, result, cascade) if timed else None
    figures.update(C_B=float(result.x[-1, 1]), C_A=float(result.x[-1, 0]), max_T=float(result.y.max()),
                   travel=float(np.abs(np.diff(result.u)).sum()))
    figures["trajectory"] = (result.t[::200], result.y[::200], result.u[::200], result.x[::200, 1])
    return figures


def own_optimum(sample: int) -> float:
    """C_B(t_f) of the jacket optimum on plant ``sample``'s true constants and initial state (120 intervals)."""
    experiment = experiment_of("nmpc_kelvin", True)
    plant = SampledPlant(experiment, sample)
    return optimal_jacket(plant.reactor, experiment.duration, plant.x, intervals=120).c_b_final


def nominal(args) -> None:
    rows, runs = [], []
    for label, name in STRATEGIES:
        figures = run_strategy(name, None, timed=True)
        if "solve_times" in figures:
            solves = figures["solve_times"]
            compute = f"{figures['compute'] * 1e6:.0f} µs mean, {solves.max() * 1e3:.0f} ms max solve"
        else:
            compute = f"{figures['compute'] * 1e6:.2f} µs"
        rows.append((label, figures["C_B"], figures["C_A"], figures["max_T"], figures["travel"], compute))
        runs.append((label, figures["trajectory"]))
    print("| strategy | C_B(t_f) | vs jacket optimum | C_A(t_f) | max T °C | valve travel Σ|Δu| "
          "| computation per sample |")
    print("|---|---|---|---|---|---|---|")
    for label, c_b, c_a, t_max, travel, compute in rows:
        print(f"| {label} | {c_b:.4f} | {100 * (c_b / JACKET_OPTIMUM - 1):+.2f} % | {c_a:.4f} | {t_max:.1f} | "
              f"{travel:.2f} | {compute} |")
    if args.plot:
        plot_trajectories(args.plot, runs)


def plot_trajectories(path, runs) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (ax_t, ax_u, ax_b) = plt.subplots(3, 1, sharex=True, figsize=(9, 9))
    for label, (t, y, u, c_b) in runs:
        ax_t.plot(t, y, label=label)
        ax_u.plot(t, u, label=label, linewidth=0.8)
        ax_b.plot(t, c_b, label=label)
    ax_t.set_ylabel("T (°C)")
    ax_u.set_ylabel("u")
    ax_b.set_ylabel("C_B")
    ax_b.set_xlabel("t (s)")
    ax_t.set_title("one batch hour, nominal plant, Kelvin Arrhenius")
    for ax in (ax_t, ax_u, ax_b):
        ax.grid(True)
    ax_b.legend(loc="lower right")
    fig.tight_layout()
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)


def uncertain(args) -> None:
    from reactor_sim.tools.dask_engine import Connection, engine, map_tasks

    plants = list(range(args.plants))
    tasks = [(name, i, i == 0) for _, name in STRATEGIES for i in plants]
    started = time.perf_counter()
    with engine(Connection(workers=args.workers)) as where:
        results = map_tasks(where, run_strategy, tasks)
        optima = np.array(map_tasks(where, own_optimum, [(i,) for i in plants]))
    wall = time.perf_counter() - started
    print(f"{args.plants} plants of issue 12's realism (seed 0), {wall:.0f} s wall; each plant's own jacket "
          f"optimum C_B p5/p50/p95 {' / '.join(f'{v:.4f}' for v in np.percentile(optima, (5, 50, 95)))}")
    print("| strategy | C_B(t_f) p5 / p50 / p95 | shortfall vs the plant's own optimum p50 / p95 / worst "
          "| C_A(t_f) p50 | max T °C p50 / p95 / worst | valve travel p50 / p95 | computation per sample |")
    print("|---|---|---|---|---|---|---|")
    by_strategy = {}
    for s, (label, _) in enumerate(STRATEGIES):
        runs = results[s * len(plants):(s + 1) * len(plants)]
        c_b = np.array([r["C_B"] for r in runs])
        shortfall = 100 * (1 - c_b / optima)
        max_t = np.array([r["max_T"] for r in runs])
        travel = np.array([r["travel"] for r in runs])
        if "solve_times" in runs[0]:
            solves = np.concatenate([r["solve_times"] for r in runs])
            fallbacks = sum(r["fallbacks"] for r in runs)
            compute = (f"{np.mean([r['compute'] for r in runs]) * 1e6:.0f} µs mean; solves p50 "
                       f"{np.percentile(solves, 50) * 1e3:.0f} ms, p99 {np.percentile(solves, 99) * 1e3:.0f} ms, max "
                       f"{solves.max() * 1e3:.0f} ms; {fallbacks} fallbacks in {len(solves)} solves")
        else:
            compute = f"{runs[0]['compute'] * 1e6:.2f} µs (plant 0)"
        print(f"| {label} | {' / '.join(f'{v:.4f}' for v in np.percentile(c_b, (5, 50, 95)))} | "
              f"{np.percentile(shortfall, 50):.2f} / {np.percentile(shortfall, 95):.2f} / {shortfall.max():.2f} % | "
              f"{np.median([r['C_A'] for r in runs]):.4f} | "
              f"{np.percentile(max_t, 50):.1f} / {np.percentile(max_t, 95):.1f} / {max_t.max():.1f} | "
              f"{np.percentile(travel, 50):.2f} / {np.percentile(travel, 95):.2f} | {compute} |")
        by_strategy[label] = (shortfall, max_t, runs)
    if args.plot:
        plot_uncertain(args.plot, by_strategy, args.plants)


def plot_uncertain(path, by_strategy, plants: int) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (ax_loss, ax_t, ax_b) = plt.subplots(3, 1, figsize=(9, 11))
    labels = list(by_strategy)
    ax_loss.boxplot([by_strategy[k][0] for k in labels], whis=(5, 95))
    ax_loss.set_xticks(range(1, len(labels) + 1), [k.split(" (")[0].replace(" + ", "\n+ ") for k in labels])
    ax_loss.set_ylabel("C_B shortfall vs the plant's own optimum (%)")
    ax_loss.set_title(f"{plants} uncertain, noisy plants (issue 12's realism); whiskers p5–p95")
    ax_t.boxplot([by_strategy[k][1] for k in labels], whis=(5, 95))
    ax_t.set_xticks(range(1, len(labels) + 1), [k.split(" (")[0].replace(" + ", "\n+ ") for k in labels])
    ax_t.set_ylabel("max T (°C)")
    for label in labels:
        lines = [r["trajectory"] for r in by_strategy[label][2]]
        t = lines[0][0]
        c_b = np.array([line[3] for line in lines])
        ax_b.fill_between(t, *np.percentile(c_b, (5, 95), axis=0), alpha=0.25)
        ax_b.plot(t, np.median(c_b, axis=0), label=label)
    ax_b.set_xlabel("t (s)")
    ax_b.set_ylabel("C_B, p50 and p5–p95")
    ax_b.legend(loc="lower right")
    for ax in (ax_loss, ax_t, ax_b):
        ax.grid(True)
    fig.tight_layout()
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.strip().splitlines()[0])
    parser.add_argument("--plot", metavar="FILE.png")
    parser.add_argument("--plants", type=int, default=0, help="sampled plants of issue 12's realism (0: nominal)")
    parser.add_argument("--workers", type=int, help="worker processes of the embedded Dask cluster (default: cores)")
    args = parser.parse_args()
    if args.plants < 0:
        parser.error(f"--plants must be >= 0, got {args.plants}")
    uncertain(args) if args.plants else nominal(args)


if __name__ == "__main__":
    main()
