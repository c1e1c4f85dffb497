"""
The thesis' PSO run end to end: compiled closed loop on one and two cores against three baselines, one run.

The thesis' setup (Table 5.2): TDOF-NPID, swarm 40, 30 swarm evaluations, Table 5.2 bounds, each cost one
4000-step simulation of the setpoint test (its stated objective, IAE); the Objective also simulates the
file's own gains once (its scale). Every variant runs the whole PSO (same seed) and is timed from the
Objective's construction to the result, overheads included (profile sampling, law rows, metrics, the PSO
itself); the figure is wall time per particle-step (one controller update and one RK4 step of one lane):

1. compiled (reactor_control.loop.simulate.closed_loop_lanes) with numba on 1 thread, then on 2 threads;
2. the compiled limit: a plain scalar loop (bench/baselines.py float_loop) compiled by numba, one particle per
   call, 1 thread: what the kernel's lanes, rows and instruments cost against it is the code's own overhead,
   measured under the same machine load;
3. numpy batch: the numpy-broadcast batch loop the package had before (a faithful copy in bench/baselines.py);
4. plain Python floats: float_loop itself, for one particle at a time in Python floats.

The compiled variants (under a second each) run the whole PSO ``--repeat`` times, interleaved, and print
the median and the range; the baselines run once. Each line also prints the process CPU time of the run: on a machine
shared with other work, wall time above CPU time (or, for 2 threads, CPU time below twice the wall time) is time the run
waited for a core. Last, 1-thread
runs time the kernel calls apart (CPU time, the median of ``--repeat`` runs): their share bounds the two-core
speed-up (Amdahl) whatever the load.

All five must find the same best position, and the same best cost at every iteration to 1e-12 relative
(exit code 1 otherwise; the trajectories are identical, the IAE sums differ in the last bits with the
memory layout of the trajectories). Compiling (or loading
the compiled code from the cache) happens before the timing and is printed apart.

Then the user's command (issue 22): `reactor-sim tune` with the thesis budget (swarm 40 × 30, its defaults:
TDOF-NPID with σ on the thesis' setpoint and disturbance tests) as a new process, start-up, loading the
compiled code and its report included, against the compiled limit of the same PSO (the same objective, bounds
and seed, every cost from the scalar loop, 1 thread) timed in this process; ``--repeat`` of each, interleaved,
medians, and their ratio (bar 1.5x). ``--command-only`` runs this part alone.

    python bench/bench_pso.py [--seed 0] [--skip-python] [--command-only]
    python bench/bench_pso.py --regenerate   # the full tuning run that produced config/tuned_tdof_npid.params.yaml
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

from bench.baselines import compiled_float_run, numpy_batch_run, python_float_run  # noqa: E402
from reactor_control.tuning.objective import Objective  # noqa: E402
from reactor_control.tuning.pso import PSOSettings, minimize  # noqa: E402
from reactor_sim import jit  # noqa: E402
from reactor_control.loop import simulate  # noqa: E402
from reactor_control.loop.experiment import load_experiment  # noqa: E402
from reactor_sim.plant import metrics  # noqa: E402
from reactor_sim.plant.model import steady_input  # noqa: E402
from reactor_control.loop.simulate import load_compiled  # noqa: E402
from reactor_sim.tools.cli import build_parser  # noqa: E402
from reactor_sim.tools.commands import tune  # noqa: E402
from reactor_sim.tools.progress import Progress  # noqa: E402

REGENERATE = ["reactor-sim", "tune", "--controller", "tdof_npid", "--tune-sigma", "--upper", "5", "20", "2", "1",
              "1", "--seed", "1", "--params-out", "config/tuned_tdof_npid.params.yaml"]
CONTROLLER = "tdof_npid"
REPEATED = ("compiled", "limit")   # under a second each: run --repeat times (the baselines take 10 s, once)
#: the user's command: `reactor-sim tune` with its defaults, the thesis budget
TUNE_COMMAND = [sys.executable, "-m", "reactor_sim.tools.cli", "tune", "--quiet"]
COMMAND_BAR = 1.5


def baseline_cost(objective: Objective, run):
    """Return the Objective's J without penalties (Σ over its experiments of IAEU / the file's) from a baseline."""
    terms = [(experiment, samples.t, samples.ys, float(steady_input(samples.ys[-1], experiment.reactor)), scale)
             for experiment, samples, scale in zip(objective.experiments, objective.samples, objective.reference_iaeu)]

    def cost(term, y, u, diverged):
        _, t, ys, u0, scale = term
        value = metrics.iaeu(t, ys, y, u, u0, objective.w) / scale
        return np.where(diverged | ~np.isfinite(value), np.inf, value)

    if run == "numpy":
        return lambda positions: sum(cost(term, *numpy_batch_run(term[0], objective.gains(positions), CONTROLLER))
                                     for term in terms)
    one_particle = python_float_run if run == "python" else compiled_float_run
    return lambda positions: np.array([sum(float(cost(term, *one_particle(term[0], objective.gains_dict(row),
                                                                          CONTROLLER))) for term in terms)
                                       for row in positions])


def timed_pso(experiment, settings, seed, run: str):
    """Objective + PSO of the thesis setup through `run`; (result, wall s, CPU s, lane-steps simulated)."""
    started, cpu_started = time.perf_counter(), time.process_time()
    objective = Objective([experiment], CONTROLLER)
    lower, upper = objective.default_bounds()
    cost = objective if run == "compiled" else baseline_cost(objective, run)
    result = minimize(cost, lower, upper, settings, seed=seed)
    elapsed, cpu = time.perf_counter() - started, time.process_time() - cpu_started
    lane_steps = (settings.swarm_size * settings.iterations + 1) * experiment.steps
    return result, elapsed, cpu, lane_steps


def kernel_share(experiment, settings, seed) -> float:
    """Return the share of a 1-thread compiled PSO's CPU time spent inside the parallel kernel (the rest is serial)."""
    kernel, inside = simulate.closed_loop_lanes, [0.0]

    def timed_kernel(*arrays):
        started = time.process_time()
        kernel(*arrays)
        inside[0] += time.process_time() - started

    jit.set_threads(1)
    simulate.closed_loop_lanes = timed_kernel
    try:
        _, _, cpu, _ = timed_pso(experiment, settings, seed, "compiled")
    finally:
        simulate.closed_loop_lanes = kernel
    return inside[0] / cpu


