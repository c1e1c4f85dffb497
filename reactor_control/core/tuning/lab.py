"""Tuning on the Temperature Control Lab (reactor_sim.core.tclab_plant): its closed loop, the relay test, PSO.

The loop is the graph's, sample by sample, with the project's one law (Controller): at t_k = k·h the lab reads
y_k = T1, the controller answers u_k from (ys_k, y_k) (its first sample starts it with the integral preset to
initial_output, as the controller node does), the heaters take Q1 = 100·u_k and Q2 = 100·d_k, and the lab
runs to t_(k+1). On the lockstep emulator with the same seed this is the run `reactor-sim run` gives.

The relay test is relay.Relay around a bias on the lab (Ku = 4d/(πa), Pu from the limit cycle,
relay.measure_limit_cycle) and the Tyreus-Luyben rule gives the PID gains. Unlike the reactor (first order in
T, no dead time: relay.py), the lab has a true ultimate point: heater and sensor are two lags in series
(≈ 17 s and 140 s in the emulator) behind the sample-and-hold, so the relay's cycle measures the plant.

PSO (pso.minimize) minimises the IAE (°C·s) of the experiment over [kp, ki, kd] in a box, each particle one
run of the emulator (a lab-hour of samples in a few ms of Python), every run with the experiment's seed so
that the cost is a function of the gains alone.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from reactor_control.core.controllers import Controller, Gains
from reactor_control.core.tuning.pso import PSOSettings, minimize
from reactor_control.core.tuning.relay import Relay, RelayError, RelayResult, measure_limit_cycle
from reactor_sim.core import metrics
from reactor_sim.core.simulate import sample_times
from reactor_sim.core.tclab_plant import Lab, LabSettings


@dataclass
class LabRun:
    """One closed-loop run on the lab: samples t_k, setpoint ys_k, reading y_k, heater u_k (Q1/100)."""

    t: np.ndarray
    ys: np.ndarray
    y: np.ndarray
    u: np.ndarray


def closed_loop(experiment, lab_settings: LabSettings, gains: Gains | None = None,
                controller_type: str | None = None) -> LabRun:
    """The experiment's loop on the lockstep emulator (module docstring), with its gains unless given."""
    controller = Controller(controller_type or experiment.controller_type, gains or experiment.gains,
                            experiment.h, derivative_filter=experiment.derivative_filter,
                            anti_windup=experiment.anti_windup)
    t = sample_times(experiment.h, experiment.duration)
    ys = np.asarray(experiment.setpoint(t), dtype=float) * np.ones(len(t))
    d = np.asarray(experiment.disturbance(t), dtype=float) * np.ones(len(t))
    y, u = np.empty(len(t)), np.empty(len(t))
    lab = Lab(lab_settings, lockstep=True)
    try:
        for k in range(len(t)):
            y[k] = lab.temperature()
            if k == 0:
                controller.reset(ys[0], y[0], integral=experiment.initial_output)
            u[k] = controller.update(ys[k], y[k]).u
            if k + 1 < len(t):
                lab.heat(u[k], d[k])
                lab.advance_to(t[k + 1])
    finally:
        lab.close()
    return LabRun(t=t, ys=ys, y=y, u=u)


def relay_test(lab_settings: LabSettings, setpoint: float, amplitude: float, hysteresis: float, bias: float,
               h: float = 1.0, duration: float = 3600.0) -> RelayResult:
    """The relay test on the lockstep emulator from the lab at rest: heater 1 = bias ± amplitude around
    the setpoint (°C) until the limit cycle is measured (Ku, Pu)."""
    relay = Relay(amplitude, hysteresis, bias)
    t = sample_times(h, duration)
    y, u = np.empty(len(t)), np.empty(len(t))
    lab = Lab(lab_settings, lockstep=True)
    try:
        for k in range(len(t)):
            y[k] = lab.temperature()
            u[k] = relay.update(setpoint, y[k])
            lab.heat(u[k], 0.0)
            lab.advance_to(t[k] + h)
    finally:
        lab.close()
    try:
        ku, pu, a, cycles = measure_limit_cycle(t, y, u, amplitude)
    except RelayError as error:
        raise RelayError(f"{error} (test of {duration:g} lab-s)") from None
    return RelayResult(ku=ku, pu=pu, output_amplitude=a, relay_amplitude=amplitude, hysteresis=hysteresis,
                       bias=bias, cycles=cycles, t=t, y=y, u=u)


def pso_tune(experiment, lab_settings: LabSettings, lower, upper, settings: PSOSettings = PSOSettings(),
             seed: int = 0, progress=None) -> tuple[Gains, float]:
    """PID gains [kp, ki, kd] in the box [lower, upper] minimising the IAE of the experiment on the emulator
    (the experiment's other gains, alpha, beta, n, sigma, kept); returns the gains and their IAE."""
    base = experiment.gains.as_dict()

    def gains_at(position) -> Gains:
        return Gains(**dict(base, kp=float(position[0]), ki=float(position[1]), kd=float(position[2])))

    def cost(positions: np.ndarray) -> np.ndarray:
        costs = np.empty(len(positions))
        for i, position in enumerate(positions):
            run = closed_loop(experiment, lab_settings, gains_at(position))
            costs[i] = float(metrics.iae(run.t, run.ys, run.y))
        return costs

    result = minimize(cost, lower, upper, settings, seed=seed, progress=progress)
    return gains_at(result.best_position), result.best_cost
