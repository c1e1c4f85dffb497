"""
The least M_peak any controller can reach in the disturbance test when it first acts t seconds after the step.

`python bench/bench_disturbance_bound.py [--samples 2000]`: on the plants of config/realistic_tdof_npid_disturbance.yaml
(UA shared ±10 %, valve lag 0.5 s, seed 0), the loop at rest at its steady input until t, then the valve commanded
shut (u = 0, full cooling: the fastest the temperature can be turned) through the exact valve
(instruments.plant_step_lane) until T falls back to 50 °C: p50 and p95 of the peak for d = 0.5 and 1 °C/s. No
controller that waits longer than t can do better on any plant (u = 0 from t on gives the least T at every later time
by the comparison theorem; dT/dt is increasing in u), so the table says how soon after the step a controller must
close the valve to beat a given p95.
"""
from __future__ import annotations

import argparse
import math
from pathlib import Path

import numpy as np

from reactor_control.loop.experiment import load_experiment
from reactor_sim.plant.instruments import plant_step_lane
from reactor_control.loop.protocol import steady_start_output
from reactor_sim.plant.realism import scenario_draws

CONFIG = Path(__file__).resolve().parent.parent / "config" / "realistic_tdof_npid_disturbance.yaml"
SHUT_TIMES = (0.0, 0.05, 0.1, 0.15, 0.2, 0.25, 0.3)


def peak_after_shutting(plant, start_u: float, shut_at: float, d: float, lag: float, h: float) -> float:
    """max(T − 50) of one plant with u = start_u until shut_at, then u = 0 until T is back at 50 °C."""
    x, v, peak = (0.0, 0.0, 50.0), start_u, 0.0
    for k in range(int(10.0 / h)):
        target = start_u if k * h < shut_at - 1e-9 else 0.0
        *x, v = plant_step_lane(plant, *x, v, target, lag, math.inf, d, h)
        peak = max(peak, x[2] - 50.0)
        if x[2] < 50.0 and k * h > shut_at:
            break
    return peak


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.strip().splitlines()[0])
    parser.add_argument("--samples", type=int, default=2000)
    args = parser.parse_args()
    experiment = load_experiment(CONFIG)
    plants = scenario_draws(experiment.realism, experiment.reactor, experiment.initial_state, np.arange(args.samples))
    start = steady_start_output(plants.plant, 50.0, 0.0)
    print(f"{args.samples} plants of {CONFIG.name} (seed {experiment.realism.seed}), "
          f"valve lag {experiment.realism.lag} s")
    for d in (0.5, 1.0):
        for shut_at in SHUT_TIMES:
            peaks = [peak_after_shutting(plants.plant[i], float(start[i]), shut_at, d, experiment.realism.lag,
                                         experiment.h) for i in range(args.samples)]
            print(f"  d = {d} °C/s, valve commanded shut {shut_at:.2f} s after the step: M_peak p50 "
                  f"{np.percentile(peaks, 50):.3f} °C, p95 {np.percentile(peaks, 95):.3f} °C")


if __name__ == "__main__":
    main()
