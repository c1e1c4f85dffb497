"""
PID, NPID and TDOF-NPID temperature controllers (thesis chapter 4) as one family.

One control law serves every user: ``law_update`` below, compiled with numba, is what the controller
node (through ``Controller``, the stateful object), the offline closed loop over lanes
(reactor_control.loop.simulate, one lane per gain set) and the tuners run. Its parameters are a *law row*
(float64, columns LAW_*, built by ``law_rows`` from the controller type, the Gains and the options), its
state a *state row* (columns STATE_*); ``law_step``, ``law_reset``, ``law_track`` and ``law_configure``
act on those rows in place.

The law, with e = ys − y, sampled every h seconds (eq. 4.4–4.10):

    P_k = Kp·((1 − α)·ys_k − y_k)                                         eq. 4.10, proportional path
    I_k = I_{k−1} + Ki·h·k(e_k)·e_k,   k(e) = exp(−e²/(2σ²))              eq. 4.4–4.6 (backward Euler)
    D_k = (Tf·D_{k−1} + Kd·(ed_k − ed_{k−1}))/(Tf + h),  ed = (1 − β)·ys − y   eq. 4.1b/4.10 (backward Euler)
    u_k = sat(P_k + I_k + D_k)  with sat onto [0, 1]                      eq. 4.3

An optional first-order measurement filter (time constant Tm = ``tf``, 0: off) puts the filtered reading in
place of y in every term: y_f,k = (Tm·y_f,k−1 + h·y_k)/(Tm + h) (backward Euler), y_f = y at the start, and the
state's previous y is y_f. It keeps a noisy reading from reaching the valve through Kp and Kd, and is tuned with
the gains (reactor_control.tuning.robust).

An optional gap path (gap action; off while ``gap_kp`` = ``gap_ki`` = 0) watches the reading through a light
filter of its own (time constant Tg = ``gap_filter``, y_g,k = (Tg·y_g,k−1 + h·y_k)/(Tg + h)) and acts on the error
beyond a gap g = ``gap`` only, e_g = (ys − y_g) − clip(ys − y_g, −g, g):

    P_k += Kg·e_g,k     I_k += Kgi·h·e_g,k

so a loop at rest, the error inside ±g, passes no sensor noise through it, while a disturbance that takes the
error beyond the gap meets its gains at once (the heavily filtered main path alone would see it late); what the
gap integral gathered stays when the error is back inside. The PSO tunes g, Tg, Kg, Kgi with the gains
(reactor_control.tuning.robust): the measurement filter and the gap path are how a noisy sensor is met.

An optional trip (a high-temperature override; off while ``trip`` = 0) watches the reading through a light filter
of its own (time constant Tt = ``trip_filter``, y_t,k = (Tt·y_t,k−1 + h·y_k)/(Tt + h)) and shuts the valve:

    tripped from the first sample with y_t − ys > b (b = ``trip``) until the first with y_t − ys < c (``trip_exit``)
    while tripped: u_k = U_MIN and I_k −= Kt·h (Kt = ``trip_ki``)

so a disturbance that heats the reactor meets the valve shut within samples (bench/bench_detection_bound.py: the
peak is set by how soon the valve is shut, and a level through a light filter detects the step about as soon as the
ramp's likelihood ratio does), one closing and one reopening instead of noise passed through a gain; the integral
learns the disturbance while the trip holds.

PID is the law with k(e) = 1 and α = β = 0; NPID adds the Gaussian integral gain; TDOF-NPID adds the
setpoint weights α (proportional) and β (derivative). σ = inf makes k(e) = 1.

The derivative filter time Tf has two forms: ``"coefficient"`` (default), Tf = 1/N, N read as the
filter coefficient of the common N·s/(s + N) form; ``"time_constant"``, Tf = Td/N = Kd/(Kp·N), eq. 4.1b
as printed. With the thesis gains the second puts Tf below h and the NPID loop chatters (README).
"""
from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from reactor_control.laws.settings import (ANTI_WINDUP_CLAMPING, ANTI_WINDUP_MODES, ANTI_WINDUP_NONE, CONTROLLER_TYPES,
                                           DERIVATIVE_FILTERS, FILTER_COEFFICIENT, GAIN_LIMITS, Gains)
from reactor_sim.jit import compile_all, interpreted_or_compiled, jit
from reactor_sim.plant.plant_constants import U_MAX, U_MIN

