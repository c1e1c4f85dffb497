"""Monte Carlo studies: an experiment over N sampled plants (realism.py), metrics of every run, percentiles.

A study is cut into chunks of sample indices; ``run_chunk`` simulates one chunk as one batch of lanes and
returns every run's metrics (on the TRUE temperature; the controller reads the sensor) and its trajectory on
a coarse grid for the envelope. A chunk's numbers depend only on the experiment, the gains and its sample
indices, so the study gives the same figures wherever and in what order its chunks run (tools/dask_engine.py).

Per run: the experiment's thesis metrics (setpoint: Mp, ts, IAE; disturbance: M_peak, t_rcy, IAE), the
valve travel Σ|Δu| and the reversals of the command u (metrics.chatter_count), ``unsafe`` (|T| beyond the
temperature limit, or diverged), ``unsettled`` (ts or t_rcy undefined) and ``holdable``: whether the valve
range can hold the final setpoint against the final disturbance on that plant at all (0 <= u0 <= 1 with the
disturbance, no reaction): a plant that cannot is lost to physics, whatever the controller.

The proof, and the bound every controller meets on such a plant (``physical_bound``): with no reactant (the
thesis' disturbance test starts at C_A = C_B = 0, so no reaction ever runs) dT/dt = α1 + α2·T + d + (β1 + β2·T)·u,
increasing in u wherever β1 + β2·T > 0. If u0 < 0, then dT/dt > 0 at T = ys even at u = 0 for every u in
[0, 1], and by the comparison theorem T(t) >= T_0(t), the plant with the valve held at u = 0 (at u = 1, and
T <= T_1(t), if u0 > 1). So M_peak >= max|T_0 − ys| and IAE >= ∫|T_0 − ys| dt for any controller, noise or
valve: ``M_peak_bound`` and ``IAE_bound`` (NaN on a holdable plant or when the test has reactant).
Settling and recovery bands are at least the sensor's noise floor (realism.band_floor, metrics docstring).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from reactor_control.core.controllers import Gains, law_rows
from reactor_sim.core import metrics
from reactor_sim.core.instruments import sensor_row, valve_rows
from reactor_sim.core.model import steady_input, steady_input_rows
from reactor_sim.core.realism import Realism, noise_matrix, scenario_draws
from reactor_sim.core.simulate import (DIVERGENCE_LIMIT, SimulationResult, experiment_samples, lane_outputs,
                                       run_experiment, run_lanes)

THESIS_METRICS = {"setpoint": ("Mp", "ts", "IAE"), "disturbance": ("M_peak", "t_rcy", "IAE")}
EFFORT_METRICS = ("travel", "reversals")
ENVELOPE_POINTS = 400
LANES_PER_BATCH = 64
PERCENTILES = (5, 50, 95)


def simulate_scenarios(experiment, gains: Gains, controller_type: str, indices, outputs=None,
                       samples=None) -> SimulationResult:
    """The closed loop of ``experiment`` on the sampled plants ``indices``, one lane each, with their noise.

    ``gains`` may be one gain set or arrays of shape (len(indices),) (a lane each: robust tuning). A test that
    starts in steady state (initial_output: steady) starts each plant at its own u0(ys(0)): the loop had
    settled on that plant before the test began. ``outputs``: simulate.lane_outputs to write into (run_lanes);
    ``samples``: experiment_samples of the experiment, when the caller has them.
    """
    indices = np.asarray(indices, dtype=np.int64)
    realism = experiment.realism
    plants = scenario_draws(realism, experiment.reactor, experiment.initial_state, indices)
    law = law_rows(controller_type, gains, experiment.h, experiment.derivative_filter, experiment.anti_windup)
    s = samples or experiment_samples(experiment)
    noise = noise_matrix(realism.seed, indices, len(s.t)) if realism.noise_std > 0.0 else None
    initial_output = steady_input_rows(s.ys[0], plants.plant) if experiment.steady_start \
        else np.full(len(indices), s.initial_output)
    x, u, u_raw, diverged, y, v, _ = run_lanes(plants.plant, law, plants.initial_state, initial_output, s.ys, s.d,
                                               experiment.h, sensor=sensor_row(realism), noise=noise,
                                               valve=valve_rows(realism, experiment.h, initial_output),
                                               instruments=True, outputs=outputs)
    return SimulationResult(t=s.t, x=x, ys=np.array(s.ys), d=np.array(s.d), u=u, u_raw=u_raw,
                            u0=float(steady_input(s.ys[-1], experiment.reactor)), diverged=diverged,
                            y_measured=y, valve=v)


def envelope_stride(samples: int) -> int:
    return max(1, samples // ENVELOPE_POINTS)


def run_metrics(experiment, t, ys, y, u, diverged, temperature_limit: float) -> dict:
    """The per-run figures of the module docstring for lanes y (n, samples), u (n, samples)."""
    ys = np.broadcast_to(np.asarray(ys, dtype=float), y.shape)
    floor = experiment.realism.band_floor
    figures = {}
    if experiment.metric_kind == "setpoint":
        y_initial, y_final = y[:, 0], ys[0, -1]
        step = y_final - y_initial
        with np.errstate(divide="ignore", invalid="ignore"):
            figures["Mp"] = np.maximum(np.max((y - y_final) * np.sign(step)[:, None], axis=-1), 0.0) \
                / np.abs(step) * 100.0
        width = experiment.band * (abs(y_final) if experiment.settling_base == metrics.SETTLING_BASE_FINAL
                                   else np.abs(step)[:, None])
        figures["ts"] = metrics.last_exit_time(t, y - y_final, np.maximum(width, floor)) - t[0]
        settled = figures["ts"]
    elif experiment.metric_kind == "disturbance":
        figures["M_peak"] = metrics.peak_deviation(y, ys)
        figures["t_rcy"] = metrics.recovery_time(t, y, ys, experiment.band, floor)
        settled = figures["t_rcy"]
    else:
        raise ValueError(f"{experiment.source}: a Monte Carlo study needs a setpoint or disturbance test, "
                         f"got metrics.kind {experiment.metric_kind!r}")
    figures["IAE"] = metrics.iae(t, ys, y)
    figures["travel"] = metrics.total_variation(u)
    figures["reversals"] = metrics.chatter_count(u).astype(float)
    figures["unsafe"] = diverged | ~(np.max(np.abs(y), axis=-1) <= temperature_limit)
    figures["diverged"] = np.asarray(diverged, dtype=bool)
    figures["unsettled"] = np.isnan(settled)
    return figures


@dataclass
class ChunkResult:
    """One chunk of a study: its sample indices, every run's figures, the coarse trajectories of y."""

    indices: np.ndarray
    figures: dict
    envelope_t: np.ndarray
    envelope_y: np.ndarray


