"""
Offline closed loop: plant + controller + profiles over lanes, compiled (numba, a prange over lanes).

Sample convention (appendix B): at t_k = k·h the controller reads y_k = T(t_k) and ys_k = ys(t_k) and
computes u_k; the plant integrates one RK4 step with u_k and d_k = d(t_k) held over [t_k, t_k+1].
Samples k = 0..N with N = duration/h (4001 samples for 200 s at h = 0.05). Runs whose |T| exceeds
``divergence_limit`` (the thesis code aborts at 1e7), or whose step gives a non-finite state (the Celsius
Arrhenius law's overflow band, see ``divergence_cause``), are frozen and flagged in ``diverged``.

A *lane* is one closed loop. Lanes may differ in everything: gains and law (one law row each), model
constants (one plant row each), initial state, integral preset and profile samples. ``closed_loop_lanes``
is the kernel; every array it takes is listed there, with its shape, in one place. It is compiled twice from
that one source (reactor_sim.jit.lane_kernels): in parallel for batches, serially
(``closed_loop_lanes_serial``) for a single lane, so one-lane runs (``reactor-sim simulate``, ``reproduce``)
never compile the parallel kernel. ``run_lanes`` calls the one that fits from numpy arrays, ``run_experiment``
from an Experiment with one gain set or a batch of them.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from reactor_control.laws.controllers import Gains, law_rows, law_start_integral, law_update
from reactor_sim.plant.instruments import (SENSOR_COLUMNS, SENSOR_DELAY, SENSOR_NOISE_STD, SENSOR_QUANTIZATION,
                                           VALVE_COLUMNS, VALVE_DEADBAND, VALVE_INITIAL, VALVE_LAG, VALVE_RATE_LIMIT,
                                           actuate_lane, measure_lane, reading_lane, sensor_row, valve_position_lane,
                                           valve_rows)
from reactor_sim.jit import compile_all, compiled, interpreted_or_compiled, is_compiled, lane_kernels, \
    lanes_one_at_a_time, prange
from reactor_sim.plant.model import (ReactorParameters, arrhenius_singular_band, derivatives, rk4_stable_step,
                                     rk4_step, steady_input)
from reactor_control.loop.protocol import (START_BUMPLESS, START_COLUMNS, START_OUTPUT, START_SETPOINT, start_rows,
                                           thesis_start_rows)
from reactor_sim.plant.realism import noise_stream
from reactor_sim.sample_grid import sample_times

DIVERGENCE_LIMIT = 1e7
#: single-lane samples a process runs interpreted before it compiles (reactor_sim.jit): ~0.7 s at ~17 µs a
#: sample, about what numba's own start costs; a longer run, or the next, is compiled
INTERPRETED_STEPS = 40_000
_interpreted = {"steps": 0}


def closed_loop_lanes(plant, law, x0, start, ys, d, sensor, noise, valve, h, divergence_limit, x_out, u_out,
                      u_raw_out, frozen_out, y_out, v_out):
    """
    Simulate L lanes of K samples each, in parallel over lanes (numba prange; inner loop scalar).

    Inputs (float64, C-contiguous). Every per-lane array has L rows, or 1 row shared by all lanes:

    ========== ================ ==========================================================================
    plant      (L|1, PLANT_COLUMNS)  model constants, columns PLANT_* (reactor_sim.plant.model; ReactorParameters.row)
    law        (L|1, LAW_COLUMNS)    control law, columns LAW_* (reactor_control.laws.controllers.law_rows)
    x0         (L|1, 3)          initial state [C_A, C_B, T]
    start      (L|1, START_COLUMNS)  the controller's start: u before the test, ys before it, bumpless (1) or
                                 the thesis' preset (0) (protocol.start_rows)
    ys         (L|1, K)          setpoint samples ys_k (°C), the profile sampled at t_k beforehand
    d          (L|1, K)          disturbance samples d_k (°C/s, added to dT/dt)
    sensor     (L|1, SENSOR_COLUMNS)  σ, q, delay D (reactor_sim.plant.instruments)
    noise      (L|1, K)          the sensor's standard normal draws z_k (a lane's noise stream)
    valve      (L|1, VALVE_COLUMNS)   lag τ, rate limit ρ, deadband b, initial position (instruments)
    h          float             RK4 step (the law's own h is its column LAW_H)
    divergence_limit float       |T| beyond it (or a non-finite state) freezes the lane and flags it
    ========== ================ ==========================================================================

    Outputs (preallocated, written in place): x_out (L, K, 3) states x_k; u_out (L, K) saturated u_k;
    u_raw_out (L, K) raw u_k; frozen_out (L,) int64 the sample k whose step diverged (the lane keeps x_k from
    there on), −1 if none; y_out (L, K) the reading y_k the controller saw;
    v_out (L, K) the valve position v(t_k+) at the start of step k (u_k for an instantaneous valve).

    Start: bumpless, the law's state at (ys before, y_0) with the integral that gives u before the test
    (law_start_integral, as Controller.track); the thesis', the integral preset to it at (ys_0, y_0).
    Sample k, the plant's sequence of instruments.py: y_k = r_max(k−D, 0) from measure_lane (r_j = Q(T_j + σ·z_j)
    in a ring of D + 1 readings); u_k from the law at (ys_k, y_k); actuate_lane sets the positioner's target c_k
    for u_k, moves the valve exactly and takes the RK4 step with d_k. With σ = q = D = 0 and an ideal valve,
    y_k = T_k and v = u_k exactly.

    To extend the loop (sensor, actuator, filter models): a new per-lane parameter is a column of a new
    (L|1, C) row array with its column constants beside the model's or the law's; a new per-sample signal
    (noise, ...) is a new (L|1, K) array; a new trajectory is a new (L, K) output. Keep the per-lane loop
    scalar (floats in registers): that is what runs at ~100 ns per lane-step.
    """
    lanes = x_out.shape[0]
    samples = x_out.shape[1]
    for parallel_lane in prange(lanes):
        lane = np.int64(parallel_lane)
        p = plant[lane if plant.shape[0] > 1 else 0]
        c = law[lane if law.shape[0] > 1 else 0]
        initial = x0[lane if x0.shape[0] > 1 else 0]
        ys_row = ys[lane if ys.shape[0] > 1 else 0]
        d_row = d[lane if d.shape[0] > 1 else 0]
        s = sensor[lane if sensor.shape[0] > 1 else 0]
        z = noise[lane if noise.shape[0] > 1 else 0]
        w = valve[lane if valve.shape[0] > 1 else 0]
        noise_std, quantization, delay = s[SENSOR_NOISE_STD], s[SENSOR_QUANTIZATION], np.int64(s[SENSOR_DELAY])
        lag, rate_limit, deadband = w[VALVE_LAG], w[VALVE_RATE_LIMIT], w[VALVE_DEADBAND]
        position = w[VALVE_INITIAL]
        target = position
        c_a, c_b, temperature = initial[0], initial[1], initial[2]
        begin = start[lane if start.shape[0] > 1 else 0]
        previous_y = reading_lane(temperature, z[0], noise_std, quantization)
        readings = np.full(delay + 1, previous_y)
        slot = 0
        if begin[START_BUMPLESS] != 0.0:
            previous_ys = begin[START_SETPOINT]
            integral = law_start_integral(c, begin[START_OUTPUT], previous_ys, previous_y)
        else:
            previous_ys, integral = ys_row[0], begin[START_OUTPUT]
        derivative = 0.0
        previous_gap_y = previous_y
        previous_trip_y, tripped = previous_y, 0.0
        frozen = -1
        for k in range(samples):
            x_out[lane, k, 0] = c_a
            x_out[lane, k, 1] = c_b
            x_out[lane, k, 2] = temperature
            y, slot = measure_lane(readings, slot, temperature, z[k], noise_std, quantization)
            y_out[lane, k] = y
            setpoint = ys_row[k]
            _, _, integral, derivative, u_raw, u, filtered, previous_ys, gap_y, previous_trip_y, tripped = law_update(
                c, integral, derivative, previous_ys, previous_y, previous_gap_y, previous_trip_y, tripped, setpoint, y)
            previous_y, previous_gap_y = filtered, gap_y
            u_out[lane, k] = u
            u_raw_out[lane, k] = u_raw
            stepping = k + 1 < samples and frozen < 0     # the last sample, a frozen lane: the valve's target only
            next_a, next_b, next_t, next_v, target = actuate_lane(p, c_a, c_b, temperature, position, target, u,
                                                                  d_row[k], deadband, lag, rate_limit,
                                                                  h if stepping else 0.0)
            v_out[lane, k] = valve_position_lane(position, target, lag, rate_limit, 0.0)
            if stepping:
                if abs(next_t) <= divergence_limit and math.isfinite(next_a) and math.isfinite(next_b):
                    c_a, c_b, temperature, position = next_a, next_b, next_t, next_v
                else:
                    frozen = k
        frozen_out[lane] = frozen


closed_loop_lanes, closed_loop_lanes_serial = lane_kernels(closed_loop_lanes)


@dataclass
class SimulationResult:
    """Trajectories on the sample grid; batched runs carry a leading batch axis (n, N+1)."""

    t: np.ndarray
    x: np.ndarray
    ys: np.ndarray
    d: np.ndarray
    u: np.ndarray
    u_raw: np.ndarray
    u0: float
    diverged: np.ndarray
    diverged_at: np.ndarray | None = None  # the time t_k whose step diverged (NaN if none)
    y_measured: np.ndarray | None = None   # what the controller read (the sensor)
    valve: np.ndarray | None = None        # valve position the plant integrated with

    @property
    def y(self) -> np.ndarray:
        return self.x[..., 2]


def _rows(value, columns=None) -> np.ndarray:
    """
    Return a per-lane input as a C-contiguous float64 array with a leading lane axis (1 = shared).

    Writable, too (a read-only input is copied): numba compiles a read-only array as another type, and the
    kernel compiled (or cached) by load_compiled must be the one every call uses.
    """
    array = np.require(value, dtype=np.float64, requirements=("C", "W"))
    return array.reshape((1,) * (array.ndim < (2 if columns else 1)) + array.shape)


NO_SENSOR = np.zeros(SENSOR_COLUMNS)
NO_VALVE = np.array([0.0, np.inf, 0.0, 0.0])
NO_NOISE = np.zeros(1)


def lane_outputs(lanes: int, samples: int) -> tuple:
    """Output arrays for closed_loop_lanes: (x (L, K, 3), u, u_raw (L, K), frozen (L,), y, v (L, K))."""
    return (np.empty((lanes, samples, 3)), np.empty((lanes, samples)), np.empty((lanes, samples)),
            np.empty(lanes, dtype=np.int64), np.empty((lanes, samples)), np.empty((lanes, samples)))


def run_lanes(plant, law, x0, start, ys, d, h: float, divergence_limit: float = DIVERGENCE_LIMIT,
              sensor=NO_SENSOR, noise=None, valve=NO_VALVE, instruments: bool = False, outputs=None):
    """
    closed_loop_lanes on arrays shaped as its docstring says (a 1-D plant/law/x0/ys/d row = shared).

    Returns (x (L, K, 3), u (L, K), u_raw (L, K), diverged (L,)), and with ``instruments`` also (y (L, K),
    v (L, K), frozen (L,): the sample whose step diverged, −1 if none); L is the largest lane count given.
    ``start``: start rows (protocol.start_rows), or a number / one per lane: the thesis' integral preset
    (protocol.thesis_start_rows). ``noise`` defaults to zeros (no draws). ``outputs`` (lane_outputs(L, K)) are written
    into and returned instead of new arrays: a caller that runs batch after batch (the tuner) reuses them rather than
    have ~9 MB
    per 40 lanes allocated and page-faulted each time. One lane runs the serial kernel, interpreted while the
    process has run fewer than INTERPRETED_STEPS such samples and nothing is compiled yet (reactor_sim.jit), else
    compiled; more lanes the parallel one, its lanes handed to the threads one at a time (jit.lanes_one_at_a_time).
    """
    plant, law, x0 = _rows(plant, True), _rows(law, True), _rows(x0, True)
    start = _rows(start if np.ndim(start) == 2 else thesis_start_rows(start), True)
    ys, d = _rows(ys, True), _rows(d, True)
    sensor, valve = _rows(sensor, True), _rows(valve, True)
    samples = ys.shape[1]
    noise = _rows(np.zeros(samples) if noise is None else noise, True)
    lanes = max(a.shape[0] for a in (plant, law, x0, start, ys, d, sensor, noise, valve))
    for name, array in (("plant", plant), ("law", law), ("x0", x0), ("start", start), ("ys", ys), ("d", d),
                        ("sensor", sensor), ("noise", noise), ("valve", valve)):
        if array.shape[0] not in (1, lanes):
            raise ValueError(f"{name} has {array.shape[0]} lanes, expected 1 or {lanes}")
    for name, array in (("d", d), ("noise", noise)):
        if array.shape[1] != samples:
            raise ValueError(f"{name} has {array.shape[1]} samples, ys {samples}")
    if sensor.shape[1] != SENSOR_COLUMNS or valve.shape[1] != VALVE_COLUMNS or start.shape[1] != START_COLUMNS:
        raise ValueError(f"sensor rows need {SENSOR_COLUMNS} columns, valve rows {VALVE_COLUMNS} and start rows "
                         f"{START_COLUMNS}")
    if outputs is None:
        outputs = lane_outputs(lanes, samples)
    elif [a.shape for a in outputs] != [(lanes, samples, 3), (lanes, samples), (lanes, samples), (lanes,),
                                        (lanes, samples), (lanes, samples)]:
        raise ValueError(f"outputs must be lane_outputs({lanes}, {samples})")
    x, u, u_raw, frozen, y, v = outputs
    arrays = (plant, law, x0, start, ys, d, sensor, noise, valve, float(h), float(divergence_limit),
              x, u, u_raw, frozen, y, v)
    if lanes > 1:
        kernel = compiled(closed_loop_lanes)
        with lanes_one_at_a_time():
            kernel(*arrays)
    elif not is_compiled() and _interpreted["steps"] + samples <= INTERPRETED_STEPS:
        _interpreted["steps"] += samples
        interpreted_or_compiled(closed_loop_lanes_serial, *arrays)
    else:
        compiled(closed_loop_lanes_serial)(*arrays)
    diverged = frozen >= 0
    return (x, u, u_raw, diverged, y, v, frozen) if instruments else (x, u, u_raw, diverged)


@dataclass(frozen=True)
class ExperimentSamples:
    """An experiment's inputs to the kernel, sampled once: times, ys_k, d_k, plant row, x0, start row."""

    t: np.ndarray
    ys: np.ndarray
    d: np.ndarray
    plant: np.ndarray
    x0: np.ndarray
    start: np.ndarray          # (1, START_COLUMNS) of the nominal plant (protocol.start_rows)


