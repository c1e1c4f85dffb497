"""
Monte Carlo against its bars (issue 22), every ratio measured in one run, with the load average.

1. `reactor-sim montecarlo config/realistic_tdof_npid_setpoint.yaml --samples 200`: the user's command as a new
   process, best wall time of 3 with a warm cache (after one that warms it), against the bar of 1 s;
2. the two-test study: `reactor-sim montecarlo config/realistic_tdof_npid_setpoint.yaml
   config/realistic_tdof_npid_disturbance.yaml --samples 10000 --seed 0` as a new process (in process on numba's
   threads: no --workers), its CPU time (user + system, start-up and summary included) against the CPU time of
   the compiled kernel alone inside that same process (simulate.closed_loop_lanes timed by a wrapper the process
   installs before it runs the command: both figures at the same moment of the machine's load), bar 1.5x; with
   --check the study is also run in this process and its percentiles must equal the command's;
3. with --dask, the old comparison: the same chunks in process and on an embedded Dask cluster of 1 and 2
   workers, plant-steps per second, identical figures checked.

The experiments have ±10 % on eight constants, sensor noise 0.05 °C and a valve lag of 0.5 s (4001 samples per
plant). On a machine shared with other work the ratios are what to read.

    python bench/bench_montecarlo.py [--samples 10000] [--check] [--command-only] [--dask [--dask-samples 2000]]
"""
from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from reactor_control.loop import montecarlo  # noqa: E402
from reactor_control.loop.experiment import load_experiment  # noqa: E402
from reactor_sim.tools.commands.montecarlo import strict_json  # noqa: E402
from reactor_sim.tools.dask_engine import Connection, InProcess, ProgressBar, engine  # noqa: E402
from reactor_sim.tools.study import DEFAULT_CHUNK, run_study  # noqa: E402

SETPOINT = ROOT / "config" / "realistic_tdof_npid_setpoint.yaml"
DISTURBANCE = ROOT / "config" / "realistic_tdof_npid_disturbance.yaml"
CLI = [sys.executable, "-m", "reactor_sim.tools.cli", "montecarlo"]
COMMAND_BAR_S = 1.0
STUDY_BAR = 1.5
SEED = 0
#: the command in a new process, its kernel calls timed (CPU) and the total printed last on stderr
TIMED_KERNEL = """
import sys, time
from reactor_control.loop import simulate
kernel, inside = simulate.closed_loop_lanes, [0.0]
def timed_kernel(*arrays):
    started = time.process_time()
    kernel(*arrays)
    inside[0] += time.process_time() - started
simulate.closed_loop_lanes = timed_kernel
from reactor_sim.tools.cli import main
code = main(sys.argv[1:])
print(f"kernel CPU {inside[0]!r}", file=sys.stderr)
sys.exit(code)
"""


def child_cpu() -> float:
    usage = resource.getrusage(resource.RUSAGE_CHILDREN)
    return usage.ru_utime + usage.ru_stime


def timed_command(command: list[str]) -> tuple[float, float, str, str]:
    """(wall s, CPU s, stdout, stderr) of a command run as a new process."""
    cpu, started = child_cpu(), time.perf_counter()
    run = subprocess.run(command, cwd=ROOT, check=True, capture_output=True, text=True)
    return time.perf_counter() - started, child_cpu() - cpu, run.stdout, run.stderr


def command_time(repeats: int = 3) -> tuple[float, float]:
    """Return the best (wall, CPU) of `reactor-sim montecarlo` of 200 plants over ``repeats`` warm runs."""
    command = CLI + [str(SETPOINT), "--samples", "200", "--quiet"]
    timed_command(command)
    return min(timed_command(command)[:2] for _ in range(repeats))


