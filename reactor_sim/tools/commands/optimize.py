"""
`reactor-sim optimize EXPERIMENT.yaml`: the yield-optimal batch (CasADi + IPOPT, reactor_sim.plant.optimal_control).

Takes the reactor, the initial state and the duration from the experiment file and prints two optima of
C_B(t_f): the free-temperature problem (T the control, --t-min..--t-max) and the jacket as it is (u ∈ [0, 1],
the plant's initial temperature, optional --jacket-t-max and --rate-limit), the latter checked with the
plant's own RK4 at the experiment's h. Writes the jacket optimum's temperature as a setpoint profile
(--setpoint-out), an experiment file tracking it (--experiment-out), one with an outer loop on C_B around
it (--cascade-out), and the optimal u (--csv).
"""
from __future__ import annotations

import csv
import json
import math
import sys

import yaml

from reactor_control.loop.experiment import load_experiment, read_experiment_text
from reactor_sim.plant.optimal_control import OptimisationError, optimal_jacket, optimal_temperature, simulate_input
from reactor_sim.plant.plant_constants import MAX_INTERVALS
from reactor_sim.tools import arguments
from reactor_sim.tools.progress import Progress

EXIT_FAILED = 1
#: the outer loop written by --cascade-out: an analyser reading every minute, on time and exact
CASCADE_DEFAULTS = {"gain": 50.0, "max_trim": 10.0, "analyser_period": 60.0, "analyser_delay": 0.0,
                    "analyser_noise": 0.0, "seed": 0}


def add_arguments(parser) -> None:
    parser.add_argument("experiment", help="experiment YAML file: reactor constants, initial state, duration, h")
    parser.add_argument("--intervals", type=int, default=360,
                        help="collocation intervals over the batch (control piecewise constant on each; default 360)")
    parser.add_argument("--t-min", type=float, default=24.85, help="free-temperature problem: lower bound of T, °C "
                                                                   "(default 24.85 = 298 K)")
    parser.add_argument("--t-max", type=float, default=124.85, help="free-temperature problem: upper bound of T, "
                                                                    "°C (default 124.85 = 398 K)")
    parser.add_argument("--jacket-t-max", type=float, help="jacket problem: path limit T <= this, °C")
    parser.add_argument("--rate-limit", type=float, help="jacket problem: path limit |du/dt| <= this, 1/s")
    parser.add_argument("--setpoint-out", metavar="FILE.yaml", help="write the jacket optimum's temperature as a "
                                                                    "setpoint profile (profile: table)")
    parser.add_argument("--experiment-out", metavar="FILE.yaml",
                        help="write the experiment file with its setpoint replaced by the jacket optimum's T")
    parser.add_argument("--cascade-out", metavar="FILE.yaml",
                        help="as --experiment-out, with a cascade section: an outer loop on C_B against the "
                             "jacket optimum's C_B(t) trims the setpoint")
    parser.add_argument("--csv", metavar="FILE", help="write t, C_A, C_B, T, u of the jacket optimum")
    parser.add_argument("--plot", metavar="FILE.png", help="plot T and u of both optima against t")
    parser.add_argument("--json", action="store_true", help="print machine-readable results")


def summary(operation, check=None) -> dict:
    result = {"problem": operation.problem, "C_B_final": operation.c_b_final, "C_A_final": float(operation.c_a[-1]),
              "max_T": float(operation.temperature.max()), "intervals": len(operation.control),
              "iterations": operation.iterations, "solve_time_s": operation.solve_time_s,
              "constraints": operation.constraints}
    if check is not None:
        result["C_B_final_plant_rk4"] = float(check[-1, 1])
        result["max_T_plant_rk4"] = float(check[:, 2].max())
    return result


def limit_warnings(jacket, check, t_max) -> list[str]:
    """Warn that the jacket's T limit holds at the collocation points only: the plant's RK4 between may exceed it."""
    peak = float(check[:, 2].max())
    if t_max is None or peak <= t_max:
        return []
    return [f"the plant's RK4 under the optimal u reaches T = {peak:.6g} °C, above --jacket-t-max {t_max:g} °C by "
            f"{peak - t_max:.3g} °C (the limit holds at the {len(jacket.control)} intervals' collocation points; more "
            f"--intervals or a lower limit keep it)"]


def write_experiment(path, source, operation, intervals, cascade: bool = False) -> None:
    """
    Write the source experiment file with its setpoint replaced by the optimal temperature.

    With ``cascade`` also a cascade section whose planned product is the optimal C_B(t) (reactor_control.laws.cascade).
    """
    data = read_experiment_text(source)[1]
    name = f"{data['name']}_{'cascade' if cascade else 'optimal'}"
    data["name"] = name
    data["description"] = (f"The yield-optimal temperature of `reactor-sim optimize {source} --intervals "
                           f"{intervals}` (jacket: u in [0, 1], T(0) = {operation.temperature[0]:g} degC; "
                           f"C_B(t_f) = {operation.c_b_final:.6f}) as the setpoint of the controller of {source}"
                           + ("; an outer loop on C_B trims it." if cascade else "."))
    data["setpoint"] = operation.setpoint_spec()
    if cascade:
        data["cascade"] = {"product_reference": [[float(t), float(c)] for t, c in zip(operation.t, operation.c_b)],
                           **CASCADE_DEFAULTS}
    data.setdefault("graph", {})["namespace"] = name
    with arguments.written(path, "--cascade-out" if cascade else "--experiment-out") as target:
        target.write_text(yaml.safe_dump(data, sort_keys=False, default_flow_style=None, width=120))


