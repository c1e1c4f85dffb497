"""
`reactor-sim`: one command-line entry point for people without the ros2 CLI.

Each subcommand lives in its own module, which provides ``add_arguments(parser)`` and ``main(args) -> int``;
SUBCOMMANDS maps the subcommand name to that module. Errors the user can fix (a bad file, a missing
bag) print one line to stderr and exit 2.
"""
from __future__ import annotations

import argparse
import importlib
import sys

from reactor_sim.errors import UserError, one_line

SUBCOMMANDS = {
    "simulate": ("reactor_sim.tools.commands.simulate", "simulate an experiment file offline"),
    "reproduce": ("reactor_sim.tools.commands.reproduce",
                  "run the thesis experiments, print Tables 5.4/5.5, write Figures 5.7/5.8"),
    "run": ("reactor_sim.tools.commands.run", "run an experiment through the ROS 2 node graph (lockstep or real time)"),
    "fleet": ("reactor_sim.tools.commands.fleet", "run several experiments through the node graph at once, "
              "each loop in its namespace (a discovery server when many)"),
    "record": ("reactor_sim.tools.commands.record", "record the experiment's topics to a rosbag2 bag (MCAP)"),
    "replay": ("reactor_sim.tools.commands.replay", "publish a bag's topics with their recorded timing"),
    "analyze": ("reactor_sim.tools.commands.analyze", "metrics and comparison plot of recorded bags"),
    "tune": ("reactor_sim.tools.commands.tune", "tune NPID / TDOF-NPID gains by PSO on the model"),
    "autotune": ("reactor_sim.tools.commands.autotune", "relay test on the model, PID gains by Tyreus-Luyben"),
    "lab-tune": ("reactor_sim.tools.commands.lab_tune", "relay or PSO tuning on the Temperature Control Lab's "
                 "emulator (an experiment with a tclab section)"),
    "optimize": ("reactor_sim.tools.commands.optimize", "yield-optimal temperature and u of the batch (CasADi, IPOPT)"),
    "montecarlo": ("reactor_sim.tools.commands.montecarlo", "an experiment over N sampled plants (noise, valve, "
                   "model uncertainty) in process or on Dask: percentiles, every run, plots"),
}


def build_parser(command: str | None = None) -> argparse.ArgumentParser:
    """Return the parser; only the chosen subcommand's module is imported (the others may need ROS)."""
    parser = argparse.ArgumentParser(prog="reactor-sim", description=__doc__.strip().splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for name, (module_name, help_text) in SUBCOMMANDS.items():
        command_parser = sub.add_parser(name, help=help_text, description=help_text)
        if name == command:
            module = importlib.import_module(module_name)
            module.add_arguments(command_parser)
            command_parser.set_defaults(handler=module.main)
    return parser


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    command = next((a for a in argv if not a.startswith("-")), None)
    args = build_parser(command).parse_args(argv)
    try:
        return int(args.handler(args) or 0)
    except (UserError, ValueError, FileNotFoundError) as error:
        print(f"reactor-sim {args.command}: error: {one_line(error)}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"reactor-sim {args.command}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
