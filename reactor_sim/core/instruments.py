"""The sensor and the valve between the reactor and the controller (realism.py holds their settings).

Sensor, at sample k (true temperature T_k, standard normal draw z_k of the plant's noise stream):

    r_k = Q(T_k + σ·z_k),   Q(y) = q·rint(y/q) (q = 0: Q(y) = y)         the reading taken at t_k
    y_k = r_max(k−D, 0)                                                   what the controller sees (delay D)

Valve, position v applied to the plant over [t_k, t_k+1] for the command u_k (v_−1 = the initial output):

    w_k = v_k−1 + a·(u_k − v_k−1),  a = 1 − exp(−h/τ)    first-order lag τ, exact for u held over a sample
                                                          (τ = 0: a = 1 and w_k = u_k exactly)
    v_k = w_k, limited to v_k−1 ± ρ·h                     rate limit ρ (1/s; inf: none)

``reading_lane`` and ``valve_lane`` are compiled scalar functions: the closed loop over lanes
(reactor_sim.core.simulate) and the plant node call the same code. With σ = q = 0, τ = 0 and ρ = inf they
return T_k and u_k themselves, bit for bit.
"""
from __future__ import annotations

import math

import numpy as np

from reactor_sim.core.jit import jit

#: Columns of a sensor row: noise σ (°C), quantisation q (°C), delay D (samples, a whole number).
(SENSOR_NOISE_STD, SENSOR_QUANTIZATION, SENSOR_DELAY) = range(3)
SENSOR_COLUMNS = 3
#: Columns of a valve row: lag coefficient a, largest step ρ·h per sample, initial position v_−1.
(VALVE_LAG_COEFFICIENT, VALVE_RATE_STEP, VALVE_INITIAL) = range(3)
VALVE_COLUMNS = 3


@jit
def reading_lane(temperature, z, noise_std, quantization):
    """r = Q(T + σ·z): the sensor's reading of the true temperature (σ = 0 and q = 0: T itself)."""
    value = temperature + noise_std * z if noise_std > 0.0 else temperature
    if quantization > 0.0:
        value = quantization * np.rint(value / quantization)
    return value


@jit
def valve_lane(previous, command, lag_coefficient, rate_step):
    """v_k from v_k−1 and the command u_k (module docstring)."""
    target = command if lag_coefficient == 1.0 else previous + lag_coefficient * (command - previous)
    step = target - previous
    if step > rate_step:
        return previous + rate_step
    if step < -rate_step:
        return previous - rate_step
    return target


def lag_coefficient(h: float, lag: float) -> float:
    """1 − exp(−h/τ), the fraction of the gap the valve closes in one sample (1 for τ = 0)."""
    return 1.0 - math.exp(-h / lag) if lag > 0.0 else 1.0


def sensor_row(realism) -> np.ndarray:
    """A Realism's sensor as a sensor row."""
    row = np.empty(SENSOR_COLUMNS)
    row[SENSOR_NOISE_STD], row[SENSOR_QUANTIZATION] = realism.noise_std, realism.quantization
    row[SENSOR_DELAY] = realism.delay
    return row


def valve_rows(realism, h: float, initial) -> np.ndarray:
    """A Realism's valve as valve rows, one per initial position (shape (n, VALVE_COLUMNS))."""
    initial = np.clip(np.atleast_1d(np.asarray(initial, dtype=float)), 0.0, 1.0)
    rows = np.empty((len(initial), VALVE_COLUMNS))
    rows[:, VALVE_LAG_COEFFICIENT] = lag_coefficient(h, realism.lag)
    rows[:, VALVE_RATE_STEP] = realism.rate_limit * h
    rows[:, VALVE_INITIAL] = initial
    return rows


class DelayLine:
    """y_k = r_max(k−D, 0) for one sensor (the plant node): holds the last D + 1 readings."""

    def __init__(self, delay: int, first_reading: float):
        self.delay = int(delay)
        self.buffer = [float(first_reading)] * (self.delay + 1)
        self.count = 0

    def push(self, value: float) -> float:
        """Store the reading of the current sample and return the one the controller sees now."""
        if self.delay == 0:
            return value
        self.buffer[self.count % (self.delay + 1)] = value
        self.count += 1
        return self.buffer[self.count % (self.delay + 1)]


def load_compiled() -> None:
    """Compile the stages now, or load them from the cache (the plant node calls this at start)."""
    reading_lane(50.0, 0.1, 0.05, 0.01)
    valve_lane(0.0, 1.0, 0.1, math.inf)