def run_chunk(experiment, gains: Gains, controller_type: str, indices,
              temperature_limit: float = DIVERGENCE_LIMIT) -> ChunkResult:
    """Simulate and measure the plants ``indices`` (the unit of work of a study), LANES_PER_BATCH at a time in
    the same trajectory arrays: a chunk's trajectories at once (~220 MB for 1000 plants) were page-faulted in
    fresh for every chunk and streamed through memory twice, which kept two workers on two cores at 1.2x one."""
    indices = np.asarray(indices, dtype=np.int64)
    s = experiment_samples(experiment)
    stride = envelope_stride(len(s.t))
    outputs = lane_outputs(min(len(indices), LANES_PER_BATCH), len(s.t))
    parts, envelopes = [], []
    for start in range(0, len(indices), LANES_PER_BATCH):
        batch = slice(start, start + LANES_PER_BATCH)
        lanes = len(indices[batch])
        result = simulate_scenarios(experiment, lane_gains(gains, batch), controller_type, indices[batch],
                                    outputs if lanes == len(outputs[3]) else None, samples=s)
        parts.append(run_metrics(experiment, result.t, result.ys, result.y, result.u, result.diverged,
                                 temperature_limit))
        envelopes.append(result.y[:, ::stride].copy())
    figures = {key: np.concatenate([part[key] for part in parts]) for key in parts[0]}
    plants = scenario_draws(experiment.realism, experiment.reactor, experiment.initial_state, indices)
    u_hold = steady_input_rows(s.ys[-1], plants.plant, s.d[-1])
    figures["holdable"] = (u_hold >= 0.0) & (u_hold <= 1.0)
    if experiment.metric_kind == "disturbance":
        figures.update(physical_bound(experiment, plants, u_hold))
    return ChunkResult(indices=indices, figures=figures, envelope_t=s.t[::stride], envelope_y=np.concatenate(envelopes))


def lane_gains(gains: Gains, lanes: slice) -> Gains:
    """The gains of a slice of the lanes (a field that is one value is shared by all)."""
    return Gains(**{name: value[lanes] if np.ndim(value) else value for name, value in gains.as_dict().items()})


def physical_bound(experiment, plants, u_hold) -> dict:
    """M_peak_bound, IAE_bound of the plants whose u_hold is outside [0, 1] (module docstring): the plant's own
    RK4 loop with the valve held at the limit it violates from t = 0, an exact sensor and valve; NaN elsewhere
    and for every plant when it starts with reactant (the comparison does not hold with reactions)."""
    bound = {"M_peak_bound": np.full(len(u_hold), np.nan), "IAE_bound": np.full(len(u_hold), np.nan)}
    lost = np.flatnonzero((u_hold < 0.0) | (u_hold > 1.0))
    if len(lost) == 0 or np.any(plants.initial_state[:, :2] != 0.0):
        return bound
    held = np.where(u_hold[lost] < 0.0, 0.0, 1.0)
    s = experiment_samples(experiment)
    law = law_rows("pid", Gains(kp=0.0, ki=0.0, kd=0.0), experiment.h)
    x, u, _, _ = run_lanes(plants.plant[lost], law, plants.initial_state[lost], held, s.ys, s.d, experiment.h)
    bound["M_peak_bound"][lost] = metrics.peak_deviation(x[:, :, 2], s.ys)
    bound["IAE_bound"][lost] = metrics.iae(s.t, s.ys, x[:, :, 2])
    return bound


