"""
Reclaim the Fast DDS shared-memory files of dead processes (issue 11, case 11).

With its shared-memory transport (used when discovery reaches beyond localhost, e.g.
ROS_AUTOMATIC_DISCOVERY_RANGE=SUBNET) every Fast DDS participant creates files in /dev/shm: segments
``fastrtps_<id>`` and port queues ``fastrtps_port<N>``, each with a lock file ``<name>_el`` that its owner holds
locked (flock, exclusive) while it lives, and a semaphore ``sem.<name>_mutex``. A SIGKILLed node never removes
them. The rule (Fast DDS' own `fastdds shm clean`, not shipped in the wheels): a file is reclaimed only when
its lock file can be locked here, i.e. no living process holds it; the lock is held while the files are
removed, so a process that opens them meanwhile waits for it. A port queue whose listener died may be
re-created by a living writer still sending to it: with ``orphan_ports`` (the runner's last reclaim, once
its graph has stopped) a ``fastrtps_port<N>`` with no lock file at all, older than ORPHAN_AGE_S, goes too.

A runner killed with SIGKILL cannot reclaim anything, its own participant's files included (issue 20, item 20:
24 files left until the next run). So the runner starts a reaper, ``python -m reactor_sim.tools.shm_cleanup``,
in a session of its own, with a pipe on its stdin: the runner writes the pid of each node process it starts,
and the pipe's end (EOF: the runner exited, however) is the reaper's signal. It then waits for those nodes to
end (they get SIGTERM from PR_SET_PDEATHSIG), kills the process group of any still alive after REAP_GRACE_S,
and reclaims what the dead left, orphan port queues included.
"""
from __future__ import annotations

import contextlib
import fcntl
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

SHM_DIR = Path("/dev/shm")
PREFIX = "fastrtps_"
LOCK_SUFFIX = "_el"
ORPHAN_AGE_S = 2.0
#: after the runner's end, how long the reaper lets its nodes stop before it kills their process groups
REAP_GRACE_S = 10.0


def reclaim_dead_segments(directory=SHM_DIR, orphan_ports: bool = False) -> list[str]:
    """Remove every Fast DDS segment in ``directory`` whose owner is dead; the names removed."""
    directory = Path(directory)
    removed = _reclaim_orphan_ports(directory) if orphan_ports else []
    try:
        locks = sorted(p for p in directory.iterdir() if p.name.startswith(PREFIX) and p.name.endswith(LOCK_SUFFIX))
    except OSError:
        return removed
    for lock in locks:
        name = lock.name[:-len(LOCK_SUFFIX)]
        try:
            descriptor = os.open(lock, os.O_RDWR | getattr(os, "O_CLOEXEC", 0))
        except OSError:
            continue
        try:
            try:
                fcntl.flock(descriptor, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except OSError:
                continue  # a living process holds it
            for path in (directory / name, directory / f"sem.{name}_mutex", lock):
                with contextlib.suppress(FileNotFoundError):
                    path.unlink()
                    removed.append(path.name)
        finally:
            os.close(descriptor)
    return removed


def _reclaim_orphan_ports(directory: Path) -> list[str]:
    removed = []
    now = time.time()
    for path in sorted(directory.glob(f"{PREFIX}port*")):
        if path.name.endswith(LOCK_SUFFIX) or (directory / f"{path.name}{LOCK_SUFFIX}").exists():
            continue
        try:
            if now - path.stat().st_ctime < ORPHAN_AGE_S:
                continue
        except OSError:
            continue
        for victim in (path, directory / f"sem.{path.name}_mutex"):
            with contextlib.suppress(FileNotFoundError):
                victim.unlink()
                removed.append(victim.name)
    return removed


def start_reaper() -> subprocess.Popen:
    """Return the reaper of this process's node processes (its stdin: the pipe to write their pids to)."""
    return subprocess.Popen([sys.executable, "-m", "reactor_sim.tools.shm_cleanup"], stdin=subprocess.PIPE,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)


def alive(pid: int) -> bool:
    """Whether pid is a living process (a zombie, whose parent has not reaped it, is not)."""
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except (OSError, IndexError):
        return False
    return state != "Z"


def reap(pids: list[int], directory=SHM_DIR) -> list[str]:
    """
    Wait for pids to end, then reclaim the files of the dead, orphan port queues included.

    Waits at most REAP_GRACE_S, then SIGKILL to their groups; orphan port queues once they are ORPHAN_AGE_S old.
    """
    deadline = time.monotonic() + REAP_GRACE_S
    while any(alive(pid) for pid in pids) and time.monotonic() < deadline:
        time.sleep(0.1)
    for pid in pids:
        if alive(pid):
            with contextlib.suppress(ProcessLookupError, PermissionError):
                os.killpg(pid, signal.SIGKILL)
    time.sleep(ORPHAN_AGE_S + 0.5)
    return reclaim_dead_segments(directory, orphan_ports=True)


def main() -> int:
    """Return the reaper: pids from stdin, one a line, until EOF; then reap them."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)   # a Ctrl-C meant for the runner
    pids = [int(line) for line in sys.stdin if line.strip().isdigit()]
    reap(pids)
    return 0


if __name__ == "__main__":
    sys.exit(main())
