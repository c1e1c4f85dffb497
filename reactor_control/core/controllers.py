"""PID, NPID and TDOF-NPID temperature controllers (thesis chapter 4) as one family.

One control law serves every user: the controller node (scalars), the offline simulator and the
vectorised tuner (numpy arrays: every gain may be an array of shape (n,) and then the controller runs
n independent loops at once).

The law, with e = ys − y, sampled every h seconds (eq. 4.4–4.10):

    P_k = Kp·((1 − α)·ys_k − y_k)                                         eq. 4.10, proportional path
    I_k = I_{k−1} + Ki·h·k(e_k)·e_k,   k(e) = exp(−e²/(2σ²))              eq. 4.4–4.6 (backward Euler)
    D_k = (Tf·D_{k−1} + Kd·(ed_k − ed_{k−1}))/(Tf + h),  ed = (1 − β)·ys − y   eq. 4.1b/4.10 (backward Euler)
    u_k = sat(P_k + I_k + D_k)  with sat onto [0, 1]                      eq. 4.3

PID is the law with k(e) = 1 and α = β = 0; NPID adds the Gaussian integral gain; TDOF-NPID adds the
setpoint weights α (proportional) and β (derivative). σ = inf makes k(e) = 1.

The derivative filter time Tf has two forms: ``"coefficient"`` (default), Tf = 1/N, N read as the
filter coefficient of the common N·s/(s + N) form; ``"time_constant"``, Tf = Td/N = Kd/(Kp·N), eq. 4.1b
as printed. With the thesis gains the second puts Tf below h and the NPID loop chatters (README).
"""
from __future__ import annotations

from dataclasses import dataclass, fields
from typing import NamedTuple

import numpy as np

from reactor_sim.core.model import U_MAX, U_MIN

CONTROLLER_TYPES = ("pid", "npid", "tdof_npid")
FILTER_COEFFICIENT = "coefficient"
FILTER_TIME_CONSTANT = "time_constant"
DERIVATIVE_FILTERS = (FILTER_COEFFICIENT, FILTER_TIME_CONSTANT)
ANTI_WINDUP_NONE = "none"
ANTI_WINDUP_CLAMPING = "clamping"
ANTI_WINDUP_MODES = (ANTI_WINDUP_NONE, ANTI_WINDUP_CLAMPING)


@dataclass(frozen=True)
class Gains:
    """Controller gains (thesis Table 5.3). Each field is a float or an array of shape (n,)."""

    kp: float = 1.0
    ki: float = 0.0
    kd: float = 0.0
    alpha: float = 0.0
    beta: float = 0.0
    n: float = 10.0
    sigma: float = np.inf

    @classmethod
    def field_names(cls) -> tuple[str, ...]:
        return tuple(f.name for f in fields(cls))

    def as_dict(self) -> dict:
        return {name: getattr(self, name) for name in self.field_names()}


def gain_errors(gains: Gains) -> list[str]:
    """Reasons the gains are unusable, empty when they are valid (checked element-wise for arrays)."""
    errors = []
    for name in ("kp", "ki", "kd", "alpha", "beta"):
        value = np.asarray(getattr(gains, name), dtype=float)
        if not np.all(np.isfinite(value)):
            errors.append(f"{name} must be finite, got {value.tolist()}")
        elif np.any(value < 0.0):
            errors.append(f"{name} must be >= 0, got {value.tolist()}")
    for name in ("alpha", "beta"):
        value = np.asarray(getattr(gains, name), dtype=float)
        if np.all(np.isfinite(value)) and np.any(value > 1.0):
            errors.append(f"{name} must be <= 1 (a setpoint weight), got {value.tolist()}")
    n = np.asarray(gains.n, dtype=float)
    if not np.all(np.isfinite(n)) or np.any(n <= 0.0):
        errors.append(f"n must be finite and > 0, got {n.tolist()}")
    sigma = np.asarray(gains.sigma, dtype=float)
    if np.any(np.isnan(sigma)) or np.any(sigma <= 0.0):
        errors.append(f"sigma must be > 0 (inf: linear integral), got {sigma.tolist()}")
    return errors


def nonlinear_gain(error, sigma):
    """k(e) = exp(−e²/(2σ²)), eq. 4.6; equal to 1 for σ = inf."""
    return np.exp(-np.square(error) / (2.0 * np.square(sigma)))


class ControllerOutput(NamedTuple):
    """One sample of the controller: error, the three actions, raw and saturated output."""

    error: np.ndarray
    proportional: np.ndarray
    integral: np.ndarray
    derivative: np.ndarray
    u_raw: np.ndarray
    u: np.ndarray


