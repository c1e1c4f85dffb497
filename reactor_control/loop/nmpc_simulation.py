"""
Offline NMPC loop.

reactor_control.laws.nmpc.YieldNMPC on the plant's RK4, sample by sample as the graph runs it: at t_k = k·h with k a
multiple of the NMPC period the controller measures x_k (T through the sensor) and solves, between solves u is held; the
plant (its valve, sampled_plant.py) steps with u_k and d_k.
"""
from __future__ import annotations

import numpy as np

from reactor_control.laws.nmpc import YieldNMPC
from reactor_sim.plant.model import steady_input
from reactor_control.loop.sampled_plant import SampledPlant
from reactor_control.loop.simulate import SimulationResult
from reactor_sim.sample_grid import sample_times, whole_samples
from reactor_sim.jit import compile_all


def run_nmpc(experiment, controller: YieldNMPC | None = None,
             sample: int | None = None) -> tuple[SimulationResult, YieldNMPC]:
    """
    Simulate an Experiment with an ``nmpc`` section on its plant, or on plant ``sample`` of its realism.

    The sample's plant is sampled_plant.py's; the NMPC keeps the experiment's nominal model and measures [C_A, C_B] and
    the sensor's T reading, as the node does. Returns the run and the controller (its diagnostics).
    """
    compile_all()                # a loop of Python calls, each compiled (reactor_sim.jit)
    if experiment.nmpc is None:
        raise ValueError(f"{experiment.source}: no nmpc section: nothing to run the NMPC with")
    h = experiment.h
    controller = controller or YieldNMPC(experiment.reactor, experiment.nmpc)
    period = whole_samples(experiment.nmpc.period, h, "period")
    plant = SampledPlant(experiment, sample)
    t = sample_times(h, experiment.duration)
    d = np.asarray(experiment.disturbance(t), dtype=float)
    xs, us, readings, valve = np.empty((len(t), 3)), np.empty(len(t)), np.empty(len(t)), np.empty(len(t))
    u = plant.initial_output
    for k in range(len(t)):
        xs[k] = plant.x
        readings[k] = plant.reading()
        if k % period == 0:
            u = controller.move(float(t[k]), [plant.x[0], plant.x[1], readings[k]], u)
        us[k] = u
        valve[k] = plant.valve
        plant.step(u, float(d[k]))
    ys = np.asarray(experiment.setpoint(t), dtype=float)
    realism = experiment.realism
    result = SimulationResult(t=t, x=xs, ys=ys, d=d, u=us, u_raw=us.copy(),
                              u0=float(steady_input(ys[-1], experiment.reactor)), diverged=np.array(False),
                              y_measured=readings if realism.has_sensor else None,
                              valve=valve if realism.has_actuator else None)
    return result, controller
