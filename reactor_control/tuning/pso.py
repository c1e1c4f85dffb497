"""
Particle swarm optimisation (thesis section 4.4.1, eq. 4.11-4.12), seeded and reproducible.

The whole swarm is handed to the cost function at once, as an array of shape (swarm_size, dimensions),
so that a cost built on the batched simulator evaluates one iteration in one simulation.

    v_i(t+1) = w·v_i(t) + c1·r1·(pbest_i − x_i(t)) + c2·r2·(gbest − x_i(t))     eq. 4.11
    x_i(t+1) = x_i(t) + v_i(t+1)                                                eq. 4.12

r1, r2 are uniform in [0, 1), drawn per particle and per dimension from one numpy Generator seeded
with ``seed``: the same seed and cost give the same result. The thesis does not state w, c1, c2; the
defaults are the constriction-equivalent values of Clerc and Kennedy (w = 0.7298, c1 = c2 = 1.49618).
Velocities are limited to ``max_velocity_fraction`` of each dimension's range; a particle that leaves
the bounds is put back on the bound it crossed and its velocity component there is set to zero.
``iterations`` counts swarm evaluations, the first at the random initial positions (Table 5.2:
swarm 40, 30 iterations, i.e. 1200 cost evaluations).
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable

import numpy as np


@dataclass(frozen=True)
class PSOSettings:
    """Swarm settings; defaults are the thesis' Table 5.2 sizes and the Clerc-Kennedy coefficients."""

    swarm_size: int = 40
    iterations: int = 30
    inertia: float = 0.7298
    cognitive: float = 1.49618
    social: float = 1.49618
    max_velocity_fraction: float = 0.5

    def __post_init__(self):
        if not (isinstance(self.swarm_size, (int, np.integer)) and self.swarm_size >= 1):
            raise ValueError(f"swarm size must be an integer >= 1, got {self.swarm_size!r}")
        if not (isinstance(self.iterations, (int, np.integer)) and self.iterations >= 1):
            raise ValueError(f"iterations must be an integer >= 1, got {self.iterations!r}")
        for name in ("inertia", "cognitive", "social"):
            value = getattr(self, name)
            if not (np.isfinite(value) and value >= 0.0):
                raise ValueError(f"PSO {name} must be finite and >= 0, got {value!r}")
        if not (np.isfinite(self.max_velocity_fraction) and self.max_velocity_fraction > 0.0):
            raise ValueError(f"max_velocity_fraction must be > 0, got {self.max_velocity_fraction!r}")


@dataclass
class PSOResult:
    """Best position and cost, with the global best cost after each iteration."""

    best_position: np.ndarray
    best_cost: float
    best_cost_history: list = field(default_factory=list)
    evaluations: int = 0


def minimize(cost: Callable[[np.ndarray], np.ndarray], lower, upper, settings: PSOSettings = PSOSettings(),
             seed: int = 0, progress: Callable[[int, float, np.ndarray], None] | None = None) -> PSOResult:
    """
    Minimise ``cost`` over the box [lower, upper] by PSO (eq. 4.11-4.12).

    ``cost(positions)`` receives shape (swarm_size, dimensions) and returns shape (swarm_size,); a cost
    that is NaN counts as +inf (e.g. a diverged simulation). ``progress(iteration, best_cost,
    best_position)`` is called after every swarm evaluation (iteration counts from 1).
    """
    lower = np.asarray(lower, dtype=float)
    upper = np.asarray(upper, dtype=float)
    if lower.ndim != 1 or lower.shape != upper.shape or lower.size == 0:
        raise ValueError(f"bounds must be two vectors of one length, got {lower.tolist()} and {upper.tolist()}")
    if not (np.all(np.isfinite(lower)) and np.all(np.isfinite(upper)) and np.all(lower < upper)):
        raise ValueError(f"bounds must be finite with lower < upper, got {lower.tolist()} and {upper.tolist()}")
    rng = np.random.default_rng(seed)
    n, dim = settings.swarm_size, lower.size
    span = upper - lower
    max_velocity = settings.max_velocity_fraction * span
    position = lower + rng.random((n, dim)) * span
    velocity = (rng.random((n, dim)) * 2.0 - 1.0) * max_velocity

    def evaluate(x):
        values = np.asarray(cost(x), dtype=float).reshape(n)
        return np.where(np.isnan(values), np.inf, values)

    personal_best = position.copy()
    personal_cost = evaluate(position)
    best = int(np.argmin(personal_cost))
    global_best, global_cost = personal_best[best].copy(), float(personal_cost[best])
    history = [global_cost]
    if progress:
        progress(1, global_cost, global_best.copy())
    for iteration in range(2, settings.iterations + 1):
        r1 = rng.random((n, dim))
        r2 = rng.random((n, dim))
        velocity = (settings.inertia * velocity + settings.cognitive * r1 * (personal_best - position)
                    + settings.social * r2 * (global_best - position))
        velocity = np.clip(velocity, -max_velocity, max_velocity)
        position = position + velocity
        outside = (position < lower) | (position > upper)
        position = np.clip(position, lower, upper)
        velocity = np.where(outside, 0.0, velocity)
        current = evaluate(position)
        improved = current < personal_cost
        personal_best[improved] = position[improved]
        personal_cost[improved] = current[improved]
        best = int(np.argmin(personal_cost))
        if personal_cost[best] < global_cost:
            global_best, global_cost = personal_best[best].copy(), float(personal_cost[best])
        history.append(global_cost)
        if progress:
            progress(iteration, global_cost, global_best.copy())
    return PSOResult(best_position=global_best, best_cost=global_cost, best_cost_history=history,
                     evaluations=n * settings.iterations)
