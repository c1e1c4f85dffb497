"""
The jacketed batch reactor, thesis eq. 3.25 with the constants of the appendix A code.

States x = [C_A, C_B, T] (T in °C), input u in [0, 1] (already saturated), disturbance d added to
dT/dt. The model is written once, as compiled scalar functions of a *plant row* (the constants as a
float64 array, columns PLANT_*; ``ReactorParameters.row``): ``rk4_lane`` is what the plant node, the
offline closed loop over lanes (reactor_control.loop.simulate) and the tuners step. ``derivatives``,
``rate_constants`` and ``rk4_step`` are the same functions for one state, called from Python.
"""
from __future__ import annotations

import math
import sys

import numpy as np

from reactor_sim.jit import compile_all, interpreted_or_compiled, jit
from reactor_sim.plant.plant_constants import KELVIN, U_MAX, U_MIN, ReactorParameters

ZERO_CELSIUS_IN_KELVIN = 273.15
#: exp(x) overflows float64 above this x (709.78).
EXP_OVERFLOW = math.log(sys.float_info.max)
#: the real-axis limit of classical RK4's stability region: |R(z)| <= 1 for z in [-2.785, 0].
RK4_REAL_STABILITY_LIMIT = 2.785

#: Columns of a plant row (float64, shape (PLANT_COLUMNS,); one row per lane in the closed loop).
#: PLANT_KELVIN is 1.0 for arrhenius_unit "kelvin" (T + 273.15 inside exp(-E/(R·T))), 0.0 for "celsius".
(PLANT_A10, PLANT_A20, PLANT_E1, PLANT_E2, PLANT_R, PLANT_GAMMA1, PLANT_GAMMA2, PLANT_ALPHA1, PLANT_ALPHA2,
 PLANT_BETA1, PLANT_BETA2, PLANT_KELVIN) = range(12)
PLANT_COLUMNS = 12


@jit
def rate_constants_lane(plant, temperature):
    """k1(T), k2(T) by the Arrhenius laws, eq. 3.3 and 3.4, for a plant row."""
    t_abs = temperature + ZERO_CELSIUS_IN_KELVIN if plant[PLANT_KELVIN] != 0.0 else temperature
    k1 = plant[PLANT_A10] * math.exp(-plant[PLANT_E1] / (plant[PLANT_R] * t_abs))
    k2 = plant[PLANT_A20] * math.exp(-plant[PLANT_E2] / (plant[PLANT_R] * t_abs))
    return k1, k2


@jit
def derivatives_lane(plant, c_a, c_b, temperature, u, d):
    """dx/dt = f(x, u, d), eq. 3.25a-c (with 3.25b's sign as in 3.15 and the appendix code)."""
    k1, k2 = rate_constants_lane(plant, temperature)
    r1 = k1 * c_a * c_a
    r2 = k2 * c_b
    d_temperature = (plant[PLANT_GAMMA1] * r1 + plant[PLANT_GAMMA2] * r2 + plant[PLANT_ALPHA1]
                     + plant[PLANT_ALPHA2] * temperature + (plant[PLANT_BETA1] + plant[PLANT_BETA2] * temperature) * u
                     + d)
    return -r1, r1 - r2, d_temperature


@jit
def rk4_inputs_lane(plant, c_a, c_b, temperature, u_start, u_middle, u_end, d, h):
    """
    One classical Runge-Kutta step of length h with the input given at the stage times and d held.

    The stage times are t, t + h/2, t + h (a valve moving over the step, reactor_sim.plant.instruments); equal inputs:
    ``rk4_lane``.
    """
    half = 0.5 * h
    a1, b1, t1 = derivatives_lane(plant, c_a, c_b, temperature, u_start, d)
    a2, b2, t2 = derivatives_lane(plant, c_a + half * a1, c_b + half * b1, temperature + half * t1, u_middle, d)
    a3, b3, t3 = derivatives_lane(plant, c_a + half * a2, c_b + half * b2, temperature + half * t2, u_middle, d)
    a4, b4, t4 = derivatives_lane(plant, c_a + h * a3, c_b + h * b3, temperature + h * t3, u_end, d)
    sixth = h / 6.0
    return (c_a + sixth * (a1 + 2.0 * a2 + 2.0 * a3 + a4), c_b + sixth * (b1 + 2.0 * b2 + 2.0 * b3 + b4),
            temperature + sixth * (t1 + 2.0 * t2 + 2.0 * t3 + t4))


@jit
def rk4_lane(plant, c_a, c_b, temperature, u, d, h):
    """One classical Runge-Kutta step of length h with u and d held over the step (appendix B ``RK4``)."""
    return rk4_inputs_lane(plant, c_a, c_b, temperature, u, u, u, d, h)


def rate_constants(temperature, params: ReactorParameters):
    """k1(T), k2(T) (eq. 3.3, 3.4) at one temperature."""
    return interpreted_or_compiled(rate_constants_lane, params.row, float(temperature))


