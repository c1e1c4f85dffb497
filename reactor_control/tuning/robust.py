"""
Robust tuning objective: a risk measure of J over N sampled plants with noise (the experiments' realism).

For candidate gains θ (one row per particle), sampled plants s = 0..N−1 (realism.py: the plant and its
noise depend on (seed, s) only) and experiments e:

    J_s(θ) = Σ_e [IAE_e,s(θ) / IAE_e,s(θ_e) + peak_weight · peak_e,s(θ) / peak_e,s(θ_e)]
             + effort_weight · Σ_e TV_e,s(θ)                 TV = Σ_k |u_k+1 − u_k|, peak = Mp or M_peak
    R(θ)   = mean_s J_s  |  p95_s J_s  |  CVaR_0.9 J_s (the mean of the worst 10 %)
             + CHATTER_PENALTY · Σ_e max(0, p50_s reversals_e,s(θ) − limit_e)      the chatter constraint

reversals are the README's measure (metrics.chatter_count: sign reversals of the significant |Δu| > 0.001), and
limit_e = reversal_limit (default 10, "no chattering") per 200 s of the test; a candidate over it pays more than
any gain in J is worth, so the swarm keeps to quiet valves. Besides the measurement filter tf the swarm may tune
the gap path (``tune_gap``: the derivative filter N, the gap g, its filter Tg and its gains Kg, Kgi;
reactor_control.laws.controllers): what a control engineer gives a loop on a noisy sensor; and the trip
(``tune_trip``: its level b, filter Tt, integral rate Kt and exit level c), the valve shut while the lightly
filtered reading is above the setpoint by more than b.

IAE on the true temperature; IAE_e,s(θ_e) is the experiment file's own controller (for the thesis files: the
thesis' gains) on the same plant with the same noise, so J_s = m + effort means "as good as the thesis on this
plant", and a plant no controller can hold (the valve saturated: physics) weighs like any other instead of
drowning the rest. A plant beyond the temperature limit or diverged costs +inf. The valve travel term is what makes the
optimiser use the measurement filter (tf, tuned with the gains) instead of passing noise to the valve.

The simulations are handed to ``mapper(function, argument_tuples) -> results`` (serial by default; the
`reactor-sim tune` command passes a Dask engine's), in chunks of particles × all plants.
"""
from __future__ import annotations

import numpy as np

from reactor_control.laws.controllers import Gains
from reactor_control.tuning.objective import (CHATTER_LIMIT, DEFAULT_SIGMA_BOUNDS, TUNED_PARAMETERS,
                                              default_bounds, tuning_experiments)
from reactor_control.loop.montecarlo import run_chunk
from reactor_control.loop.simulate import DIVERGENCE_LIMIT

RISKS = ("mean", "p95", "cvar")
CVAR_LEVEL = 0.9
DEFAULT_FILTER_BOUNDS = (0.0, 5.0)
#: the gap path's search box: derivative filter N, gap g (°C), its filter Tg (s), Kg, Kgi
GAP_PARAMETERS = ("n", "gap", "gap_filter", "gap_kp", "gap_ki")
DEFAULT_GAP_BOUNDS = ((0.1, 0.05, 0.0, 0.0, 0.0), (2.0, 0.25, 0.3, 10.0, 3.0))
#: the trip's search box: level b (°C), filter Tt (s), integral rate Kt (1/s), exit level c (°C)
TRIP_PARAMETERS = ("trip", "trip_filter", "trip_ki", "trip_exit")
DEFAULT_TRIP_BOUNDS = ((0.06, 0.02, 0.0, 0.0), (0.2, 0.2, 0.15, 0.12))
CHATTER_PENALTY = 1.0
REVERSALS_PER = 200.0
LANES_PER_TASK = 256
PEAK = {"setpoint": "Mp", "disturbance": "M_peak"}


