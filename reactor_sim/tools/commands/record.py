"""
`reactor-sim record DIR [--topics ...] [--namespace NS] [--experiment FILE]`: the recorder, standalone.

Records until Ctrl-C or SIGTERM, then closes the bag (reactor_sim.tools.recorder).
"""
from __future__ import annotations

from reactor_control.loop.experiment import load_experiment
from reactor_sim.tools import arguments
from reactor_control.loop.interface import RECORDED_TOPICS


def add_arguments(parser) -> None:
    parser.add_argument("bag", metavar="DIR", help="new bag directory (never overwritten)")
    parser.add_argument("--topics", nargs="+", default=list(RECORDED_TOPICS), metavar="TOPIC",
                        help="topics relative to the namespace (default: %(default)s)")
    parser.add_argument("--namespace", default="", metavar="NS",
                        help="the experiment's namespace; /clock is read from NS/clock as the runner remaps it")
    parser.add_argument("--experiment", metavar="FILE", help="experiment file to store in the bag for analyze")


def main(args) -> int:
    arguments.namespace(args.namespace)
    if args.experiment:
        load_experiment(args.experiment)
    from reactor_sim.tools.recorder import run_standalone
    return run_standalone(args.bag, args.topics, args.namespace, args.experiment)