def derivatives(x, u, d, params: ReactorParameters) -> np.ndarray:
    """dx/dt = f(x, u, d) (eq. 3.25) of one state x = [C_A, C_B, T]."""
    return np.array(interpreted_or_compiled(derivatives_lane, params.row, float(x[0]), float(x[1]), float(x[2]),
                                            float(u), float(d)))


def rk4_step(x, u, d, h: float, params: ReactorParameters) -> np.ndarray:
    """One RK4 step (rk4_lane) of one state x = [C_A, C_B, T]."""
    return np.array(interpreted_or_compiled(rk4_lane, params.row, float(x[0]), float(x[1]), float(x[2]), float(u),
                                            float(d), float(h)))


def load_compiled() -> None:
    """Compile the model now, or load it from the cache (a node calls this at start, not at its first sample)."""
    compile_all()
    rk4_step((0.0, 0.0, 25.0), 0.0, 0.0, 0.05, ReactorParameters())
    rate_constants(25.0, ReactorParameters())


def arrhenius_singular_band(params: ReactorParameters) -> tuple[float, float]:
    """
    Return the temperatures (°C, lower, upper] where exp(-E/(R·T_abs)) of eq. 3.3/3.4 overflows or divides by zero.

    T_abs in (-max(E1, E2)/(R·709.78), 0], T_abs = T for "celsius" (-7.08…0 °C with the thesis' constants), T + 273.15
    for "kelvin". A state there makes the rates infinite and the step non-finite.
    """
    offset = ZERO_CELSIUS_IN_KELVIN if params.arrhenius_unit == KELVIN else 0.0
    return -max(params.e1, params.e2) / (params.r * EXP_OVERFLOW) - offset, 0.0 - offset


def singular_start_error(temperature: float, params: ReactorParameters) -> str | None:
    """Why a run cannot start at this T(0) (°C), or None: inside arrhenius_singular_band the first step is NaN."""
    low, high = arrhenius_singular_band(params)
    if low < temperature <= high:
        return (f"T(0) = {temperature:g} °C lies in {low:.4g}…{high:.4g} °C, where the {params.arrhenius_unit} "
                "Arrhenius law exp(-E/(R·T)) overflows (use arrhenius_unit: kelvin, or start above 0 °C)")
    return None


def rk4_amplification(z):
    """|R(z)|, R(z) = 1 + z + z²/2 + z³/6 + z⁴/24: RK4's growth per step on dx/dt = λx with z = h·λ."""
    z = np.asarray(z, dtype=complex)
    return np.abs(1 + z + z * z / 2 + z ** 3 / 6 + z ** 4 / 24)


def jacobian(x, u, d, params: ReactorParameters) -> np.ndarray:
    """∂f/∂x of eq. 3.25 at (x, u, d), by central differences (3 × 3)."""
    x = np.asarray(x, dtype=float)
    columns = []
    for i in range(3):
        step = 1e-6 * max(1.0, abs(x[i]))
        up, down = x.copy(), x.copy()
        up[i] += step
        down[i] -= step
        columns.append((derivatives(up, u, d, params) - derivatives(down, u, d, params)) / (2 * step))
    return np.column_stack(columns)


def rk4_stable_step(params: ReactorParameters, states, inputs=(U_MIN, U_MAX)) -> tuple[float, dict]:
    """
    Return the largest h for which RK4 amplifies no mode of the linearised model, and where it binds.

    The largest h (from 2.785/|λ| down in 1 % steps) for which RK4 amplifies no mode of the model linearised at each
    state in ``states`` and each u in ``inputs`` (|R(h·λ)| <= 1 for every eigenvalue λ), and where it binds ({"lambda",
    "T", "u"}). Modes with λ >= 0 (growing in the model itself) and states where the model is not finite
    (arrhenius_singular_band) do not limit h.
    """
    best, where = math.inf, {}
    for x in states:
        for u in inputs:
            with np.errstate(all="ignore"):
                linearised = jacobian(x, u, 0.0, params)
            if not np.all(np.isfinite(linearised)):
                continue
            for lam in np.linalg.eigvals(linearised):
                if lam.real >= 0 or not np.isfinite(lam):
                    continue
                h = RK4_REAL_STABILITY_LIMIT / abs(lam)
                while h > 0 and rk4_amplification(h * lam) > 1.0:
                    h *= 0.99
                if h < best:
                    best, where = float(h), {"lambda": complex(lam), "T": float(x[2]), "u": float(u)}
    return best, where


def steady_input(temperature, params: ReactorParameters, disturbance=0.0):
    """u0(T) = -(α1 + α2·T + d)/(β1 + β2·T), the input that holds T with no reaction (eq. 3.27; d = 0 there)."""
    return -(params.alpha1 + params.alpha2 * temperature + disturbance) / (params.beta1 + params.beta2 * temperature)


def steady_input_rows(temperature, plant, disturbance=0.0) -> np.ndarray:
    """steady_input for plant rows (shape (n, PLANT_COLUMNS)): one u0 per plant."""
    plant = np.atleast_2d(plant)
    return -(plant[:, PLANT_ALPHA1] + plant[:, PLANT_ALPHA2] * temperature + disturbance) \
        / (plant[:, PLANT_BETA1] + plant[:, PLANT_BETA2] * temperature)