def study_ratio(samples: int, check: bool) -> bool:
    """
    Print the two-test study's CPU against its kernel's.

    With ``check``, also return whether its percentiles are those of the study run here.
    """
    arguments = [str(SETPOINT), str(DISTURBANCE), "--samples", str(samples), "--seed", str(SEED), "--quiet", "--json"]
    wall, cpu, stdout, stderr = timed_command([sys.executable, "-c", TIMED_KERNEL, "montecarlo", *arguments])
    kernel_cpu = float(stderr.strip().splitlines()[-1].split()[-1])
    steps = 2 * samples * (load_experiment(SETPOINT).steps + 1)
    print(f"two-test study, {samples} plants each ({steps:.3g} plant-steps), as a new process: {wall:.1f} s wall, "
          f"{cpu:.1f} s CPU, of which the kernel {kernel_cpu:.1f} s CPU ({kernel_cpu / steps * 1e9:.0f} ns per "
          f"plant-step)")
    print(f"  command CPU / kernel CPU: {cpu / kernel_cpu:.2f} (bar {STUDY_BAR})")
    if not check:
        return True
    experiments = [experiment.with_changes(realism=replace(experiment.realism, seed=SEED))
                   for experiment in map(load_experiment, (SETPOINT, DISTURBANCE))]
    summaries = [montecarlo.summarize(e, run_study(InProcess(), e, e.gains, e.controller_type, samples,
                                                   DEFAULT_CHUNK)) for e in experiments]
    same = all(report["metrics"] == strict_json(summary["metrics"], {})
               for report, summary in zip(json.loads(stdout), summaries))
    print(f"  the same percentiles as the study run in this process: {same}")
    return same


def dask_comparison(samples: int, chunk: int) -> bool:
    """In process against an embedded cluster of 1 and 2 workers, the same chunks; whether the figures agree."""
    experiment = load_experiment(SETPOINT)
    steps = samples * (experiment.steps + 1)
    gains, kind = experiment.gains, experiment.controller_type
    started = time.perf_counter()
    serial = montecarlo.merge([montecarlo.run_chunk(experiment, gains, kind, c)
                               for c in montecarlo.chunks_of(samples, chunk)])
    rates = {"in-process, no Dask": steps / (time.perf_counter() - started)}
    same = True
    for workers in (1, 2):
        with engine(Connection(workers=workers), in_process=False) as cluster:
            cluster.client.run(lambda: montecarlo.run_chunk(experiment, gains, kind, np.arange(4)) and None)
            started = time.perf_counter()
            study = run_study(cluster, experiment, gains, kind, samples, chunk,
                              progress=ProgressBar(f"Dask, {workers} worker(s)", "plants"))
            rates[f"Dask, {workers} worker{'s' if workers > 1 else ''}"] = steps / (time.perf_counter() - started)
        same &= all(np.array_equal(study.figures[k], serial.figures[k], equal_nan=True) for k in serial.figures)
    print(f"{samples} plants × {experiment.steps + 1} samples, chunks of {chunk} (identical figures in every "
          f"configuration: {same})")
    base = rates["in-process, no Dask"]
    for name, rate in rates.items():
        print(f"  {name:<20} {rate / 1e6:8.3f} M plant-steps/s   ({rate / base:.2f} × in-process)")
    return same


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.strip().splitlines()[0])
    parser.add_argument("--samples", type=int, default=10000, help="plants per test of the two-test study")
    parser.add_argument("--check", action="store_true", help="also run the study here and compare the percentiles")
    parser.add_argument("--command-only", action="store_true", help="only the 200-plant command")
    parser.add_argument("--dask", action="store_true", help="also in process against Dask clusters")
    parser.add_argument("--dask-samples", type=int, default=2000)
    parser.add_argument("--dask-chunk", type=int, default=500)
    args = parser.parse_args()
    print(f"{os.cpu_count()} cores, load average {os.getloadavg()[0]:.1f} at the start")
    wall, cpu = command_time()
    print(f"reactor-sim montecarlo {SETPOINT.name} --samples 200: {wall:.2f} s wall, {cpu:.2f} s CPU (best of 3, "
          f"warm cache): {wall / COMMAND_BAR_S:.2f} × the bar of {COMMAND_BAR_S:g} s")
    same = True
    if not args.command_only:
        same &= study_ratio(args.samples, args.check)
    if args.dask:
        same &= dask_comparison(args.dask_samples, args.dask_chunk)
    print(f"load average {os.getloadavg()[0]:.1f} at the end")
    return 0 if same else 1


if __name__ == "__main__":
    sys.exit(main())
