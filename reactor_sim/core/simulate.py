"""Offline closed loop: plant + controller + profiles, for one gain set or a batch of them.

Sample convention (appendix B): at t_k = k·h the controller reads y_k = T(t_k) and ys_k = ys(t_k) and
computes u_k; the plant integrates one RK4 step with u_k and d_k = d(t_k) held over [t_k, t_k+1].
Samples k = 0..N with N = duration/h (4001 samples for 200 s at h = 0.05). Runs whose |T| exceeds
``divergence_limit`` (the thesis code aborts at 1e7) are frozen and flagged in ``diverged``.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from reactor_control.core.controllers import Controller, Gains
from reactor_sim.core.model import ReactorParameters, rk4_step, steady_input

DIVERGENCE_LIMIT = 1e7


@dataclass
class SimulationResult:
    """Trajectories on the sample grid; batched runs carry a leading batch axis (n, N+1)."""

    t: np.ndarray
    x: np.ndarray
    ys: np.ndarray
    d: np.ndarray
    u: np.ndarray
    u_raw: np.ndarray
    u0: float
    diverged: np.ndarray

    @property
    def y(self) -> np.ndarray:
        return self.x[..., 2]


def sample_times(h: float, duration: float) -> np.ndarray:
    """t_k = k·h for k = 0..round(duration/h)."""
    return np.arange(int(round(duration / h)) + 1) * h


def closed_loop(params: ReactorParameters, x0, controller: Controller, setpoint, disturbance,
                h: float, duration: float, initial_output=0.0, u0: float | None = None,
                divergence_limit: float = DIVERGENCE_LIMIT) -> SimulationResult:
    """Simulate the loop; the batch size is that of the controller's gains (scalars: one run)."""
    t = sample_times(h, duration)
    ys = np.asarray(setpoint(t), dtype=float)
    d = np.asarray(disturbance(t), dtype=float)
    batch = np.shape(controller.gains.kp)
    x = np.broadcast_to(np.asarray(x0, dtype=float), batch + (3,)).copy()
    xs = np.empty((len(t),) + batch + (3,))
    us = np.empty((len(t),) + batch)
    u_raws = np.empty((len(t),) + batch)
    diverged = np.zeros(batch, dtype=bool)
    controller.reset(ys[0], x[..., 2], integral=initial_output)
    with np.errstate(over="ignore", invalid="ignore"):
        for k in range(len(t)):
            xs[k] = x
            out = controller.update(ys[k], x[..., 2])
            us[k] = out.u
            u_raws[k] = out.u_raw
            if k + 1 < len(t):
                x_next = rk4_step(x, out.u, d[k], h, params)
                diverged |= ~(np.abs(x_next[..., 2]) <= divergence_limit)
                x = np.where(diverged[..., None], x, x_next) if batch else (x if diverged else x_next)
    if u0 is None:
        u0 = float(steady_input(ys[-1], params))
    return SimulationResult(t=t, x=np.moveaxis(xs, 0, -2), ys=ys, d=d, u=np.moveaxis(us, 0, -1),
                            u_raw=np.moveaxis(u_raws, 0, -1), u0=u0, diverged=diverged)


def run_experiment(experiment, gains: Gains | None = None, controller_type: str | None = None) -> SimulationResult:
    """Simulate an Experiment (reactor_sim.core.experiment), optionally with other (batched) gains or type."""
    controller = Controller(controller_type or experiment.controller_type, gains or experiment.gains,
                            experiment.h, derivative_filter=experiment.derivative_filter,
                            anti_windup=experiment.anti_windup)
    return closed_loop(experiment.reactor, experiment.initial_state, controller, experiment.setpoint,
                       experiment.disturbance, experiment.h, experiment.duration,
                       initial_output=experiment.initial_output)
