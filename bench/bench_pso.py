"""Wall time of the thesis' PSO setup, batched against a plain per-particle scalar simulation loop.

The thesis' setup (Table 5.2): TDOF-NPID, swarm 40, 30 iterations, Table 5.2 bounds, each cost one
4000-step simulation of the setpoint test (its stated objective, IAE). The batched PSO simulates the
whole swarm as one batch per iteration; the scalar PSO is the same algorithm, seed and objective with
each particle simulated alone with scalar gains. Both are run in this process, one after the other.

The scalar run is long (about 0.25 s per particle, 1200 particles). By default it is not run to the end:
the batched PSO records the swarm of every iteration, and the scalar loop evaluates the swarms of
--scalar-samples iterations spread over the run (first, last and between), each timed right beside a
batched evaluation of the same swarm (the machine's load is shared); the scalar PSO's full wall time is
ESTIMATED as its mean time per sampled iteration × 30, and the output says so. The scalar costs must
equal the batched ones (same swarm trajectory). --full runs the scalar PSO itself to the end.

    python bench/bench_pso.py [--scalar-samples 4] [--full] [--seed 0]
    python bench/bench_pso.py --regenerate   # the full tuning run that produced config/tuned_tdof_npid.params.yaml
"""
from __future__ import annotations

import argparse
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from reactor_control.core.tuning.objective import Objective  # noqa: E402
from reactor_control.core.tuning.pso import PSOSettings, minimize  # noqa: E402
from reactor_sim.core.experiment import load_experiment  # noqa: E402

REGENERATE = ["reactor-sim", "tune", "--controller", "tdof_npid", "--tune-sigma", "--upper", "5", "20", "2", "1",
              "1", "--seed", "1", "--params-out", "config/tuned_tdof_npid.params.yaml"]


def timed_pso(cost, lower, upper, settings, seed):
    """Run the PSO; its result, wall time and the swarm positions of every iteration."""
    swarms = []

    def recording_cost(positions):
        swarms.append(positions.copy())
        return cost(positions)

    started = time.perf_counter()
    result = minimize(recording_cost, lower, upper, settings, seed=seed)
    return result, time.perf_counter() - started, swarms


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scalar-samples", type=int, default=4,
                        help="iterations whose swarm the scalar loop evaluates (default 4)")
    parser.add_argument("--full", action="store_true", help="run the scalar PSO for all 30 iterations")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--regenerate", action="store_true",
                        help="run the full tuning that produced the shipped gains, then exit")
    args = parser.parse_args()
    if args.regenerate:
        print(" ".join(REGENERATE))
        return subprocess.call(REGENERATE, cwd=ROOT)

    experiment = load_experiment(ROOT / "config" / "tdof_npid_setpoint.yaml")
    objective = Objective([experiment], "tdof_npid")
    lower, upper = objective.default_bounds()
    settings = PSOSettings()
    steps = experiment.steps
    print(f"thesis PSO setup: TDOF-NPID, swarm {settings.swarm_size} × {settings.iterations} iterations × "
          f"{steps} steps, bounds {lower.tolist()}..{upper.tolist()}, objective IAE of {experiment.name}")

    batched, batched_time, swarms = timed_pso(objective, lower, upper, settings, args.seed)
    print(f"batched PSO: {batched_time:.2f} s measured ({batched_time / settings.iterations:.3f} s per iteration), "
          f"best J {batched.best_cost:.6g} at {np.round(batched.best_position, 4).tolist()}")

    def scalar_cost(positions):
        return np.array([objective.scalar_cost(row) for row in positions])

    if args.full:
        scalar, scalar_time, _ = timed_pso(scalar_cost, lower, upper, settings, args.seed)
        same = scalar.best_cost_history == batched.best_cost_history
        print(f"scalar PSO:  {scalar_time:.2f} s measured over all {settings.iterations} iterations; "
              f"same best cost at every iteration: {same}")
        print(f"speed-up, thesis PSO setup (both measured): {scalar_time / batched_time:.1f}×")
        return 0 if same else 1

    count = max(1, min(args.scalar_samples, settings.iterations))
    samples = np.unique(np.linspace(0, settings.iterations - 1, count).round().astype(int))
    scalar_times, batched_times, same = [], [], True
    for index in samples:
        started = time.perf_counter()
        batched_costs = objective(swarms[index])
        batched_times.append(time.perf_counter() - started)
        started = time.perf_counter()
        scalar_costs = scalar_cost(swarms[index])
        scalar_times.append(time.perf_counter() - started)
        same &= bool(np.allclose(scalar_costs, batched_costs, rtol=1e-9, atol=0.0))
    scalar_full = float(np.mean(scalar_times)) * settings.iterations
    print(f"scalar loop: swarms of iterations {(samples + 1).tolist()} evaluated particle by particle: "
          f"{np.mean(scalar_times):.3f} s per iteration (batched beside it: {np.mean(batched_times):.3f} s)")
    print(f"scalar PSO:  ESTIMATED {scalar_full:.1f} s for {settings.iterations} iterations "
          f"(mean of {len(samples)} measured iterations × {settings.iterations}; --full measures it)")
    print(f"scalar costs equal the batched costs on the sampled swarms: {same}")
    print(f"speed-up per iteration, measured side by side: {np.sum(scalar_times) / np.sum(batched_times):.1f}×")
    print(f"speed-up, thesis PSO setup (batched measured, scalar estimated): {scalar_full / batched_time:.1f}×")
    return 0 if same else 1


if __name__ == "__main__":
    sys.exit(main())
