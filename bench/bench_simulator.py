"""
Plant steps per second of the offline closed loop, compiled on 1 and 2 threads against two baselines, one run.

    python bench/bench_simulator.py [--batch 40] [--steps 4000] [--repeat 5]

The batch is the tuning case: 40 TDOF-NPID gain sets x 4000 steps of the thesis setpoint test, through
reactor_control.loop.simulate.run_experiment (compiled; best of --repeat runs, overheads included), against
the numpy batch loop the package had before and a plain-Python float loop over the gain sets
(bench/baselines.py, each run once). Every trajectory must equal the compiled one (exit code 1 otherwise).
"""
import argparse
import os
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from bench.baselines import numpy_batch_run, python_float_run  # noqa: E402
from reactor_control.laws.controllers import Gains  # noqa: E402
from reactor_sim import jit  # noqa: E402
from reactor_control.loop.experiment import load_experiment  # noqa: E402
from reactor_control.loop.simulate import load_compiled, run_experiment  # noqa: E402
from reactor_sim.tools.progress import Progress  # noqa: E402


def best_time(function, repeat: int):
    times, result = [], None
    with Progress("bench_simulator", repeat, "runs") as runs:
        for _ in range(repeat):
            started = time.perf_counter()
            result = function()
            times.append(time.perf_counter() - started)
            runs.update(len(times))
    return min(times), result


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.strip().splitlines()[0])
    parser.add_argument("--batch", type=int, default=40)
    parser.add_argument("--steps", type=int, default=4000)
    parser.add_argument("--repeat", type=int, default=5)
    args = parser.parse_args()
    experiment = load_experiment(ROOT / "config" / "tdof_npid_setpoint.yaml")
    experiment = experiment.with_changes(duration=args.steps * experiment.h)
    rng = np.random.default_rng(0)
    sets = rng.uniform([0, 0, 0, 0, 0], [5, 2, 2, 1, 1], (args.batch, 5))
    gains = Gains(*sets.T, n=10.0, sigma=np.inf)
    plant_steps = args.batch * args.steps
    print(f"batch {args.batch} gain sets x {args.steps} steps = {plant_steps} plant steps; {os.cpu_count()} cores, "
          f"load average {os.getloadavg()[0]:.1f}")
    load_compiled()

    times, reference = {}, None
    for threads in (1, 2):
        jit.set_threads(threads)
        times[f"compiled, {threads} thread{'s' * (threads > 1)}"], result = best_time(
            lambda: run_experiment(experiment, gains=gains), args.repeat)
        reference = result.y if reference is None else reference
    jit.set_threads(jit.numba.config.NUMBA_NUM_THREADS)
    times["numpy batch (main's path, bench/baselines.py)"], (numpy_y, _, _) = best_time(
        lambda: numpy_batch_run(experiment, gains, "tdof_npid"), 1)
    times["plain Python floats, one gain set at a time"], python_y = best_time(
        lambda: np.array([python_float_run(experiment, {**dict(zip(("kp", "ki", "kd", "alpha", "beta"), row)),
                                                        "n": 10.0, "sigma": np.inf}, "tdof_npid")[0]
                          for row in sets]), 1)
    one = times["compiled, 1 thread"]
    for label, elapsed in times.items():
        print(f"{label:48s} {elapsed:8.4f} s  {elapsed / plant_steps * 1e9:9.1f} ns per plant-step  "
              f"{plant_steps / elapsed:12,.0f} plant-steps/s  ({elapsed / one:.1f}x the compiled 1-thread time)")
    same = np.array_equal(numpy_y, reference) and np.array_equal(python_y, reference)
    print(f"two-thread speed-up: {one / times['compiled, 2 threads']:.2f}x; trajectories identical: {same}")
    return 0 if same else 1


if __name__ == "__main__":
    sys.exit(main())
