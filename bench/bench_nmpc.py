"""
Solve time of the yield NMPC over one batch hour (config/nmpc_kelvin.yaml), against its sample deadline.

    python bench/bench_nmpc.py [--period 60] [--experiment config/nmpc_kelvin.yaml]

Runs the offline NMPC loop (the nmpc node runs the same YieldNMPC.move per solve) and prints the wall time of
each solve: p50, p99, max, IPOPT iterations; the deadline is the NMPC period in sim time, so in real time at
real_time_factor F a solve must end within period/F wall seconds: met at F = 1 when max < period, and the
largest F the p99 allows is period/p99. Beside it, the same batch with every solve cold-started (no shifted
previous plan), measured in the same run: the ratio is what the warm start buys.
"""
import argparse
import dataclasses
import time
from pathlib import Path

import numpy as np

from reactor_control.laws.nmpc import YieldNMPC
from reactor_control.loop.experiment import load_experiment
from reactor_control.loop.nmpc_simulation import run_nmpc

CONFIG = Path(__file__).resolve().parent.parent / "config"


class ColdStartNMPC(YieldNMPC):
    """The same controller with the warm start switched off (each solve from u = 0.5, x held)."""

    def move(self, t, x, u_now):
        self.w_guess = None
        return super().move(t, x, u_now)


def report(label, result, controller, period):
    times = controller.diagnostics.solve_times()
    iterations = np.array([r.iterations for r in controller.diagnostics.solves])
    p50, p99 = np.percentile(times, [50, 99])
    print(f"{label}: {len(times)} solves, C_B(t_f) = {result.x[-1, 1]:.6f}, "
          f"fallbacks {controller.diagnostics.failures}")
    print(f"  solve time p50 {p50 * 1e3:.1f} ms, p99 {p99 * 1e3:.1f} ms, max {times.max() * 1e3:.1f} ms; "
          f"IPOPT iterations p50 {np.median(iterations):.0f}, max {iterations.max()}")
    print(f"  deadline {period:g} s (the NMPC period) at real_time_factor 1: "
          f"{'met' if times.max() < period else 'MISSED'} (max/period = {times.max() / period:.2g}); "
          f"largest real_time_factor the p99 allows: {period / p99:.0f}")
    return p50


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.strip().splitlines()[0])
    parser.add_argument("--experiment", default=str(CONFIG / "nmpc_kelvin.yaml"))
    parser.add_argument("--period", type=float, help="NMPC period, s (default: the file's)")
    args = parser.parse_args()
    experiment = load_experiment(args.experiment)
    if args.period:
        experiment = experiment.with_changes(nmpc=dataclasses.replace(experiment.nmpc, period=args.period))
    period = experiment.nmpc.period
    started = time.perf_counter()
    warm = YieldNMPC(experiment.reactor, experiment.nmpc)
    print(f"NLP built in {time.perf_counter() - started:.2f} s ({warm.moves} moves, {warm.unknowns} unknowns)")
    result, warm = run_nmpc(experiment, warm)
    warm_p50 = report("warm-started", result, warm, period)
    result, cold = run_nmpc(experiment, ColdStartNMPC(experiment.reactor, experiment.nmpc))
    cold_p50 = report("cold-started", result, cold, period)
    print(f"warm start: solve time p50 {cold_p50 / warm_p50:.2f}x shorter than cold")


if __name__ == "__main__":
    main()
