"""
Monte Carlo throughput (plant-steps/s) on the Dask engine with 1 and 2 workers, against no Dask at all.

In one run, against the same chunks simulated in this process with no Dask at all (the strongest honest alternative: no
scheduling, no pickling), and optionally the wall time of the README's 10 000-plant study; first, the wall and CPU time
of the user's command `reactor-sim montecarlo` of 200 plants (in process, no Dask: issue 22's bar is 1 s), with the load
average.

The study is config/realistic_tdof_npid_setpoint.yaml (±10 % on eight constants, sensor noise 0.05 °C, valve
lag 0.5 s; 4001 samples per plant). Every configuration runs the same plants in the same chunks, and the
numbers must be identical (checked). On a machine shared with other work the ratios are what to read.

    python bench/bench_montecarlo.py [--samples 2000] [--chunk 500] [--full-study] [--command-only]
"""
from __future__ import annotations

import argparse
import os
import resource
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from reactor_control.loop import montecarlo  # noqa: E402
from reactor_control.loop.experiment import load_experiment  # noqa: E402
from reactor_sim.tools.dask_engine import Connection, ProgressBar, engine  # noqa: E402
from reactor_sim.tools.study import run_study  # noqa: E402

EXPERIMENT = ROOT / "config" / "realistic_tdof_npid_setpoint.yaml"
COMMAND = [sys.executable, "-m", "reactor_sim.tools.cli", "montecarlo", str(EXPERIMENT), "--samples", "200", "--quiet"]


def command_time(repeats: int = 3) -> tuple[float, float]:
    """
    Return the best wall time of `reactor-sim montecarlo` of 200 plants, and that run's CPU time.

    The best over ``repeats`` runs (after one that warms the numba cache); the CPU time of that run is user + system of
    the child.
    """
    subprocess.run(COMMAND, cwd=ROOT, check=True, capture_output=True)
    best = (float("inf"), float("inf"))
    for _ in range(repeats):
        before = resource.getrusage(resource.RUSAGE_CHILDREN)
        started = time.perf_counter()
        subprocess.run(COMMAND, cwd=ROOT, check=True, capture_output=True)
        wall = time.perf_counter() - started
        after = resource.getrusage(resource.RUSAGE_CHILDREN)
        best = min(best, (wall, after.ru_utime - before.ru_utime + after.ru_stime - before.ru_stime))
    return best


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.strip().splitlines()[0])
    parser.add_argument("--samples", type=int, default=2000)
    parser.add_argument("--chunk", type=int, default=500)
    parser.add_argument("--full-study", action="store_true", help="also time the 10 000-plant study on 2 workers "
                        "(setpoint and disturbance tests, the thesis gains)")
    parser.add_argument("--command-only", action="store_true", help="only the 200-plant command")
    args = parser.parse_args()
    load = os.getloadavg()
    wall, cpu = command_time()
    print(f"reactor-sim montecarlo {EXPERIMENT.name} --samples 200: {wall:.2f} s wall, {cpu:.2f} s CPU (best of 3, "
          f"warm cache; bar 1 s), load average {load[0]:.1f} → {os.getloadavg()[0]:.1f}")
    if args.command_only:
        return 0
    experiment = load_experiment(EXPERIMENT)
    steps = args.samples * (experiment.steps + 1)
    gains, kind = experiment.gains, experiment.controller_type

    montecarlo.run_chunk(experiment, gains, kind, np.arange(4))      # imports and first-call costs out of the way
    started = time.perf_counter()
    serial = montecarlo.merge([montecarlo.run_chunk(experiment, gains, kind, c)
                               for c in montecarlo.chunks_of(args.samples, args.chunk)])
    rates = {"in-process, no Dask": steps / (time.perf_counter() - started)}
    for workers in (1, 2):
        with engine(Connection(workers=workers), in_process=False) as cluster:
            cluster.client.run(lambda: montecarlo.run_chunk(experiment, gains, kind, np.arange(4)) and None)
            started = time.perf_counter()
            study = run_study(cluster, experiment, gains, kind, args.samples, args.chunk,
                              progress=ProgressBar(f"Dask, {workers} worker(s)", "plants"))
            rates[f"Dask, {workers} worker{'s' if workers > 1 else ''}"] = steps / (time.perf_counter() - started)
        assert all(np.array_equal(study.figures[k], serial.figures[k], equal_nan=True) for k in serial.figures)
    print(f"{args.samples} plants × {experiment.steps + 1} samples, chunks of {args.chunk} "
          f"(identical figures in every configuration)")
    base = rates["in-process, no Dask"]
    for name, rate in rates.items():
        print(f"  {name:<20} {rate / 1e6:8.3f} M plant-steps/s   ({rate / base:.2f} × in-process)")
    print(f"  2 workers / 1 worker: {rates['Dask, 2 workers'] / rates['Dask, 1 worker']:.2f}")
    if args.full_study:
        disturbance = load_experiment(ROOT / "config" / "realistic_tdof_npid_disturbance.yaml")
        with engine(Connection(workers=2), in_process=False) as cluster:
            started = time.perf_counter()
            for study_experiment in (experiment, disturbance):
                run_study(cluster, study_experiment, study_experiment.gains, study_experiment.controller_type,
                          10000, args.chunk)
            wall = time.perf_counter() - started
        print(f"10 000-plant study (setpoint + disturbance tests, 2 × 10 000 × 4001 plant-steps) on 2 workers: "
              f"{wall:.1f} s wall, {2e4 * 4001 / wall / 1e6:.3f} M plant-steps/s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
