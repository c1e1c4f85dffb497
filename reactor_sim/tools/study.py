"""A Monte Carlo study of one experiment on a Dask engine: chunks of sampled plants as tasks, merged in order."""
from __future__ import annotations

import math

from reactor_sim.core import montecarlo
from reactor_sim.core.simulate import DIVERGENCE_LIMIT
from reactor_sim.tools.dask_engine import map_tasks

DEFAULT_CHUNK = 50


def run_study(client, experiment, gains, controller_type: str, samples: int, chunk_size: int = DEFAULT_CHUNK,
              temperature_limit: float = DIVERGENCE_LIMIT, progress=None) -> montecarlo.ChunkResult:
    """Plants 0..samples-1 of ``experiment`` (its realism) with ``gains``; every run's figures, in sample order.

    The chunks are fixed by ``chunk_size`` alone, so the result does not depend on the workers.
    """
    chunks = montecarlo.chunks_of(samples, chunk_size)
    results = map_tasks(client, montecarlo.run_chunk,
                        [(experiment, gains, controller_type, indices, temperature_limit) for indices in chunks],
                        progress=progress, weights=[len(c) for c in chunks])
    return montecarlo.merge(results)


def temperature_limit_of(experiment) -> float:
    """The experiment's graph.safety_limit (the plant's alarm), 1e7 as the thesis code when not set."""
    limit = experiment.graph.get("safety_limit", DIVERGENCE_LIMIT)
    return float(limit) if math.isfinite(float(limit)) else DIVERGENCE_LIMIT
