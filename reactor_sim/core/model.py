"""The jacketed batch reactor, thesis eq. 3.25 with the constants of the appendix A code.

States x = [C_A, C_B, T] (T in °C), input u in [0, 1] (already saturated), disturbance d added to
dT/dt. Every function takes a single state of shape (3,) or a batch of shape (n, 3) with u and d
broadcast per row.
"""
from __future__ import annotations

from dataclasses import asdict, dataclass, fields

import numpy as np

CELSIUS = "celsius"
KELVIN = "kelvin"
ARRHENIUS_UNITS = (CELSIUS, KELVIN)
ZERO_CELSIUS_IN_KELVIN = 273.15
#: the valve's range: u = 0 is full cooling, u = 1 full steam heating (the actuator saturates onto it).
U_MIN, U_MAX = 0.0, 1.0


@dataclass(frozen=True)
class ReactorParameters:
    """Model constants (thesis Table 5.1 and appendix A ``BatchReactor``).

    ``gamma2`` is 83.6 as in the appendix code (Table 5.1 prints 86.6). ``arrhenius_unit`` selects the
    temperature inside exp(-E/(R·T)): "celsius" as the thesis code does (reactions practically frozen),
    or "kelvin", the physically consistent form.
    """

    a10: float = 1.1
    a20: float = 172.2
    e1: float = 20900.0
    e2: float = 41800.0
    r: float = 8.3143
    gamma1: float = 41.8
    gamma2: float = 83.6
    alpha1: float = 4.3145
    alpha2: float = -0.1099
    beta1: float = 1.4962
    beta2: float = 0.0515
    arrhenius_unit: str = CELSIUS

    def __post_init__(self):
        if self.arrhenius_unit not in ARRHENIUS_UNITS:
            raise ValueError(f"arrhenius_unit must be one of {ARRHENIUS_UNITS}, got {self.arrhenius_unit!r}")
        for f in fields(self):
            value = getattr(self, f.name)
            if f.name != "arrhenius_unit" and not np.isfinite(value):
                raise ValueError(f"reactor parameter {f.name} must be finite, got {value!r}")

    def as_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def field_names(cls) -> tuple[str, ...]:
        return tuple(f.name for f in fields(cls))


def rate_constants(temperature, params: ReactorParameters):
    """k1(T), k2(T) by the Arrhenius laws, eq. 3.3 and 3.4."""
    t_abs = temperature + ZERO_CELSIUS_IN_KELVIN if params.arrhenius_unit == KELVIN else temperature
    k1 = params.a10 * np.exp(-params.e1 / (params.r * t_abs))
    k2 = params.a20 * np.exp(-params.e2 / (params.r * t_abs))
    return k1, k2


def derivatives(x, u, d, params: ReactorParameters):
    """dx/dt = f(x, u, d), eq. 3.25a-c (with 3.25b's sign as in 3.15 and the appendix code)."""
    x = np.asarray(x, dtype=float)
    c_a, c_b, temperature = x[..., 0], x[..., 1], x[..., 2]
    k1, k2 = rate_constants(temperature, params)
    r1 = k1 * c_a * c_a
    r2 = k2 * c_b
    d_temperature = (params.gamma1 * r1 + params.gamma2 * r2 + params.alpha1 + params.alpha2 * temperature
                     + (params.beta1 + params.beta2 * temperature) * u + d)
    return np.stack(np.broadcast_arrays(-r1, r1 - r2, d_temperature), axis=-1)


def rk4_step(x, u, d, h: float, params: ReactorParameters):
    """One classical Runge-Kutta step of length h with u and d held over the step (appendix B ``RK4``)."""
    k1 = derivatives(x, u, d, params)
    k2 = derivatives(x + 0.5 * h * k1, u, d, params)
    k3 = derivatives(x + 0.5 * h * k2, u, d, params)
    k4 = derivatives(x + h * k3, u, d, params)
    return x + (h / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)


def steady_input(temperature, params: ReactorParameters):
    """u0(T) = -(α1 + α2·T)/(β1 + β2·T), the input that holds T with no reaction (eq. 3.27)."""
    return -(params.alpha1 + params.alpha2 * temperature) / (params.beta1 + params.beta2 * temperature)