#: Columns of a law row (float64, shape (LAW_COLUMNS,); one row per lane in the closed loop): the effective
#: parameters of the chosen member of the family. α = β = 0 for pid and npid, σ = inf for pid;
#: LAW_FILTER_TIME is Tf (1/N, or Kd/(Kp·N) with the time_constant form, 0 when Kp = 0);
#: LAW_CLAMPING is 1.0 for clamping anti-windup, 0.0 for none; LAW_H the sample time h; LAW_MEASUREMENT_FILTER
#: the measurement filter's time constant Tm (Gains.tf; 0: no filter); LAW_GAP, LAW_GAP_FILTER, LAW_GAP_KP,
#: LAW_GAP_KI the gap path's g, Tg, Kg, Kgi (Gains.gap, gap_filter, gap_kp, gap_ki); LAW_TRIP, LAW_TRIP_FILTER,
#: LAW_TRIP_KI, LAW_TRIP_EXIT the trip's b, Tt, Kt, c (Gains.trip, trip_filter, trip_ki, trip_exit).
(LAW_KP, LAW_KI, LAW_KD, LAW_ALPHA, LAW_BETA, LAW_FILTER_TIME, LAW_SIGMA, LAW_CLAMPING, LAW_H,
 LAW_MEASUREMENT_FILTER, LAW_GAP, LAW_GAP_FILTER, LAW_GAP_KP, LAW_GAP_KI, LAW_TRIP, LAW_TRIP_FILTER, LAW_TRIP_KI,
 LAW_TRIP_EXIT) = range(18)
LAW_COLUMNS = 18
#: Columns of a state row: integral and derivative actions, the previous sample's ys, y (y_f), y_g and y_t, and
#: 1.0 while the trip holds (0.0 otherwise).
(STATE_INTEGRAL, STATE_DERIVATIVE, STATE_PREVIOUS_YS, STATE_PREVIOUS_Y, STATE_PREVIOUS_GAP_Y, STATE_PREVIOUS_TRIP_Y,
 STATE_TRIPPED) = range(7)
STATE_COLUMNS = 7
#: Columns of an output row, in ControllerOutput's order (error, P, I, D, u_raw, u).
OUTPUT_COLUMNS = 6
#: °C: a setpoint or reading beyond it, or not finite, is no temperature (the offline loop's divergence limit,
#: reactor_control.loop.simulate.DIVERGENCE_LIMIT): the law holds its state and answers its previous output, so one
#: bad value (inf, a ±1e308 pair) cannot poison the integral or the derivative for the rest of the run
SIGNAL_LIMIT = 1e7


def gain_errors(gains: Gains) -> list[str]:
    """Reasons the gains are unusable (settings.GAIN_LIMITS), empty when they are valid (element-wise for arrays)."""
    errors = []
    for name, limit in GAIN_LIMITS.items():
        value = np.asarray(getattr(gains, name), dtype=float)
        refused = np.isnan(value) | ((value <= 0.0) if limit.above else (value < 0.0))
        if limit.finite:
            refused |= np.isinf(value)
        if limit.high is not None:
            refused |= value > limit.high
        if np.any(refused):
            errors.append(f"{name} must be {limit.expectation()}, got {value.tolist()}")
    return errors


@jit
def nonlinear_gain_lane(error, sigma):
    """k(e) = exp(−e²/(2σ²)), eq. 4.6; exactly 1 for σ = inf, and e² overflowing σ² gives exp(−(e/σ)²/2)."""
    if sigma == math.inf:
        return 1.0
    exponent = error * error / (2.0 * (sigma * sigma))
    if exponent != exponent:            # e² and σ² both overflow (|e|, σ > 1e154): the ratio is still defined
        exponent = 0.5 * (error / sigma) * (error / sigma)
    return math.exp(-exponent)


def nonlinear_gain(error, sigma) -> float:
    """k(e) of one error (nonlinear_gain_lane)."""
    return interpreted_or_compiled(nonlinear_gain_lane, float(error), float(sigma))


@jit
def gap_error_lane(error, gap):
    """e_g = e − clip(e, −g, g): the error beyond the gap (module docstring)."""
    if error > gap:
        return error - gap
    if error < -gap:
        return error + gap
    return 0.0


@jit
def gap_reading_lane(law, previous_gap_y, y):
    """y_g: the gap path's filtered reading (the reading itself for Tg = 0)."""
    gap_filter = law[LAW_GAP_FILTER]
    if gap_filter > 0.0:
        return (gap_filter * previous_gap_y + law[LAW_H] * y) / (gap_filter + law[LAW_H])
    return y


