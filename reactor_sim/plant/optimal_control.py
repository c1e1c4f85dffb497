"""
Yield-optimal batch operation by direct collocation (CasADi + IPOPT).

The batch A → B → C (eq. 3.25) exists to make B: maximise C_B(t_f) over one batch. Two problems:

- free temperature (``optimal_temperature``): T(t) itself is the control, T_min ≤ T ≤ T_max, on the two
  concentration states (the classic benchmark of dynamic optimisation: with k1 = 4000·e^(−2500/T),
  k2 = 620 000·e^(−5000/T) per hour, 298–398 K and one hour the optimum is C_B(t_f) = 0.6108);
- the jacket as it is (``optimal_jacket``): the full three-state model with u ∈ [0, 1] piecewise constant,
  T(0) the plant's initial temperature, optional path limits T ≤ T_max and |du/dt| ≤ rate.

Both are transcribed by Radau collocation (degree 3 on each of N equal intervals, control piecewise
constant per interval) and solved by IPOPT. The CasADi model is ``casadi_derivatives``; it equals
reactor_sim.plant.model.derivatives (tests/test_optimal_control.py checks it).
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np

from reactor_sim.plant.model import (KELVIN, ZERO_CELSIUS_IN_KELVIN, ReactorParameters, arrhenius_singular_band,
                                     rate_constants, rk4_step)
from reactor_sim.sample_grid import sample_count

COLLOCATION_DEGREE = 3
#: show_eval_warnings off: CasADi prints an iterate's Inf on stdout (it broke --json); IPOPT retries a shorter step
DEFAULT_IPOPT_OPTIONS = {"ipopt.print_level": 0, "ipopt.tol": 1e-10, "ipopt.max_iter": 3000, "print_time": False,
                         "ipopt.sb": "yes", "show_eval_warnings": False}


class OptimisationError(RuntimeError):
    """IPOPT did not find an optimum (the message says what it returned)."""


@dataclass
class OptimalOperation:
    """
    An optimal batch on the grid t_0 = 0 < t_1 < ... < t_N = duration (interval boundaries).

    ``temperature`` (°C), ``c_a``, ``c_b`` at the boundaries (N + 1); ``control`` on the intervals (N):
    u for the jacket problem, T (°C) for the free-temperature problem.
    """

    problem: str
    t: np.ndarray
    c_a: np.ndarray
    c_b: np.ndarray
    temperature: np.ndarray
    control: np.ndarray
    status: str
    iterations: int
    solve_time_s: float
    constraints: dict = field(default_factory=dict)

    @property
    def c_b_final(self) -> float:
        return float(self.c_b[-1])

    def setpoint_spec(self) -> dict:
        """Return the optimal temperature as a setpoint profile (piecewise-linear table, reactor_sim.plant.profiles)."""
        return {"profile": "table", "points": [[float(t), float(v)] for t, v in zip(self.t, self.temperature)]}


def casadi_rate_constants(temperature, params: ReactorParameters):
    """k1(T), k2(T) (eq. 3.3, 3.4) for CasADi expressions; T in °C as in the model."""
    import casadi as ca

    t_abs = temperature + ZERO_CELSIUS_IN_KELVIN if params.arrhenius_unit == KELVIN else temperature
    return (params.a10 * ca.exp(-params.e1 / (params.r * t_abs)),
            params.a20 * ca.exp(-params.e2 / (params.r * t_abs)))


def casadi_derivatives(x, u, d, params: ReactorParameters):
    """dx/dt of eq. 3.25 for CasADi expressions, x = [C_A, C_B, T] (the same as model.derivatives)."""
    import casadi as ca

    c_a, c_b, temperature = x[0], x[1], x[2]
    k1, k2 = casadi_rate_constants(temperature, params)
    r1 = k1 * c_a * c_a
    r2 = k2 * c_b
    d_temperature = (params.gamma1 * r1 + params.gamma2 * r2 + params.alpha1 + params.alpha2 * temperature
                     + (params.beta1 + params.beta2 * temperature) * u + d)
    return ca.vertcat(-r1, r1 - r2, d_temperature)


def collocation_matrices(degree: int):
    """Radau points tau_0 = 0 < tau_1..tau_d = 1, derivative matrix C[j, r] and end weights D[j]."""
    import casadi as ca

    tau = np.append(0.0, ca.collocation_points(degree, "radau"))
    c = np.zeros((degree + 1, degree + 1))
    end = np.zeros(degree + 1)
    for j in range(degree + 1):
        basis = np.poly1d([1.0])
        for r in range(degree + 1):
            if r != j:
                basis *= np.poly1d([1.0, -tau[r]]) / (tau[j] - tau[r])
        end[j] = basis(1.0)
        derivative = np.polyder(basis)
        for r in range(degree + 1):
            c[j, r] = derivative(tau[r])
    return tau, c, end


class _Transcription:
    """Decision variables, constraints and bounds of one collocation NLP."""

    def __init__(self):
        self.w, self.w0, self.lbw, self.ubw = [], [], [], []
        self.g, self.lbg, self.ubg = [], [], []

    def variable(self, name, size, lower, upper, guess):
        import casadi as ca

        v = ca.SX.sym(name, size)
        self.w.append(v)
        self.lbw += list(np.broadcast_to(lower, size))
        self.ubw += list(np.broadcast_to(upper, size))
        self.w0 += list(np.broadcast_to(guess, size))
        return v

    def constrain(self, expression, lower, upper):
        size = expression.shape[0]
        self.g.append(expression)
        self.lbg += list(np.broadcast_to(lower, size))
        self.ubg += list(np.broadcast_to(upper, size))

    def solve(self, objective, options: dict):
        import casadi as ca

        nlp = {"x": ca.vertcat(*self.w), "f": objective, "g": ca.vertcat(*self.g)}
        solver = ca.nlpsol("solver", "ipopt", nlp, {**DEFAULT_IPOPT_OPTIONS, **options})
        started = time.perf_counter()
        solution = solver(x0=self.w0, lbx=self.lbw, ubx=self.ubw, lbg=self.lbg, ubg=self.ubg)
        elapsed = time.perf_counter() - started
        stats = solver.stats()
        if not stats["success"]:
            raise OptimisationError(f"IPOPT: {stats['return_status']} after {stats['iter_count']} iterations")
        return np.asarray(solution["x"]).ravel(), stats, elapsed


def _collocate(nlp: _Transcription, dynamics, x_start, control, dt, size, guess, lower, upper, tag, path=None):
    """Radau collocation of one interval: returns the state at its end; ``path`` constrains each point."""
    tau, c, end = collocation_matrices(COLLOCATION_DEGREE)
    points = [nlp.variable(f"{tag}_{j}", size, lower, upper, guess) for j in range(1, COLLOCATION_DEGREE + 1)]
    states = [x_start, *points]
    for j in range(1, COLLOCATION_DEGREE + 1):
        slope = sum(c[r, j] * states[r] for r in range(COLLOCATION_DEGREE + 1))
        nlp.constrain(dt * dynamics(states[j], control) - slope, 0.0, 0.0)
        if path is not None:
            path(states[j])
    return sum(end[r] * states[r] for r in range(COLLOCATION_DEGREE + 1))


def objective_scaling(product_guess: float) -> dict:
    """
    Return IPOPT's scaling of −C_B(t_f) to order one at the initial guess.

    Unscaled, a product of 1e-11 (the celsius Arrhenius law's: its rates are tiny) has gradients below IPOPT's
    tolerance, and the guess came back as the optimum.
    """
    return {"ipopt.obj_scaling_factor": 1.0 / product_guess} if math.isfinite(product_guess) and product_guess > 0 \
        else {}


def _product_at(params, c_a0, c_b0, temperature, duration, steps=1000) -> float:
    """C_B(t_f) at a constant temperature (RK4 of the two concentration states): the free problem's guess."""
    k1, k2 = (float(k) for k in rate_constants(temperature, params))
    h, x = duration / steps, np.array([c_a0, c_b0], dtype=float)

    def slope(c):
        return np.array([-k1 * c[0] ** 2, k1 * c[0] ** 2 - k2 * c[1]])
    for _ in range(steps):
        s1 = slope(x)
        s2 = slope(x + 0.5 * h * s1)
        s3 = slope(x + 0.5 * h * s2)
        s4 = slope(x + h * s3)
        x = x + h / 6.0 * (s1 + 2 * s2 + 2 * s3 + s4)
    return float(x[1])


def _state_guess(params, x0, u, duration, intervals):
    """States at the interval boundaries for a constant u (a feasible start for IPOPT)."""
    steps_per_interval = 20
    h = duration / intervals / steps_per_interval
    x = np.asarray(x0, dtype=float)
    guess = [x]
    for _ in range(intervals):
        for _ in range(steps_per_interval):
            x = rk4_step(x, u, 0.0, h, params)
        guess.append(x)
    return np.array(guess)


def optimal_temperature(params: ReactorParameters, duration: float, c_a0: float = 1.0, c_b0: float = 0.0,
                        t_min: float = 24.85, t_max: float = 124.85, intervals: int = 100,
                        options: dict | None = None) -> OptimalOperation:
    """Maximise C_B(t_f) with T(t) ∈ [t_min, t_max] (°C) the control, piecewise constant on ``intervals``."""
    import casadi as ca

    if not t_min < t_max:
        raise ValueError(f"t_min must be below t_max, got {t_min} and {t_max}")

    def dynamics(x, temperature):
        k1, k2 = casadi_rate_constants(temperature, params)
        return ca.vertcat(-k1 * x[0] ** 2, k1 * x[0] ** 2 - k2 * x[1])

    nlp = _Transcription()
    dt = duration / intervals
    x = nlp.variable("x0", 2, [c_a0, c_b0], [c_a0, c_b0], [c_a0, c_b0])
    boundaries, controls = [x], []
    scaling = objective_scaling(_product_at(params, c_a0, c_b0, 0.5 * (t_min + t_max), duration))
    for k in range(intervals):
        temperature = nlp.variable(f"T{k}", 1, t_min, t_max, 0.5 * (t_min + t_max))
        x_end = _collocate(nlp, dynamics, x, temperature, dt, 2, [c_a0, c_b0], 0.0, c_a0 + c_b0, f"xc{k}")
        x = nlp.variable(f"x{k + 1}", 2, 0.0, c_a0 + c_b0, [c_a0, c_b0])
        nlp.constrain(x_end - x, 0.0, 0.0)
        boundaries.append(x)
        controls.append(temperature)
    values, stats, elapsed = nlp.solve(-x[1], {**scaling, **(options or {})})
    pick = ca.Function("pick", [ca.vertcat(*nlp.w)], [ca.horzcat(*boundaries), ca.vertcat(*controls)])
    states, temperatures = (np.asarray(v) for v in pick(values))
    temperatures = temperatures.ravel()
    # the temperature at the boundaries: each interval's value, the last one held to the end
    return OptimalOperation(problem="free temperature", t=np.linspace(0.0, duration, intervals + 1),
                            c_a=states[0], c_b=states[1], temperature=np.append(temperatures, temperatures[-1]),
                            control=temperatures, status=stats["return_status"], iterations=stats["iter_count"],
                            solve_time_s=elapsed, constraints={"t_min": t_min, "t_max": t_max})


def optimal_jacket(params: ReactorParameters, duration: float, initial_state, intervals: int = 120,
                   t_max: float | None = None, rate_limit: float | None = None,
                   options: dict | None = None) -> OptimalOperation:
    """
    Maximise C_B(t_f) on the full model with u ∈ [0, 1] piecewise constant on ``intervals``, x(0) = initial_state.

    Optional path limits T ≤ t_max (°C, at every collocation point) and |du/dt| ≤ rate_limit (1/s, between consecutive
    intervals: |u_k+1 − u_k| ≤ rate_limit·Δt).
    """
    import casadi as ca

    initial_state = np.asarray(initial_state, dtype=float)
    if t_max is not None and not t_max > initial_state[2]:
        raise ValueError(f"t_max must be above the initial temperature {initial_state[2]} °C, got {t_max}")
    if rate_limit is not None and not rate_limit > 0:
        raise ValueError(f"rate_limit must be > 0, got {rate_limit}")

    def dynamics(x, u):
        return casadi_derivatives(x, u, 0.0, params)

    def path(x):
        if t_max is not None:
            nlp.constrain(x[2], -np.inf, t_max)

    guess = _state_guess(params, initial_state, 0.5, duration, intervals)
    c_total = initial_state[0] + initial_state[1]
    band_low, band_high = arrhenius_singular_band(params)
    # T stays above the Arrhenius law's singular band the plant starts above (celsius: 0 °C)
    lowest = max(-50.0, band_high + 1e-3) if initial_state[2] > band_high else -50.0
    lower, upper = [0.0, 0.0, lowest], [c_total, c_total, 400.0]
    nlp = _Transcription()
    dt = duration / intervals
    x = nlp.variable("x0", 3, initial_state, initial_state, initial_state)
    boundaries, controls = [x], []
    for k in range(intervals):
        u = nlp.variable(f"u{k}", 1, 0.0, 1.0, 0.5)
        if rate_limit is not None and controls:
            nlp.constrain(u - controls[-1], -rate_limit * dt, rate_limit * dt)
        x_end = _collocate(nlp, dynamics, x, u, dt, 3, guess[k + 1], lower, upper, f"xc{k}", path)
        x = nlp.variable(f"x{k + 1}", 3, lower, upper, guess[k + 1])
        nlp.constrain(x_end - x, 0.0, 0.0)
        boundaries.append(x)
        controls.append(u)
    values, stats, elapsed = nlp.solve(-x[1], {**objective_scaling(float(guess[-1][1])), **(options or {})})
    pick = ca.Function("pick", [ca.vertcat(*nlp.w)], [ca.horzcat(*boundaries), ca.vertcat(*controls)])
    states, u_values = (np.asarray(v) for v in pick(values))
    return OptimalOperation(problem="jacket", t=np.linspace(0.0, duration, intervals + 1), c_a=states[0],
                            c_b=states[1], temperature=states[2], control=np.clip(u_values.ravel(), 0.0, 1.0),
                            status=stats["return_status"], iterations=stats["iter_count"], solve_time_s=elapsed,
                            constraints={"t_max": t_max, "rate_limit": rate_limit})


def simulate_input(params: ReactorParameters, initial_state, t_grid, u_intervals, h: float) -> np.ndarray:
    """Return the plant's RK4 (step h) under a piecewise-constant u: the states at every k·h (check of an optimum)."""
    n = sample_count(t_grid[-1], h)
    x = np.asarray(initial_state, dtype=float)
    states = np.empty((n + 1, 3))
    states[0] = x
    index = np.minimum(np.searchsorted(t_grid, np.arange(n) * h + 0.5 * h, side="right") - 1, len(u_intervals) - 1)
    for k in range(n):
        x = rk4_step(x, float(u_intervals[index[k]]), 0.0, h, params)
        states[k + 1] = x
    return states
