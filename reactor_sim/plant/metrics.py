"""
Performance metrics as the thesis defines them (section 4.4.2, 5.6; appendix B).

Setpoint tests: overshoot Mp (%), settling time ts (2 % band), IAE. Disturbance tests: peak deviation
M_peak, recovery time t_rcy, IAE. IAE and IAEU (eq. 4.18) use the trapezoid rule of the appendix B code.
A metric that is undefined (a response that never settles or recovers) is ``None``, and the reason is
given in ``undefined``; it is never a number that looks valid.

Under sensor noise (issue 12) the metrics stay on the true temperature, and a settling or recovery band is
never narrower than ``floor`` (°C): the noise floor, 2σ of the sensor's reading error (realism.band_floor).
A band below what the instrument resolves cannot be verified on the plant, and the true temperature of any
loop closed on that sensor ripples by a part of it. ``floor`` = 0 (no noise) is the thesis' definition.
"""
from __future__ import annotations

import numpy as np

from reactor_sim.jit import interpreted_or_compiled, jit

SETTLING_BASE_FINAL = "final_value"
SETTLING_BASE_STEP = "step"
SETTLING_BASES = (SETTLING_BASE_FINAL, SETTLING_BASE_STEP)
CHATTER_THRESHOLD = 1e-3


@jit
def _integrand(values, reference, row, k):
    """v_r,k: values[r, k], or |values[r, k] − reference[r, k]| when reference has rows (one row: shared)."""
    if reference.shape[0] == 0:
        return values[row, k]
    return abs(values[row, k] - reference[row if reference.shape[0] > 1 else 0, k])


@jit
def _trapezoid_rows(values, reference, t, out):
    """
    Compute out[r] = Σ_k 0.5·(t_k+1 − t_k)·(v_r,k+1 + v_r,k), v = _integrand, in numpy's np.sum order.

    numpy's order is pairwise summation: blocks of <= 128 terms added by 8 accumulators, a longer range split in two at
    a multiple of 8 below its middle. numpy recurses; this walks the same tree with an explicit stack (numba's cache
    cannot load a recursive function), all in one function (one compile).
    """
    frame_start = np.empty(64, dtype=np.int64)
    frame_count = np.empty(64, dtype=np.int64)
    frame_stage = np.empty(64, dtype=np.int64)
    sums = np.empty(64)
    partial = np.empty(8)
    for row in range(values.shape[0]):
        frame_start[0], frame_count[0], frame_stage[0] = 0, values.shape[1] - 1, 0
        top, filled = 0, 0
        while top >= 0:
            start, count = frame_start[top], frame_count[top]
            half = count // 2
            half -= half % 8
            if count < 8:
                total = -0.0
                for k in range(start, start + count):
                    total += 0.5 * (t[k + 1] - t[k]) * (_integrand(values, reference, row, k + 1)
                                                        + _integrand(values, reference, row, k))
                sums[filled] = total
                filled += 1
                top -= 1
            elif count <= 128:
                for j in range(8):
                    k = start + j
                    partial[j] = 0.5 * (t[k + 1] - t[k]) * (_integrand(values, reference, row, k + 1)
                                                            + _integrand(values, reference, row, k))
                i = 8
                while i < count - count % 8:
                    for j in range(8):
                        k = start + i + j
                        partial[j] += 0.5 * (t[k + 1] - t[k]) * (_integrand(values, reference, row, k + 1)
                                                                 + _integrand(values, reference, row, k))
                    i += 8
                total = ((partial[0] + partial[1]) + (partial[2] + partial[3])) \
                    + ((partial[4] + partial[5]) + (partial[6] + partial[7]))
                for k in range(start + i, start + count):
                    total += 0.5 * (t[k + 1] - t[k]) * (_integrand(values, reference, row, k + 1)
                                                        + _integrand(values, reference, row, k))
                sums[filled] = total
                filled += 1
                top -= 1
            elif frame_stage[top] < 2:
                frame_stage[top] += 1
                first = frame_stage[top] == 1
                top += 1
                frame_start[top] = start if first else start + half
                frame_count[top] = half if first else count - half
                frame_stage[top] = 0
            else:
                filled -= 1
                sums[filled - 1] = sums[filled - 1] + sums[filled]
                top -= 1
        out[row] = 0.0 + sums[0]


