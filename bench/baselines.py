"""
Baselines of the benchmarks, NOT the package's code: the loops the compiled closed loop is measured against.

1. ``numpy_batch_run``: a faithful copy of the numpy-broadcast batch path the package had before the
   compiled core (main at commit 7c2e3ff: reactor_sim/plant/model.py rk4_step/derivatives,
   reactor_control/laws/controllers.py Controller.update/reset, reactor_control/loop/simulate.py
   closed_loop), every gain an array over the batch, one numpy operation per term and sample.
2. ``python_float_run``: the same loop for one gain set in plain Python floats with math.exp, the
   strongest loop without a compiler (``float_loop``);
3. ``compiled_float_run``: that very loop compiled by numba (``compiled_float_loop``), one gain set per call:
   the compiled limit, what a hand-written scalar loop reaches without lanes, rows or instruments.

All return (y (…, K), u (…, K), diverged) for an Experiment and gains (reactor_control.loop.experiment), so a
benchmark feeds them to the same cost as the compiled path and checks the figures agree.
"""
from __future__ import annotations

import math

import numpy as np

from reactor_sim.jit import compiled, jit, renamed
from reactor_control.loop.simulate import DIVERGENCE_LIMIT
from reactor_sim.sample_grid import sample_times

ZERO_CELSIUS_IN_KELVIN = 273.15


# --- 1. main's numpy batch path (copied; only the batch loop, no validation) ----------------------------------

def _numpy_derivatives(x, u, d, p):
    c_a, c_b, temperature = x[..., 0], x[..., 1], x[..., 2]
    t_abs = temperature + ZERO_CELSIUS_IN_KELVIN if p.arrhenius_unit == "kelvin" else temperature
    k1 = p.a10 * np.exp(-p.e1 / (p.r * t_abs))
    k2 = p.a20 * np.exp(-p.e2 / (p.r * t_abs))
    r1 = k1 * c_a * c_a
    r2 = k2 * c_b
    d_temperature = (p.gamma1 * r1 + p.gamma2 * r2 + p.alpha1 + p.alpha2 * temperature
                     + (p.beta1 + p.beta2 * temperature) * u + d)
    return np.stack(np.broadcast_arrays(-r1, r1 - r2, d_temperature), axis=-1)


def _numpy_rk4_step(x, u, d, h, p):
    k1 = _numpy_derivatives(x, u, d, p)
    k2 = _numpy_derivatives(x + 0.5 * h * k1, u, d, p)
    k3 = _numpy_derivatives(x + 0.5 * h * k2, u, d, p)
    k4 = _numpy_derivatives(x + h * k3, u, d, p)
    return x + (h / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)


class _NumpyBatchController:
    """main's Controller.reset/update for batched gains (arrays of shape (n,))."""

    def __init__(self, controller_type, gains, h, derivative_filter, anti_windup):
        self.h = h
        self.gains = gains
        self.alpha, self.beta = (gains.alpha, gains.beta) if controller_type == "tdof_npid" else (0.0, 0.0)
        self.sigma = np.inf if controller_type == "pid" else gains.sigma
        if derivative_filter == "coefficient":
            self.filter_time = 1.0 / np.asarray(gains.n, dtype=float)
        else:
            kp = np.asarray(gains.kp, dtype=float)
            with np.errstate(divide="ignore", invalid="ignore"):
                self.filter_time = np.where(kp > 0.0, np.asarray(gains.kd, dtype=float) / (kp * gains.n), 0.0)
        self.clamping = anti_windup == "clamping"

    def reset(self, ys, y, integral):
        integral = np.asarray(integral, dtype=float)
        self.integral = np.array(np.broadcast_to(integral, np.broadcast_shapes(integral.shape,
                                                                               np.shape(self.gains.kp))))
        self.derivative = np.zeros_like(self.integral)
        self.previous = (np.asarray(ys, dtype=float), np.asarray(y, dtype=float))

    def update(self, ys, y):
        gains = self.gains
        ys = np.asarray(ys, dtype=float)
        y = np.asarray(y, dtype=float)
        error = ys - y
        proportional = gains.kp * ((1.0 - self.alpha) * ys - y)
        previous_ys, previous_y = self.previous
        derivative_error = (1.0 - self.beta) * ys - y
        previous_derivative_error = (1.0 - self.beta) * previous_ys - previous_y
        derivative = (self.filter_time * self.derivative + gains.kd * (derivative_error - previous_derivative_error)) \
            / (self.filter_time + self.h)
        gain = np.exp(-np.square(error) / (2.0 * np.square(self.sigma)))
        integral = self.integral + gains.ki * self.h * gain * error
        u_raw = proportional + integral + derivative
        if self.clamping:
            winding = ((u_raw > 1.0) & (error > 0.0)) | ((u_raw < 0.0) & (error < 0.0))
            integral = np.where(winding, self.integral, integral)
            u_raw = proportional + integral + derivative
        u = np.clip(u_raw, 0.0, 1.0)
        self.integral, self.derivative, self.previous = integral, derivative, (ys, y)
        return u