def command_limit(seed_args: list[str]):
    """
    Time the compiled limit of `reactor-sim tune`'s PSO: (wall s, CPU s, lane-steps).

    Its objective, bounds, settings and seed (its own argument parser and defaults), every cost from the scalar loop.
    """
    args = build_parser("tune").parse_args(["tune", *seed_args])
    tune.resolve_defaults(args)
    lower, upper = tune._bounds(args)
    settings = PSOSettings(swarm_size=args.swarm, iterations=args.iterations)
    started, cpu = time.perf_counter(), time.process_time()
    objective = Objective([load_experiment(path) for path in tune.thesis_experiment_paths(args.controller)],
                          args.controller, w=args.w, tune_sigma=args.tune_sigma, sigma=args.sigma)
    minimize(baseline_cost(objective, "limit"), lower, upper, settings, seed=args.seed)
    lane_steps = (settings.swarm_size * settings.iterations + 1) * sum(e.steps for e in objective.experiments)
    return time.perf_counter() - started, time.process_time() - cpu, lane_steps


def command_ratio(repeat: int) -> None:
    """`reactor-sim tune` as a new process against its compiled limit, interleaved, ``repeat`` times each."""
    jit.set_threads(1)
    command_limit(["--swarm", "2", "--iterations", "1"])         # the scalar loop compiled or loaded first
    subprocess.run(TUNE_COMMAND + ["--swarm", "2", "--iterations", "1"], cwd=ROOT, check=True, capture_output=True)
    commands, limits = [], []
    for _ in range(repeat):
        cpu = children_cpu()
        started = time.perf_counter()
        subprocess.run(TUNE_COMMAND, cwd=ROOT, check=True, capture_output=True)
        commands.append((time.perf_counter() - started, children_cpu() - cpu))
        limit, limit_cpu, lane_steps = command_limit([])
        limits.append((limit, limit_cpu))
    jit.set_threads(jit.numba.config.NUMBA_NUM_THREADS)
    wall, cpu = (float(np.median(column)) for column in zip(*commands))
    limit, limit_cpu = (float(np.median(column)) for column in zip(*limits))
    print(f"`reactor-sim tune` (thesis budget, {lane_steps} particle-steps) as a new process: {wall:.2f} s wall "
          f"(CPU {cpu:.2f} s; {min(w for w, _ in commands):.2f}-{max(w for w, _ in commands):.2f} s), its compiled "
          f"limit {limit:.2f} s (CPU {limit_cpu:.2f} s; {min(w for w, _ in limits):.2f}-{max(w for w, _ in limits):.2f}"
          f" s); medians of {repeat}")
    print(f"  command / compiled limit: {wall / limit:.2f}x wall (bar {COMMAND_BAR}x), {cpu / limit_cpu:.2f}x CPU "
          f"(the command on {jit.numba.config.NUMBA_NUM_THREADS} threads, the limit on 1: under load the wall ratio "
          f"waits for cores)")


