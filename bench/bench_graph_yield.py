"""
The yield experiments of issue 13 through the node graph in lockstep, each compared with its offline run.

All three at once, for their whole batch hour (72 001 samples each), each compared with its offline run sample by
sample:

    python bench/bench_graph_yield.py [--domain-id N]

Prints per run: the wall time, max |ΔT| and |Δu| against offline, C_B(t_f) through the graph, and the bar it
meets (optimal trajectory + TDOF-NPID >= 0.605; cascade and NMPC within 0.5 % of the jacket-limited optimum
0.608454). The suite runs the first 300 s of each (tests/test_graph_yield.py); this is the hour.
"""
from __future__ import annotations

import argparse
import csv
import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from reactor_control.loop.cascade_simulation import run_cascade  # noqa: E402
from reactor_control.loop.experiment import load_experiment  # noqa: E402
from reactor_control.loop.nmpc_simulation import run_nmpc  # noqa: E402
from reactor_control.loop.simulate import run_experiment  # noqa: E402

JACKET_OPTIMUM = 0.608454
RUNS = {"optimal_trajectory_kelvin": (run_experiment, 0.605),
        "cascade_kelvin": (run_cascade, (1 - 0.005) * JACKET_OPTIMUM),
        "nmpc_kelvin": (lambda e: run_nmpc(e)[0], (1 - 0.005) * JACKET_OPTIMUM)}


def read_csv(path: Path) -> dict:
    with open(path) as handle:
        rows = list(csv.DictReader(handle))
    return {key: np.array([float(row[key]) for row in rows]) for key in rows[0]}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.strip().splitlines()[0])
    parser.add_argument("--domain-id", type=int, default=31)
    args = parser.parse_args()
    env = dict(os.environ, ROS_DOMAIN_ID=str(args.domain_id),
               ROS_AUTOMATIC_DISCOVERY_RANGE=os.environ.get("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST"))
    out = Path(tempfile.mkdtemp(prefix="bench_graph_yield_"))
    started = time.monotonic()
    processes = {name: subprocess.Popen([sys.executable, "-m", "reactor_sim.tools.cli", "run",
                                         str(ROOT / "config" / f"{name}.yaml"), "--mode", "lockstep",
                                         "--namespace", f"bench_{name}", "--csv", str(out / f"{name}.csv")],
                                        env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True,
                                        start_new_session=True)
                 for name in RUNS}
    failed = False
    try:
        for name, process in processes.items():
            _, err = process.communicate()
            wall = time.monotonic() - started
            if process.returncode != 0:
                print(f"{name}: run failed (exit {process.returncode}): {err.strip()[-500:]}")
                failed = True
                continue
            simulate, bar = RUNS[name]
            offline = simulate(load_experiment(ROOT / "config" / f"{name}.yaml"))
            graph = read_csv(out / f"{name}.csv")
            c_b = graph["C_B"][-1]
            print(f"{name}: {len(graph['T'])} samples, done after {wall:.0f} s wall; max |ΔT| "
                  f"{np.max(np.abs(graph['T'] - offline.y)):.2e} °C, "
                  f"max |Δu| {np.max(np.abs(graph['u'] - offline.u)):.2e};"
                  f" C_B(t_f) {c_b:.6f} (offline {offline.x[-1, 1]:.6f}; bar {bar:.6f}: "
                  f"{'met' if c_b >= bar else 'NOT met'})")
            failed |= not c_b >= bar
    finally:
        for process in processes.values():
            if process.poll() is None:
                os.killpg(process.pid, signal.SIGINT)
                process.wait()
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
