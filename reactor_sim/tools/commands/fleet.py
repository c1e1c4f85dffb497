"""
`reactor-sim fleet A.yaml B.yaml ...`.

Several experiments through the node graph at once, each loop in its namespace on one ROS domain (issue 19).

Each loop is one `reactor-sim run` of its own (reactor_sim.tools.fleet starts them together and collects what each
reports); so every loop is checked, started, stopped and reported as a single run is. Discovery: a fleet too large
for simple discovery on LOCALHOST (its participants with those already on the host above its limit of 32
participant ids, reactor_sim.tools.discovery_server) gets a Fast DDS discovery server of its own on loopback,
given to every node as ROS_DISCOVERY_SERVER; the environment's ROS_DISCOVERY_SERVER is used if set. Exit 0 when
every loop ended with 0, else the largest exit code of a loop; each loop's line says what it ended with.
"""
from __future__ import annotations

import json
import sys
from pathlib import Path

from reactor_control.loop import interface
from reactor_control.loop.experiment import load_experiment
from reactor_sim.tools import arguments, discovery_server, fleet


def add_arguments(parser) -> None:
    parser.add_argument("experiments", nargs="+", metavar="EXPERIMENT", help="experiment YAML files, one loop each")
    parser.add_argument("--copies", type=int, default=1, metavar="N",
                        help="run each experiment N times, in namespaces NS_1 .. NS_N (default 1: in its namespace)")
    parser.add_argument("--mode", choices=interface.MODES,
                        help="lockstep or realtime for every loop (default: each file's graph.mode)")
    parser.add_argument("--domain-id", type=int, metavar="N", help="ROS_DOMAIN_ID of the fleet (default: the "
                                                                   "environment's)")
    parser.add_argument("--out", metavar="DIR", help="write each loop's metrics (NS.json) and samples (NS.csv) "
                                                     "into the existing directory DIR")
    parser.add_argument("--discovery-server", choices=discovery_server.CHOICES, default="auto",
                        help="auto: the environment's ROS_DISCOVERY_SERVER if set, else a discovery server of the "
                             "fleet's own when its participants would pass simple discovery's limit; always: a "
                             "server of the fleet's own; never: simple discovery (default: auto)")
    parser.add_argument("--json", action="store_true", help="print one JSON object: each loop's report by namespace")


def main(args) -> int:
    arguments.domain_id(args.domain_id)
    if args.copies < 1:
        raise ValueError(f"--copies {args.copies}: expected a number of loops >= 1")
    if args.out is not None and not Path(args.out).is_dir():
        raise ValueError(f"--out {args.out}: no such directory")
    experiments = [(path, load_experiment(path)) for path in args.experiments]
    loops = fleet.plan(experiments, args.copies)
    if args.out is not None:
        taken = [name for name in (f"{loop.namespace}.{suffix}" for loop in loops for suffix in ("json", "csv"))
                 if (Path(args.out) / name).exists()]
        if taken:
            raise ValueError(f"--out {args.out}: {', '.join(taken[:3])} exist already; not overwriting them")
    results = fleet.run_fleet(loops, mode=args.mode, domain_id=args.domain_id, out=args.out,
                              discovery=args.discovery_server)
    if args.json:
        print(json.dumps({result.loop.namespace: result.report for result in results}))
    for result in results:
        print(f"reactor-sim fleet: {result.summary()}", file=sys.stderr if args.json else sys.stdout)
    return max((result.code for result in results), default=0)
