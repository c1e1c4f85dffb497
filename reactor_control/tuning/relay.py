"""
The relay test on the reactor model (thesis 5.2).

The relay of reactor_control.laws.relay in the controller's place, u_k from y_k held over the RK4 step, and Ku, Pu
measured from the limit cycle (that module's docstring).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from reactor_control.laws.relay import Relay, RelayError, measure_limit_cycle
from reactor_sim.plant.model import ReactorParameters, rk4_step, steady_input
from reactor_sim.sample_grid import sample_times
from reactor_sim.jit import compile_all


@dataclass(frozen=True)
class RelaySettings:
    """Relay test settings: setpoint (°C), relay amplitude d, hysteresis ε (°C), bias (None: u0(ys))."""

    setpoint: float = 50.0
    amplitude: float = 0.2
    hysteresis: float = 0.05
    bias: float | None = None
    h: float = 0.05
    duration: float = 60.0


@dataclass
class RelayResult:
    """Measured limit cycle: Ku, Pu, output amplitude a, and the recorded test."""

    ku: float
    pu: float
    output_amplitude: float
    relay_amplitude: float
    hysteresis: float
    bias: float
    cycles: int
    t: np.ndarray
    y: np.ndarray
    u: np.ndarray


def relay_test(params: ReactorParameters = ReactorParameters(), settings: RelaySettings = RelaySettings(),
               initial_state=None, disturbance: float = 0.0) -> RelayResult:
    """Run the relay test on the model and measure Ku and Pu from the limit cycle (module docstring)."""
    compile_all()                # a loop of Python calls, each compiled (reactor_sim.jit)
    h = settings.h
    if not (np.isfinite(h) and h > 0):
        raise RelayError(f"sample time h must be > 0, got {h!r}")
    bias = float(steady_input(settings.setpoint, params)) if settings.bias is None else float(settings.bias)
    relay = Relay(settings.amplitude, settings.hysteresis, bias)
    t = sample_times(h, settings.duration)
    x = np.array(initial_state if initial_state is not None else (0.0, 0.0, settings.setpoint), dtype=float)
    y = np.empty(len(t))
    u = np.empty(len(t))
    for k in range(len(t)):
        y[k] = x[2]
        u[k] = relay.update(settings.setpoint, y[k])
        x = rk4_step(x, u[k], disturbance, h, params)
    try:
        ku, pu, a, cycles = measure_limit_cycle(t, y, u, settings.amplitude)
    except RelayError as error:
        raise RelayError(f"{error} (test of {settings.duration} s)") from None
    return RelayResult(ku=ku, pu=pu, output_amplitude=a, relay_amplitude=settings.amplitude,
                       hysteresis=settings.hysteresis, bias=bias, cycles=cycles, t=t, y=y, u=u)
