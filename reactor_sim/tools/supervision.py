"""The run's node processes: started tied to the runner, watched for exits (respawned where allowed), stopped."""
from __future__ import annotations

import contextlib
import os
import sys
from pathlib import Path

from reactor_sim.tools.processes import STOP_GRACE_S, NodeProcess, stop_processes
from reactor_sim.tools.shm_cleanup import reclaim_dead_segments, start_reaper

EXIT_FAILED = 1
#: a node outside the run publishes into the lockstep loop (issue 11, case 6)
EXIT_FOREIGN_PUBLISHER = 4
#: nodes the runner may restart (--respawn); a restarted plant would lose the reactor's state, so it never is.
RESPAWNABLE = ("controller", "setpoint", "disturbance")
MAX_RESPAWNS = 5
RECORDER_DRAIN_S = 4.0


CLOCK_TICKS = os.sysconf("SC_CLK_TCK")


def process_stat(pid: int) -> list[str]:
    """Return the fields of /proc/PID/stat after the command name (state first), [] if there is none."""
    try:
        return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    except (OSError, IndexError):
        return []


class RunError(Exception):
    """The graph failed: a node died, raised an alarm or never connected (exit 1, the message says which)."""

    exit_code = EXIT_FAILED


class ForeignPublisherError(RunError):
    """Lockstep: a loop topic has a publisher that is not the run's node (exit 4)."""

    exit_code = EXIT_FOREIGN_PUBLISHER


class Supervisor:
    """
    The node processes of a run by name.

    ``restart_command(name)`` gives a respawned node's command and a note for the warning.
    """

    def __init__(self, respawn: bool, restart_command):
        self.env: dict = {}
        self.respawn = respawn
        self.restart_command = restart_command
        self.commands: dict[str, list] = {}
        self.children: list[NodeProcess] = []
        self.respawns: dict[str, int] = {}
        self.reaper = None

    def start(self, commands: dict[str, list], env: dict) -> None:
        self.commands, self.env = commands, env
        self.reaper = start_reaper()
        self.children = [self.started(NodeProcess.start(command, env, name=name, tied=True))
                         for name, command in commands.items()]

    def started(self, child: NodeProcess) -> NodeProcess:
        """Tell the reaper (reactor_sim.tools.shm_cleanup) of a new child; it cleans up if this process dies."""
        try:
            self.reaper.stdin.write(f"{child.pid}\n".encode())
            self.reaper.stdin.flush()
        except OSError:
            pass  # the reaper is gone: the runner's own reclaims remain
        return child

    def check(self) -> None:
        """
        Respawn a child that exited (if allowed), else raise RunError naming it with its last output.

        A dead child's Fast DDS shared-memory files are reclaimed.
        """
        for index, child in enumerate(self.children):
            code = child.popen.poll()
            if code is None:
                continue
            reclaim_dead_segments()
            if self.respawn and child.name in RESPAWNABLE and self.respawns.get(child.name, 0) < MAX_RESPAWNS:
                command, note = self.restart_command(child.name)
                self.respawns[child.name] = self.respawns.get(child.name, 0) + 1
                print(f"reactor-sim run: warning: node {child.name!r} exited with code {code}; respawned "
                      f"({self.respawns[child.name]}/{MAX_RESPAWNS}{note})", file=sys.stderr)
                child.log.close()
                self.children[index] = self.started(NodeProcess.start(command, self.env, name=child.name,
                                                                      tied=True))
            else:
                tail = child.tail()
                raise RunError(f"node {child.name!r} exited with code {code} during the experiment"
                               + (f":\n{tail}" if tail else ""))

    def release_reaper(self) -> None:
        """Tell the reaper that the run ended and cleaned up itself: it may reap (the stopped children) and exit."""
        if self.reaper is not None:
            with contextlib.suppress(OSError):
                self.reaper.stdin.close()

    def stopped(self) -> list[str]:
        """List the children in state T or t in /proc/PID/stat (Linux): stopped by SIGSTOP or a debugger."""
        return [child.name for child in self.children if process_stat(child.pid)[:1] in (["T"], ["t"])]

    def cpu_seconds(self, name: str) -> float | None:
        """CPU time (user + system) the child has used so far, None if it is gone."""
        child = next((c for c in self.children if c.name == name), None)
        fields = process_stat(child.pid) if child is not None else []
        return (int(fields[11]) + int(fields[12])) / CLOCK_TICKS if len(fields) > 12 else None

    def returncode(self, name: str) -> int | None:
        return next((child.popen.returncode for child in self.children if child.name == name), None)

    def stop(self) -> list[str]:
        """
        Stop every child; the names of those forced past SIGINT.

        The recorder goes first, while the publishers are still alive to deliver what it has not yet received (it writes
        until its input is quiet, then closes the bag).
        """
        recorder = [c for c in self.children if c.name == "recorder"]
        others = [c for c in self.children if c.name != "recorder"]
        forced = stop_processes(recorder, STOP_GRACE_S + RECORDER_DRAIN_S) + stop_processes(others, STOP_GRACE_S)
        for child in self.children:
            child.log.close()
        return forced
