"""
Economic NMPC of the batch (the literature baseline): maximise C_B(t_f) over the rest of the batch.

Every ``period`` s the controller measures x = [C_A, C_B, T], solves the yield problem of
reactor_sim.plant.optimal_control from x to the end of the batch (shrinking horizon: one control move per
period up to t_f, Radau collocation, u ∈ [0, 1], optional T ≤ T_max and |du/dt| ≤ rate on the moves,
the first move against the u applied now) and applies the first move until the next solve.

One NLP is built once: the intervals past t_f get length 0 (a parameter), so the problem keeps its shape
as the horizon shrinks and each solve after the first is warm-started from the previous primal-dual
solution, shifted by one move (IPOPT's warm_start_init_point; the first solve starts cold).
IPOPT is bounded by ``max_iterations`` and ``max_solve_time`` (CPU s); a failed or cut-off solve never
raises: the next move of the last good plan is applied (``safe_u`` when there is none) and counted.
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np

from reactor_control.laws.settings import NMPCSettings
from reactor_sim.plant.model import ReactorParameters
from reactor_sim.plant.optimal_control import COLLOCATION_DEGREE, casadi_derivatives, collocation_matrices

#: IPOPT starts from the shifted previous primal-dual solution, close to the bounds it was at
WARM_START_OPTIONS = {"ipopt.warm_start_init_point": "yes", "ipopt.warm_start_bound_push": 1e-9,
                      "ipopt.warm_start_bound_frac": 1e-9, "ipopt.warm_start_mult_bound_push": 1e-9,
                      "ipopt.mu_init": 1e-5}
#: weight of Σ(Δu)² in the objective: makes the moves past t_f (no effect on C_B) and flat directions unique
MOVE_REGULARISATION = 1e-8


@dataclass
class SolveRecord:
    """One NMPC solve: when, how long (wall s), IPOPT's status and iterations, the move applied, fallback or not."""

    t: float
    solve_time_s: float
    iterations: int
    status: str
    u: float
    fallback: bool


@dataclass
class NMPCDiagnostics:
    solves: list = field(default_factory=list)

    @property
    def failures(self) -> int:
        return sum(record.fallback for record in self.solves)

    def solve_times(self) -> np.ndarray:
        return np.array([record.solve_time_s for record in self.solves])