def trapezoid(values, t) -> np.ndarray:
    """
    ∫ values dt by the trapezoid rule along the last axis: Σ 0.5·Δt_k·(v_k+1 + v_k) (appendix B).

    Compiled; the terms and their summation order are numpy's ``np.sum(0.5 * np.diff(t) * (v[..., 1:] +
    v[..., :-1]), axis=-1)`` (pairwise summation), so the result is that expression's to the bit, without
    its four temporary arrays (the tuner integrates 40 × 4001 samples per swarm evaluation).
    """
    return _integrate(t, values, NO_REFERENCE)


def absolute_error_integral(t, reference, values) -> np.ndarray:
    """
    Return ∫ |reference − values| dt, the trapezoid rule of ``trapezoid`` on the absolute error.

    The error is formed term by term (no temporary array); ``reference`` is one row shared by every row of ``values`` or
    one row each.
    """
    values = np.asarray(values, dtype=float)
    reference = np.asarray(reference, dtype=float)
    if reference.ndim == 2 and reference.strides[0] == 0:     # one row broadcast to every row: that row
        reference = reference[0]
    if reference.shape not in (values.shape, values.shape[-1:]):
        raise ValueError(f"the reference needs the shape of the values or of one row: {reference.shape}, "
                         f"values {values.shape}")
    return _integrate(t, values, _writable(reference.reshape(-1, reference.shape[-1])))


NO_REFERENCE = np.empty((0, 0))


def _writable(array) -> np.ndarray:
    """Return the array itself when numba can take it as it is (writable: read-only arrays compile as another type)."""
    return np.require(array, dtype=np.float64, requirements="W")


def _integrate(t, values, reference) -> np.ndarray:
    values = np.asarray(values, dtype=float)
    t = np.require(t, dtype=np.float64, requirements=("C", "W"))
    if t.ndim != 1 or t.shape[0] != values.shape[-1]:
        raise ValueError(f"trapezoid needs one time per sample: t {t.shape}, values {values.shape}")
    rows = _writable(values.reshape(-1, values.shape[-1]))
    out = np.zeros(rows.shape[0])
    if values.shape[-1] > 1:
        interpreted_or_compiled(_trapezoid_rows, rows, reference, t, out)
    return out.reshape(values.shape[:-1]) if values.ndim > 1 else out[0]


def iae(t, ys, y) -> np.ndarray:
    """Integral of absolute error ∫|ys − y| dt, eq. 4.14 / 5.1."""
    return absolute_error_integral(t, ys, y)


def iaeu(t, ys, y, u, u0, w: float) -> np.ndarray:
    """IAEU = ∫ |e| + w·|u − u0| dt, eq. 4.18 (w = 0 gives the IAE, and skips the u term)."""
    if not w:
        return iae(t, ys, y)
    return trapezoid(np.abs(np.subtract(ys, y, dtype=float)) + w * np.abs(np.asarray(u) - u0), t)


def overshoot(y, y_initial, y_final) -> np.ndarray:
    """
    Mp = 100·(peak beyond the final value)/(step size), in %, 0 when the response never passes it.

    NaN when there is no step (y_initial = y_final).
    """
    y = np.asarray(y, dtype=float)
    step = y_final - y_initial
    beyond = (y - y_final) * np.sign(step)
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.maximum(np.max(beyond, axis=-1), 0.0) / np.abs(step) * 100.0


def last_exit_time(t, deviation, band):
    """
    Return the time after which |deviation| stays within ``band`` (the start of the last in-band stretch).

    NaN where the last sample is outside the band (never settles).
    """
    t = np.asarray(t, dtype=float)
    outside = np.abs(np.asarray(deviation, dtype=float)) > band
    any_outside = outside.any(axis=-1)
    last_outside = outside.shape[-1] - 1 - np.argmax(outside[..., ::-1], axis=-1)
    settled = ~outside[..., -1]
    index = np.minimum(last_outside + 1, len(t) - 1)
    return np.where(~any_outside, t[0], np.where(settled, t[index], np.nan))


