"""
Node processes: started in their own session (a process group), output kept, stopped by group.

The runner (reactor_sim.tools.runner) and the tests (tests/rosgraph.py) start and stop nodes through
NodeProcess: SIGINT to the group, SIGTERM and SIGKILL after grace periods, each with a SIGCONT so that a
stopped (SIGSTOP) node handles it; a signal to a parent alone would not reach what it started. A runner's
child is started through reactor_sim.tools.child_process.launcher, so that it dies with the runner.
"""
from __future__ import annotations

import contextlib
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from reactor_sim.ros.discovery import localhost_by_default
from reactor_sim.tools.child_process import launcher

STOP_GRACE_S = 5.0
KILL_GRACE_S = 2.0


def search_prefixes() -> list[str]:
    """
    AMENT_PREFIX_PATH's prefixes and this Python's.

    A venv of the ROS wheels holds an ament index too, so a runner started without `. tools/env.sh` finds its nodes;
    ament_index_python raised OSError.
    """
    prefixes = [p for p in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep) if p]
    return prefixes + ([sys.prefix] if sys.prefix not in prefixes else [])


def package_prefixes() -> list[Path]:
    """
    Return the ament prefixes (search_prefixes) whose resource index holds reactor_sim.

    A colcon install (install/reactor_sim), an apt install (/opt/ros/jazzy), where ament_python puts the node
    executables in <prefix>/lib/reactor_sim, or the venv.
    """
    return [Path(prefix) for prefix in search_prefixes()
            if (Path(prefix) / "share" / "ament_index" / "resource_index" / "packages" / "reactor_sim").is_file()]


def find_executable(name: str) -> str:
    """
    Return a node executable of the installation this runner belongs to.

    <prefix>/lib/reactor_sim/<name> of the ament prefix that holds this module, else the console script beside this
    Python (a venv), else the first ament prefix that has it, else PATH.
    """
    here = Path(__file__).resolve()
    prefixes = package_prefixes()
    own = [prefix for prefix in prefixes if here.is_relative_to(prefix.resolve())]
    python = Path(sys.prefix)
    candidates = [prefix / "lib" / "reactor_sim" / name for prefix in own]
    candidates += [python / "bin" / name, python / "lib" / "reactor_sim" / name]
    candidates += [prefix / "lib" / "reactor_sim" / name for prefix in prefixes]
    for candidate in candidates:
        if candidate.is_file():
            return str(candidate)
    found = shutil.which(name)
    if found is None:
        raise FileNotFoundError(f"node executable {name!r} not found in {[str(c.parent) for c in candidates]} "
                                f"or on PATH (is reactor_sim installed, its setup.bash sourced?)")
    return found


def graph_environment(domain_id: int | None) -> dict:
    """Return the children's environment: localhost discovery unless the user chose a range, the ament prefix."""
    env = dict(os.environ)
    localhost_by_default(env)
    if domain_id is not None:
        env["ROS_DOMAIN_ID"] = str(domain_id)
    prefixes = [p for p in env.get("AMENT_PREFIX_PATH", "").split(os.pathsep) if p]
    if sys.prefix not in prefixes:
        env["AMENT_PREFIX_PATH"] = os.pathsep.join([sys.prefix, *prefixes])
    env["PYTHONUNBUFFERED"] = "1"
    return env


class NodeProcess:
    """One child process in its own session; its output (stdout and stderr) goes to a temporary file."""

    def __init__(self, name: str, popen: subprocess.Popen, log):
        self.name = name
        self.popen = popen
        self.log = log

    @classmethod
    def start(cls, command: list, env: dict, cwd=None, name: str | None = None,
              tied: bool = False) -> "NodeProcess":
        """
        Start command (its first word an executable's name, found by find_executable, or a path).

        Tied: through the launcher that ends it when this process dies.
        """
        command = list(command)
        if os.sep not in command[0]:
            command[0] = find_executable(command[0])
        log = tempfile.TemporaryFile()
        popen = subprocess.Popen(launcher(command) if tied else command, env=env, cwd=cwd, stdin=subprocess.DEVNULL,
                                 stdout=log, stderr=subprocess.STDOUT, start_new_session=True)
        return cls(name or Path(command[0]).name, popen, log)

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
        self.log.flush()
        self.log.seek(0)
        return self.log.read().decode(errors="replace")

    def tail(self, lines: int = 5) -> str:
        return "\n".join(self.output().strip().splitlines()[-lines:])

    def kill_group(self, grace_s: float = STOP_GRACE_S) -> bool:
        """stop_processes of this one; whether it had to be forced."""
        return bool(stop_processes([self], grace_s))

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.kill_group()
        self.log.close()


def stop_processes(processes: list[NodeProcess], grace_s: float = STOP_GRACE_S) -> list[str]:
    """
    SIGINT to each one's group, then SIGTERM and SIGKILL after grace periods, and reap them.

    Returns the names of those that did not stop on SIGINT.
    """
    forced = []
    for sig, grace in ((signal.SIGINT, grace_s), (signal.SIGTERM, KILL_GRACE_S), (signal.SIGKILL, KILL_GRACE_S)):
        running = [p for p in processes if p.popen.poll() is None]
        if not running:
            break
        if sig != signal.SIGINT:
            forced += [p.name for p in running]
        for process in running:
            with contextlib.suppress(ProcessLookupError):
                os.killpg(process.popen.pid, sig)
                os.killpg(process.popen.pid, signal.SIGCONT)  # a stopped (SIGSTOP) node handles it now
        deadline = time.monotonic() + grace
        while time.monotonic() < deadline and any(p.popen.poll() is None for p in running):
            time.sleep(0.02)
    for process in processes:
        with contextlib.suppress(ProcessLookupError):
            os.killpg(process.popen.pid, signal.SIGKILL)
        process.popen.wait()
    return sorted(set(forced))
