"""
One plant of an experiment's realism stepped sample by sample, as the plant node steps it.

The scalar counterpart of the closed loop over lanes (reactor_control.loop.simulate) for the loops that are not a law
row (the cascade's outer law, the NMPC).

``sample=None`` is the experiment's own plant (nominal constants, noise stream 0: what `simulate`, `run` and
the graph's plant use); ``sample=i`` is plant i of a Monte Carlo study (its constants and initial state from
realism.scenario_draws, its noise stream i, its start by the protocol: protocol.start_rows), the same plant a
lane of montecarlo.simulate_scenarios runs. ``start`` is its start row (the controller starts from it).
At sample k, the plant's sequence of instruments.py: ``reading()`` (its k-th call) is y_k = r_max(k−D, 0) with
r_j = Q(T_j + σ·z_j) (instruments.measure_lane), ``step(u, d)`` sets the positioner's target for the command
u_k and takes the plant's step with the exact valve path and d_k held (instruments.actuate_lane). Without
realism the reading is T_k and the valve position is u_k, bit for bit.
"""
from __future__ import annotations

import numpy as np

from reactor_sim.jit import interpreted_or_compiled
from reactor_sim.plant.instruments import DelayLine, actuate_lane, reading_lane
from reactor_sim.plant.model import ReactorParameters
from reactor_control.loop.protocol import START_OUTPUT, start_rows
from reactor_sim.plant.realism import noise_stream, scenario_draws


class SampledPlant:
    """Plant ``sample`` of ``experiment`` with its sensor and valve (module docstring); ``x`` its true state."""

    def __init__(self, experiment, sample: int | None = None, initial_output: float | None = None):
        realism = experiment.realism
        self.h = experiment.h
        samples = experiment.steps + 1
        if sample is None:
            self.row, x0, stream = experiment.reactor.row, np.asarray(experiment.initial_state, dtype=float), 0
        else:
            draws = scenario_draws(realism, experiment.reactor, experiment.initial_state, [sample])
            self.row, x0, stream = draws.plant[0], draws.initial_state[0], int(sample)
        self.x = np.array(x0, dtype=float)
        self.z = noise_stream(realism.seed, stream, samples) if realism.noise_std > 0.0 else np.zeros(samples)
        self.noise_std, self.quantization, self.delay = realism.noise_std, realism.quantization, realism.delay
        self.lag, self.rate_limit, self.deadband = realism.lag, realism.rate_limit, realism.deadband
        self.start = start_rows(experiment, self.row)[0]
        if initial_output is not None:
            self.start[START_OUTPUT] = initial_output
        self.initial_output = float(self.start[START_OUTPUT])
        self.valve = float(np.clip(self.initial_output, 0.0, 1.0))
        self.target = self.valve
        self.k = 0
        first = interpreted_or_compiled(reading_lane, float(self.x[2]), float(self.z[0]), self.noise_std,
                                        self.quantization)
        self.delay_line = DelayLine(self.delay, first)

    @property
    def reactor(self) -> ReactorParameters:
        """Return the plant's constants (the sampled ones for a sample)."""
        names = [n for n in ReactorParameters.field_names() if n != "arrhenius_unit"]
        unit = "kelvin" if self.row[-1] != 0.0 else "celsius"
        return ReactorParameters(**{n: float(v) for n, v in zip(names, self.row)}, arrhenius_unit=unit)

    def reading(self) -> float:
        """y_k of the current sample k (the k-th call): the sensor reading the controller sees (its delay line)."""
        value = self.delay_line.measure(float(self.x[2]), float(self.z[self.k]), self.noise_std, self.quantization)
        self.k += 1
        return value

    def step(self, u: float, d: float) -> np.ndarray:
        """Step with command u: the positioner's target, then the plant's step with valve path and d; the new state."""
        c_a, c_b, temperature, self.valve, self.target = interpreted_or_compiled(
            actuate_lane, self.row, float(self.x[0]), float(self.x[1]), float(self.x[2]), self.valve, self.target,
            float(u), float(d), self.deadband, self.lag, self.rate_limit, self.h)
        self.x = np.array([c_a, c_b, temperature])
        return self.x
