"""
Tuning on the Temperature Control Lab (reactor_sim.plant.tclab_plant): its closed loop, the relay test, PSO.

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
that the cost is a function of the gains alone; or one run of a LagModel fitted to a run recorded on the board
(fit_lag_model), the way to PSO-tune the hardware, which cannot run a swarm.

LagModel: T1 behind two first-order lags from heater 1, the emulator's structure without heater 2 and its
coupling, tau_h·dH/dt = T_a + K·u − H, tau_s·dT/dt = H − T (u = Q1/100), stepped exactly over each sample
(zero-order hold); K, tau_h, tau_s by least squares on a recorded (t, u, T1), T_a its first reading.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.linalg import expm
from scipy.optimize import least_squares

from reactor_control.laws.controllers import Controller, Gains
from reactor_control.tuning.pso import PSOSettings, minimize
from reactor_control.laws.relay import Relay, RelayError, measure_limit_cycle
from reactor_control.tuning.relay import RelayResult
from reactor_sim.plant import metrics
from reactor_sim.plant.tclab_plant import Lab, LabSettings
from reactor_sim.sample_grid import sample_times
from reactor_sim.jit import compile_all


@dataclass
class LabRun:
    """One closed-loop run on the lab: samples t_k, setpoint ys_k, reading y_k, heater u_k (Q1/100)."""

    t: np.ndarray
    ys: np.ndarray
    y: np.ndarray
    u: np.ndarray


@dataclass(frozen=True)
class LagModel:
    """T1 from heater 1 through two lags (module docstring): gain K (°C at u = 1), tau_h, tau_s (s), T_a (°C)."""

    gain: float
    tau_heater: float
    tau_sensor: float
    ambient: float

    def step_matrices(self, h: float) -> tuple[np.ndarray, np.ndarray]:
        """(Phi, Gamma): x_(k+1) = Phi·x_k + Gamma·u_k for x = [H, T] − T_a, u held over h (exact)."""
        a = np.array([[-1.0 / self.tau_heater, 0.0], [1.0 / self.tau_sensor, -1.0 / self.tau_sensor]])
        b = np.array([self.gain / self.tau_heater, 0.0])
        augmented = np.zeros((3, 3))
        augmented[:2, :2], augmented[:2, 2] = a * h, b * h
        exponential = expm(augmented)
        return exponential[:2, :2], exponential[:2, 2]

    def response(self, u, h: float) -> np.ndarray:
        """T1 at each sample for the inputs u_k (from rest at T_a)."""
        lab, y = ModelLab(self, h), np.empty(len(u))
        for k, value in enumerate(u):
            y[k] = lab.temperature()
            lab.heat(value, 0.0)
            lab.advance_to((k + 1) * h)
        return y


def fit_lag_model(t, u, y) -> tuple[LagModel, float]:
    """Return the LagModel that best reproduces a recorded run (least squares on T1), and its RMS residual (°C)."""
    t, u, y = (np.asarray(v, dtype=float) for v in (t, u, y))
    h = float(t[1] - t[0])
    if len(t) < 10 or not np.allclose(np.diff(t), h) or not np.all(np.isfinite(u) & np.isfinite(y)):
        raise ValueError("a recorded run needs at least 10 finite samples on a uniform time grid")

    def residual(logs):
        gain, tau_h, tau_s = np.exp(logs)
        return LagModel(gain, tau_h, tau_s, float(y[0])).response(u, h) - y

    fit = least_squares(residual, np.log([40.0, 20.0, 140.0]))
    model = LagModel(*(float(v) for v in np.exp(fit.x)), float(y[0]))
    return model, float(np.sqrt(np.mean(fit.fun ** 2)))


class ModelLab:
    """A LagModel with the Lab's interface (temperature, heat, advance_to, close); heater 2 is not modelled."""

    def __init__(self, model: LagModel, h: float):
        self.model, self.h = model, h
        phi, gamma = model.step_matrices(h)
        self.phi, self.gamma = phi.tolist(), gamma.tolist()     # Python floats: a scalar step per sample
        self.heater = self.sensor = 0.0                         # H − T_a, T − T_a
        self.u, self.t = 0.0, 0.0

    def temperature(self) -> float:
        return self.model.ambient + self.sensor

    def heat(self, u: float, d: float) -> None:
        self.u = min(max(float(u), 0.0), 1.0)

    def advance_to(self, t: float) -> None:
        (p00, _), (p10, p11) = self.phi
        g0, g1 = self.gamma
        while self.t < t - 1e-9 * self.h:
            self.heater, self.sensor = (p00 * self.heater + g0 * self.u,
                                        p10 * self.heater + p11 * self.sensor + g1 * self.u)
            self.t += self.h

    def close(self) -> None:
        self.u = 0.0


def closed_loop(experiment, lab_settings: LabSettings, gains: Gains | None = None,
                controller_type: str | None = None, model: LagModel | None = None) -> LabRun:
    """
    Run the experiment's loop on the lockstep emulator (module docstring), or on a fitted model.

    The experiment's gains are used unless given.
    """
    compile_all()                # a loop of Python calls, each compiled (reactor_sim.jit)
    controller = Controller(controller_type or experiment.controller_type, gains or experiment.gains,
                            experiment.h, derivative_filter=experiment.derivative_filter,
                            anti_windup=experiment.anti_windup)
    t = sample_times(experiment.h, experiment.duration)
    ys = np.asarray(experiment.setpoint(t), dtype=float) * np.ones(len(t))
    d = np.asarray(experiment.disturbance(t), dtype=float) * np.ones(len(t))
    y, u = np.empty(len(t)), np.empty(len(t))
    lab = Lab(lab_settings, lockstep=True) if model is None else ModelLab(model, experiment.h)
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
    """
    Run the relay test on the lockstep emulator from the lab at rest.

    Heater 1 = bias ± amplitude around the setpoint (°C) until the limit cycle is measured (Ku, Pu).
    """
    compile_all()                # a loop of Python calls, each compiled (reactor_sim.jit)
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
             seed: int = 0, progress=None, model: LagModel | None = None) -> tuple[Gains, float]:
    """
    Tune PID gains [kp, ki, kd] in the box [lower, upper] for the least IAE; return the gains and their IAE.

    The IAE is the experiment's on the emulator or on a fitted model (the experiment's other gains, alpha, beta, n,
    sigma, kept).
    """
    compile_all()                # a loop of Python calls, each compiled (reactor_sim.jit)
    base = experiment.gains.as_dict()

    def gains_at(position) -> Gains:
        return Gains(**dict(base, kp=float(position[0]), ki=float(position[1]), kd=float(position[2])))

    def cost(positions: np.ndarray) -> np.ndarray:
        costs = np.empty(len(positions))
        for i, position in enumerate(positions):
            run = closed_loop(experiment, lab_settings, gains_at(position), model=model)
            costs[i] = float(metrics.iae(run.t, run.ys, run.y))
        return costs

    result = minimize(cost, lower, upper, settings, seed=seed, progress=progress)
    return gains_at(result.best_position), result.best_cost