def risk(values, measure: str) -> np.ndarray:
    """Return the risk measure over the last axis (plants) of J values; +inf stays +inf."""
    values = np.where(np.isnan(values), np.inf, np.asarray(values, dtype=float))
    if measure == "mean":
        return np.mean(values, axis=-1)
    if measure == "p95":
        return np.percentile(values, 95, axis=-1, method="inverted_cdf")
    if measure == "cvar":
        ordered = np.sort(values, axis=-1)
        tail = max(1, int(np.ceil((1.0 - CVAR_LEVEL) * values.shape[-1])))
        return np.mean(ordered[..., -tail:], axis=-1)
    raise ValueError(f"risk measure must be one of {RISKS}, got {measure!r}")


def serial_mapper(function, arguments):
    return [function(*args) for args in arguments]


class ScenarioObjective:
    """R(θ) of the module docstring; positions are rows of TUNED_PARAMETERS (+ σ) (+ tf)."""

    def __init__(self, experiments, controller_type: str = "tdof_npid", scenarios: int = 32,
                 risk_measure: str = "cvar", effort_weight: float = 0.01, tune_sigma: bool = False,
                 sigma: float = np.inf, tune_filter: bool = True, mapper=serial_mapper,
                 temperature_limit: float = DIVERGENCE_LIMIT, peak_weight: float = 0.0, tune_gap: bool = False,
                 reversal_limit: float = CHATTER_LIMIT, tune_trip: bool = False):
        if controller_type not in TUNED_PARAMETERS:
            raise ValueError(f"PSO tunes one of {sorted(TUNED_PARAMETERS)}, got {controller_type!r}")
        if risk_measure not in RISKS:
            raise ValueError(f"risk measure must be one of {RISKS}, got {risk_measure!r}")
        if not (isinstance(scenarios, (int, np.integer)) and scenarios >= 1):
            raise ValueError(f"scenarios must be an integer >= 1, got {scenarios!r}")
        for name, value in (("effort weight", effort_weight), ("peak weight", peak_weight)):
            if not (np.isfinite(value) and value >= 0.0):
                raise ValueError(f"{name} must be finite and >= 0, got {value!r}")
        if not reversal_limit >= 0.0:
            raise ValueError(f"reversal limit must be >= 0 (inf: none), got {reversal_limit!r}")
        self.peak_weight = float(peak_weight)
        self.tune_gap, self.tune_trip = tune_gap, tune_trip
        self.reversal_limit = float(reversal_limit)
        self.experiments = tuning_experiments(experiments)
        self.controller_type = controller_type
        self.scenarios = int(scenarios)
        self.risk_measure = risk_measure
        self.effort_weight = float(effort_weight)
        self.tune_sigma, self.tune_filter = tune_sigma, tune_filter
        self.mapper = mapper
        self.temperature_limit = temperature_limit
        self.names = TUNED_PARAMETERS[controller_type] + (("sigma",) if tune_sigma else ()) \
            + (("tf",) if tune_filter else ()) + (GAP_PARAMETERS if tune_gap else ()) \
            + (TRIP_PARAMETERS if tune_trip else ())
        self.fixed = self.experiments[0].gains.as_dict() | {"sigma": float(sigma)}
        if controller_type == "npid":
            self.fixed |= {"alpha": 0.0, "beta": 0.0}
        self.reference_iae, self.reference_peak = [], []
        for experiment in self.experiments:
            plants = np.arange(self.scenarios)
            (chunk,) = mapper(run_chunk, [(experiment, experiment.gains, experiment.controller_type, plants,
                                           temperature_limit)])
            value = chunk.figures["IAE"]
            if not (np.all(np.isfinite(value)) and np.all(value > 0.0)):
                raise ValueError(f"{experiment.source}: the file's own controller gives IAE {value.min()} on a "
                                 "sampled plant, which cannot scale the objective")
            self.reference_iae.append(value)
            peak = chunk.figures[PEAK[experiment.metric_kind]]
            self.reference_peak.append(np.where(peak > 0.0, peak, np.inf))

    @property
    def dimensions(self) -> int:
        return len(self.names)

    def default_bounds(self, sigma_bounds=DEFAULT_SIGMA_BOUNDS, filter_bounds=DEFAULT_FILTER_BOUNDS):
        lower, upper = default_bounds(self.controller_type, self.tune_sigma, sigma_bounds)
        if self.tune_filter:
            lower, upper = np.append(lower, filter_bounds[0]), np.append(upper, filter_bounds[1])
        if self.tune_gap:
            lower, upper = np.append(lower, DEFAULT_GAP_BOUNDS[0]), np.append(upper, DEFAULT_GAP_BOUNDS[1])
        if self.tune_trip:
            lower, upper = np.append(lower, DEFAULT_TRIP_BOUNDS[0]), np.append(upper, DEFAULT_TRIP_BOUNDS[1])
        return lower, upper

    def gains(self, positions) -> Gains:
        positions = np.atleast_2d(np.asarray(positions, dtype=float))
        values = {name: np.full(positions.shape[0], float(value)) for name, value in self.fixed.items()}
        for column, name in enumerate(self.names):
            values[name] = positions[:, column]
        return Gains(**values)

    def gains_dict(self, position) -> dict:
        return {name: float(value[0]) for name, value in self.gains(np.asarray(position)[None, :]).as_dict().items()}

    def scenario_costs(self, positions) -> np.ndarray:
        """J_s of every row of ``positions`` on every plant: shape (particles, scenarios)."""
        return self.costs_and_reversals(positions)[0]

    def costs_and_reversals(self, positions) -> tuple[np.ndarray, np.ndarray]:
        """J_s (particles, scenarios) and each experiment's p50 of reversals per 200 s (experiments, particles)."""
        positions = np.atleast_2d(np.asarray(positions, dtype=float))
        particles = positions.shape[0]
        plants = np.arange(self.scenarios)
        tasks, owners = [], []
        per_task = max(1, LANES_PER_TASK // self.scenarios)
        for e, experiment in enumerate(self.experiments):
            for start in range(0, particles, per_task):
                rows = np.arange(start, min(start + per_task, particles))
                gains = self.gains(np.repeat(positions[rows], self.scenarios, axis=0))
                tasks.append((experiment, gains, self.controller_type, np.tile(plants, len(rows)),
                              self.temperature_limit))
                owners.append((e, rows))
        cost = np.zeros((particles, self.scenarios))
        reversals = np.zeros((len(self.experiments), particles))
        for (e, rows), chunk in zip(owners, self.mapper(run_chunk, tasks)):
            figures = chunk.figures
            experiment = self.experiments[e]
            lane_cost = figures["IAE"] / np.tile(self.reference_iae[e], len(rows)) \
                + self.effort_weight * figures["travel"]
            if self.peak_weight:
                lane_cost = lane_cost + self.peak_weight * figures[PEAK[experiment.metric_kind]] \
                    / np.tile(self.reference_peak[e], len(rows))
            lane_cost = np.where(figures["unsafe"] | ~np.isfinite(lane_cost), np.inf, lane_cost)
            cost[rows] += lane_cost.reshape(len(rows), self.scenarios)
            per_200_s = figures["reversals"].reshape(len(rows), self.scenarios) * REVERSALS_PER / experiment.duration
            reversals[e, rows] = np.percentile(per_200_s, 50, axis=1, method="inverted_cdf")
        return cost, reversals

    def __call__(self, positions) -> np.ndarray:
        cost, reversals = self.costs_and_reversals(positions)
        excess = np.sum(np.maximum(reversals - self.reversal_limit, 0.0), axis=0) if np.isfinite(self.reversal_limit) \
            else 0.0
        return risk(cost, self.risk_measure) + CHATTER_PENALTY * excess