def numpy_batch_run(experiment, gains, controller_type):
    """Run main's closed_loop over a gain batch: (y (n, K), u (n, K), diverged (n,))."""
    h = experiment.h
    t = sample_times(h, experiment.duration)
    ys = np.asarray(experiment.setpoint(t), dtype=float)
    d = np.asarray(experiment.disturbance(t), dtype=float)
    controller = _NumpyBatchController(controller_type, gains, h, experiment.derivative_filter,
                                       experiment.anti_windup)
    batch = np.shape(gains.kp)
    x = np.broadcast_to(np.asarray(experiment.initial_state, dtype=float), batch + (3,)).copy()
    xs = np.empty((len(t),) + batch + (3,))
    us = np.empty((len(t),) + batch)
    diverged = np.zeros(batch, dtype=bool)
    controller.reset(ys[0], x[..., 2], integral=experiment.initial_output)
    with np.errstate(over="ignore", invalid="ignore"):
        for k in range(len(t)):
            xs[k] = x
            u = controller.update(ys[k], x[..., 2])
            us[k] = u
            if k + 1 < len(t):
                x_next = _numpy_rk4_step(x, u, d[k], h, experiment.reactor)
                diverged |= ~(np.abs(x_next[..., 2]) <= DIVERGENCE_LIMIT)
                x = np.where(diverged[..., None], x, x_next)
    return np.moveaxis(xs, 0, -2)[..., 2], np.moveaxis(us, 0, -1), diverged


# --- 2. plain Python floats, and the same loop compiled: the compiled limit ---------------------------------

def float_loop(ys, ds, c_a, c_b, temperature, integral, h, plant, law, y_out, u_out):
    """
    Run the closed loop of one gain set, one sample at a time in scalars; y_k, u_k into y_out, u_out; diverged.

    ``plant`` = (a10, a20, e1, e2, r, γ1, γ2, α1, α2, β1, β2, offset added to T inside exp), ``law`` = (Kp, Ki,
    Kd, α, β, Tf, σ, clamping 1.0/0.0). Run as it is on lists of floats (plain Python) or compiled by numba
    on arrays (the compiled limit: no lanes, no rows, no instruments).
    """
    a10, a20, e1, e2, r, g1, g2, al1, al2, b1, b2, offset = plant
    kp, ki, kd, alpha, beta, tf, sigma, clamping = law

    def f(c_a, c_b, temperature, u, d):
        t_abs = temperature + offset
        k1 = a10 * math.exp(-e1 / (r * t_abs))
        k2 = a20 * math.exp(-e2 / (r * t_abs))
        r1 = k1 * c_a * c_a
        r2 = k2 * c_b
        return -r1, r1 - r2, g1 * r1 + g2 * r2 + al1 + al2 * temperature + (b1 + b2 * temperature) * u + d

    samples = len(ys)
    derivative = 0.0
    previous_ys, previous_y = ys[0], temperature
    diverged = False
    half, sixth = 0.5 * h, h / 6.0
    for k in range(samples):
        y_out[k] = temperature
        setpoint = ys[k]
        error = setpoint - temperature
        proportional = kp * ((1.0 - alpha) * setpoint - temperature)
        derivative = (tf * derivative + kd * (((1.0 - beta) * setpoint - temperature)
                                              - ((1.0 - beta) * previous_ys - previous_y))) / (tf + h)
        gain = 1.0 if sigma == math.inf else math.exp(-(error * error) / (2.0 * (sigma * sigma)))
        new_integral = integral + ki * h * gain * error
        u_raw = proportional + new_integral + derivative
        if clamping != 0.0 and ((u_raw > 1.0 and error > 0.0) or (u_raw < 0.0 and error < 0.0)):
            new_integral = integral
            u_raw = proportional + new_integral + derivative
        integral = new_integral
        u = 0.0 if u_raw < 0.0 else 1.0 if u_raw > 1.0 else u_raw
        previous_ys, previous_y = setpoint, temperature
        u_out[k] = u
        if k + 1 < samples and not diverged:
            d = ds[k]
            a1, b1_, t1 = f(c_a, c_b, temperature, u, d)
            a2, b2_, t2 = f(c_a + half * a1, c_b + half * b1_, temperature + half * t1, u, d)
            a3, b3_, t3 = f(c_a + half * a2, c_b + half * b2_, temperature + half * t2, u, d)
            a4, b4_, t4 = f(c_a + h * a3, c_b + h * b3_, temperature + h * t3, u, d)
            next_t = temperature + sixth * (t1 + 2.0 * t2 + 2.0 * t3 + t4)
            if abs(next_t) <= DIVERGENCE_LIMIT:
                c_a, c_b = (c_a + sixth * (a1 + 2.0 * a2 + 2.0 * a3 + a4),
                            c_b + sixth * (b1_ + 2.0 * b2_ + 2.0 * b3_ + b4_))
                temperature = next_t
            else:
                diverged = True
    return diverged


