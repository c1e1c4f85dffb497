"""
Test helpers for real ROS 2 processes.

Each test starts node executables (or the runner) as processes in their own session, on their own ROS_DOMAIN_ID, with
localhost-only discovery, and stops the whole process group afterwards (NodeProcess is the runner's own,
reactor_sim.tools.processes).

    env = ros_env(domain_id=12)
    with NodeProcess.start(["plant", "--ros-args", "-p", "running:=false"], env) as plant:
        ...                                  # plant.alive(), plant.wait(timeout), plant.output()
    with ros_context(12) as context:         # an rclpy context in this process on the same domain
        node = rclpy.create_node("probe", context=context)
"""
from __future__ import annotations

import contextlib
import csv
import os
import signal
import sys
import time
from pathlib import Path

import numpy as np

from reactor_sim.tools.processes import NodeProcess
from reactor_sim.tools.processes import find_executable as executable

__all__ = ["NodeProcess", "OWN_NETWORK", "executable", "processes_with", "read_csv", "ros_context", "ros_env",
           "run_experiments_through_the_graph", "spin_for", "wait_until"]

VENV = Path(sys.prefix)

#: a command prefix: its own network namespace with only loopback up, so that discovery opened wider than
#: LOCALHOST (multicast on SUBNET) still reaches no other address
OWN_NETWORK = ["unshare", "--user", "--map-root-user", "--net", "sh", "-c", 'ip link set lo up && exec "$@"', "sh"]


def ros_env(domain_id: int, **extra) -> dict:
    """Return the environment of a ROS process of the tests: own domain, localhost discovery, the venv's prefix."""
    env = dict(os.environ)
    prefixes = [p for p in env.get("AMENT_PREFIX_PATH", "").split(os.pathsep) if p]
    if str(VENV) not in prefixes:
        prefixes.insert(0, str(VENV))
    env.update(ROS_DOMAIN_ID=str(domain_id), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST",
               AMENT_PREFIX_PATH=os.pathsep.join(prefixes), PYTHONUNBUFFERED="1",
               PATH=f"{VENV / 'bin'}{os.pathsep}{env.get('PATH', '')}")
    env.update({k: str(v) for k, v in extra.items()})
    return env


def spin_for(executor):
    """
    spin(seconds) for wait_until.

    Every callback that is ready within the seconds, not just the first (spin_once takes one message, so a backlog of
    thousands would outlast any timeout).
    """
    def spin(seconds: float) -> None:
        deadline = time.monotonic() + seconds
        while (left := deadline - time.monotonic()) > 0:
            executor.spin_once(timeout_sec=left)
    return spin


STALL_LINE = "has not advanced for 5 s (lockstep waits for a slow node; a gone one ends the run)"


def stop_until_reported(pid: int, runner: NodeProcess, line: str, then=signal.SIGCONT, timeout: float = 60.0) -> bool:
    """
    Stop ``pid`` (SIGSTOP) until the runner prints ``line``, then send it ``then``; whether the line came.

    A fixed stop races the runner's monitor: samples queued before the stop can keep its count moving for a second or
    more on a busy machine, so a 6 s stop was once seen as a stall of less than 5 s (a CI run).
    """
    os.kill(pid, signal.SIGSTOP)
    try:
        return wait_until(lambda: line in runner.output() or not runner.alive(), timeout) and line in runner.output()
    finally:
        os.kill(pid, then)


def wait_until(predicate, timeout: float, interval: float = 0.05, spin=None) -> bool:
    """Poll predicate until true or timeout; spin(interval) (e.g. an executor's spin_once) between polls."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if predicate():
            return True
        if spin is not None:
            spin(interval)
        else:
            time.sleep(interval)
    return predicate()


@contextlib.contextmanager
def ros_context(domain_id: int):
    """Return an initialised rclpy Context on domain_id in this process (localhost discovery), shut down on exit."""
    import rclpy

    os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    context = rclpy.Context()
    rclpy.init(context=context, domain_id=domain_id)
    try:
        yield context
    finally:
        rclpy.try_shutdown(context=context)


def processes_with(text: str) -> list[int]:
    """Return the PIDs of live (non-zombie) processes whose command line contains text (e.g. '__ns:=/my_ns')."""
    found = []
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit() or int(entry.name) == os.getpid():
            continue
        try:
            cmdline = (entry / "cmdline").read_bytes().replace(b"\0", b" ").decode(errors="replace")
            state = (entry / "stat").read_text().rsplit(")", 1)[1].split()[0]
        except OSError:
            continue
        if text in cmdline and state != "Z":
            found.append(int(entry.name))
    return found


def read_csv(path) -> dict:
    """Return a `reactor-sim run --csv` file as {column: array}."""
    with open(path) as handle:
        rows = list(csv.DictReader(handle))
    return {key: np.array([float(row[key]) for row in rows]) for key in rows[0]}


def run_experiments_through_the_graph(paths, out: Path, env: dict, timeout: float) -> dict:
    """
    `reactor-sim run --mode lockstep --json --csv` of each experiment file at once, each in namespace ns_<stem>.

    {stem: (exit code, output)}; the trajectories are in out/<stem>.csv (read_csv).
    """
    runs = {}
    for path in paths:
        command = [sys.executable, "-m", "reactor_sim.tools.cli", "run", str(path), "--mode", "lockstep", "--json",
                   "--namespace", f"ns_{path.stem}", "--csv", str(out / f"{path.stem}.csv")]
        runs[path.stem] = NodeProcess.start(command, env)
    results = {}
    try:
        for name, process in runs.items():
            code = process.wait(timeout=timeout)
            results[name] = (code, process.output())
    finally:
        for process in runs.values():
            process.kill_group()
    return results
