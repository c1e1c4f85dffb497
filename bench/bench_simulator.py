"""Plant steps per second: the batched simulator (40 gain sets at once) against a scalar loop, one run.

    python bench/bench_simulator.py [--batch 40] [--steps 4000]

The batch is the tuning case: 40 TDOF-NPID gain sets × 4000 steps of the thesis setpoint test.
"""
import argparse
import time
from pathlib import Path

import numpy as np

from reactor_control.core.controllers import Gains
from reactor_sim.core.experiment import load_experiment
from reactor_sim.core.simulate import run_experiment

CONFIG = Path(__file__).resolve().parent.parent / "config"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--batch", type=int, default=40)
    parser.add_argument("--steps", type=int, default=4000)
    args = parser.parse_args()
    experiment = load_experiment(CONFIG / "tdof_npid_setpoint.yaml")
    experiment = experiment.with_changes(duration=args.steps * experiment.h)
    rng = np.random.default_rng(0)
    low, high = np.array([0, 0, 0, 0, 0]), np.array([5, 2, 2, 1, 1])
    sets = rng.uniform(low, high, (args.batch, 5))
    batch_gains = Gains(*sets.T, n=10.0, sigma=np.inf)

    start = time.perf_counter()
    batched = run_experiment(experiment, gains=batch_gains)
    batched_time = time.perf_counter() - start

    start = time.perf_counter()
    scalar_y = [run_experiment(experiment, gains=Gains(*row, n=10.0, sigma=np.inf)).y for row in sets]
    scalar_time = time.perf_counter() - start

    difference = float(np.nanmax(np.abs(batched.y - np.array(scalar_y))))
    plant_steps = args.batch * args.steps
    print(f"batch {args.batch} gain sets x {args.steps} steps = {plant_steps} plant steps")
    print(f"batched: {batched_time:.3f} s  {plant_steps / batched_time:,.0f} plant-steps/s")
    print(f"scalar : {scalar_time:.3f} s  {plant_steps / scalar_time:,.0f} plant-steps/s")
    print(f"speed-up batched/scalar: {scalar_time / batched_time:.1f}x  (max |y_batched - y_scalar| = {difference:.2e} °C)")


if __name__ == "__main__":
    main()
