"""
The least p95 M_peak of the disturbance test that a controller meeting the reversal bar can reach: an information limit.

`python bench/bench_detection_bound.py [--samples 2000] [--false-alarms 1 2 5]`, on the plants and noise of
config/realistic_tdof_npid_disturbance{_half,}.yaml (UA shared ±10 %, valve lag 0.5 s, sensor noise σ = 0.05 °C
white per sample at h = 0.05 s: r_k = T_k + σ·z_k, instruments.reading_lane; the measurement filter is the law's,
not the sensor's, so the raw reading is all any controller has).

At rest (T = ys = 50 °C), the step d adds a ramp μ_k ≈ d·h·k to the reading k samples later (μ_k below is the
nominal plant's own rise at its held input). bench_disturbance_bound.py: the peak is set by how soon the valve is
commanded shut. A command that drops significantly (|Δu| > 0.001, the reversal measure) and comes back costs two
reversals, so the bar (p50 ≤ 10 per 200 s) allows F ≤ 5 false alarms per 200 s, a rate r = F·h/200 per sample.
The figures per d and F:

- **bound** (Neyman–Pearson): with τ the first significant closing after the step, {τ ≤ n} is an event of the
  readings 0…n that noise alone makes at most (n + 1)·r likely, so P(τ ≤ n) ≤ Φ(a_n − Φ⁻¹(1 − (n + 1)·r)), the
  power of the most powerful test at that size, the matched filter of the ramp (a_n = sqrt(Σ_{m≤n} μ_m²)/σ). The
  peaks of the plants shut at the earliest delays this allows: a lower bound of the p95 M_peak of every causal
  controller with at most F false alarms per 200 s, its SE by bootstrap over the plants.
- **detectors**: real ones, each with its threshold set on noise alone for F alarms per 200 s and run on each plant
  with that plant's noise stream, the valve commanded shut at the alarm: the window-limited generalised likelihood
  ratio of the ramp (onsets in the last 2 s), its slope known (better than any law can be: no law knows d) or
  fitted ≥ 0; a CUSUM of the level (one state); the level through a first-order filter (the gap path's detector).
- the thesis gains' p95 on the same plants and noise (montecarlo.run_chunk), the bar to beat.

Assumptions, all in the controller's favour: the onset is unknown but the baseline (50 °C) and σ known; false
alarms come at a steady rate (median count ≈ mean); F = 5 is the whole budget (the response itself needs one
reversal, shut then reopen, so the bar leaves at most 4.5); a move down below 0.001 per sample before the alarm
(≤ 0.006 in 6 samples) is neglected; the delay does not depend on the plant (the plants' μ_k differ by < 0.4 % up
to k = 8); a false alarm is undone with a significant move (one that creeps back below 0.001 per sample costs no
reversal, but keeps the valve shut for ≥ u_s/0.001 samples: the dip's IAE is printed, against the thesis'
whole-run IAE); the peak is measured until T is back at 50 °C.
"""
from __future__ import annotations

import argparse
import math
import os
import sys
import time
from pathlib import Path

import numpy as np
from scipy.special import ndtr, ndtri

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from reactor_control.loop import montecarlo  # noqa: E402
from reactor_control.loop.experiment import load_experiment  # noqa: E402
from reactor_control.loop.protocol import steady_start_output  # noqa: E402
from reactor_sim.jit import compile_all, jit  # noqa: E402
from reactor_sim.plant.instruments import plant_step_lane  # noqa: E402
from reactor_sim.plant.metrics import CHATTER_THRESHOLD  # noqa: E402
from reactor_sim.plant.realism import noise_matrix, scenario_draws  # noqa: E402

CONFIGS = {0.5: ROOT / "config" / "realistic_tdof_npid_disturbance_half.yaml",
           1.0: ROOT / "config" / "realistic_tdof_npid_disturbance.yaml"}
REVERSAL_LIMIT = 10
REVERSALS_PER_FALSE_ALARM = 2
MAX_DELAY = 16              # samples: the bound's delays; more than any detector here needs
WINDOW = 40                 # samples (2 s): the GLR's onsets
CALIBRATION_STREAMS = 400   # noise-only runs of the test's length setting each GLR threshold
CALIBRATION_OFFSET = 1_000_000   # their stream indices, apart from the plants'
PEAK_HORIZON = 10.0         # s: the runs stop when T is back at 50 °C, at the latest here
#: the detectors: the ramp's GLR with its slope known / fitted, a CUSUM of the level, the level through a filter
(GLR_KNOWN, GLR_FITTED, CUSUM, LEVEL) = range(4)
CUSUM_DRIFTS = (0.0125, 0.025, 0.05, 0.1)      # °C: κ tried, the best kept (per d: in the detector's favour)
LEVEL_FILTERS = (0.05, 0.1, 0.2, 0.4)          # s: Tg tried, likewise


