"""
Children that die with their runner (issue 11, case 11).

A runner killed with SIGKILL cannot stop its node processes, and nodes left running would make the next run
fail ("2 publishers"). So the runner starts each node through this module's launcher,
``python -m reactor_sim.tools.child_process RUNNER_PID COMMAND...``: it sets Linux's PR_SET_PDEATHSIG
(SIGTERM to this process when its parent dies, whatever killed it; a node treats SIGTERM as Ctrl-C and the
setting survives the exec), exits at once if the runner already died, then execs the node in its own place
(same pid, so the runner's process handling is unchanged). No preexec_fn: forking a multithreaded runner
(rclpy, Fast DDS) and running Python before exec is unsafe.
"""
from __future__ import annotations

import ctypes
import os
import signal
import sys

PR_SET_PDEATHSIG = 1


def launcher(command: list[str]) -> list[str]:
    """``command`` prefixed by the launcher that ties it to this process (Linux; elsewhere unchanged)."""
    if not sys.platform.startswith("linux"):
        return list(command)
    return [sys.executable, "-m", "reactor_sim.tools.child_process", str(os.getpid()), *command]


def main(argv: list[str]) -> int:
    parent, command = int(argv[0]), argv[1:]
    libc = ctypes.CDLL(None, use_errno=True)
    if libc.prctl(PR_SET_PDEATHSIG, int(signal.SIGTERM), 0, 0, 0) != 0:
        print(f"child_process: prctl failed: {os.strerror(ctypes.get_errno())}", file=sys.stderr)
    if os.getppid() != parent:
        return 1  # the runner died before the setting took effect
    os.execvp(command[0], command)
    return 127


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
