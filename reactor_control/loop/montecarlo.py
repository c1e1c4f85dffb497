"""
Monte Carlo studies: an experiment over N sampled plants (realism.py), metrics of every run, percentiles.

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

import functools
import math
from dataclasses import dataclass, replace

import numpy as np

from reactor_control.laws.controllers import Gains, law_rows
from reactor_sim.plant import metrics
from reactor_sim.plant.instruments import sensor_row, valve_rows
from reactor_sim.plant.model import steady_input, steady_input_rows
from reactor_control.loop.protocol import START_OUTPUT, before_test, start_rows
from reactor_sim.plant.realism import Realism, noise_matrix, scenario_draws
from reactor_control.loop.simulate import (DIVERGENCE_LIMIT, SimulationResult, experiment_samples, lane_outputs,
                                           run_experiment, run_lanes)
from reactor_sim.sample_grid import sample_times

THESIS_METRICS = {"setpoint": ("Mp", "ts", "IAE"), "disturbance": ("M_peak", "t_rcy", "IAE")}
EFFORT_METRICS = ("travel", "reversals")
ENVELOPE_POINTS = 400
LANES_PER_BATCH = 64
PERCENTILES = (5, 50, 95)
BOOTSTRAP_RESAMPLES = 200
BOOTSTRAP_SEED = 18


def simulate_scenarios(experiment, gains: Gains, controller_type: str, indices, outputs=None,
                       samples=None, plants=None) -> SimulationResult:
    """
    Run the closed loop of ``experiment`` on the sampled plants ``indices``, one lane each, with their noise.

    ``gains`` may be one gain set or arrays of shape (len(indices),) (a lane each: robust tuning). Each plant
    starts as the experiment's protocol says on that plant (protocol.start_rows: bumpless at its own steady
    input; the thesis' start at its own u0(ys(0)) with initial_output: steady), with its drawn setpoint step and
    disturbance magnitude where the realism draws them. ``outputs``: simulate.lane_outputs to write into
    (run_lanes); ``samples``: experiment_samples of the experiment, ``plants``: the scenario_draws of ``indices``,
    when the caller has them.
    """
    indices = np.asarray(indices, dtype=np.int64)
    realism = experiment.realism
    if plants is None:
        plants = scenario_draws(realism, experiment.reactor, experiment.initial_state, indices)
    law = law_rows(controller_type, gains, experiment.h, experiment.derivative_filter, experiment.anti_windup)
    s = samples or experiment_samples(experiment)
    noise = noise_matrix(realism.seed, indices, len(s.t)) if realism.noise_std > 0.0 else None
    ys, d, ys_before, d_before = scenario_profiles(experiment, plants, s)
    start = start_rows(experiment, plants.plant, ys_before, d_before)
    x, u, u_raw, diverged, y, v, _ = run_lanes(plants.plant, law, plants.initial_state, start, ys, d,
                                               experiment.h, sensor=sensor_row(realism), noise=noise,
                                               valve=valve_rows(realism, start[:, START_OUTPUT]),
                                               instruments=True, outputs=outputs)
    return SimulationResult(t=s.t, x=x, ys=np.array(ys), d=np.array(d), u=u, u_raw=u_raw,
                            u0=float(steady_input(s.ys[-1], experiment.reactor)), diverged=diverged,
                            y_measured=y, valve=v)


def scenario_profiles(experiment, plants, samples) -> tuple:
    """
    (ys, d) samples, (L|1, K) each, and their values before the test (n,) of the plants.

    The experiment's profiles, a step's final value replaced by the plant's draw where the realism draws it.
    """
    n = len(plants.indices)
    profiles = []
    for key, profile, sampled in (("setpoint.final", experiment.setpoint, samples.ys),
                                  ("disturbance.final", experiment.disturbance, samples.d)):
        finals = plants.profile_finals.get(key)
        if finals is None:
            profiles.append((sampled[None, :], np.full(n, before_test(profile, experiment.h))))
            continue
        drawn = np.array([replace(profile, final=float(final))(samples.t) for final in finals],
                         dtype=float).reshape(n, len(samples.t))
        profiles.append((drawn, np.array([replace(profile, final=float(final))(-experiment.h) for final in finals],
                                         dtype=float)))
    (ys, ys_before), (d, d_before) = profiles
    return ys, d, ys_before, d_before


def envelope_stride(samples: int) -> int:
    return max(1, samples // ENVELOPE_POINTS)


def run_metrics(experiment, t, ys, y, u, diverged, temperature_limit: float) -> dict:
    """Return the per-run figures of the module docstring for lanes y (n, samples), u (n, samples)."""
    ys = np.broadcast_to(np.asarray(ys, dtype=float), y.shape)
    floor = experiment.realism.band_floor
    figures = {}
    if experiment.metric_kind == "setpoint":
        y_initial, y_final = y[:, 0], ys[:, -1]
        step = y_final - y_initial
        deviation = y - y_final[:, None]
        with np.errstate(divide="ignore", invalid="ignore"):
            figures["Mp"] = np.maximum(np.max(deviation * np.sign(step)[:, None], axis=-1), 0.0) / np.abs(step) * 100.0
        width = experiment.band * (np.abs(y_final) if experiment.settling_base == metrics.SETTLING_BASE_FINAL
                                   else np.abs(step))[:, None]
        figures["ts"] = metrics.last_exit_time(t, deviation, np.maximum(width, floor)) - t[0]
        settled = figures["ts"]
    elif experiment.metric_kind == "disturbance":
        figures["M_peak"] = metrics.peak_deviation(y, ys)
        figures["t_rcy"] = metrics.recovery_time(t, y, ys, experiment.band, floor, peak=figures["M_peak"])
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
    """
    Simulate and measure the plants ``indices`` (the unit of work of a study), LANES_PER_BATCH at a time.

    The batches share the same trajectory arrays: a chunk's trajectories at once (~220 MB for 1000 plants) were
    page-faulted in fresh for every chunk and streamed through memory twice, which kept two workers on two cores at 1.2x
    one.
    """
    indices = np.asarray(indices, dtype=np.int64)
    s = experiment_samples(experiment)
    plants = scenario_draws(experiment.realism, experiment.reactor, experiment.initial_state, indices)
    stride = envelope_stride(len(s.t))
    outputs = lane_outputs(min(len(indices), LANES_PER_BATCH), len(s.t))
    parts, envelopes = [], []
    for start in range(0, len(indices), LANES_PER_BATCH):
        batch = slice(start, start + LANES_PER_BATCH)
        lanes = len(indices[batch])
        result = simulate_scenarios(experiment, lane_gains(gains, batch), controller_type, indices[batch],
                                    outputs if lanes == len(outputs[3]) else None, samples=s,
                                    plants=plants.lanes(batch))
        parts.append(run_metrics(experiment, result.t, result.ys, result.y, result.u, result.diverged,
                                 temperature_limit))
        envelopes.append(result.y[:, ::stride].copy())
    figures = {key: np.concatenate([part[key] for part in parts]) for key in parts[0]}
    ys, d, _, _ = scenario_profiles(experiment, plants, s)
    u_hold = steady_input_rows(ys[:, -1], plants.plant, d[:, -1])
    figures["holdable"] = (u_hold >= 0.0) & (u_hold <= 1.0)
    if experiment.metric_kind == "disturbance":
        figures.update(physical_bound(experiment, plants, u_hold, ys, d))
    return ChunkResult(indices=indices, figures=figures, envelope_t=s.t[::stride], envelope_y=np.concatenate(envelopes))


def lane_gains(gains: Gains, lanes: slice) -> Gains:
    """Return the gains of a slice of the lanes (a field that is one value is shared by all)."""
    return Gains(**{name: value[lanes] if np.ndim(value) else value for name, value in gains.as_dict().items()})


def physical_bound(experiment, plants, u_hold, ys, d) -> dict:
    """
    M_peak_bound, IAE_bound of the plants whose u_hold is outside [0, 1] (module docstring).

    The plant's own RK4 loop with the valve held at the limit it violates from t = 0, an exact sensor and valve; NaN
    elsewhere and for every plant when it starts with reactant (the comparison does not hold with reactions). ``ys``,
    ``d``: the plants' profile samples, (n|1, K) (scenario_profiles).
    """
    bound = {"M_peak_bound": np.full(len(u_hold), np.nan), "IAE_bound": np.full(len(u_hold), np.nan)}
    lost = np.flatnonzero((u_hold < 0.0) | (u_hold > 1.0))
    if len(lost) == 0 or np.any(plants.initial_state[:, :2] != 0.0):
        return bound
    held = np.where(u_hold[lost] < 0.0, 0.0, 1.0)
    t = sample_times(experiment.h, experiment.duration)
    ys, d = (np.ascontiguousarray(a[lost] if a.shape[0] > 1 else a) for a in (ys, d))
    law = law_rows("pid", Gains(kp=0.0, ki=0.0, kd=0.0), experiment.h)
    x, u, _, _ = run_lanes(plants.plant[lost], law, plants.initial_state[lost], held, ys, d, experiment.h)
    bound["M_peak_bound"][lost] = metrics.peak_deviation(x[:, :, 2], ys)
    bound["IAE_bound"][lost] = metrics.iae(t, ys, x[:, :, 2])
    return bound


def uniform_sum_cdf(offset: float, widths, x: float, strict: bool = False) -> float:
    """
    Return P(offset + Σ_j w_j·U_j <= x) (< x with ``strict``) for independent U_j uniform on [0, 1], exactly.

    Any signs of w_j: Σ_S (−1)^|S| (x − offset' − Σ_S |w_j|)_+^n / (n!·Π|w_j|), the CDF of a sum of uniforms of widths
    |w_j| (offset' = offset + Σ of the negative w_j).
    """
    widths = np.asarray([w for w in widths if w != 0.0], dtype=float)
    offset = float(offset + np.sum(widths[widths < 0.0]))
    widths = np.abs(widths)
    n = len(widths)
    if n == 0:
        return float(offset < x if strict else offset <= x)
    if x - offset >= np.sum(widths):
        return 1.0
    total = 0.0
    for subset in range(1 << n):
        chosen = [j for j in range(n) if subset >> j & 1]
        reach = x - offset - float(np.sum(widths[chosen]))
        if reach > 0.0:
            total += (-1.0) ** len(chosen) * reach ** n
    return float(min(max(total / (math.factorial(n) * float(np.prod(widths))), 0.0), 1.0))


def holdable_share(experiment) -> float | None:
    """
    Return the share of the experiment's sampled plants on which u in [0, 1] can hold the final setpoint.

    Held against the final disturbance (0 <= u0 <= 1, no reaction), in closed form, or None where no closed form is
    given here.

    With L = α1 + α2·ys + d and B = β1 + β2·ys > 0: u0 = −L/B, so holdable ⟺ L <= 0 and L + B >= 0, and as
    {L + B < 0} lies inside {L <= 0}, P(holdable) = P(L <= 0) − P(L + B < 0). L and L + B are affine in the
    draws; for independent uniform draws (constants, groups' factors, the disturbance's magnitude) each is a sum
    of uniforms (uniform_sum_cdf). Not given (None): normal draws, correlated groups, a drawn setpoint, reactant at
    the start (the reaction terms are not affine).
    """
    realism, reactor = experiment.realism, experiment.reactor
    if any(dist.kind != "uniform" for dist in realism.uncertainty.values()) or \
            any(dist.kind != "uniform" for _, dist in realism.groups.values()) or \
            np.any(np.array(realism.correlation) != np.eye(len(realism.groups))) or \
            "setpoint.final" in realism.uncertainty or experiment.initial_state[0] != 0.0 or \
            experiment.initial_state[1] != 0.0 or any(key.startswith("initial_state.C") for key in realism.uncertainty):
        return None
    t_end = experiment.duration
    ys, d = float(experiment.setpoint(t_end)), float(experiment.disturbance(t_end))
    in_l, in_b = {"alpha1": 1.0, "alpha2": ys}, {"beta1": 1.0, "beta2": ys}
    nominal = reactor.as_dict()
    offset_l = nominal["alpha1"] + ys * nominal["alpha2"] + d
    offset_lb = offset_l + nominal["beta1"] + ys * nominal["beta2"]
    widths_l, widths_lb = [], []
    draws = []          # (coefficient in L, coefficient in L + B, relative or absolute spread) per uniform draw
    for key, dist in realism.uncertainty.items():
        if key == "disturbance.final":
            draws.append((1.0, 1.0, dist.spread))
        elif key in in_l:
            draws.append((in_l[key], in_l[key], dist.spread))
        elif key in in_b:
            draws.append((0.0, in_b[key], dist.spread))
    for constants, dist in realism.groups.values():
        on_l = sum(in_l[c] * nominal[c] for c in constants if c in in_l)
        on_b = sum(in_b[c] * nominal[c] for c in constants if c in in_b)
        draws.append((on_l, on_l + on_b, dist.spread))
    for on_l, on_lb, spread in draws:           # the draw's deviation is spread·(2U − 1)
        offset_l, offset_lb = offset_l - on_l * spread, offset_lb - on_lb * spread
        widths_l.append(2.0 * on_l * spread)
        widths_lb.append(2.0 * on_lb * spread)
    return uniform_sum_cdf(offset_l, widths_l, 0.0) - uniform_sum_cdf(offset_lb, widths_lb, 0.0, strict=True)


def chunks_of(samples: int, chunk_size: int) -> list[np.ndarray]:
    """Sample indices 0..samples-1 cut into consecutive chunks of ``chunk_size``."""
    if samples < 1 or chunk_size < 1:
        raise ValueError(f"samples and chunk size must be >= 1, got {samples} and {chunk_size}")
    return [np.arange(start, min(start + chunk_size, samples)) for start in range(0, samples, chunk_size)]


def merge(chunks: list[ChunkResult]) -> ChunkResult:
    """Return the chunks of a study as one, in sample order."""
    chunks = sorted(chunks, key=lambda c: int(c.indices[0]))
    return ChunkResult(indices=np.concatenate([c.indices for c in chunks]),
                       figures={key: np.concatenate([c.figures[key] for c in chunks]) for key in chunks[0].figures},
                       envelope_t=chunks[0].envelope_t,
                       envelope_y=np.concatenate([c.envelope_y for c in chunks]))


@functools.lru_cache(maxsize=4)
def bootstrap_resamples(runs: int) -> np.ndarray:
    """
    Return the BOOTSTRAP_RESAMPLES resamples of ``runs`` runs (indices, seeded by the run count).

    Drawn once for every metric of a study of that many runs.
    """
    resamples = np.random.default_rng([BOOTSTRAP_SEED, runs]).integers(0, runs, (BOOTSTRAP_RESAMPLES, runs))
    resamples.flags.writeable = False
    return resamples


def percentile_summary(values) -> dict:
    """
    Return p5, p50, p95 and the worst of one metric over the runs, with bootstrap standard errors.

    The worst is the largest; the standard errors are those of p50 and p95 (p50_se, p95_se: the std of the percentile
    over BOOTSTRAP_RESAMPLES resamples of the runs, seeded by the run count, so a study's figures are reproducible); an
    undefined run (NaN: never settles) counts as worse than any number, so p95 is undefined (None) when more than 5 %
    never settle (its SE too, when a resample's is).
    """
    values = np.asarray(values, dtype=float)
    if values.size == 0:
        return dict.fromkeys([f"p{q}" for q in PERCENTILES] + ["worst", "p50_se", "p95_se"])
    ranked = np.where(np.isnan(values), np.inf, values)
    summary = {f"p{q}": float(np.percentile(ranked, q, method="inverted_cdf")) for q in PERCENTILES}
    summary["worst"] = float(np.max(ranked))
    spreads = np.percentile(ranked[bootstrap_resamples(len(ranked))], (50, 95), axis=1, method="inverted_cdf")
    for q, spread in zip((50, 95), spreads):
        summary[f"p{q}_se"] = float(np.std(spread)) if np.all(np.isfinite(spread)) else math.inf
    return {key: (None if np.isinf(value) else value) for key, value in summary.items()}


def summarize(experiment, study: ChunkResult) -> dict:
    """
    Summarise a study: percentiles of every metric, the shares of failed runs, the band floor, the bounds.

    Percentiles of every metric (over all runs, and over the holdable plants alone), the shares of unsafe, unsettled and
    unholdable runs (and of holdable runs that never settle), the band floor, and on the unholdable plants how far
    M_peak and IAE are above their physical bound (0 = what physics forces).

    A run that diverged (simulate: frozen at a non-finite state or beyond the divergence limit) has no
    figures: its frozen trajectory is not a response. It counts in ``diverged_share`` (and as unsafe) and
    nowhere else; the percentiles are of the other runs (``runs_measured``), undefined when none is left.
    """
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
            "unholdable_share_closed_form": None if (share := holdable_share(experiment)) is None else 1.0 - share,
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
    """Return the nominal plant with no noise and an ideal valve: what the envelope is drawn beside."""
    return run_experiment(experiment.with_changes(realism=Realism()), gains=gains, controller_type=controller_type)
