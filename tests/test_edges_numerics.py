"""
Issue 11, case 7.

The control law's arithmetic cannot overflow into NaN. |e| above ~1.3e154 squares to inf in the Gaussian gain k(e) =
exp(−e²/2σ²); with σ = inf (PID, linear integral) inf/inf was NaN and u and the integral stayed NaN for the rest of the
run.
"""
from __future__ import annotations

import math

import numpy as np
import pytest

from conftest import CONFIG
from reactor_control.laws.controllers import Controller, nonlinear_gain
from reactor_control.loop.experiment import load_experiment

pytestmark = pytest.mark.core


def test_gaussian_gain_of_a_huge_error_is_finite_and_unchanged_for_ordinary_ones():
    assert nonlinear_gain(1e200, np.inf) == 1.0 and nonlinear_gain(-1e300, np.inf) == 1.0
    assert nonlinear_gain(1e200, 25.0) == 0.0 and nonlinear_gain(1e200, 1e200) == pytest.approx(math.exp(-0.5))
    for error in np.linspace(-100, 100, 201):
        assert nonlinear_gain(error, 25.0) == math.exp(-error * error / (2.0 * 25.0 ** 2))


@pytest.mark.parametrize("name", ["pid_setpoint", "npid_setpoint", "tdof_npid_setpoint"])
def test_one_setpoint_of_minus_1e300_or_a_setpoint_of_1e200_leaves_u_and_the_integral_finite(name):
    experiment = load_experiment(CONFIG / f"{name}.yaml")
    for spike in (-1e300, 1e200):
        controller = Controller(experiment.controller_type, experiment.gains, experiment.h)
        controller.reset(50.0, 25.0)
        outputs = [controller.update(ys, 25.0 + 0.01 * k) for k, ys in enumerate([50.0] * 5 + [spike] + [50.0] * 20)]
        for out in outputs:
            assert np.isfinite(out.u) and 0.0 <= out.u <= 1.0 and np.isfinite(out.integral), (spike, out)
        if experiment.gains.sigma != np.inf:  # the Gaussian integral ignores the spike: k(e) = 0 there
            reference = Controller(experiment.controller_type, experiment.gains, experiment.h)
            reference.reset(50.0, 25.0)
            clean = [reference.update(ys, 25.0 + 0.01 * k) for k, ys in enumerate([50.0] * 26)]
            missing = clean[5].integral - clean[4].integral  # the spike sample added nothing instead of this
            assert outputs[-1].integral == pytest.approx(clean[-1].integral - missing, abs=1e-9)
