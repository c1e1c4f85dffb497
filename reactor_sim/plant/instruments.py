"""
The sensor and the valve between the reactor and the controller (realism.py holds their settings).

Sensor, at sample k (true temperature T_k, standard normal draw z_k of the plant's noise stream):

    r_k = Q(T_k + σ·z_k),   Q(y) = q·rint(y/q) (q = 0: Q(y) = y)         the reading taken at t_k
    y_k = r_max(k−D, 0)                                                   what the controller sees (delay D)

Valve, for the command u_k held over [t_k, t_k+1] (c_−1 = v(t_0) = the initial position):

    c_k = c_k−1 unless |u_k − c_k−1| > b/2, then u_k ∓ b/2      positioner deadband b (hysteresis, ISA-75.25
                                                                  backlash: a reversal moves nothing within b)
    dv/dt = clip((c_k − v)/τ, −ρ, ρ)                              first-order lag τ, rate limit ρ (1/s)

integrated exactly over the step: v(t) is the ramp at ±ρ while |c − v| > ρ·τ, then c − (c − v)·exp(−t/τ)
(``valve_position_lane``); τ = 0 and ρ = inf: v = c at once. The plant's RK4 step reads v at its stage
times t_k, t_k + h/2, t_k+1 (model.rk4_inputs_lane), and a step in which the ramp ends (a kink of v) is split
there into two RK4 steps, so every RK4 step sees a smooth v (``plant_step_lane``: the one step of the plant
with its valve, for the closed loop over lanes, the sampled plant and the plant node). With τ = 0, ρ = inf and
b = 0 the step is rk4_lane with u_k, bit for bit the exact model; against a finely sub-stepped continuous valve
(v a fourth state) the step is within 1e-9 °C at h = 0.05 s (tests/test_realism.py).

The sample's sequence, read → delay → (the controller) → valve → RK4, is two compiled functions, one each side
of the controller: ``measure_lane`` (r_k into the delay ring, y_k out) and ``actuate_lane`` (c_k for the
command u_k, then ``plant_step_lane``). The closed loop over lanes (reactor_control.loop.simulate), the sampled
plant (reactor_control.loop.sampled_plant) and the plant node call these two and nothing else of the stages.
"""
from __future__ import annotations

import math

import numpy as np

from reactor_sim.jit import compile_all, interpreted_or_compiled, jit
from reactor_sim.plant.model import ReactorParameters, rk4_inputs_lane

#: Columns of a sensor row: noise σ (°C), quantisation q (°C), delay D (samples, a whole number).
(SENSOR_NOISE_STD, SENSOR_QUANTIZATION, SENSOR_DELAY) = range(3)
SENSOR_COLUMNS = 3
#: Columns of a valve row: lag τ (s), rate limit ρ (1/s, inf: none), positioner deadband b, initial position.
(VALVE_LAG, VALVE_RATE_LIMIT, VALVE_DEADBAND, VALVE_INITIAL) = range(4)
VALVE_COLUMNS = 4


@jit
def reading_lane(temperature, z, noise_std, quantization):
    """Return r = Q(T + σ·z): the sensor's reading of the true temperature (σ = 0 and q = 0: T itself)."""
    value = temperature + noise_std * z if noise_std > 0.0 else temperature
    if quantization > 0.0:
        value = quantization * np.rint(value / quantization)
    return value


@jit
def positioner_lane(target, command, deadband):
    """c_k from c_k−1 and the command u_k: the deadband b (module docstring); b = 0: u_k itself."""
    if deadband <= 0.0:
        return command
    half = 0.5 * deadband
    if command > target + half:
        return command - half
    if command < target - half:
        return command + half
    return target


@jit
def ramp_time_lane(position, target, lag, rate_limit):
    """How long the valve moves at its rate limit towards the target from ``position`` (0: not at all)."""
    if rate_limit == math.inf:
        return 0.0
    excess = abs(target - position) - rate_limit * lag
    return excess / rate_limit if excess > 0.0 else 0.0


@jit
def valve_position_lane(position, target, lag, rate_limit, t):
    """
    v(t) after t seconds at a constant target c from v(0) = position.

    Dv/dt = clip((c − v)/τ, −ρ, ρ) (v(0) is the position itself unless the valve is instantaneous, τ = 0 and ρ = inf:
    then the target).
    """
    if t == 0.0 and (lag > 0.0 or rate_limit < math.inf):
        return position
    gap = target - position
    ramp = ramp_time_lane(position, target, lag, rate_limit)
    if ramp > 0.0:
        if t <= ramp:
            return position + math.copysign(rate_limit * t, gap)
        if lag == 0.0:
            return target
        return target - math.copysign(rate_limit * lag, gap) * math.exp(-(t - ramp) / lag)
    if lag == 0.0:
        return target
    return target - gap * math.exp(-t / lag)


@jit
def valve_rk4_lane(plant, c_a, c_b, temperature, position, target, lag, rate_limit, d, h):
    """One RK4 step of length h with the valve moving from ``position`` towards ``target`` (v smooth over it)."""
    return rk4_inputs_lane(plant, c_a, c_b, temperature,
                           valve_position_lane(position, target, lag, rate_limit, 0.0),
                           valve_position_lane(position, target, lag, rate_limit, 0.5 * h),
                           valve_position_lane(position, target, lag, rate_limit, h), d, h)