def children_cpu() -> float:
    usage = resource.getrusage(resource.RUSAGE_CHILDREN)
    return usage.ru_utime + usage.ru_stime


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--repeat", type=int, default=7,
                        help="whole PSO runs of each compiled variant, interleaved; the median is reported")
    parser.add_argument("--skip-python", action="store_true", help="leave out the plain-Python baseline (~30 s)")
    parser.add_argument("--command-only", action="store_true", help="only `reactor-sim tune` against its limit")
    parser.add_argument("--regenerate", action="store_true",
                        help="run the full tuning that produced the shipped gains, then exit")
    args = parser.parse_args()
    if args.regenerate:
        print(" ".join(REGENERATE))
        return subprocess.call(REGENERATE, cwd=ROOT)

    if args.command_only:
        print(f"{os.cpu_count()} cores, load average {os.getloadavg()[0]:.1f}")
        command_ratio(args.repeat)
        print(f"load average {os.getloadavg()[0]:.1f} at the end")
        return 0
    experiment = load_experiment(ROOT / "config" / "tdof_npid_setpoint.yaml")
    settings = PSOSettings()
    print(f"thesis PSO setup: TDOF-NPID, swarm {settings.swarm_size} x {settings.iterations} swarm evaluations "
          f"(+1 reference run) x {experiment.steps} steps x 1 experiment ({experiment.name}, IAE); "
          f"{os.cpu_count()} cores, load average {os.getloadavg()[0]:.1f}")
    started = time.perf_counter()
    load_compiled()
    compiled_float_run(experiment, experiment.gains.as_dict(), CONTROLLER)
    print(f"compiled code loaded/compiled in {time.perf_counter() - started:.2f} s (cache {jit.CACHE_DIR}), "
          f"threading layer {jit.numba.threading_layer()}")

    runs = [("compiled, 1 thread", "compiled", 1), ("compiled, 2 threads", "compiled", 2),
            ("compiled limit (scalar loop, one particle a call)", "limit", 1),
            ("numpy batch (main's path, bench/baselines.py)", "numpy", 1)]
    if not args.skip_python:
        runs.append(("plain Python floats, one particle at a time", "python", 1))
    timings = {label: [] for label, _, _ in runs}
    results = {}
    repetitions = Progress("bench_pso", args.repeat, "repetitions")
    for repetition in range(args.repeat):
        for label, run, threads in runs:
            if repetition and run not in REPEATED:
                continue
            jit.set_threads(threads)
            result, elapsed, cpu, lane_steps = timed_pso(experiment, settings, args.seed, run)
            timings[label].append((elapsed, cpu))
            results[label] = result
        repetitions.update(repetition + 1)
    repetitions.finish()
    measured = {}
    for label, times in timings.items():
        elapsed, cpu = (float(np.median(column)) for column in zip(*times))
        measured[label] = (results[label], elapsed)
        spread = (f"median of {len(times)} runs, {min(t for t, _ in times):.3f}-{max(t for t, _ in times):.3f} s"
                  if len(times) > 1 else "1 run")
        print(f"{label:50s} {elapsed:8.3f} s {elapsed / lane_steps * 1e9:8.1f} ns per particle-step (CPU "
              f"{cpu:7.3f} s, {cpu / lane_steps * 1e9:7.1f} ns)  best J {results[label].best_cost:.10g}  ({spread})",
              flush=True)
    share = float(np.median([kernel_share(experiment, settings, args.seed) for _ in range(args.repeat)]))
    jit.set_threads(jit.numba.config.NUMBA_NUM_THREADS)

    one, two = measured["compiled, 1 thread"][1], measured["compiled, 2 threads"][1]
    reference = measured["compiled, 1 thread"][0]
    same = all(np.array_equal(result.best_position, reference.best_position)
               and np.allclose(result.best_cost_history, reference.best_cost_history, rtol=1e-12, atol=0.0)
               for result, _ in measured.values())
    print(f"particle-steps per run: {lane_steps} ({settings.swarm_size * settings.iterations + 1} lanes x "
          f"{experiment.steps} steps)")
    print(f"two-thread speed-up of the compiled PSO: {one / two:.2f}x; the parallel kernel is {100 * share:.1f} % of "
          f"the 1-thread PSO's CPU time (the rest serial), so 2 free cores give at most {1 / (1 - share / 2):.2f}x")
    limit = measured["compiled limit (scalar loop, one particle a call)"][1]
    print(f"compiled 1 thread against the compiled limit: {one / limit:.2f}x its time")
    for label in list(measured)[3:]:
        elapsed = measured[label][1]
        print(f"compiled 1 thread vs {label}: {elapsed / one:.1f}x   (2 threads: {elapsed / two:.1f}x)")
    print(f"same best position, and best cost at every iteration to 1e-12, in all runs: {same}")
    command_ratio(args.repeat)
    print(f"load average {os.getloadavg()[0]:.1f} at the end")
    return 0 if same else 1


if __name__ == "__main__":
    sys.exit(main())
