"""
The product of the yield experiments over their whole batch hour, offline (issue 13's bars).

The graph gives the same trajectories: tests/test_graph_yield.py for the first 300 s, bench/bench_graph_yield.py for the
hour.
"""
from __future__ import annotations

import pytest

from conftest import CONFIG
from reactor_control.loop.cascade_simulation import run_cascade
from reactor_control.loop.experiment import load_experiment
from reactor_control.loop.nmpc_simulation import run_nmpc
from reactor_control.loop.simulate import run_experiment

pytestmark = pytest.mark.core

#: C_B(t_f) of the jacket-limited optimum (reactor-sim optimize, 360 intervals; plant RK4 the same)
JACKET_OPTIMUM = 0.608454


def test_thesis_trajectory_gives_0_594_and_the_optimal_one_at_least_0_605():
    thesis = run_experiment(load_experiment(CONFIG / "exponential_trajectory_kelvin.yaml"))
    optimal = run_experiment(load_experiment(CONFIG / "optimal_trajectory_kelvin.yaml"))
    assert len(optimal.t) == 72001
    assert thesis.x[-1, 1] == pytest.approx(0.594, abs=5e-4)
    assert optimal.x[-1, 1] >= 0.605


def test_cascade_is_within_half_a_percent_of_the_jacket_optimum():
    experiment = load_experiment(CONFIG / "cascade_kelvin.yaml")
    result = run_cascade(experiment)
    assert result.x[-1, 1] >= (1 - 0.005) * JACKET_OPTIMUM


def test_nmpc_is_within_half_a_percent_of_the_jacket_optimum_without_a_fallback():
    result, controller = run_nmpc(load_experiment(CONFIG / "nmpc_kelvin.yaml"))
    assert controller.diagnostics.failures == 0 and len(controller.diagnostics.solves) == 60
    assert result.x[-1, 1] >= (1 - 0.005) * JACKET_OPTIMUM
