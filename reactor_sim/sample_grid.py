"""
Keep the sample grid t_k = k·h: the one rule by which a duration, a period or a stamp is a number of samples.

Thesis appendix B steps RK4 and the controller at h = 0.05 s. A time t is a whole number of samples when
|t/h − round(t/h)| ≤ SAMPLE_TOLERANCE·max(1, t/h) (float division leaves t/h a few ulps off a whole number:
0.3/0.1 = 2.9999999999999996); it is then round(t/h) samples. The stamp of sample k is round(k·h·1e9) integer
nanoseconds, and a stamp is sample k's only when it is exactly that (reactor_sim.ros.stamps pairs the graph's
samples by it).
"""
from __future__ import annotations

NANOSECONDS = 1_000_000_000
#: relative tolerance of "a whole number of samples" (module docstring)
SAMPLE_TOLERANCE = 1e-9


def sample_count(duration: float, h: float) -> int:
    """Count the samples k = 1..N of a run of ``duration`` s after sample 0: round(duration/h)."""
    return int(round(duration / h))


def is_whole_samples(value: float, h: float) -> bool:
    """Tell whether ``value`` s is a whole number of samples h (module docstring)."""
    return abs(value / h - round(value / h)) <= SAMPLE_TOLERANCE * max(1.0, value / h)


def whole_samples(value: float, h: float, name: str) -> int:
    """Return value / h as a whole number of samples (ValueError naming the field if it is not)."""
    if not is_whole_samples(value, h):
        raise ValueError(f"{name}: expected a whole number of samples h = {h}, got {value}")
    return sample_count(value, h)


def sample_times(h: float, duration: float):
    """Return t_k = k·h for k = 0..round(duration/h), a numpy array (numpy imported here: the stamps need none)."""
    import numpy as np

    return np.arange(sample_count(duration, h) + 1) * h


def sample_stamp_ns(k: int, h: float) -> int:
    """Return the stamp of sample k, t_k = k·h, in nanoseconds."""
    return round(k * h * NANOSECONDS)


def sample_of_stamp(ns: int, h: float) -> int | None:
    """Return k when ``ns`` is the stamp of sample k (sample_stamp_ns), None for a stamp between samples."""
    k = round(ns / (h * NANOSECONDS))
    return k if sample_stamp_ns(k, h) == ns else None
