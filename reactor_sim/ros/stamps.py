"""
Sim-time stamps: builtin_interfaces/Time <-> integer nanoseconds, and the stamp t_k = k·h of sample k.

Every sample of the graph is stamped with its sim time t_k = k·h (docs/architecture.md); stamps are
compared as integer nanoseconds so that a lockstep run pairs samples exactly. The grid's rule (which stamp is
sample k's) is reactor_sim.sample_grid's.
"""
from __future__ import annotations

from reactor_control.loop.interface import MAX_LOOKAHEAD
from reactor_sim.sample_grid import NANOSECONDS, sample_of_stamp, sample_stamp_ns


def stamp_ns(stamp) -> int:
    """builtin_interfaces/Time as integer nanoseconds."""
    return stamp.sec * NANOSECONDS + stamp.nanosec


def set_stamp(stamp, ns: int) -> None:
    """Write integer nanoseconds into a builtin_interfaces/Time in place."""
    stamp.sec, stamp.nanosec = divmod(ns, NANOSECONDS)


def sample_time(ns: int, h: float) -> float:
    """Sim time of a stamp: exactly k·h (the offline grid) when the stamp is sample k's, else ns·1e-9."""
    k = sample_of_stamp(ns, h)
    return ns / NANOSECONDS if k is None else k * h


def in_lookahead_window(stamp: int, current: int, h: float) -> bool:
    """
    Apply the rule that bounds what a lockstep node holds for later samples (issue 11, case 3).

    A stamped input is kept only when it is a sample stamp k·h (none in between) no earlier than ``current`` and at most
    MAX_LOOKAHEAD + 1 samples after it, the farthest a setpoint or disturbance node publishes ahead. So a node holds at
    most MAX_LOOKAHEAD + 2 future samples, whatever stamps arrive.
    """
    return (sample_of_stamp(stamp, h) is not None and current <= stamp
            <= max(current, 0) + sample_stamp_ns(MAX_LOOKAHEAD + 1, h))