class Controller:
    """The PID / NPID / TDOF-NPID law above, with its state, for a scalar or a batch of gain sets."""

    def __init__(self, controller_type: str, gains: Gains, h: float, *,
                 derivative_filter: str = FILTER_COEFFICIENT, anti_windup: str = ANTI_WINDUP_NONE):
        if not (np.isfinite(h) and h > 0.0):
            raise ValueError(f"sample time h must be finite and > 0, got {h!r}")
        if derivative_filter not in DERIVATIVE_FILTERS:
            raise ValueError(f"derivative_filter must be one of {DERIVATIVE_FILTERS}, got {derivative_filter!r}")
        if anti_windup not in ANTI_WINDUP_MODES:
            raise ValueError(f"anti_windup must be one of {ANTI_WINDUP_MODES}, got {anti_windup!r}")
        self.h = float(h)
        self.derivative_filter = derivative_filter
        self.anti_windup = anti_windup
        self._check(controller_type, gains)
        self.controller_type = controller_type
        self.gains = gains
        self._integral = np.float64(0.0)
        self._derivative = np.float64(0.0)
        self._previous: tuple | None = None
        self.last: ControllerOutput | None = None

    @staticmethod
    def _check(controller_type: str, gains: Gains):
        if controller_type not in CONTROLLER_TYPES:
            raise ValueError(f"controller_type must be one of {CONTROLLER_TYPES}, got {controller_type!r}")
        errors = gain_errors(gains)
        if errors:
            raise ValueError("; ".join(errors))

    # effective parameters of the chosen member of the family
    def _weights(self, controller_type=None, gains=None):
        controller_type = controller_type or self.controller_type
        gains = gains or self.gains
        if controller_type == "tdof_npid":
            return gains.alpha, gains.beta
        return 0.0, 0.0

    def _sigma(self, controller_type=None, gains=None):
        controller_type = controller_type or self.controller_type
        gains = gains or self.gains
        return np.inf if controller_type == "pid" else gains.sigma

    def _filter_time(self, gains=None):
        gains = gains or self.gains
        if self.derivative_filter == FILTER_COEFFICIENT:
            return 1.0 / np.asarray(gains.n, dtype=float)
        kp = np.asarray(gains.kp, dtype=float)
        with np.errstate(divide="ignore", invalid="ignore"):
            return np.where(kp > 0.0, np.asarray(gains.kd, dtype=float) / (kp * gains.n), 0.0)

    def reset(self, ys, y, integral=0.0):
        """Start (or restart) at setpoint ys and measurement y with the integral action preset.

        The integral is preset to ``integral`` (the thesis starts from u = 0 for the setpoint test and
        from u0(50 °C) for the disturbance test); the derivative starts from the current error, so the
        first sample has no derivative kick.
        """
        integral = np.asarray(integral, dtype=float)
        self._integral = np.array(np.broadcast_to(integral, np.broadcast_shapes(integral.shape,
                                                                                np.shape(self.gains.kp))))
        self._derivative = np.zeros_like(self._integral)
        self._previous = (np.asarray(ys, dtype=float), np.asarray(y, dtype=float))
        self.last = None

    def track(self, u, ys, y):
        """Bumpless transfer: restart so that the raw output at (ys, y) equals u (e.g. a restarted node)."""
        alpha, _ = self._weights()
        proportional = np.asarray(self.gains.kp) * ((1.0 - alpha) * np.asarray(ys) - np.asarray(y))
        self.reset(ys, y, integral=np.asarray(u, dtype=float) - proportional)

    def update(self, ys, y) -> ControllerOutput:
        """Advance one sample with setpoint ys and measurement y; return the output and its parts."""
        if self._previous is None:
            self.reset(ys, y)
        gains = self.gains
        alpha, beta = self._weights()
        ys = np.asarray(ys, dtype=float)
        y = np.asarray(y, dtype=float)
        error = ys - y
        proportional = gains.kp * ((1.0 - alpha) * ys - y)
        previous_ys, previous_y = self._previous
        derivative_error = (1.0 - beta) * ys - y
        previous_derivative_error = (1.0 - beta) * previous_ys - previous_y
        filter_time = self._filter_time()
        derivative = (filter_time * self._derivative + gains.kd * (derivative_error - previous_derivative_error)) \
            / (filter_time + self.h)
        integral = self._integral + gains.ki * self.h * nonlinear_gain(error, self._sigma()) * error
        u_raw = proportional + integral + derivative
        if self.anti_windup == ANTI_WINDUP_CLAMPING:
            winding = ((u_raw > U_MAX) & (error > 0.0)) | ((u_raw < U_MIN) & (error < 0.0))
            integral = np.where(winding, self._integral, integral)
            u_raw = proportional + integral + derivative
        u = np.clip(u_raw, U_MIN, U_MAX)
        self._integral = integral
        self._derivative = derivative
        self._previous = (ys, y)
        self.last = ControllerOutput(error, proportional, integral, derivative, u_raw, u)
        return self.last

    def configure(self, controller_type: str | None = None, gains: Gains | None = None):
        """Change type and/or gains without a bump: the next output continues from the last one.

        The derivative state is rescaled to the new Kd, the previous derivative error is re-weighted with
        the new β implicitly (it is rebuilt from the stored ys, y) and the integral absorbs the change in
        the proportional and derivative actions, so P + I + D at the last sample is unchanged.
        """
        controller_type = controller_type or self.controller_type
        gains = gains or self.gains
        self._check(controller_type, gains)
        if self.last is not None:
            ys, y = self._previous
            alpha, _ = self._weights(controller_type, gains)
            old_kd = np.asarray(self.gains.kd, dtype=float)
            with np.errstate(divide="ignore", invalid="ignore"):
                scale = np.where(old_kd > 0.0, np.asarray(gains.kd, dtype=float) / old_kd, 0.0)
            derivative = self._derivative * scale
            proportional = gains.kp * ((1.0 - alpha) * ys - y)
            self._integral = self.last.u_raw - proportional - derivative
            self._derivative = derivative
        self.controller_type = controller_type
        self.gains = gains
