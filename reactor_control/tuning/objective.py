"""
The tuning objective: IAEU (eq. 4.18) over one or several experiments, with optional penalties.

For a batch of candidate gain sets θ (one row per particle) and experiments e = 1..m (e.g. the thesis'
setpoint and disturbance tests at once, all simulated with the same gains, one batch per experiment):

    J(θ) = Σ_e IAEU_e(θ) / IAEU_e(θ_e)                          IAEU_e = ∫ |e| + w·|u − u0| dt, eq. 4.18
         + overshoot_weight · Σ_setpoint-tests max(0, Mp(θ) − overshoot_limit)          (Mp in %)
         + effort_weight    · Σ_e TV_e(θ)                  TV = Σ_k |u_k+1 − u_k|, the actuator travel
         + chatter_weight   · Σ_e chatter_e(θ)

Each experiment's IAEU is divided by the IAEU of the experiment file's own controller θ_e (for the
thesis' files: the thesis' gains), so tests of very different scale (setpoint IAE ≈ 160, disturbance
IAE ≈ 0.05) weigh alike and J = m means "as good as the file's controller". A diverged run costs +inf.

Chatter measure (``chatter_count``): the number of sign reversals of the significant input increments,
Δu_k = u_k+1 − u_k with |Δu_k| > CHATTER_THRESHOLD (0.1 % of the actuator range [0, 1]); increments
below the threshold are skipped, so a reversal is counted between consecutive significant increments
of opposite sign. A smooth, damped response has a handful (the thesis' gains: 0-6 per test); a loop
that chatters reverses almost every sample (thousands in 4000 samples). A run "does not chatter"
when its count is at most CHATTER_LIMIT = 10.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from reactor_control.laws.controllers import Gains
from reactor_sim.plant import metrics
from reactor_sim.plant.metrics import chatter_count, total_variation
from reactor_control.loop.experiment import evaluate
from reactor_sim.plant.model import steady_input
from reactor_control.loop.simulate import experiment_samples, lane_outputs, run_experiment

TUNED_PARAMETERS = {"npid": ("kp", "ki", "kd"), "tdof_npid": ("kp", "ki", "kd", "alpha", "beta")}
DEFAULT_BOUNDS = {  # thesis Table 5.2
    "npid": ((0.0, 0.0, 0.0), (3.0, 3.0, 3.0)),
    "tdof_npid": ((0.0, 0.0, 0.0, 0.0, 0.0), (5.0, 2.0, 2.0, 1.0, 1.0)),
}
DEFAULT_SIGMA_BOUNDS = (0.1, 10.0)
CHATTER_LIMIT = 10


def default_bounds(controller_type: str, tune_sigma: bool = False, sigma_bounds=DEFAULT_SIGMA_BOUNDS):
    """Table 5.2's search box for the controller, with σ's range appended when σ is tuned."""
    lower, upper = (list(b) for b in DEFAULT_BOUNDS[controller_type])
    if tune_sigma:
        lower.append(sigma_bounds[0])
        upper.append(sigma_bounds[1])
    return np.array(lower), np.array(upper)


@dataclass(frozen=True)
class Penalties:
    """Optional penalty terms of J (module docstring); None / 0 switches a term off."""

    overshoot_limit: float | None = None
    overshoot_weight: float = 1.0
    effort_weight: float = 0.0
    chatter_weight: float = 0.0

    def __post_init__(self):
        if self.overshoot_limit is not None and not (np.isfinite(self.overshoot_limit) and self.overshoot_limit >= 0):
            raise ValueError(f"overshoot limit must be a finite percentage >= 0, got {self.overshoot_limit!r}")
        for name in ("overshoot_weight", "effort_weight", "chatter_weight"):
            value = getattr(self, name)
            if not (np.isfinite(value) and value >= 0.0):
                raise ValueError(f"{name.replace('_', ' ')} must be finite and >= 0, got {value!r}")


def tuning_experiments(experiments) -> list:
    """Return the experiments as a list, each a setpoint or disturbance test (what the objectives measure)."""
    for experiment in experiments:
        if experiment.metric_kind not in ("setpoint", "disturbance"):
            raise ValueError(f"{experiment.source}: tuning needs a setpoint or disturbance test, "
                             f"got metrics.kind {experiment.metric_kind!r}")
    return list(experiments)


class Objective:
    """
    J(θ) of the module docstring for a controller type over a list of experiments.

    The tuned vector is TUNED_PARAMETERS[controller_type], followed by σ when ``tune_sigma``. Fields not
    tuned come from ``fixed`` (default: the first experiment's gains, with σ = ``sigma``).
    """

    def __init__(self, experiments, controller_type: str = "tdof_npid", w: float = 0.0, tune_sigma: bool = False,
                 sigma: float = np.inf, penalties: Penalties = Penalties()):
        if controller_type not in TUNED_PARAMETERS:
            raise ValueError(f"PSO tunes one of {sorted(TUNED_PARAMETERS)}, got {controller_type!r}")
        if not experiments:
            raise ValueError("at least one experiment is needed to tune on")
        if not (np.isfinite(w) and w >= 0.0):
            raise ValueError(f"IAEU weight w must be finite and >= 0, got {w!r}")
        if np.isnan(sigma) or sigma <= 0.0:
            raise ValueError(f"sigma must be > 0 (inf: linear integral), got {sigma!r}")
        self.experiments = tuning_experiments(experiments)
        self.controller_type = controller_type
        self.w = float(w)
        self.tune_sigma = tune_sigma
        self.penalties = penalties
        self.names = TUNED_PARAMETERS[controller_type] + (("sigma",) if tune_sigma else ())
        self.fixed = self.experiments[0].gains.as_dict() | {"sigma": float(sigma)}
        if controller_type == "npid":
            self.fixed |= {"alpha": 0.0, "beta": 0.0}
        self.samples = [experiment_samples(e) for e in self.experiments]    # profiles sampled once
        self._outputs = [lane_outputs(0, len(s.t)) for s in self.samples]    # trajectories, reused batch to batch
        self.reference_iaeu = np.array([self._iaeu(e, run_experiment(e, samples=s))
                                        for e, s in zip(self.experiments, self.samples)]).ravel()
        for experiment, value in zip(self.experiments, self.reference_iaeu):
            if not (np.isfinite(value) and value > 0.0):
                raise ValueError(f"{experiment.source}: the file's own controller gives IAEU {value}, "
                                 "which cannot scale the objective")

    @property
    def dimensions(self) -> int:
        return len(self.names)

    def default_bounds(self, sigma_bounds=DEFAULT_SIGMA_BOUNDS):
        return default_bounds(self.controller_type, self.tune_sigma, sigma_bounds)

    def gains(self, positions) -> Gains:
        """Return the gain sets of the rows of ``positions`` (shape (n, dimensions)) as one batched Gains."""
        positions = np.atleast_2d(np.asarray(positions, dtype=float))
        batch = positions.shape[0]
        values = {name: np.full(batch, float(value)) for name, value in self.fixed.items()}
        for column, name in enumerate(self.names):
            values[name] = positions[:, column]
        return Gains(**values)

    def gains_dict(self, position) -> dict:
        """One position as a plain dict of all gain fields (floats)."""
        return {name: float(value[0]) for name, value in self.gains(np.asarray(position)[None, :]).as_dict().items()}

    def _iaeu(self, experiment, result):
        u0 = float(steady_input(result.ys[-1], experiment.reactor))
        return metrics.iaeu(result.t, result.ys, result.y, result.u, u0, self.w)

    def __call__(self, positions) -> np.ndarray:
        """J of each row of ``positions``, the rows simulated as one batch per experiment."""
        return self.cost_of(self.gains(positions))

    def scalar_cost(self, position) -> float:
        """J of one position, simulated alone with scalar gains (the unbatched reference path)."""
        return float(self.cost_of(Gains(**self.gains_dict(position))))

    def cost_of(self, gains: Gains) -> np.ndarray:
        """J of a Gains (scalar or batched)."""
        cost = np.zeros(np.shape(gains.kp))
        lanes = cost.size
        for index, (experiment, samples, scale) in enumerate(zip(self.experiments, self.samples, self.reference_iaeu)):
            if len(self._outputs[index][3]) != lanes:
                self._outputs[index] = lane_outputs(lanes, len(samples.t))
            result = run_experiment(experiment, gains=gains, controller_type=self.controller_type, samples=samples,
                                    outputs=self._outputs[index])
            cost = cost + self._iaeu(experiment, result) / scale
            if self.penalties.overshoot_limit is not None and experiment.metric_kind == "setpoint":
                mp = metrics.overshoot(result.y, experiment.initial_state[2], result.ys[-1])
                cost = cost + self.penalties.overshoot_weight * np.maximum(mp - self.penalties.overshoot_limit, 0.0)
            if self.penalties.effort_weight:
                cost = cost + self.penalties.effort_weight * total_variation(result.u)
            if self.penalties.chatter_weight:
                cost = cost + self.penalties.chatter_weight * chatter_count(result.u)
            cost = np.where(result.diverged | ~np.isfinite(cost), np.inf, cost)
        return cost


def assess(experiment, gains: Gains, controller_type: str) -> dict:
    """Return the experiment's metrics (as `reactor-sim simulate` prints them) for one gain set, plus chatter and TV."""
    result = run_experiment(experiment, gains=gains, controller_type=controller_type)
    figures = evaluate(experiment, result.t, result.ys, result.y, result.u)
    figures["chatter"] = int(chatter_count(result.u))
    figures["TV_u"] = float(total_variation(result.u))
    figures["diverged"] = bool(result.diverged)
    return figures


def bang_bang_bound(experiment, secant_iterations: int = 6) -> dict:
    """
    Return the least IAE any controller with u in [0, 1] reaches on a setpoint step (the bang-bang bound).

    Time-optimal on the sample grid: at each sample the input that brings y_k+1 as close to ys_k+1 as
    the saturation allows (u = 1 while the setpoint is more than a step away, then the input that lands
    y on ys and holds it), found per step by the secant method on one RK4 step of the model (y_k+1 is
    affine in u up to the reaction terms). 25 → 50 °C on the thesis model: IAE 81.56, no overshoot.
    """
    from reactor_sim.plant.model import rk4_step
    from reactor_sim.sample_grid import sample_times

    t = sample_times(experiment.h, experiment.duration)
    ys = np.asarray(experiment.setpoint(t), dtype=float)
    x = np.asarray(experiment.initial_state, dtype=float)
    y = np.empty(len(t))
    disturbance = np.asarray(experiment.disturbance(t), dtype=float)

    def landing(state, u, k):
        return rk4_step(state, u, disturbance[k], experiment.h, experiment.reactor)[2] - ys[min(k + 1, len(t) - 1)]

    for k in range(len(t)):
        y[k] = x[2]
        low, high = landing(x, 0.0, k), landing(x, 1.0, k)
        if high <= 0.0:
            u = 1.0
        elif low >= 0.0:
            u = 0.0
        else:
            u_a, f_a, u_b, f_b = 0.0, low, 1.0, high
            for _ in range(secant_iterations):
                if f_b == f_a:
                    break
                u_a, f_a, u_b = u_b, f_b, u_b - f_b * (u_b - u_a) / (f_b - f_a)
                f_b = landing(x, u_b, k)
            u = float(np.clip(u_b, 0.0, 1.0))
        x = rk4_step(x, u, disturbance[k], experiment.h, experiment.reactor)
    y_initial, y_final = float(y[0]), float(ys[-1])
    ts = metrics.settling_time(t, y, y_initial, y_final, experiment.band, experiment.settling_base)
    return {"IAE": float(metrics.iae(t, ys, y)), "Mp": float(metrics.overshoot(y, y_initial, y_final)),
            "ts": None if np.isnan(ts) else float(ts)}
