"""
Offline cascade loop.

The outer product law (reactor_control.laws.cascade) around the inner loop of reactor_control.loop.simulate, with the
same Controller and the plant's RK4, sample by sample as the graph runs it: at t_k the analyser sees C_B(t_k), the outer
law gives T_sp(t_k) = T*(t_k) + ΔT_k, the controller reads (T_sp(t_k), y_k) and answers u_k, the plant (its sensor and
valve, sampled_plant.py) steps with u_k and d_k.
"""
from __future__ import annotations

import numpy as np

from reactor_control.laws.cascade import ProductTrim
from reactor_control.laws.controllers import Controller
from reactor_sim.plant.model import steady_input
from reactor_control.loop.protocol import START_SETPOINT
from reactor_control.loop.sampled_plant import SampledPlant
from reactor_control.loop.simulate import SimulationResult
from reactor_sim.sample_grid import sample_times
from reactor_sim.jit import compile_all


def run_cascade(experiment, sample: int | None = None) -> SimulationResult:
    """
    Simulate an Experiment with a ``cascade`` section on its plant, or on plant ``sample`` of its realism.

    The sample's plant is sampled_plant.py's (sensor, valve, sampled constants); ``ys`` holds the trimmed setpoint T_sp,
    ``y`` the true temperature, ``y_measured`` the reading the controller saw.
    """
    compile_all()                # a loop of Python calls, each compiled (reactor_sim.jit)
    if experiment.cascade is None:
        raise ValueError(f"{experiment.source}: no cascade section: nothing to run the outer loop with")
    h = experiment.h
    controller = Controller(experiment.controller_type, experiment.gains, h,
                            derivative_filter=experiment.derivative_filter, anti_windup=experiment.anti_windup)
    outer = ProductTrim(experiment.cascade, h)
    plant = SampledPlant(experiment, sample)
    t = sample_times(h, experiment.duration)
    feedforward = np.asarray(experiment.setpoint(t), dtype=float)
    d = np.asarray(experiment.disturbance(t), dtype=float)
    xs, ys, us, u_raws, readings, valve = (np.empty((len(t), 3)), np.empty(len(t)), np.empty(len(t)),
                                           np.empty(len(t)), np.empty(len(t)), np.empty(len(t)))
    for k in range(len(t)):
        xs[k] = plant.x
        readings[k] = plant.reading()
        ys[k] = feedforward[k] + outer.update(k, float(plant.x[1]))
        if k == 0 and experiment.bumpless:
            controller.track(plant.initial_output, plant.start[START_SETPOINT], readings[0])
        elif k == 0:
            controller.reset(ys[0], readings[0], integral=plant.initial_output)
        out = controller.update(ys[k], readings[k])
        us[k], u_raws[k] = out.u, out.u_raw
        valve[k] = plant.valve
        plant.step(float(out.u), float(d[k]))
    realism = experiment.realism
    return SimulationResult(t=t, x=xs, ys=ys, d=d, u=us, u_raw=u_raws,
                            u0=float(steady_input(ys[-1], experiment.reactor)), diverged=np.array(False),
                            y_measured=readings if realism.has_sensor else None,
                            valve=valve if realism.has_actuator else None)