@jit
def trip_lane(law, previous_trip_y, tripped, ys, y):
    """
    (y_t, tripped) at this sample: the trip's filtered reading and whether it holds (module docstring).

    Off (b = 0): y_t is the reading itself and the trip never holds.
    """
    if law[LAW_TRIP] <= 0.0:
        return y, 0.0
    trip_filter = law[LAW_TRIP_FILTER]
    trip_y = (trip_filter * previous_trip_y + law[LAW_H] * y) / (trip_filter + law[LAW_H]) if trip_filter > 0.0 else y
    if tripped == 0.0 and trip_y - ys > law[LAW_TRIP]:
        return trip_y, 1.0
    if tripped != 0.0 and trip_y - ys < law[LAW_TRIP_EXIT]:
        return trip_y, 0.0
    return trip_y, tripped


@jit
def proportional_lane(law, ys, y, gap_y):
    """P = Kp·((1 − α)·ys − y), eq. 4.10, with the gap path's Kg·e_g when it is on."""
    proportional = law[LAW_KP] * ((1.0 - law[LAW_ALPHA]) * ys - y)
    if law[LAW_GAP_KP] > 0.0:
        proportional += law[LAW_GAP_KP] * gap_error_lane(ys - gap_y, law[LAW_GAP])
    return proportional


@jit
def law_update(law, integral, derivative, previous_ys, previous_y, previous_gap_y, previous_trip_y, tripped, ys, y):
    """
    One sample of the law (module docstring) from the state (I, D, ys_{k−1}, y_{k−1}, y_g,k−1, y_t,k−1, tripped).

    Returns (e, P, I, D, u_raw, u, y_f, ys, y_g, y_t, tripped) at (ys_k, y_k); the new state is (I, D, ys, y_f, y_g,
    y_t, tripped), y_f the filtered reading (y itself without the measurement filter), y_g the gap path's, y_t the
    trip's. u_raw is P + I + D, u the valve's command (U_MIN while the trip holds). A ys or y beyond SIGNAL_LIMIT
    (or NaN) leaves the state as it was: the previous sample's output again, and its state returned.
    """
    if not (abs(ys) <= SIGNAL_LIMIT and abs(y) <= SIGNAL_LIMIT):
        held = proportional_lane(law, previous_ys, previous_y, previous_gap_y)
        u_raw = held + integral + derivative
        u = U_MIN if tripped != 0.0 else min(max(u_raw, U_MIN), U_MAX)
        return (previous_ys - previous_y, held, integral, derivative, u_raw, u, previous_y, previous_ys, previous_gap_y,
                previous_trip_y, tripped)
    h = law[LAW_H]
    trip_y, tripped = trip_lane(law, previous_trip_y, tripped, ys, y)
    gap_on = law[LAW_GAP_KP] > 0.0 or law[LAW_GAP_KI] > 0.0
    gap_y = gap_reading_lane(law, previous_gap_y, y) if gap_on else y
    measurement_filter = law[LAW_MEASUREMENT_FILTER]
    if measurement_filter > 0.0:
        y = (measurement_filter * previous_y + h * y) / (measurement_filter + h)
    error = ys - y
    proportional = proportional_lane(law, ys, y, gap_y)
    derivative_error = (1.0 - law[LAW_BETA]) * ys - y
    previous_derivative_error = (1.0 - law[LAW_BETA]) * previous_ys - previous_y
    filter_time = law[LAW_FILTER_TIME]
    derivative = (filter_time * derivative + law[LAW_KD] * (derivative_error - previous_derivative_error)) \
        / (filter_time + h)
    new_integral = integral + law[LAW_KI] * h * nonlinear_gain_lane(error, law[LAW_SIGMA]) * error
    if law[LAW_GAP_KI] > 0.0:
        new_integral += law[LAW_GAP_KI] * h * gap_error_lane(ys - gap_y, law[LAW_GAP])
    u_raw = proportional + new_integral + derivative
    if law[LAW_CLAMPING] != 0.0 and ((u_raw > U_MAX and error > 0.0) or (u_raw < U_MIN and error < 0.0)):
        new_integral = integral
        u_raw = proportional + new_integral + derivative
    if tripped != 0.0:
        new_integral -= law[LAW_TRIP_KI] * h
        u_raw = proportional + new_integral + derivative
    u = u_raw
    if u < U_MIN or tripped != 0.0:
        u = U_MIN
    elif u > U_MAX:
        u = U_MAX
    return error, proportional, new_integral, derivative, u_raw, u, y, ys, gap_y, trip_y, tripped