compiled_float_loop = jit(renamed(float_loop, "_compiled"))


def _float_loop_inputs(experiment, gains: dict, controller_type: str):
    t = sample_times(experiment.h, experiment.duration)
    ys = np.array(np.broadcast_to(experiment.setpoint(t), t.shape), dtype=float)
    ds = np.array(np.broadcast_to(experiment.disturbance(t), t.shape), dtype=float)
    p = experiment.reactor
    plant = (p.a10, p.a20, p.e1, p.e2, p.r, p.gamma1, p.gamma2, p.alpha1, p.alpha2, p.beta1, p.beta2,
             ZERO_CELSIUS_IN_KELVIN if p.arrhenius_unit == "kelvin" else 0.0)
    kp, kd, n = gains["kp"], gains["kd"], gains["n"]
    alpha, beta = (gains["alpha"], gains["beta"]) if controller_type == "tdof_npid" else (0.0, 0.0)
    sigma = math.inf if controller_type == "pid" else gains["sigma"]
    if experiment.derivative_filter == "coefficient":
        tf = 1.0 / n
    else:
        tf = kd / (kp * n) if kp > 0.0 else 0.0
    law = tuple(float(v) for v in (kp, gains["ki"], kd, alpha, beta, tf, sigma,
                                   1.0 if experiment.anti_windup == "clamping" else 0.0))
    c_a, c_b, temperature = (float(v) for v in experiment.initial_state)
    return ys, ds, c_a, c_b, temperature, float(experiment.initial_output), float(experiment.h), \
        tuple(float(v) for v in plant), law


def python_float_run(experiment, gains: dict, controller_type: str):
    """One gain set in plain Python floats (float_loop on lists): (y (K,), u (K,), diverged)."""
    ys, ds, *scalars = _float_loop_inputs(experiment, gains, controller_type)
    y, u = [0.0] * len(ys), [0.0] * len(ys)
    diverged = float_loop(ys.tolist(), ds.tolist(), *scalars, y, u)
    return np.array(y), np.array(u), diverged


def compiled_float_run(experiment, gains: dict, controller_type: str):
    """One gain set through the compiled float_loop (the compiled limit): (y (K,), u (K,), diverged)."""
    ys, ds, *scalars = _float_loop_inputs(experiment, gains, controller_type)
    y, u = np.empty(len(ys)), np.empty(len(ys))
    diverged = compiled(compiled_float_loop)(ys, ds, *scalars, y, u)
    return y, u, diverged