def chunks_of(samples: int, chunk_size: int) -> list[np.ndarray]:
    """Sample indices 0..samples-1 cut into consecutive chunks of ``chunk_size``."""
    if samples < 1 or chunk_size < 1:
        raise ValueError(f"samples and chunk size must be >= 1, got {samples} and {chunk_size}")
    return [np.arange(start, min(start + chunk_size, samples)) for start in range(0, samples, chunk_size)]


def merge(chunks: list[ChunkResult]) -> ChunkResult:
    """The chunks of a study as one, in sample order."""
    chunks = sorted(chunks, key=lambda c: int(c.indices[0]))
    return ChunkResult(indices=np.concatenate([c.indices for c in chunks]),
                       figures={key: np.concatenate([c.figures[key] for c in chunks]) for key in chunks[0].figures},
                       envelope_t=chunks[0].envelope_t,
                       envelope_y=np.concatenate([c.envelope_y for c in chunks]))


def percentile_summary(values) -> dict:
    """p5, p50, p95 and the worst (largest) of one metric over the runs; an undefined run (NaN: never
    settles) counts as worse than any number, so p95 is undefined (None) when more than 5 % never settle."""
    values = np.asarray(values, dtype=float)
    if values.size == 0:
        return dict.fromkeys([f"p{q}" for q in PERCENTILES] + ["worst"])
    ranked = np.where(np.isnan(values), np.inf, values)
    summary = {f"p{q}": float(np.percentile(ranked, q, method="inverted_cdf")) for q in PERCENTILES}
    summary["worst"] = float(np.max(ranked))
    return {key: (None if np.isinf(value) else value) for key, value in summary.items()}


def summarize(experiment, study: ChunkResult) -> dict:
    """Percentiles of every metric (over all runs, and over the holdable plants alone), the shares of unsafe,
    unsettled and unholdable runs (and of holdable runs that never settle), the band floor, and on the
    unholdable plants how far M_peak and IAE are above their physical bound (0 = what physics forces).

    A run that diverged (simulate: frozen at a non-finite state or beyond the divergence limit) has no
    figures: its frozen trajectory is not a response. It counts in ``diverged_share`` (and as unsafe) and
    nowhere else; the percentiles are of the other runs (``runs_measured``), undefined when none is left."""
    diverged = study.figures["diverged"]
    figures = {key: values[~diverged] for key, values in study.figures.items()}
    keys = THESIS_METRICS[experiment.metric_kind] + EFFORT_METRICS
    holdable = figures["holdable"]
    bounded = ~np.isnan(figures["M_peak_bound"]) if "M_peak_bound" in figures else np.zeros_like(holdable)
    return {"runs": int(len(study.indices)),
            "runs_measured": int(np.count_nonzero(~diverged)),
            "diverged_share": float(np.mean(diverged)),
            "band_floor": experiment.realism.band_floor,
            "metrics": {key: percentile_summary(figures[key]) for key in keys},
            "unsafe_share": float(np.mean(study.figures["unsafe"])),
            "unsettled_share": float(np.mean(figures["unsettled"])) if len(holdable) else None,
            "unholdable_share": float(np.mean(~study.figures["holdable"])),
            "metrics_holdable": {key: percentile_summary(figures[key][holdable]) for key in keys}
            if np.any(holdable) else None,
            "unsettled_share_holdable": float(np.mean(figures["unsettled"][holdable])) if np.any(holdable) else None,
            "unholdable_above_bound": {key: percentile_summary(figures[key][bounded] - figures[f"{key}_bound"][bounded])
                                       for key in ("M_peak", "IAE")} if np.any(bounded) else None}


def envelope(study: ChunkResult) -> dict:
    """p5, p50, p95 of y at each coarse sample time."""
    low, mid, high = np.percentile(study.envelope_y, PERCENTILES, axis=0)
    return {"t": study.envelope_t, "p5": low, "p50": mid, "p95": high}


def nominal_run(experiment, gains: Gains, controller_type: str) -> SimulationResult:
    """The nominal plant with no noise and an ideal valve: what the envelope is drawn beside."""
    return run_experiment(experiment.with_changes(realism=Realism()), gains=gains, controller_type=controller_type)