def settling_time(t, y, y_initial, y_final, band: float = 0.02, base: str = SETTLING_BASE_FINAL,
                  floor: float = 0.0):
    """
    ts: time after which y stays within band·base of the final value, measured from the step at t[0].

    base "final_value": band·|y_final| (2 % of 50 °C = 1 °C, as the thesis'
    figures imply); base "step": band·|y_final − y_initial|. The width is at least ``floor`` (°C).
    """
    if base not in SETTLING_BASES:
        raise ValueError(f"settling base must be one of {SETTLING_BASES}, got {base!r}")
    width = band * (abs(y_final) if base == SETTLING_BASE_FINAL else abs(y_final - y_initial))
    return last_exit_time(t, np.asarray(y) - y_final, np.maximum(width, floor)) - t[0]


def peak_deviation(y, ys) -> np.ndarray:
    """M_peak = max |y − ys| (disturbance test)."""
    return np.max(np.abs(np.asarray(y, dtype=float) - np.asarray(ys, dtype=float)), axis=-1)


def recovery_time(t, y, ys, band: float = 0.02, floor: float = 0.0, peak=None):
    """
    Return t_rcy: the time after which |y − ys| stays within band·M_peak.

    The band is 2 % of the peak deviation (at least ``floor`` °C wide); ``peak``: peak_deviation(y, ys), when the
    caller has it.
    """
    deviation = np.asarray(y, dtype=float) - np.asarray(ys, dtype=float)
    peak = np.max(np.abs(deviation), axis=-1) if peak is None else np.asarray(peak, dtype=float)
    width = band * peak[..., None]
    return last_exit_time(t, deviation, np.maximum(width, floor)) - t[0]


def _value(x):
    x = float(x)
    return None if np.isnan(x) else x


#: a setpoint that changes more often than this is not a step test (use metrics kind "tracking").
MAX_SETPOINT_STEPS = 100


def setpoint_steps(ys, y) -> list[int]:
    """
    Return the sample indices where a step starts.

    0 when y(0) differs from ys(0) (the thesis' 25 → 50 °C at t = 0), and every sample where ys changes.
    """
    ys = np.asarray(ys, dtype=float)
    starts = [0] if float(y[0]) != float(ys[0]) else []
    return starts + [int(k) for k in np.flatnonzero(np.diff(ys) != 0) + 1]


def step_response(t, ys, y, k0: int, k1: int, band: float, base: str, floor: float = 0.0) -> dict:
    """
    Mp and ts of the step starting at sample k0 and lasting until k1 (the next step or the end).

    From y(t_k0) to ys(t_k0), either direction; Mp in % of the step (0 when y never passes the new setpoint), ts from
    the step's time.
    """
    t, y = np.asarray(t[k0:k1], dtype=float), np.asarray(y[k0:k1], dtype=float)
    y_initial, y_final = float(y[0]), float(ys[k0])
    return {"t": float(t[0]), "from": y_initial, "to": y_final, "Mp": _value(overshoot(y, y_initial, y_final)),
            "ts": _value(settling_time(t, y, y_initial, y_final, band, base, floor))}


