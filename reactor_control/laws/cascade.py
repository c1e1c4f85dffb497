"""
Cascade control of the product (thesis 6.2).

An outer loop on C_B trims the temperature setpoint of the inner TDOF-NPID loop.

The analyser samples C_B every ``analyser_period`` s (t_j = j·P), its reading, with Gaussian noise
(seeded: the reading of sample j depends on (seed, j) only), arrives ``analyser_delay`` s later. With the
latest reading available at t_k, taken at t_j:

    e_j  = C_B*(t_j) − C̃_B(t_j)                                product deficit against the planned batch
    ΔT_k = clip(K_c·e_j, −max_trim, max_trim)                  the outer law (held between readings)
    T_sp(t_k) = T*(t_k) + ΔT_k                                 T* the inner loop's feedforward setpoint

C_B*(t) and T*(t) are the optimal batch (`reactor-sim optimize --cascade-out`): less product than planned
heats (more A → B while A is plentiful), more cools. Before the first reading ΔT = 0.
"""
from __future__ import annotations

import numpy as np

from reactor_control.laws.settings import CascadeSettings
from reactor_sim.sample_grid import whole_samples


def planned_product(settings: CascadeSettings, t) -> float:
    """C_B*(t): the planned product, linear between the points of ``settings.product_reference``."""
    times, values = zip(*settings.product_reference)
    return float(np.interp(t, times, values))


class ProductTrim:
    """
    The outer law above on the sample grid t_k = k·h.

    ``update(k, c_b)`` is called once per sample k with the plant's C_B(t_k) and returns ΔT_k (°C). A repeated k returns
    the stored trim (nothing is sampled twice).
    """

    def __init__(self, settings: CascadeSettings, h: float):
        self.settings = settings
        self.h = h
        self.period = whole_samples(settings.analyser_period, h, "analyser_period")
        if self.period < 1:
            raise ValueError(f"analyser_period: expected at least one sample h = {h}, got {settings.analyser_period}")
        self.delay = whole_samples(settings.analyser_delay, h, "analyser_delay")
        self.pending: list[tuple[int, int, float]] = []   # (arrival sample, analyser sample index j, reading)
        self.trims: dict[int, float] = {}
        self.trim = 0.0
        self.last_reading: tuple[float, float] | None = None   # (t_j, reading)

    def reading(self, j: int, c_b: float) -> float:
        """Return the analyser's reading of sample j: C_B plus seeded Gaussian noise."""
        if self.settings.analyser_noise == 0.0:
            return c_b
        draw = np.random.default_rng([int(self.settings.seed) & 0xFFFFFFFF, j]).standard_normal()
        return c_b + self.settings.analyser_noise * float(draw)

    def configure(self, settings: CascadeSettings) -> None:
        """Take a new gain, limits or noise from the next reading on (the analyser's timing stays)."""
        self.settings = settings

    def update(self, k: int, c_b: float) -> float:
        if k in self.trims:
            return self.trims[k]
        if k % self.period == 0:
            j = k // self.period
            self.pending.append((k + self.delay, j, self.reading(j, c_b)))
        while self.pending and self.pending[0][0] <= k:
            _, j, reading = self.pending.pop(0)
            t_j = j * self.period * self.h
            self.last_reading = (t_j, reading)
            deficit = planned_product(self.settings, t_j) - reading
            self.trim = float(np.clip(self.settings.gain * deficit, -self.settings.max_trim, self.settings.max_trim))
        self.trims[k] = self.trim
        self.trims.pop(k - 2 * (self.delay + self.period), None)
        return self.trim