@jit
def peak_after(plant, start_u, shut_at, lag, d, h, setpoint):
    """max(T − ys) of one plant held at start_u until sample shut_at, then commanded shut until T is back."""
    c_a, c_b, temperature, position, peak = 0.0, 0.0, setpoint, start_u, 0.0
    for k in range(int(PEAK_HORIZON / h)):
        target = start_u if k < shut_at else 0.0
        c_a, c_b, temperature, position = plant_step_lane(plant, c_a, c_b, temperature, position, target, lag,
                                                          math.inf, d, h)
        peak = max(peak, temperature - setpoint)
        if temperature < setpoint and k >= shut_at:
            break
    return peak


@jit
def detector_statistic(kind, parameter, state, valid, e, noise_var, h):
    """
    Push the reading's deviation e = y − ys into a detector's state; its statistic (alarm above a threshold).

    GLR_KNOWN, GLR_FITTED: the GLR of a ramp over its onsets in the window, from the sums A_m = Σ_l l·e of the
    last m samples (state[m − 1]; only the ``valid`` latest onsets, since the start or the last alarm): the slope per
    sample ``parameter`` known, LLR_m = (s·A_m − s²·Q_m/2)/σ², or fitted ≥ 0, A_m²/(2·Q_m·σ²) (Q_m = Σ_{l≤m} l²).
    CUSUM: g = max(0, g + e − κ) (κ = ``parameter``, °C). LEVEL: the reading through a first-order filter of time
    constant ``parameter`` (the gap path's y_g − ys).
    """
    if kind == CUSUM:
        state[0] = max(0.0, state[0] + e - parameter)
        return state[0]
    if kind == LEVEL:
        state[0] = (parameter * state[0] + h * e) / (parameter + h)
        return state[0]
    window = state.shape[0]
    for m in range(window - 1, 0, -1):
        state[m] = state[m - 1] + (m + 1) * e
    state[0] = e
    best = -math.inf
    for m in range(min(valid, window)):
        length = m + 1.0
        q = length * (length + 1.0) * (2.0 * length + 1.0) / 6.0
        a = state[m]
        if kind == GLR_KNOWN:
            value = (parameter * a - 0.5 * parameter * parameter * q) / noise_var
        else:
            value = a * a / (2.0 * q * noise_var) if a > 0.0 else 0.0
        best = max(best, value)
    return best


@jit
def false_alarm_count(kind, parameter, z, noise_std, threshold, h):
    """Alarms of a detector on noise alone (rows of z: runs), restarted after each alarm: the mean per run."""
    total = 0
    state = np.zeros(WINDOW)
    for row in range(z.shape[0]):
        state[:] = 0.0
        valid = 0
        for k in range(z.shape[1]):
            valid += 1
            if detector_statistic(kind, parameter, state, valid, noise_std * z[row, k], noise_std * noise_std,
                                  h) > threshold:
                total += 1
                valid = 0
                state[:] = 0.0
    return total / z.shape[0]


@jit
def detect_and_shut(kind, parameter, threshold, plant, start_u, lag, d, h, setpoint, z, noise_std):
    """
    Run the loop at rest at start_u, a detector on its noisy reading, the valve commanded shut at the alarm.

    Returns (alarm sample, peak of T − ys until T is back); alarm −1 when none came within PEAK_HORIZON.
    """
    c_a, c_b, temperature, position, peak, alarm = 0.0, 0.0, setpoint, start_u, 0.0, -1
    state = np.zeros(WINDOW)
    for k in range(int(PEAK_HORIZON / h)):
        if alarm < 0 and detector_statistic(kind, parameter, state, k + 1, temperature + noise_std * z[k] - setpoint,
                                            noise_std * noise_std, h) > threshold:
            alarm = k
        target = start_u if alarm < 0 else 0.0
        c_a, c_b, temperature, position = plant_step_lane(plant, c_a, c_b, temperature, position, target, lag,
                                                          math.inf, d, h)
        peak = max(peak, temperature - setpoint)
        if alarm >= 0 and temperature < setpoint:
            break
    return alarm, peak