@jit
def plant_step_lane(plant, c_a, c_b, temperature, position, target, lag, rate_limit, d, h):
    """
    Step the plant with its valve over one sample: RK4 with the exact valve path, split where the ramp ends.

    ``target`` is c_k (positioner_lane of the command); returns (C_A, C_B, T, v) at t_k+1.
    """
    ramp = ramp_time_lane(position, target, lag, rate_limit)
    if 0.0 < ramp < h:
        c_a, c_b, temperature = valve_rk4_lane(plant, c_a, c_b, temperature, position, target, lag, rate_limit,
                                               d, ramp)
        position = valve_position_lane(position, target, lag, rate_limit, ramp)
        h = h - ramp
    next_a, next_b, next_t = valve_rk4_lane(plant, c_a, c_b, temperature, position, target, lag, rate_limit, d, h)
    return next_a, next_b, next_t, valve_position_lane(position, target, lag, rate_limit, h)


@jit
def delay_lane(readings, slot, reading):
    """
    Delay the reading of sample k: r_k into the ring ``readings`` at ``slot``; (y_k = r_max(k−D, 0), next slot).

    The ring has D + 1 slots, every one r_0 before sample 0 (``delay_ring``); D = 0: y_k = r_k.
    """
    readings[slot] = reading
    slot = slot + 1 if slot + 1 < readings.shape[0] else 0
    return readings[slot], slot


@jit
def measure_lane(readings, slot, temperature, z, noise_std, quantization):
    """Read → delay of sample k: r_k = reading_lane(T_k, z_k) through delay_lane; returns (y_k, next slot)."""
    return delay_lane(readings, slot, reading_lane(temperature, z, noise_std, quantization))


@jit
def actuate_lane(plant, c_a, c_b, temperature, position, target, command, d, deadband, lag, rate_limit, h):
    """
    Valve → RK4 of sample k: c_k = positioner_lane(c_k−1, u_k), then plant_step_lane with d_k held.

    Returns (C_A, C_B, T, v) at t_k+1 and c_k; h = 0 (the closed loop's last sample, a frozen lane): c_k and
    the state as it is, no RK4 step.
    """
    target = positioner_lane(target, command, deadband)
    if h == 0.0:
        return c_a, c_b, temperature, position, target
    next_a, next_b, next_t, next_v = plant_step_lane(plant, c_a, c_b, temperature, position, target, lag,
                                                     rate_limit, d, h)
    return next_a, next_b, next_t, next_v, target


def delay_ring(delay: int, first_reading: float) -> np.ndarray:
    """Return the ring of delay_lane before sample 0: D + 1 slots of r_0."""
    return np.full(int(delay) + 1, float(first_reading))


def sensor_row(realism) -> np.ndarray:
    """Return a Realism's sensor as a sensor row."""
    row = np.empty(SENSOR_COLUMNS)
    row[SENSOR_NOISE_STD], row[SENSOR_QUANTIZATION] = realism.noise_std, realism.quantization
    row[SENSOR_DELAY] = realism.delay
    return row


def valve_rows(realism, initial) -> np.ndarray:
    """Return a Realism's valve as valve rows, one per initial position (shape (n, VALVE_COLUMNS))."""
    initial = np.clip(np.atleast_1d(np.asarray(initial, dtype=float)), 0.0, 1.0)
    rows = np.empty((len(initial), VALVE_COLUMNS))
    rows[:, VALVE_LAG] = realism.lag
    rows[:, VALVE_RATE_LIMIT] = realism.rate_limit
    rows[:, VALVE_DEADBAND] = realism.deadband
    rows[:, VALVE_INITIAL] = initial
    return rows


class DelayLine:
    """
    Hold y_k = r_max(k−D, 0) for one plant stepped sample by sample (the plant node, the sampled plant).

    It is the ring of delay_lane and its slot.
    """

    def __init__(self, delay: int, first_reading: float):
        self.readings = delay_ring(delay, first_reading)
        self.slot = 0

    def push(self, value: float) -> float:
        """Store the reading of the current sample and return the one the controller sees now."""
        seen, self.slot = interpreted_or_compiled(delay_lane, self.readings, self.slot, float(value),
                                                  mutable=(self.readings,))
        return float(seen)

    def measure(self, temperature: float, z: float, noise_std: float, quantization: float) -> float:
        """Read → delay the current sample (measure_lane): return the reading the controller sees now."""
        seen, self.slot = interpreted_or_compiled(measure_lane, self.readings, self.slot, float(temperature), float(z),
                                                  float(noise_std), float(quantization), mutable=(self.readings,))
        return float(seen)


def load_compiled() -> None:
    """Compile the stages now, or load them from the cache (the plant node calls this at start)."""
    compile_all()
    reading_lane(50.0, 0.1, 0.05, 0.01)
    DelayLine(1, 50.0).push(50.0)
    DelayLine(1, 50.0).measure(50.0, 0.1, 0.05, 0.01)
    actuate_lane(ReactorParameters().row, 0.0, 0.0, 50.0, 0.0, 1.0, 0.5, 0.0, 0.01, 0.5, 1.0, 0.05)
