"""
Random and malformed values for the fault tests (tests/test_faults_*.py), and the behaviour they must meet.

Every generator is seeded, so a failing fuzz run is reproduced by its seed. The expected-behaviour helpers
state issue 5's rules in the plainest form (they are the tests' oracle, not a copy of the nodes' code):
a non-finite or malformed value holds the last valid one; u outside [0, 1] is clamped.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

NONFINITE = (math.nan, math.inf, -math.inf)


@dataclass(frozen=True)
class FuzzValue:
    """One value sent on a topic: the positions array of the message and what kind of value it is."""

    position: tuple
    kind: str  # "valid", "nonfinite", "malformed" (not exactly one value), "out_of_range"


def control_inputs(rng: np.random.Generator, n: int) -> list[FuzzValue]:
    """
    Return n control_input positions.

    Valid u in [0, 1] (edges included), NaN/±inf, |u| up to 1e300 outside [0, 1], and malformed arrays (empty, two
    values, a thousand values).
    """
    values = []
    for choice in rng.integers(0, 10, n):
        if choice <= 3:
            values.append(FuzzValue((float(rng.choice([0.0, 1.0, -0.0, rng.random()])),), "valid"))
        elif choice <= 5:
            values.append(FuzzValue((NONFINITE[int(rng.integers(3))],), "nonfinite"))
        elif choice <= 7:
            magnitude = 10.0 ** rng.uniform(-3, 300)
            u = float(-magnitude if rng.random() < 0.5 else 1.0 + magnitude)
            values.append(FuzzValue((u,), "out_of_range"))
        else:
            length = int(rng.choice([0, 2, 1000]))
            values.append(FuzzValue(tuple(float(v) for v in rng.uniform(0, 1, length)), "malformed"))
    return values


def disturbances(rng: np.random.Generator, n: int) -> list[FuzzValue]:
    """Return n disturbance positions: finite d in [-5, 5] °C/s, NaN/±inf, and malformed arrays."""
    values = []
    for choice in rng.integers(0, 10, n):
        if choice <= 4:
            values.append(FuzzValue((float(rng.uniform(-5.0, 5.0)),), "valid"))
        elif choice <= 7:
            values.append(FuzzValue((NONFINITE[int(rng.integers(3))],), "nonfinite"))
        else:
            length = int(rng.choice([0, 2, 7]))
            values.append(FuzzValue(tuple(float(v) for v in rng.uniform(-5, 5, length)), "malformed"))
    return values


def temperatures(rng: np.random.Generator, n: int, low: float, high: float) -> list[float]:
    """Return n scalar temperatures or setpoints: finite values in [low, high] and NaN/±inf; the first is finite."""
    values = [float(rng.uniform(low, high))]
    for choice in rng.integers(0, 10, n - 1):
        values.append(NONFINITE[int(rng.integers(3))] if choice <= 3 else float(rng.uniform(low, high)))
    return values


def applied_control_inputs(values: list[FuzzValue], failsafe_u: float = 0.0) -> list[float]:
    """
    Return the u the plant must integrate for each received value.

    Clamp to [0, 1]; hold the last valid u for a non-finite or malformed one (failsafe_u before any valid one).
    """
    applied, held = [], failsafe_u
    for value in values:
        if value.kind in ("valid", "out_of_range"):
            held = min(max(value.position[0], 0.0), 1.0)
        applied.append(held)
    return applied


def applied_disturbances(values: list[FuzzValue]) -> list[float]:
    """Return the d the plant must integrate: the value, or the last valid d (0 before any) for a rejected one."""
    applied, held = [], 0.0
    for value in values:
        if value.kind == "valid":
            held = value.position[0]
        applied.append(held)
    return applied


def held_finite(values: list[float]) -> list[float | None]:
    """Each value, or the last finite one before it (None before any) when it is not finite."""
    out, held = [], None
    for value in values:
        if math.isfinite(value):
            held = value
        out.append(held)
    return out


def kind_counts(values: list[FuzzValue]) -> dict[str, int]:
    counts = {"valid": 0, "nonfinite": 0, "malformed": 0, "out_of_range": 0}
    for value in values:
        counts[value.kind] += 1
    return counts


def parameter_values(rng: np.random.Generator, n: int) -> list:
    """
    Return n values of every ROS parameter type, many of them bad.

    NaN, ±inf, negatives, huge, wrong types, empty and odd-length arrays, unknown strings.
    """
    pool = [math.nan, math.inf, -math.inf, -1.0, 0.0, 1e-9, 0.5, 1.0, 2.0, 50.0, 1e300, -1e300, 0, 1, -3, 10**6,
            True, False, "", "pid", "npid", "tdof_npid", "bogus", "kelvin", "step", "constant", "sine",
            "exponential", "schedule", "noise", "pulse", "ramp", "\u00e9\u00e8\u0000x",
            [], [1.0], [0.0, 25.0, 10.0, 50.0], [0.0, 25.0, 10.0], [math.nan, 1.0], [1, 2], [True], ["a", "b"]]
    return [pool[int(i)] for i in rng.integers(0, len(pool), n)]
