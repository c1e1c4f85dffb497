"""
A Monte Carlo study of one experiment on an engine (tools/dask_engine.py).

Chunks of sampled plants as tasks, merged in order; and the checks a study's inputs get before any work.
"""
from __future__ import annotations

import math

from reactor_control.loop import montecarlo
from reactor_sim.plant.model import arrhenius_singular_band
from reactor_control.loop.simulate import DIVERGENCE_LIMIT
from reactor_sim.tools.dask_engine import map_tasks

DEFAULT_CHUNK = 50
#: Plants per experiment a study may ask for: every run's figures and its coarse trajectory (~400 points,
#: ~3.3 KB) stay in memory until the summary, 330 MB at this bound.
MAX_SAMPLES = 100_000


def run_study(engine, experiment, gains, controller_type: str, samples: int, chunk_size: int = DEFAULT_CHUNK,
              temperature_limit: float = DIVERGENCE_LIMIT, progress=None) -> montecarlo.ChunkResult:
    """
    Plants 0..samples-1 of ``experiment`` (its realism) with ``gains``; every run's figures, in sample order.

    The chunks are fixed by ``chunk_size`` alone, so the result does not depend on the engine or its workers.
    """
    chunks = montecarlo.chunks_of(samples, chunk_size)
    results = map_tasks(engine, montecarlo.run_chunk,
                        [(experiment, gains, controller_type, indices, temperature_limit) for indices in chunks],
                        progress=progress, weights=[len(c) for c in chunks])
    return montecarlo.merge(results)


def temperature_limit_of(experiment) -> float:
    """Return the experiment's graph.safety_limit (the plant's alarm), 1e7 as the thesis code when not set."""
    limit = experiment.graph.get("safety_limit", DIVERGENCE_LIMIT)
    return float(limit) if math.isfinite(float(limit)) else DIVERGENCE_LIMIT


def check_temperature_limit(limit: float) -> None:
    if not (math.isfinite(limit) and limit > 0):
        raise ValueError(f"--temperature-limit must be a finite temperature > 0 °C, got {limit}")


def initial_temperature_error(experiment, temperature_limit: float = DIVERGENCE_LIMIT) -> str | None:
    """
    Why the experiment's sampled plants cannot all start, or None.

    The range T(0) ± the largest deviation of ``realism.uncertainty.initial_state.T`` must stay out of the Arrhenius
    law's singular band (model.arrhenius_singular_band) and within ``temperature_limit`` (a plant starting beyond it is
    unsafe before the controller acts).
    """
    spread = experiment.realism.uncertainty.get("initial_state.T")
    if spread is None:
        return None
    nominal = float(experiment.initial_state[2])
    low, high = nominal - spread.bound, nominal + spread.bound
    key = f"{experiment.source}: realism.uncertainty.initial_state.T"
    if not (abs(low) <= temperature_limit and abs(high) <= temperature_limit):
        return (f"{key}: can draw T(0) in [{low:g}, {high:g}] °C, beyond the temperature limit "
                f"{temperature_limit:g} °C")
    band_low, band_high = arrhenius_singular_band(experiment.reactor)
    if low <= band_high and high > band_low:
        return (f"{key}: can draw T(0) in [{low:g}, {high:g}] °C, which reaches {band_low:.4g}…{band_high:.4g} °C, "
                f"where the {experiment.reactor.arrhenius_unit} Arrhenius law exp(-E/(R·T)) overflows (narrow the "
                "spread, or use arrhenius_unit: kelvin)")
    return None
