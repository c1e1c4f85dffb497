"""
The evaluation protocol: how a test starts (the experiment file's top-level `protocol`).

``bumpless`` (the default): the loop has been running before the test, on the setpoint and disturbance of the
sample before it (t = −h), and the controller holds the plant's steady input there. Its state is set as a
bumpless transfer does (Controller.track): the previous setpoint is ys(−h), the previous reading y_0, and the
integral gives u = u_s exactly at (ys(−h), y_0), with

    u_s = clip(u0(ys(−h), d(−h)), 0, 1),   u0(T, d) = −(α1 + α2·T + d)/(β1 + β2·T)   (model.steady_input)

of the plant being run (each sampled plant its own); the valve starts at u_s. A controller then gets nothing for
free: a disturbance step at t = 0 finds u = u_s whatever the gains, a setpoint step at t = 0 meets the full
proportional and derivative response of its setpoint weights. Where the plant cannot hold ys(−h) with the valve
(25 °C needs u0 = −0.56 on the thesis' plant: it heats up at full cooling) u_s is the valve limit it presses on.

``thesis``: the start of the thesis' appendix B, kept to reproduce its tables: the integral preset to
``controller.initial_output`` (0 for the setpoint test, ``steady`` = u0(ys(0)) of the nominal plant for the
disturbance test) with the previous setpoint ys(0). Its proportional action then starts at −Kp·α·ys, which in
the disturbance test is a feedforward of the step the gains can be fitted to (issue 18).
"""
from __future__ import annotations

import numpy as np

from reactor_sim.plant.model import U_MAX, U_MIN, steady_input_rows

PROTOCOL_BUMPLESS = "bumpless"
PROTOCOL_THESIS = "thesis"
PROTOCOLS = (PROTOCOL_BUMPLESS, PROTOCOL_THESIS)

#: Columns of a start row (one per lane of the closed loop): u before the test (bumpless) or the integral
#: preset (thesis), the setpoint before the test, 1.0 for bumpless and 0.0 for the thesis' start.
(START_OUTPUT, START_SETPOINT, START_BUMPLESS) = range(3)
START_COLUMNS = 3


def before_test(profile, h: float) -> float:
    """Return a profile's value at the sample before the test, t = −h: what the loop held until then."""
    return float(profile(-h))


def steady_start_output(plant_rows, setpoint, disturbance) -> np.ndarray:
    """u_s of each plant row: its steady input at (setpoint, disturbance), clipped onto the valve's range."""
    return np.clip(steady_input_rows(setpoint, plant_rows, disturbance), U_MIN, U_MAX)


def start_rows(experiment, plant_rows, setpoint_before=None, disturbance_before=None) -> np.ndarray:
    """
    Return the start rows (n, START_COLUMNS) of ``experiment`` on plants ``plant_rows`` (n, PLANT_COLUMNS).

    ``setpoint_before``/``disturbance_before`` (n,) override the profiles' values at t = −h (drawn profiles).
    """
    plant_rows = np.atleast_2d(plant_rows)
    n = plant_rows.shape[0]
    rows = np.empty((n, START_COLUMNS))
    if experiment.protocol == PROTOCOL_BUMPLESS:
        ys = np.full(n, before_test(experiment.setpoint, experiment.h)) if setpoint_before is None \
            else np.asarray(setpoint_before, dtype=float)
        d = np.full(n, before_test(experiment.disturbance, experiment.h)) if disturbance_before is None \
            else np.asarray(disturbance_before, dtype=float)
        rows[:, START_OUTPUT] = steady_start_output(plant_rows, ys, d)
        rows[:, START_SETPOINT] = ys
        rows[:, START_BUMPLESS] = 1.0
    else:
        rows[:, START_OUTPUT] = steady_input_rows(float(experiment.setpoint(0.0)), plant_rows) \
            if experiment.steady_start else experiment.initial_output
        rows[:, START_SETPOINT] = np.nan
        rows[:, START_BUMPLESS] = 0.0
    return rows


def thesis_start_rows(integral) -> np.ndarray:
    """Start rows of the thesis' start with these integral presets (a number or one per lane)."""
    integral = np.atleast_1d(np.asarray(integral, dtype=float))
    rows = np.empty((len(integral), START_COLUMNS))
    rows[:, START_OUTPUT], rows[:, START_SETPOINT], rows[:, START_BUMPLESS] = integral, np.nan, 0.0
    return rows
