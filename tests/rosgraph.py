"""Test helpers for real ROS 2 processes: each test starts node executables (or the runner) as processes
in their own session, on their own ROS_DOMAIN_ID, with localhost-only discovery, and kills the whole
process group afterwards.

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
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

VENV = Path(sys.prefix)


def ros_env(domain_id: int, **extra) -> dict:
    """The environment of a ROS process of the tests: own domain, localhost discovery, the venv's ament prefix."""
    env = dict(os.environ)
    prefixes = [p for p in env.get("AMENT_PREFIX_PATH", "").split(os.pathsep) if p]
    if str(VENV) not in prefixes:
        prefixes.insert(0, str(VENV))
    env.update(ROS_DOMAIN_ID=str(domain_id), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST",
               AMENT_PREFIX_PATH=os.pathsep.join(prefixes), PYTHONUNBUFFERED="1",
               PATH=f"{VENV / 'bin'}{os.pathsep}{env.get('PATH', '')}")
    env.update({k: str(v) for k, v in extra.items()})
    return env


def executable(name: str) -> str:
    """Path of a console script of the package (venv bin, or lib/reactor_sim of an install tree)."""
    for candidate in (VENV / "bin" / name, VENV / "lib" / "reactor_sim" / name):
        if candidate.exists():
            return str(candidate)
    raise FileNotFoundError(f"executable {name!r} not found under {VENV}")


class NodeProcess:
    """A child process in its own session (process group); output goes to a temporary file."""

    def __init__(self, popen: subprocess.Popen, log):
        self.popen = popen
        self.log = log

    @classmethod
    def start(cls, command: list, env: dict, cwd=None) -> "NodeProcess":
        """Start command (its first word a package executable name or a path) with env."""
        command = list(command)
        if os.sep not in command[0]:
            command[0] = executable(command[0])
        log = tempfile.TemporaryFile()
        popen = subprocess.Popen(command, env=env, cwd=cwd, stdout=log, stderr=subprocess.STDOUT,
                                 start_new_session=True)
        return cls(popen, log)

    @property
    def pid(self) -> int:
        return self.popen.pid

    def alive(self) -> bool:
        return self.popen.poll() is None

    def wait(self, timeout: float) -> int:
        """Wait for exit; raises subprocess.TimeoutExpired after timeout s."""
        return self.popen.wait(timeout=timeout)

    def signal(self, sig=signal.SIGINT) -> None:
        """Send sig to the child only (not its group), as Ctrl-C of a terminal would to a foreground program."""
        if self.alive():
            self.popen.send_signal(sig)

    def output(self) -> str:
        self.log.seek(0)
        return self.log.read().decode(errors="replace")

    def kill_group(self, grace: float = 3.0) -> None:
        """SIGINT to the process group, SIGKILL after grace s; reaps the child."""
        with contextlib.suppress(ProcessLookupError):
            os.killpg(self.popen.pid, signal.SIGINT)
        try:
            self.popen.wait(timeout=grace)
        except subprocess.TimeoutExpired:
            pass
        with contextlib.suppress(ProcessLookupError):
            os.killpg(self.popen.pid, signal.SIGKILL)
        self.popen.wait(timeout=10)

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.kill_group()
        self.log.close()


def spin_for(executor):
    """spin(seconds) for wait_until: every callback that is ready within the seconds, not just the first
    (spin_once takes one message, so a backlog of thousands would outlast any timeout)."""
    def spin(seconds: float) -> None:
        deadline = time.monotonic() + seconds
        while (left := deadline - time.monotonic()) > 0:
            executor.spin_once(timeout_sec=left)
    return spin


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
    """An initialised rclpy Context on domain_id in this process (localhost discovery), shut down on exit."""
    import rclpy

    os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    context = rclpy.Context()
    rclpy.init(context=context, domain_id=domain_id)
    try:
        yield context
    finally:
        rclpy.try_shutdown(context=context)


def processes_with(text: str) -> list[int]:
    """PIDs of live (non-zombie) processes whose command line contains text (e.g. '__ns:=/my_ns')."""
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
    """A `reactor-sim run --csv` file as {column: array}."""
    with open(path) as handle:
        rows = list(csv.DictReader(handle))
    return {key: np.array([float(row[key]) for row in rows]) for key in rows[0]}


def run_experiments_through_the_graph(paths, out: Path, env: dict, timeout: float) -> dict:
    """`reactor-sim run --mode lockstep --json --csv` of each experiment file at once, each in namespace
    ns_<stem>: {stem: (exit code, output)}; the trajectories are in out/<stem>.csv (read_csv)."""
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
