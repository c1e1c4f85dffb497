"""
Many loops at once on one host and one domain, beside CPU-burning processes (issue 19).

Every run must complete and equal its offline trajectory.

    /work/bin/isolated python bench/bench_fleet.py --loops 16 --burners 2                # reactor-sim fleet --copies 16
    /work/bin/isolated python bench/bench_fleet.py --loops 10 --burners 2 --independent  # ten `reactor-sim run` at once

--independent starts N separate `reactor-sim run EXPERIMENT --namespace ns_i` processes at the same moment (no fleet,
each choosing its discovery alone: simple discovery, and once more through a server of its own if its loop hits
the participant limit); otherwise one `reactor-sim fleet EXPERIMENT --copies N`. Prints each loop's exit code,
max |ΔT| and |Δu| against the offline run, the wall time, the load average; exit 1 unless every loop is exact.
"""
from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from reactor_control.loop.experiment import load_experiment  # noqa: E402
from reactor_control.loop.simulate import run_experiment  # noqa: E402
from reactor_sim.tools.child_process import launcher  # noqa: E402
from tests.rosgraph import read_csv  # noqa: E402

BURNER = "while True: pass"


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.strip().splitlines()[0])
    parser.add_argument("--experiment", default=str(ROOT / "config" / "pid_setpoint.yaml"))
    parser.add_argument("--loops", type=int, default=16)
    parser.add_argument("--burners", type=int, default=2)
    parser.add_argument("--independent", action="store_true", help="N `reactor-sim run` processes, not one fleet")
    parser.add_argument("--domain-id", type=int, default=int(os.environ.get("ROS_DOMAIN_ID") or 47))
    parser.add_argument("--timeout", type=float, default=1800.0)
    args = parser.parse_args()

    experiment = load_experiment(args.experiment)
    offline = run_experiment(experiment)
    env = dict(os.environ, ROS_DOMAIN_ID=str(args.domain_id), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    env.pop("ROS_DISCOVERY_SERVER", None)
    cli = [sys.executable, "-m", "reactor_sim.tools.cli"]
    namespaces = [f"{experiment.namespace or experiment.name}_{i}" for i in range(1, args.loops + 1)]
    burners = [subprocess.Popen(launcher([sys.executable, "-c", BURNER])) for _ in range(args.burners)]  # die with us
    out = Path(tempfile.mkdtemp(prefix="bench_fleet-"))
    started = time.monotonic()
    try:
        if args.independent:
            runs = [subprocess.Popen(launcher([*cli, "run", args.experiment, "--namespace", ns, "--json", "--csv",
                                               str(out / f"{ns}.csv")]),
                                     env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
                    for ns in namespaces]
        else:
            command = [*cli, "fleet", args.experiment, "--copies", str(args.loops), "--out", str(out)]
            runs = [subprocess.Popen(launcher(command), env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                                     text=True)]
        outputs = [run.communicate(timeout=args.timeout)[0] for run in runs]
        codes = [run.returncode for run in runs]
        wall = time.monotonic() - started
        load = os.getloadavg()
    finally:
        for burner in burners:
            burner.kill()
            burner.wait()
    exact = 0
    for i, ns in enumerate(namespaces):
        csv = out / f"{ns}.csv"
        code = codes[i] if args.independent else codes[0]
        if not csv.is_file():
            print(f"/{ns}: exit {code}, no CSV")
            continue
        graph = read_csv(csv)
        d_t = float(np.max(np.abs(graph["T"] - offline.y)))
        d_u = float(np.max(np.abs(graph["u"] - offline.u)))
        ok = len(graph["T"]) == len(offline.t) and d_t <= 1e-9 and d_u <= 1e-9
        exact += ok
        print(f"/{ns}: exit {code}, max|dT| {d_t:.3g}, max|du| {d_u:.3g}{'' if ok else '  NOT EXACT'}")
    retried = sum("starting the loop again through a discovery server" in output for output in outputs)
    print(f"{exact}/{args.loops} loops complete and = offline; {'independent runs' if args.independent else 'fleet'}, "
          f"{args.burners} burners, wall {wall:.1f} s, load average {load[0]:.1f} {load[1]:.1f} {load[2]:.1f}"
          + (f", {retried} run(s) restarted through a discovery server of their own" if args.independent else ""))
    if exact < args.loops:
        for output in outputs:
            print("\n".join(line for line in output.splitlines()
                            if any(word in line for word in ("error", "warning", "exit")))[:3000])
    return 0 if exact == args.loops and all(code == 0 for code in codes) else 1


if __name__ == "__main__":
    sys.exit(main())