@jit
def slow_return_dip(plant, start_u, lag, h, setpoint):
    """
    IAE (°C·s) of a false alarm undone without a reversal: shut for one sample, then back up 0.001 per sample.

    Counted until T is back at ys (a lower bound: the loop must still recover the heat lost).
    """
    c_a, c_b, temperature, position, iae, command = 0.0, 0.0, setpoint, start_u, 0.0, 0.0
    for _ in range(int(1000.0 / h)):
        c_a, c_b, temperature, position = plant_step_lane(plant, c_a, c_b, temperature, position, command, lag,
                                                          math.inf, 0.0, h)
        iae += abs(temperature - setpoint) * h
        command = min(start_u, command + CHATTER_THRESHOLD)
        if temperature >= setpoint and command >= start_u:
            break
    return iae


def ramp_means(plant, start_u, lag, d, h, setpoint) -> np.ndarray:
    """μ_k, k = 0…MAX_DELAY: T_k − ys of the plant held at its steady input after the step (no noise)."""
    c_a, c_b, temperature, position = 0.0, 0.0, setpoint, start_u
    means = [0.0]
    for _ in range(MAX_DELAY):
        c_a, c_b, temperature, position = plant_step_lane(plant, c_a, c_b, temperature, position, start_u, lag,
                                                          math.inf, d, h)
        means.append(temperature - setpoint)
    return np.array(means)


def detection_bound(detectability: np.ndarray, rate: float) -> np.ndarray:
    """
    B(n) = Φ(a_n − Φ⁻¹(1 − (n + 1)·rate)), n = 0…len − 1: the most P(τ ≤ n) of any detector (module docstring).

    {τ ≤ n} is an event of the readings 0…n whose probability on noise alone is at most (n + 1)·rate, so by the
    Neyman–Pearson lemma its probability under the ramp is at most the matched filter's power at that size
    (detectability[n] = a_n; a_0 = 0: B(0) = rate).
    """
    size = np.minimum(1.0, (np.arange(len(detectability)) + 1.0) * rate)
    return ndtr(detectability - ndtri(1.0 - size))


def mixture_p95(peaks: np.ndarray, delay_cdf: np.ndarray) -> float:
    """p95 of M_peak when each plant's delay has the CDF delay_cdf (the rest of the mass at the last delay)."""
    weights = np.diff(np.concatenate([[0.0], delay_cdf]))
    weights[-1] += 1.0 - delay_cdf[-1]
    values = peaks.ravel()
    mass = np.tile(weights, peaks.shape[0]) / peaks.shape[0]
    order = np.argsort(values, kind="stable")
    cumulative = np.cumsum(mass[order])
    return float(values[order][np.searchsorted(cumulative, 0.95 - 1e-12)])


def bootstrap(statistic, rows: int, resamples: int) -> tuple[float, float]:
    """statistic(all rows) and its bootstrap SE over resamples of the plants (montecarlo's seed scheme)."""
    draws = np.random.default_rng([montecarlo.BOOTSTRAP_SEED, rows]).integers(0, rows, (resamples, rows))
    return statistic(np.arange(rows)), float(np.std([statistic(index) for index in draws]))