def experiment_samples(experiment) -> ExperimentSamples:
    """Sample an Experiment's profiles on its grid (reactor_control.loop.experiment)."""
    t = sample_times(experiment.h, experiment.duration)
    ys = np.array(np.broadcast_to(np.asarray(experiment.setpoint(t), dtype=float), t.shape))   # writable: run_lanes
    d = np.array(np.broadcast_to(np.asarray(experiment.disturbance(t), dtype=float), t.shape))  # takes them as they are
    return ExperimentSamples(t=t, ys=ys, d=d, plant=experiment.reactor.row,
                             x0=np.asarray(experiment.initial_state, dtype=float),
                             start=start_rows(experiment, experiment.reactor.row))


def run_experiment(experiment, gains: Gains | None = None, controller_type: str | None = None,
                   samples: ExperimentSamples | None = None, outputs=None) -> SimulationResult:
    """
    Simulate an Experiment (reactor_control.loop.experiment), optionally with other gains or type.

    Gains whose fields are arrays of shape (n,) run n lanes at once; the result then has a leading axis n.
    ``samples`` (experiment_samples of the same experiment) skips sampling the profiles again; ``outputs``
    (lane_outputs(n, samples)) are reused for the trajectories (run_lanes), so the result is valid until the
    next call with the same outputs.
    """
    gains = gains or experiment.gains
    controller_type = controller_type or experiment.controller_type
    batched = any(np.ndim(value) for value in gains.as_dict().values())
    law = law_rows(controller_type, gains, experiment.h, experiment.derivative_filter, experiment.anti_windup)
    s = samples or experiment_samples(experiment)
    realism = experiment.realism
    noise = noise_stream(realism.seed, 0, len(s.t)) if realism.noise_std > 0.0 else None
    x, u, u_raw, diverged, y, v, frozen = run_lanes(s.plant, law, s.x0, s.start, s.ys, s.d, experiment.h,
                                                    sensor=sensor_row(realism), noise=noise,
                                                    valve=valve_rows(realism, s.start[:, START_OUTPUT]),
                                                    instruments=True, outputs=outputs)
    diverged_at = np.where(frozen >= 0, s.t[np.maximum(frozen, 0)], np.nan)
    if not batched:
        x, u, u_raw, diverged, y, v, diverged_at = x[0], u[0], u_raw[0], diverged[0], y[0], v[0], diverged_at[0]
    return SimulationResult(t=s.t, x=x, ys=np.array(s.ys), d=np.array(s.d), u=u, u_raw=u_raw,
                            u0=float(steady_input(s.ys[-1], experiment.reactor)), diverged=np.asarray(diverged),
                            diverged_at=np.asarray(diverged_at),
                            y_measured=y if realism.has_sensor else None, valve=v if realism.has_actuator else None)


