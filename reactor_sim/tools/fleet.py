"""
A fleet: several loops through the node graph at once on one host and domain, each in its namespace (issue 19).

Each loop is a `reactor-sim run` process of its own (the single-run engine: checks, readiness, collection, stop,
exit codes), started together; the fleet chooses the discovery (discovery_server: its own server when the
fleet would pass simple discovery's participant limit), stops every loop on Ctrl-C or SIGTERM and collects each
one's exit code, JSON report and last error line.
"""
from __future__ import annotations

import json
import os
import signal
import sys
import time
from dataclasses import dataclass
from pathlib import Path

from reactor_control.loop.experiment import Experiment
from reactor_control.loop.ros_names import namespace_error
from reactor_sim.tools import arguments, discovery_server
from reactor_sim.tools.processes import NodeProcess, graph_environment, stop_processes

#: a loop's `reactor-sim run` gets this long to stop on SIGINT (it stops its nodes first)
LOOP_STOP_GRACE_S = 20.0
EXIT_INTERRUPTED = 130


@dataclass
class Loop:
    """One loop of the fleet: its experiment file and namespace."""

    path: str
    experiment: Experiment
    namespace: str


@dataclass
class LoopResult:
    loop: Loop
    code: int
    report: dict | None
    output: str

    def summary(self) -> str:
        """One line: the namespace, the exit code and the IAE, or the loop's last error line."""
        text = f"/{self.loop.namespace} ({Path(self.loop.path).name}): exit {self.code}"
        errors = [line for line in self.output.splitlines() if "error:" in line]
        if self.report is not None:
            iae = self.report.get("metrics", {}).get("IAE")
            text += f", IAE {iae:.6g}" if isinstance(iae, float) else ""
            text += ", complete" if self.report.get("complete") else ", incomplete"
        if self.code != 0 and errors:
            text += f": {errors[0].split('error:', 1)[1].strip()}"
        return text


def plan(experiments: list[tuple[str, Experiment]], copies: int = 1) -> list[Loop]:
    """
    Return the loops: each experiment ``copies`` times (namespaces NS_1 .. NS_N when copies > 1).

    Two loops in one namespace are refused (ValueError, one line).
    """
    loops = []
    for path, experiment in experiments:
        namespace = experiment.namespace or experiment.name
        names = [namespace] if copies == 1 else [f"{namespace}_{i}" for i in range(1, copies + 1)]
        for name in names:
            why = namespace_error(name)
            if why:
                raise ValueError(f"{path}: namespace {name!r} of a fleet loop: {why}")
            loops.append(Loop(path=str(path), experiment=experiment, namespace=name))
    seen = {}
    for loop in loops:
        if loop.namespace in seen:
            raise ValueError(f"{loop.path} and {seen[loop.namespace]}: both run in namespace /{loop.namespace}; "
                             f"give each loop its own (graph.namespace, or --copies)")
        seen[loop.namespace] = loop.path
    return loops


def needs_server(loops: list[Loop], domain_id: int) -> bool:
    """Whether the fleet's participants, with those already on the host's domain, pass simple discovery's limit."""
    present = len(discovery_server.participant_ids(domain_id))
    return present + discovery_server.LOOP_PARTICIPANTS * len(loops) > discovery_server.SIMPLE_LOCALHOST_SLOTS


def loop_command(loop: Loop, mode: str | None, domain_id: int | None, out: str | None) -> list[str]:
    command = [sys.executable, "-m", "reactor_sim.tools.cli", "run", loop.path, "--namespace", loop.namespace,
               "--json"]
    if mode:
        command += ["--mode", mode]
    if domain_id is not None:
        command += ["--domain-id", str(domain_id)]
    if out is not None:
        command += ["--csv", str(Path(out) / f"{loop.namespace}.csv")]
    return command


def report_of(output: str) -> dict | None:
    """Return the JSON report a `reactor-sim run --json` printed (its last line that is a JSON object)."""
    for line in reversed(output.splitlines()):
        if line.startswith("{"):
            try:
                return json.loads(line)
            except ValueError:
                return None
    return None


def run_fleet(loops: list[Loop], mode: str | None = None, domain_id: int | None = None, out: str | None = None,
              discovery: str = "auto") -> list[LoopResult]:
    """Run every loop at once and wait for all; each loop's result, in the order of ``loops``."""
    domain = domain_id if domain_id is not None else int(os.environ.get("ROS_DOMAIN_ID") or 0)
    env = graph_environment(domain_id)
    user_server = env.get("ROS_DISCOVERY_SERVER")
    own = discovery == "always" or (discovery == "auto" and not user_server and needs_server(loops, domain))
    server = discovery_server.DiscoveryServer().start() if own else None
    if server is not None:
        env["ROS_DISCOVERY_SERVER"] = server.address
        print(f"reactor-sim fleet: {len(loops)} loops through the discovery server {server.address} "
              f"(ROS_DISCOVERY_SERVER={server.address}; ROS_SUPER_CLIENT=TRUE for ros2 CLI introspection)",
              file=sys.stderr, flush=True)
    stop_requested = []
    previous = {sig: signal.signal(sig, lambda signum, frame: stop_requested.append(signum))
                for sig in (signal.SIGINT, signal.SIGTERM)}
    processes = []
    try:
        for loop in loops:
            command = loop_command(loop, mode, domain_id, out)
            if discovery == "never" and not server:
                command += ["--discovery-server", "never"]
            processes.append(NodeProcess.start(command, env, name=loop.namespace, tied=True))
        while any([process.alive() for process in processes]) and not stop_requested:   # each one reaped
            time.sleep(0.2)
        if stop_requested:
            stop_processes(processes, LOOP_STOP_GRACE_S)
        results = []
        for loop, process in zip(loops, processes):
            output = process.output()
            code = process.popen.wait()
            code = EXIT_INTERRUPTED if stop_requested and code < 0 else code
            report = report_of(output)
            if out is not None and report is not None:
                with arguments.written(Path(out) / f"{loop.namespace}.json", "--out") as path:
                    Path(path).write_text(json.dumps(report) + "\n")
            results.append(LoopResult(loop, code if code >= 0 else 128 - code, report, output))
        return results
    finally:
        stop_processes(processes, LOOP_STOP_GRACE_S)
        for process in processes:
            process.log.close()
        if server is not None:
            server.stop()
        for sig, handler in previous.items():
            signal.signal(sig, handler)