def alarm_threshold(kind, parameter, z, noise_std, h, per_run: float) -> float:
    """Find the threshold giving a detector ``per_run`` false alarms per run of z (bisection on noise alone)."""
    low, high = 0.0, 40.0
    for _ in range(22):
        middle = 0.5 * (low + high)
        if false_alarm_count(kind, parameter, z, noise_std, middle, h) > per_run:
            low = middle
        else:
            high = middle
    return high


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.strip().splitlines()[0])
    parser.add_argument("--samples", type=int, default=2000, help="plants per magnitude (default 2000)")
    parser.add_argument("--false-alarms", type=float, nargs="+", default=[1.0, 2.0, 5.0],
                        help="false alarms per test run allowed (default 1 2 5; the bar allows at most 5)")
    parser.add_argument("--resamples", type=int, default=montecarlo.BOOTSTRAP_RESAMPLES)
    args = parser.parse_args()
    if args.samples < 20 or args.resamples < 2 or min(args.false_alarms) <= 0.0:
        parser.error("--samples ≥ 20, --resamples ≥ 2 and --false-alarms > 0, got "
                     f"{args.samples}, {args.resamples}, {args.false_alarms}")
    compile_all()
    begun, load = time.monotonic(), os.getloadavg()[0]
    for d, config in CONFIGS.items():
        experiment = load_experiment(config)
        realism, h, setpoint = experiment.realism, experiment.h, float(experiment.setpoint(0.0))
        sigma, lag, samples = realism.noise_std, realism.lag, experiment.steps + 1
        plants = scenario_draws(realism, experiment.reactor, experiment.initial_state, np.arange(args.samples))
        start = steady_start_output(plants.plant, setpoint, 0.0)
        print(f"d = {d} °C/s: {args.samples} plants of {config.name} (seed {realism.seed}), σ = {sigma} °C per "
              f"sample, h = {h} s, valve lag {lag} s, {experiment.duration:.0f} s runs")
        thesis = montecarlo.summarize(experiment, montecarlo.run_chunk(
            experiment, experiment.gains, experiment.controller_type, np.arange(args.samples)))["metrics"]
        print(f"  thesis gains: M_peak p95 {thesis['M_peak']['p95']:.3f} ± {thesis['M_peak']['p95_se']:.4f} °C, "
              f"IAE p95 {thesis['IAE']['p95']:.2f} ± {thesis['IAE']['p95_se']:.3f}, reversals p50 "
              f"{thesis['reversals']['p50']:.0f}")
        nominal = experiment.reactor.row
        nominal_u = float(steady_start_output(nominal[None, :], setpoint, 0.0)[0])
        means = ramp_means(nominal, nominal_u, lag, d, h, setpoint)
        detectability = np.sqrt(np.cumsum(means ** 2)) / sigma
        peaks = np.array([[peak_after(plants.plant[i], start[i], n, lag, d, h, setpoint)
                           for n in range(MAX_DELAY + 1)] for i in range(args.samples)])
        print(f"  ramp μ_k/(d·h·k), k = 1, 4, 8: {means[1] / (d * h):.4f}, {means[4] / (4 * d * h):.4f}, "
              f"{means[8] / (8 * d * h):.4f}; matched-filter a_k, k = 1…6: "
              + ", ".join(f"{a:.2f}" for a in detectability[1:7]))
        noise = noise_matrix(realism.seed, np.arange(args.samples), int(PEAK_HORIZON / h))
        calibration = noise_matrix(realism.seed, CALIBRATION_OFFSET + np.arange(CALIBRATION_STREAMS), samples)
        for false_alarms in args.false_alarms:
            rate = false_alarms / samples
            bound = detection_bound(detectability, rate)
            first = int(np.argmax(bound >= 0.05))
            lorden = int(np.argmax(np.cumsum(means ** 2) / (2.0 * sigma ** 2) >= math.log(1.0 / rate)))
            value, error = bootstrap(lambda index: mixture_p95(peaks[index], bound), args.samples, args.resamples)
            print(f"  F = {false_alarms:g} false alarms per run ({false_alarms * REVERSALS_PER_FALSE_ALARM:g} of the "
                  f"{REVERSAL_LIMIT} reversals), ARL {1.0 / rate:.0f} samples:")
            print("    bound: P(shut by sample n) ≤ " + ", ".join(f"{b:.3f}" for b in bound[1:8])
                  + f" (n = 1…7); p95 delay ≥ {int(np.argmax(bound >= 0.95))} samples, p5 ≥ {first}; Lorden "
                  f"delay log(ARL)/KL {lorden} samples; M_peak p95 ≥ {value:.3f} ± {error:.4f} °C")
            for name, kind, parameters in (("GLR, slope known", GLR_KNOWN, (means[1],)),
                                           ("GLR, slope fitted", GLR_FITTED, (0.0,)),
                                           ("CUSUM of the level (one state), best κ", CUSUM, CUSUM_DRIFTS),
                                           ("filtered level (the gap path's detector), best Tg", LEVEL, LEVEL_FILTERS)):
                best = None
                for parameter in parameters:
                    threshold = alarm_threshold(kind, parameter, calibration, sigma, h, false_alarms)
                    runs = np.array([detect_and_shut(kind, parameter, threshold, plants.plant[i], start[i], lag, d, h,
                                                     setpoint, noise[i], sigma) for i in range(args.samples)])
                    summary = montecarlo.percentile_summary(runs[:, 1])
                    if best is None or summary["p95"] < best[0]["p95"]:
                        best = summary, runs[:, 0], parameter, threshold
                summary, alarms, parameter, threshold = best
                print(f"    {name}: {parameter:g}, threshold {threshold:.3f}: delay p50 "
                      f"{np.percentile(alarms, 50):.0f}, p95 {np.percentile(alarms, 95):.0f} samples; M_peak p50 "
                      f"{summary['p50']:.3f}, p95 {summary['p95']:.3f} ± {summary['p95_se']:.4f} °C")
        dip = slow_return_dip(nominal, nominal_u, lag, h, setpoint)
        print(f"  a false alarm undone without a reversal (back at 0.001 per sample from shut): IAE ≥ {dip:.1f} "
              f"°C·s on the nominal plant, against the thesis' p95 {thesis['IAE']['p95']:.2f} for the whole run")
    print(f"({time.monotonic() - begun:.0f} s wall, load average {load:.1f} → {os.getloadavg()[0]:.1f})")


if __name__ == "__main__":
    main()
