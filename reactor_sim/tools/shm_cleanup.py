"""Reclaim the Fast DDS shared-memory files of dead processes (issue 11, case 11).

With its shared-memory transport (used when discovery reaches beyond localhost, e.g.
ROS_AUTOMATIC_DISCOVERY_RANGE=SUBNET) every Fast DDS participant creates files in /dev/shm: segments
``fastrtps_<id>`` and port queues ``fastrtps_port<N>``, each with a lock file ``<name>_el`` that its owner holds
locked (flock, exclusive) while it lives, and a semaphore ``sem.<name>_mutex``. A SIGKILLed node never removes
them. The rule (Fast DDS' own `fastdds shm clean`, not shipped in the wheels): a file is reclaimed only when
its lock file can be locked here, i.e. no living process holds it; the lock is held while the files are
removed, so a process that opens them meanwhile waits for it. A port queue whose listener died may be
re-created by a living writer still sending to it: with ``orphan_ports`` (the runner's last reclaim, once
its graph has stopped) a ``fastrtps_port<N>`` with no lock file at all, older than ORPHAN_AGE_S, goes too.
"""
from __future__ import annotations

import contextlib
import fcntl
import os
from pathlib import Path

SHM_DIR = Path("/dev/shm")
PREFIX = "fastrtps_"
LOCK_SUFFIX = "_el"
ORPHAN_AGE_S = 2.0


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
    import time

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
