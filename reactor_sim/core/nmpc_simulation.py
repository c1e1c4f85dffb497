"""Offline NMPC loop: reactor_control.core.nmpc.YieldNMPC on the plant's rk4_step, sample by sample as the
graph runs it: at t_k = k·h with k a multiple of the NMPC period the controller measures x_k and solves,
between solves u is held; the plant steps with u_k and d_k.
"""
from __future__ import annotations

import numpy as np

from reactor_control.core.cascade import whole_samples
from reactor_control.core.nmpc import YieldNMPC
from reactor_sim.core.model import rk4_step, steady_input
from reactor_sim.core.simulate import SimulationResult, sample_times


def run_nmpc(experiment, controller: YieldNMPC | None = None) -> tuple[SimulationResult, YieldNMPC]:
    """Simulate an Experiment with an ``nmpc`` section; returns the run and the controller (its diagnostics)."""
    if experiment.nmpc is None:
        raise ValueError(f"{experiment.source}: no nmpc section: nothing to run the NMPC with")
    h = experiment.h
    controller = controller or YieldNMPC(experiment.reactor, experiment.nmpc)
    period = whole_samples(experiment.nmpc.period, h, "period")
    t = sample_times(h, experiment.duration)
    d = np.asarray(experiment.disturbance(t), dtype=float)
    x = np.asarray(experiment.initial_state, dtype=float)
    xs, us = np.empty((len(t), 3)), np.empty(len(t))
    u = float(experiment.initial_output)
    for k in range(len(t)):
        xs[k] = x
        if k % period == 0:
            u = controller.move(float(t[k]), x, u)
        us[k] = u
        if k + 1 < len(t):
            x = rk4_step(x, u, float(d[k]), h, experiment.reactor)
    ys = np.asarray(experiment.setpoint(t), dtype=float)
    result = SimulationResult(t=t, x=xs, ys=ys, d=d, u=us, u_raw=us.copy(),
                              u0=float(steady_input(ys[-1], experiment.reactor)), diverged=np.array(False))
    return result, controller