def setpoint_metrics(t, ys, y, u=None, u0=0.0, w=0.0, band=0.02, base=SETTLING_BASE_FINAL, floor=0.0) -> dict:
    """
    Mp (%), ts (s), IAE and IAEU of a setpoint-step response (scalar run), per step.

    Each step (setpoint_steps) is measured on its own stretch, up or down (step_response); Mp and ts are the
    worst of the steps (the largest Mp, the longest ts), which for the thesis' single step at t = 0 are
    its Mp and ts. With more than one step, ``steps`` lists each one's t, from, to, Mp and ts.
    """
    ys = np.broadcast_to(np.asarray(ys, dtype=float), np.shape(y))
    starts = setpoint_steps(ys, y) or [0]
    result = {"Mp": None, "ts": None, "IAE": float(iae(t, ys, y))}
    if u is not None:
        result["IAEU"] = float(iaeu(t, ys, y, u, u0, w))
    undefined = result["undefined"] = {}
    if len(starts) > MAX_SETPOINT_STEPS:
        undefined["Mp"] = undefined["ts"] = (f"the setpoint changes {len(starts)} times, not a step test "
                                             f"(metrics kind tracking measures it)")
        return result
    steps = [step_response(t, ys, y, k0, k1, band, base, floor) for k0, k1 in zip(starts, starts[1:] + [len(y)])]
    overshoots = [s["Mp"] for s in steps if s["Mp"] is not None]
    result["Mp"] = max(overshoots) if overshoots else None
    if result["Mp"] is None:
        undefined["Mp"] = "no setpoint step (initial and final value equal)"
    if any(s["ts"] is None for s in steps):
        late = next(s for s in steps if s["ts"] is None)
        undefined["ts"] = (f"never settles within {band:.0%} band" if len(steps) == 1 else
                           f"the step at t = {late['t']:g} s never settles within {band:.0%} band before "
                           f"{'the next step' if late is not steps[-1] else 'the end'}")
    else:
        result["ts"] = max(s["ts"] for s in steps)
    if len(steps) > 1:
        result["steps"] = steps
    return result


def disturbance_metrics(t, ys, y, u=None, u0=0.0, w=0.0, band=0.02, floor=0.0) -> dict:
    """M_peak (°C), t_rcy (s), IAE and IAEU of one disturbance response (scalar run)."""
    ys = np.broadcast_to(np.asarray(ys, dtype=float), np.shape(y))
    t_rcy = _value(recovery_time(t, y, ys, band, floor))
    result = {"M_peak": float(peak_deviation(y, ys)), "t_rcy": t_rcy, "IAE": float(iae(t, ys, y))}
    if u is not None:
        result["IAEU"] = float(iaeu(t, ys, y, u, u0, w))
    within = f"{band:.0%} of M_peak" + (f" (at least {floor:g} °C)" if floor else "")
    result["undefined"] = {} if t_rcy is not None else {"t_rcy": f"never recovers within {within}"}
    return result


def tracking_metrics(t, ys, y, u=None, u0=0.0, w=0.0) -> dict:
    """IAE, the largest and the final tracking error of a trajectory-following run."""
    error = np.asarray(ys, dtype=float) - np.asarray(y, dtype=float)
    result = {"IAE": float(iae(t, ys, y)), "max_abs_error": float(np.max(np.abs(error))),
              "final_error": float(error[-1])}
    if u is not None:
        result["IAEU"] = float(iaeu(t, ys, y, u, u0, w))
    result["undefined"] = {}
    return result


@jit
def _chatter_rows(u, threshold, out):
    """out[r]: reversals of row r of u (chatter_count), one pass, no temporaries."""
    for row in range(u.shape[0]):
        count, previous = 0, 0.0
        for k in range(u.shape[1] - 1):
            du = u[row, k + 1] - u[row, k]
            if abs(du) > threshold:
                sign = 1.0 if du > 0.0 else -1.0
                if previous != 0.0 and sign != previous:
                    count += 1
                previous = sign
        out[row] = count


def chatter_count(u, threshold: float = CHATTER_THRESHOLD) -> np.ndarray:
    """Sign reversals between consecutive significant increments of u (|Δu| > threshold), last axis."""
    u = np.asarray(u, dtype=float)
    rows = _writable(u.reshape(-1, u.shape[-1]))
    out = np.zeros(rows.shape[0], dtype=np.int64)
    interpreted_or_compiled(_chatter_rows, rows, float(threshold), out)
    return out.reshape(u.shape[:-1]) if u.ndim > 1 else out[0]


def total_variation(u) -> np.ndarray:
    """Σ |u_k+1 − u_k| along the last axis: how far the actuator travels."""
    return np.sum(np.abs(np.diff(np.asarray(u, dtype=float), axis=-1)), axis=-1)