class YieldNMPC:
    """The shrinking-horizon yield NMPC above for one reactor; ``move(t, x, u_now)`` gives the u to apply."""

    def __init__(self, params: ReactorParameters, settings: NMPCSettings):
        import casadi as ca

        self.params = params
        self.settings = settings
        self.moves = int(math.ceil(settings.batch_end / settings.period - 1e-9))
        self.diagnostics = NMPCDiagnostics()
        self.plan: tuple[float, np.ndarray] | None = None     # (t of its first move, moves)
        tau, c, end = collocation_matrices(COLLOCATION_DEGREE)
        x0, u_now = ca.SX.sym("x0", 3), ca.SX.sym("u_now")
        lengths = ca.SX.sym("dt", self.moves)
        w, lbw, ubw, g, self.lbg, self.ubg = [], [], [], [], [], []
        u_vars, x_vars = [], []
        x = x0
        previous_u = u_now
        regularisation = 0
        for i in range(self.moves):
            u = ca.SX.sym(f"u{i}")
            w.append(u)
            lbw.append(0.0)
            ubw.append(1.0)
            u_vars.append(u)
            if math.isfinite(settings.rate_limit):
                g.append(u - previous_u)
                self.lbg.append(-settings.rate_limit * settings.period)
                self.ubg.append(settings.rate_limit * settings.period)
            regularisation += (u - previous_u) ** 2
            previous_u = u
            points = [ca.SX.sym(f"x{i}_{j}", 3) for j in range(1, COLLOCATION_DEGREE + 1)]
            for p in points:
                w.append(p)
                lbw += [0.0, 0.0, -50.0]
                ubw += [10.0, 10.0, 400.0]
                x_vars.append(p)
            states = [x, *points]
            for j in range(1, COLLOCATION_DEGREE + 1):
                slope = sum(c[r, j] * states[r] for r in range(COLLOCATION_DEGREE + 1))
                g.append(lengths[i] * casadi_derivatives(states[j], u, 0.0, params) - slope)
                self.lbg += [0.0] * 3
                self.ubg += [0.0] * 3
                if math.isfinite(settings.t_max):
                    g.append(states[j][2])
                    self.lbg.append(-math.inf)
                    self.ubg.append(settings.t_max)
            boundary = ca.SX.sym(f"x{i + 1}", 3)   # the interval's end as a variable: the Jacobian stays banded
            w.append(boundary)
            lbw += [0.0, 0.0, -50.0]
            ubw += [10.0, 10.0, 400.0]
            g.append(sum(end[r] * states[r] for r in range(COLLOCATION_DEGREE + 1)) - boundary)
            self.lbg += [0.0] * 3
            self.ubg += [0.0] * 3
            x = boundary
            if i == 0:
                self.g_block = len(self.lbg)
        self.lbw, self.ubw = lbw, ubw
        nlp = {"x": ca.vertcat(*w), "p": ca.vertcat(x0, u_now, lengths),
               "f": -x[1] + MOVE_REGULARISATION * regularisation, "g": ca.vertcat(*g)}
        options = {"ipopt.print_level": 0, "print_time": False, "ipopt.sb": "yes", "ipopt.tol": 1e-9,
                   "ipopt.max_iter": settings.max_iterations, "ipopt.max_cpu_time": settings.max_solve_time,
                   "error_on_fail": False}
        self.cold_solver = ca.nlpsol("nmpc_cold", "ipopt", nlp, options)
        self.warm_solver = ca.nlpsol("nmpc_warm", "ipopt", nlp, {**options, **WARM_START_OPTIONS})
        self.pick_u = ca.Function("pick_u", [ca.vertcat(*w)], [ca.vertcat(*u_vars)])
        self.w_guess: tuple | None = None     # (primal, bound multipliers, constraint multipliers) of the last solve
        self.unknowns = sum(v.shape[0] for v in w)
        self.block = 1 + 3 * (COLLOCATION_DEGREE + 1)

    def interval_lengths(self, t: float) -> np.ndarray:
        """Length of each move's interval from t: period up to t_f (the last one shortened), then 0."""
        starts = t + self.settings.period * np.arange(self.moves)
        return np.clip(self.settings.batch_end - starts, 0.0, self.settings.period)

    def initial_guess(self, x) -> dict:
        """Return the previous primal-dual solution shifted by one move (warm start), else u = 0.5 and x held."""
        if self.w_guess is None:
            block = np.concatenate([[0.5], np.tile(np.asarray(x, dtype=float), COLLOCATION_DEGREE + 1)])
            return {"x0": np.tile(block, self.moves)}
        w, lam_x, lam_g = self.w_guess
        return {"x0": _shift(w, self.block), "lam_x0": _shift(lam_x, self.block), "lam_g0": _shift(lam_g, self.g_block)}

    def move(self, t: float, x, u_now: float) -> float:
        """
        Return the u to apply from t (one period), solving from the measured x; never raises on a solver failure.

        At or after the batch end nothing is left to decide: u_now is held, no solve.
        """
        if t >= self.settings.batch_end - 1e-9 * self.settings.period:
            return float(u_now)
        x = np.asarray(x, dtype=float)
        started = time.perf_counter()
        status, iterations, u, fallback = "not solved", 0, None, True
        try:
            if not np.all(np.isfinite(x)):
                raise ValueError(f"non-finite state {x.tolist()}")
            solver = self.cold_solver if self.w_guess is None else self.warm_solver
            solution = solver(**self.initial_guess(x), p=np.concatenate([x, [u_now], self.interval_lengths(t)]),
                              lbx=self.lbw, ubx=self.ubw, lbg=self.lbg, ubg=self.ubg)
            stats = solver.stats()
            status, iterations = stats["return_status"], int(stats["iter_count"])
            if stats["success"]:
                w = np.asarray(solution["x"]).ravel()
                self.w_guess = (w, np.asarray(solution["lam_x"]).ravel(), np.asarray(solution["lam_g"]).ravel())
                moves = np.clip(np.asarray(self.pick_u(w)).ravel(), 0.0, 1.0)
                self.plan = (t, moves)
                u, fallback = float(moves[0]), False
        except (RuntimeError, ValueError) as error:
            status = f"error: {error}"
        if fallback:
            u = self.fallback_u(t)
        self.diagnostics.solves.append(SolveRecord(t, time.perf_counter() - started, iterations, status, u, fallback))
        return u

    def fallback_u(self, t: float) -> float:
        """Return the last good plan's move for t, else safe_u."""
        if self.plan is None:
            return self.settings.safe_u
        start, moves = self.plan
        index = int(round((t - start) / self.settings.period))
        return float(moves[index]) if 0 <= index < len(moves) else self.settings.safe_u


def _shift(values: np.ndarray, block: int) -> np.ndarray:
    """Drop the first move's block, repeat the last one (the plan one period later)."""
    return np.concatenate([values[block:], values[-block:]])