def plot(path, free, jacket) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (ax_t, ax_u) = plt.subplots(2, 1, sharex=True, figsize=(8, 6))
    ax_t.step(free.t[:-1], free.control, where="post", label=f"free T: C_B = {free.c_b_final:.4f}")
    ax_t.plot(jacket.t, jacket.temperature, label=f"jacket: C_B = {jacket.c_b_final:.4f}")
    ax_u.step(jacket.t[:-1], jacket.control, where="post", label="jacket u")
    ax_t.set_ylabel("T (°C)")
    ax_u.set_ylabel("u")
    ax_u.set_xlabel("t (s)")
    ax_t.set_title("yield-optimal batch")
    for ax in (ax_t, ax_u):
        ax.grid(True)
        ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def check_arguments(args, experiment) -> None:
    """Every option checked before the first solve (issue 20): one line naming it, exit 2."""
    if not 1 <= args.intervals <= MAX_INTERVALS:
        raise ValueError(f"--intervals {args.intervals}: expected an integer in [1, {MAX_INTERVALS}]")
    if not math.isfinite(args.t_min) or not math.isfinite(args.t_max) or not args.t_min < args.t_max:
        raise ValueError(f"--t-min {args.t_min:g} --t-max {args.t_max:g}: expected finite bounds with "
                         f"--t-min below --t-max")
    if args.jacket_t_max is not None and not args.jacket_t_max > experiment.initial_state[2]:
        raise ValueError(f"--jacket-t-max {args.jacket_t_max:g}: expected a limit above the initial temperature "
                         f"T(0) = {experiment.initial_state[2]:g} °C")
    if args.rate_limit is not None and not args.rate_limit > 0:
        raise ValueError(f"--rate-limit {args.rate_limit:g}: expected a number > 0 (1/s)")
    for option in ("setpoint_out", "experiment_out", "cascade_out", "csv"):
        if getattr(args, option):
            arguments.output_file(getattr(args, option), "--" + option.replace("_", "-"))
    if args.plot:
        arguments.plot_file(args.plot)


def main(args) -> int:
    experiment = load_experiment(args.experiment)
    check_arguments(args, experiment)
    c_a0, c_b0, _ = experiment.initial_state
    try:
        with Progress(f"optimize {experiment.name}", 2, "IPOPT solves") as solves:
            jacket = optimal_jacket(experiment.reactor, experiment.duration, experiment.initial_state,
                                    args.intervals, args.jacket_t_max, args.rate_limit)
            solves.update(1)
            free = optimal_temperature(experiment.reactor, experiment.duration, c_a0, c_b0, args.t_min, args.t_max,
                                       args.intervals)
            solves.update(2)
    except OptimisationError as error:
        print(f"reactor-sim optimize: error: {error}", file=sys.stderr)
        return EXIT_FAILED
    check = simulate_input(experiment.reactor, experiment.initial_state, jacket.t, jacket.control, experiment.h)
    results = [summary(free), summary(jacket, check)]
    warnings = limit_warnings(jacket, check, args.jacket_t_max)
    for warning in warnings:
        print(f"reactor-sim optimize: warning: {warning}", file=sys.stderr)
    if args.json:
        print(json.dumps({"experiment": experiment.name, "results": results, "warnings": warnings}, indent=2))
    else:
        print(f"{experiment.name}: max C_B(t_f), {experiment.duration:g} s, {experiment.reactor.arrhenius_unit} "
              f"Arrhenius, C_A(0) = {c_a0:g}, {args.intervals} intervals")
        print(f"  free temperature ({args.t_min:g} <= T <= {args.t_max:g} °C): C_B(t_f) = {free.c_b_final:.6g}, "
              f"C_A = {free.c_a[-1]:.4f}, T from {free.control[0]:.2f} to {free.control[-1]:.2f} °C "
              f"({free.iterations} IPOPT iterations, {free.solve_time_s:.2f} s)")
        limits = ", ".join(f"{k} = {v:g}" for k, v in jacket.constraints.items() if v is not None) or "no path limits"
        print(f"  jacket (u in [0, 1], T(0) = {experiment.initial_state[2]:g} °C, {limits}): "
              f"C_B(t_f) = {jacket.c_b_final:.6g}, C_A = {jacket.c_a[-1]:.4f}, "
              f"max T = {jacket.temperature.max():.2f} °C at the collocation points "
              f"({jacket.iterations} IPOPT iterations, {jacket.solve_time_s:.2f} s)")
        print(f"    its u through the plant's RK4 (h = {experiment.h:g} s): C_B(t_f) = {check[-1, 1]:.6g}, "
              f"max T = {check[:, 2].max():.6g} °C")
    if args.setpoint_out:
        with arguments.written(args.setpoint_out, "--setpoint-out") as target:
            target.write_text(yaml.safe_dump(jacket.setpoint_spec(), sort_keys=False, default_flow_style=None,
                                             width=120))
    if args.experiment_out:
        write_experiment(args.experiment_out, experiment.source, jacket, args.intervals)
    if args.cascade_out:
        write_experiment(args.cascade_out, experiment.source, jacket, args.intervals, cascade=True)
    if args.csv:
        with arguments.written(args.csv, "--csv") as target, open(target, "w", newline="") as handle:
            writer = csv.writer(handle)
            writer.writerow(["t", "C_A", "C_B", "T", "u"])
            for k, t in enumerate(jacket.t):
                u = jacket.control[min(k, len(jacket.control) - 1)]
                writer.writerow([repr(float(v)) for v in (t, jacket.c_a[k], jacket.c_b[k], jacket.temperature[k], u)])
    if args.plot:
        with arguments.written(args.plot, "--plot") as target:
            plot(target, free, jacket)
    return 0