def divergence(experiment, result: SimulationResult) -> dict | None:
    """Of one run: None, or {"time": t_k, "cause": ...} for the sample whose step the kernel refused."""
    if not bool(result.diverged):
        return None
    k = int(np.searchsorted(result.t, float(result.diverged_at)))
    x = result.x[k]
    u = result.valve[k] if result.valve is not None else result.u[k]
    following = rk4_step(x, u, result.d[k], experiment.h, experiment.reactor)
    low, high = arrhenius_singular_band(experiment.reactor)
    singular = [t for t in stage_temperatures(x, u, result.d[k], experiment.h, experiment.reactor) if low < t <= high]
    if np.all(np.isfinite(following)):
        cause = f"|T| = {abs(following[2]):.3g} °C exceeded {DIVERGENCE_LIMIT:g} °C"
    elif singular:
        cause = (f"the step from T = {x[2]:.4g} °C gave a non-finite state: it reached T = {singular[0]:.4g} °C, "
                 f"where the {experiment.reactor.arrhenius_unit} Arrhenius law exp(-E/(R·T)) overflows "
                 f"(T in {low:.4g}…{high:.4g} °C)")
    else:
        cause = (f"the step from T = {x[2]:.4g} °C with u = {u:.4g}, d = {result.d[k]:.4g} °C/s gave a non-finite "
                 f"state: dx/dt beyond the float range")
    return {"time": float(result.t[k]), "cause": cause}