@jit
def law_step(law, state, ys, y, output):
    """law_update on a state row, in place; the six outputs into ``output``; returns u."""
    error, proportional, integral, derivative, u_raw, u, filtered, kept_ys, gap_y, trip_y, tripped = law_update(
        law, state[STATE_INTEGRAL], state[STATE_DERIVATIVE], state[STATE_PREVIOUS_YS], state[STATE_PREVIOUS_Y],
        state[STATE_PREVIOUS_GAP_Y], state[STATE_PREVIOUS_TRIP_Y], state[STATE_TRIPPED], ys, y)
    state[STATE_INTEGRAL] = integral
    state[STATE_DERIVATIVE] = derivative
    state[STATE_PREVIOUS_YS] = kept_ys
    state[STATE_PREVIOUS_Y] = filtered
    state[STATE_PREVIOUS_GAP_Y] = gap_y
    state[STATE_PREVIOUS_TRIP_Y] = trip_y
    state[STATE_TRIPPED] = tripped
    output[0], output[1], output[2], output[3], output[4], output[5] = (error, proportional, integral, derivative,
                                                                        u_raw, u)
    return u


@jit
def law_reset(state, ys, y, integral):
    """Start at (ys, y) with the integral preset, the derivative at 0 (no kick at the first sample), the trip off."""
    state[STATE_INTEGRAL] = integral
    state[STATE_DERIVATIVE] = 0.0
    state[STATE_PREVIOUS_YS] = ys
    state[STATE_PREVIOUS_Y] = y
    state[STATE_PREVIOUS_GAP_Y] = y
    state[STATE_PREVIOUS_TRIP_Y] = y
    state[STATE_TRIPPED] = 0.0


@jit
def law_start_integral(law, u, ys, y):
    """Return the integral that makes the raw output at (ys, y) equal u with D = 0: u − P(ys, y) (a bumpless start)."""
    return u - proportional_lane(law, ys, y, y)


@jit
def law_track(law, state, u, ys, y):
    """Bumpless start: reset so that the raw output at (ys, y) equals u (P + I = u, D = 0)."""
    law_reset(state, ys, y, law_start_integral(law, u, ys, y))


@jit
def law_configure(old_law, new_law, state, last_u_raw):
    """Bumpless change of law row: D rescaled to the new Kd, I absorbs the change of P and D at the last sample."""
    old_kd = old_law[LAW_KD]
    scale = new_law[LAW_KD] / old_kd if old_kd > 0.0 else 0.0
    derivative = state[STATE_DERIVATIVE] * scale
    proportional = proportional_lane(new_law, state[STATE_PREVIOUS_YS], state[STATE_PREVIOUS_Y],
                                     state[STATE_PREVIOUS_GAP_Y])
    state[STATE_INTEGRAL] = last_u_raw - proportional - derivative
    state[STATE_DERIVATIVE] = derivative


def law_rows(controller_type: str, gains: Gains, h: float, derivative_filter: str = FILTER_COEFFICIENT,
             anti_windup: str = ANTI_WINDUP_NONE) -> np.ndarray:
    """Law rows, shape (lanes, LAW_COLUMNS), of a controller type and Gains whose fields are floats or arrays (n,)."""
    lanes = np.broadcast_shapes(*(np.shape(getattr(gains, name)) for name in Gains.field_names()))
    lanes = int(np.prod(lanes)) if lanes else 1

    def column(value):
        return np.broadcast_to(np.asarray(value, dtype=np.float64).ravel() if np.ndim(value) else value, (lanes,))

    kp, kd, n = column(gains.kp), column(gains.kd), column(gains.n)
    rows = np.empty((lanes, LAW_COLUMNS))
    rows[:, LAW_KP], rows[:, LAW_KI], rows[:, LAW_KD] = kp, column(gains.ki), kd
    weighted = controller_type == "tdof_npid"
    rows[:, LAW_ALPHA] = column(gains.alpha) if weighted else 0.0
    rows[:, LAW_BETA] = column(gains.beta) if weighted else 0.0
    if derivative_filter == FILTER_COEFFICIENT:
        rows[:, LAW_FILTER_TIME] = 1.0 / n
    else:
        with np.errstate(divide="ignore", invalid="ignore"):
            rows[:, LAW_FILTER_TIME] = np.where(kp > 0.0, kd / (kp * n), 0.0)
    rows[:, LAW_SIGMA] = np.inf if controller_type == "pid" else column(gains.sigma)
    rows[:, LAW_CLAMPING] = 1.0 if anti_windup == ANTI_WINDUP_CLAMPING else 0.0
    rows[:, LAW_H] = h
    rows[:, LAW_MEASUREMENT_FILTER] = column(gains.tf)
    rows[:, LAW_GAP], rows[:, LAW_GAP_FILTER] = column(gains.gap), column(gains.gap_filter)
    rows[:, LAW_GAP_KP], rows[:, LAW_GAP_KI] = column(gains.gap_kp), column(gains.gap_ki)
    rows[:, LAW_TRIP], rows[:, LAW_TRIP_FILTER] = column(gains.trip), column(gains.trip_filter)
    rows[:, LAW_TRIP_KI], rows[:, LAW_TRIP_EXIT] = column(gains.trip_ki), column(gains.trip_exit)
    return rows


