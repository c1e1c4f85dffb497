"""
The relay with hysteresis (Åström-Hägglund), Ku and Pu from its limit cycle, the Tyreus-Luyben rules (thesis 5.2).

The relay test replaces the controller by a relay with hysteresis around a bias input u_b (default the
steady input u0(ys), eq. 3.27), sampled like the controller (u_k from y_k, held over the RK4 step):

    u_k = u_b + d   if e_k >  ε,      u_k = u_b − d   if e_k < −ε,      else u_k = u_(k−1),    e = ys − y

After the start-up cycles the loop settles into a limit cycle of output amplitude a (half the peak to
peak of y) and period Pu; the describing function of the relay gives the ultimate gain

    Ku = 4·d / (π·a).

Limits (documented and tested): the thesis plant is first order in T with no dead time, so its Nyquist
curve never reaches −180° and a relay finds no plant ultimate point. What oscillates is the loop of
relay, sample-and-hold and hysteresis: with an ideal relay (ε = 0) at h = 0.05 s the output switches at
every sample and Pu = 2h = 0.1 s whatever the plant; with hysteresis, a ≈ ε and Pu grows with ε (the
time the plant needs to cross the band 2ε), so Ku and Pu measure the relay settings, not the plant.
The thesis' Ku = 5.66, Pu = 0.25 s are such a pair.

Tyreus-Luyben rules (Ki = Kp/Ti, Kd = Kp·Td), each with its factor named:
    "pi"     Kp = Ku/3.2, Ti = 2.2·Pu                  (Tyreus-Luyben PI)
    "pid"    Kp = Ku/2.2, Ti = 2.2·Pu, Td = Pu/6.3     (Tyreus-Luyben PID)
    "thesis" Kp = Ku/3.2, Ti = 2.2·Pu, Td = Pu/6.3     (eq. 5.3a-c: the PI factor 3.2 with the PID Ti, Td)
"""
from __future__ import annotations

import numpy as np

from reactor_control.laws.settings import TYREUS_LUYBEN_RULES

START_UP_SWITCHES = 4


class RelayError(ValueError):
    """A relay test that cannot run or finds no limit cycle."""


class Relay:
    """The relay with hysteresis of the module docstring, one sample at a time (offline and in the node)."""

    def __init__(self, amplitude: float, hysteresis: float, bias: float):
        if not (np.isfinite(hysteresis) and hysteresis >= 0):
            raise RelayError(f"hysteresis must be >= 0 degC, got {hysteresis!r}")
        if not (np.isfinite(amplitude) and amplitude > 0 and np.isfinite(bias)
                and 0.0 <= bias - amplitude and bias + amplitude <= 1.0):
            raise RelayError(f"relay output bias ± amplitude = {bias:.4g} ± {amplitude!r} must lie within [0, 1] "
                             "(amplitude > 0)")
        self.amplitude, self.hysteresis, self.bias = float(amplitude), float(hysteresis), float(bias)
        self.high = True

    def update(self, ys: float, y: float) -> float:
        error = ys - y
        if error > self.hysteresis:
            self.high = True
        elif error < -self.hysteresis:
            self.high = False
        return self.bias + self.amplitude if self.high else self.bias - self.amplitude


def upward_switches(u) -> np.ndarray:
    """Return the indices k where the relay output rose (u_k > u_(k−1))."""
    return np.flatnonzero(np.diff(np.asarray(u, dtype=float)) > 0) + 1


def measure_limit_cycle(t, y, u, amplitude: float):
    """(Ku, Pu, a, cycles) from a recorded relay test, skipping START_UP_SWITCHES upward switches."""
    upward = upward_switches(u)
    if len(upward) < START_UP_SWITCHES + 2:
        raise RelayError(f"no sustained limit cycle (only {len(upward)} upward switches); lengthen the test or "
                         "reduce the hysteresis")
    cycle_starts = upward[START_UP_SWITCHES:]
    pu = float(np.mean(np.diff(np.asarray(t)[cycle_starts])))
    cycle = np.asarray(y)[cycle_starts[0]:cycle_starts[-1]]
    a = 0.5 * float(np.max(cycle) - np.min(cycle))
    if not a > 0:
        raise RelayError("the limit cycle has no output amplitude")
    return 4.0 * amplitude / (np.pi * a), pu, a, len(cycle_starts) - 1


def tyreus_luyben(ku: float, pu: float, rule: str = "thesis") -> dict:
    """PID gains {kp, ki, kd} from Ku, Pu by the named Tyreus-Luyben rule (module docstring)."""
    if rule not in TYREUS_LUYBEN_RULES:
        raise ValueError(f"rule must be one of {sorted(TYREUS_LUYBEN_RULES)}, got {rule!r}")
    if not (np.isfinite(ku) and ku > 0 and np.isfinite(pu) and pu > 0):
        raise ValueError(f"Ku and Pu must be finite and > 0, got Ku={ku!r}, Pu={pu!r}")
    gain_factor, ti_factor, td_divisor = TYREUS_LUYBEN_RULES[rule]
    kp = ku / gain_factor
    ti = ti_factor * pu
    td = pu / td_divisor if td_divisor else 0.0
    return {"kp": kp, "ki": kp / ti, "kd": kp * td}


def rule_description(rule: str) -> str:
    """Return the rule's formulae in words, e.g. 'Kp = Ku/3.2, Ti = 2.2·Pu, Td = Pu/6.3'."""
    gain_factor, ti_factor, td_divisor = TYREUS_LUYBEN_RULES[rule]
    text = f"Kp = Ku/{gain_factor}, Ti = {ti_factor}·Pu"
    return text + (f", Td = Pu/{td_divisor}" if td_divisor else ", no derivative")