def stage_temperatures(x, u, d, h: float, params: ReactorParameters) -> list[float]:
    """Return the temperatures at which one RK4 step (model.rk4_lane) evaluates the model: x's and its three stages'."""
    x = np.asarray(x, dtype=float)
    with np.errstate(all="ignore"):
        slope = derivatives(x, u, d, params)
        temperatures = [float(x[2])]
        for fraction in (0.5, 0.5, 1.0):
            stage = x + fraction * h * slope
            temperatures.append(float(stage[2]))
            slope = derivatives(stage, u, d, params)
    return temperatures


def step_warnings(experiment) -> list[str]:
    """
    Numerical warnings about an experiment.

    h beyond RK4's stability limit for the model linearised at the initial state and at the setpoint's extremes, with
    the valve shut and fully open (model.rk4_stable_step).
    """
    s = experiment_samples(experiment)
    c_a, c_b, _ = s.x0
    states = [s.x0] + [np.array([c_a, c_b, t]) for t in (float(np.min(s.ys)), float(np.max(s.ys)))]
    limit, where = rk4_stable_step(experiment.reactor, states)
    if experiment.h <= limit:
        return []
    lam = where["lambda"]
    return [f"h = {experiment.h:g} s exceeds RK4's stability limit for this plant, about {limit:.3g} s "
            f"(|R(h·λ)| > 1 for λ = {lam.real:.3g}{'' if lam.imag == 0 else f'{lam.imag:+.3g}j'} 1/s at "
            f"T = {where['T']:g} °C, u = {where['u']:g}): the trajectory is a numerical artefact"]


def load_compiled() -> None:
    """Compile the closed loop now (serial: one lane, parallel: two), or load it from the cache."""
    compile_all()
    for lanes in (1, 2):
        run_lanes(ReactorParameters().row, law_rows("pid", Gains(kp=np.ones(lanes)), 0.05), [0.0, 0.0, 25.0],
                  [[0.0, 25.0, 1.0]], [50.0, 50.0], [0.0, 0.0], 0.05, sensor=[0.05, 0.01, 1.0], noise=[0.1, -0.1],
                  valve=[0.5, 1.0, 0.01, 0.0])