class ControllerOutput(NamedTuple):
    """One sample of the controller: error, the three actions, raw and saturated output."""

    error: float
    proportional: float
    integral: float
    derivative: float
    u_raw: float
    u: float


class Controller:
    """
    One loop of the law above with its state: the object the nodes and the tests use (compiled step inside).

    Many loops at once (gain sets, plants) run through the closed loop over lanes, reactor_control.loop.simulate.
    """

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
        self.law = self._law(controller_type, gains)
        self.controller_type = controller_type
        self.gains = gains
        self.state = np.zeros(STATE_COLUMNS)
        self._output = np.zeros(OUTPUT_COLUMNS)
        self._started = False
        self.last: ControllerOutput | None = None

    def _law(self, controller_type: str, gains: Gains) -> np.ndarray:
        if controller_type not in CONTROLLER_TYPES:
            raise ValueError(f"controller_type must be one of {CONTROLLER_TYPES}, got {controller_type!r}")
        errors = gain_errors(gains)
        if errors:
            raise ValueError("; ".join(errors))
        if any(np.ndim(value) for value in gains.as_dict().values()):
            raise ValueError("Controller runs one loop: gains must be numbers (run gain batches through "
                             "reactor_control.loop.simulate.run_experiment)")
        return law_rows(controller_type, gains, self.h, self.derivative_filter, self.anti_windup)[0]

    def reset(self, ys, y, integral=0.0):
        """
        Start (or restart) at setpoint ys and measurement y with the integral action preset.

        The integral is preset to ``integral`` (the thesis starts from u = 0 for the setpoint test and
        from u0(50 °C) for the disturbance test); the derivative starts from the current error, so the
        first sample has no derivative kick.
        """
        interpreted_or_compiled(law_reset, self.state, float(ys), float(y), float(integral), mutable=(self.state,))
        self._started = True
        self.last = None

    def track(self, u, ys, y):
        """Bumpless transfer: restart so that the raw output at (ys, y) equals u (e.g. a restarted node)."""
        interpreted_or_compiled(law_track, self.law, self.state, float(u), float(ys), float(y), mutable=(self.state,))
        self._started = True
        self.last = None

    def update(self, ys, y) -> ControllerOutput:
        """Advance one sample with setpoint ys and measurement y; return the output and its parts."""
        if not self._started:
            self.reset(ys, y)
        interpreted_or_compiled(law_step, self.law, self.state, float(ys), float(y), self._output,
                                mutable=(self.state, self._output))
        self.last = ControllerOutput(*self._output.tolist())
        return self.last

    def configure(self, controller_type: str | None = None, gains: Gains | None = None):
        """
        Change type and/or gains without a bump: the next output continues from the last one.

        The derivative state is rescaled to the new Kd, the previous derivative error is re-weighted with
        the new β implicitly (it is rebuilt from the stored ys, y) and the integral absorbs the change in
        the proportional and derivative actions, so P + I + D at the last sample is unchanged.
        """
        controller_type = controller_type or self.controller_type
        gains = gains or self.gains
        law = self._law(controller_type, gains)
        if self.last is not None:
            interpreted_or_compiled(law_configure, self.law, law, self.state, self.last.u_raw, mutable=(self.state,))
        self.law = law
        self.controller_type = controller_type
        self.gains = gains


def load_compiled() -> None:
    """Compile the law now, or load it from the cache (a node calls this at start, not at its first sample)."""
    compile_all()
    controller = Controller("tdof_npid", Gains(kd=1.0, sigma=1.0, gap=0.1, gap_filter=0.1, gap_kp=1.0, gap_ki=1.0,
                                               trip=0.1, trip_filter=0.05, trip_ki=0.1), 0.05)
    controller.track(0.5, 50.0, 49.0)
    controller.update(50.0, 49.0)
    controller.configure(gains=Gains(kd=2.0))
    nonlinear_gain(1.0, 1.0)
