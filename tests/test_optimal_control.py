"""
The yield-optimal batch (reactor_sim.plant.optimal_control, `reactor-sim optimize`).

The published benchmark, the thesis' constants (free temperature and the jacket as it is), path limits, the setpoint it
writes.

Coarse grids here (the command's default is 360 intervals); each solve takes well under a second.
"""
from __future__ import annotations

import numpy as np
import pytest

from reactor_control.loop.experiment import load_experiment
from reactor_sim.plant.model import ReactorParameters, derivatives
from reactor_sim.plant.optimal_control import (casadi_derivatives, optimal_jacket, optimal_temperature,
                                               simulate_input)
from reactor_sim.plant.profiles import SETPOINT_PROFILES, ProfileError, Table, profile_from_spec, spec_of
from reactor_sim.tools.cli import main as cli_main

pytestmark = pytest.mark.core

R = 8.3143
#: k1 = 4000·e^(−2500/T), k2 = 620 000·e^(−5000/T) per hour (DYNOPT / TOMLAB example), in the model's per-second form
BENCHMARK = ReactorParameters(a10=4000 / 3600, a20=620000 / 3600, e1=2500 * R, e2=5000 * R, arrhenius_unit="kelvin")
BENCHMARK_OPTIMUM = 0.6108
THESIS_KELVIN = ReactorParameters(arrhenius_unit="kelvin")
ONE_HOUR = 3600.0
FREE_T_PROBE = 0.6088      # issue 13: 40 piecewise-constant segments by scipy
JACKET_PROBE = 0.6084      # issue 13: 24 segments of u
EXPERIMENT = "config/exponential_trajectory_kelvin.yaml"


@pytest.mark.parametrize("unit", ["kelvin", "celsius"])
def test_casadi_model_equals_the_plant_model(unit):
    import casadi as ca

    params = ReactorParameters(arrhenius_unit=unit)
    x, u, d = ca.SX.sym("x", 3), ca.SX.sym("u"), ca.SX.sym("d")
    f = ca.Function("f", [x, u, d], [casadi_derivatives(x, u, d, params)])
    rng = np.random.default_rng(1)
    for _ in range(20):
        state = np.array([rng.uniform(0, 1), rng.uniform(0, 1), rng.uniform(20, 130)])
        u_value, d_value = rng.uniform(0, 1), rng.uniform(-1, 1)
        expected = derivatives(state, u_value, d_value, params)
        assert np.allclose(np.asarray(f(state, u_value, d_value)).ravel(), expected, rtol=1e-13, atol=1e-15)


def test_published_benchmark_is_reproduced_to_1e_4():
    """298 <= T <= 398 K, one hour, C_A(0) = 1: C_B(t_f) = 0.6108 (DYNOPT, TOMLAB)."""
    optimum = optimal_temperature(BENCHMARK, ONE_HOUR, t_min=298 - 273.15, t_max=398 - 273.15, intervals=100)
    assert abs(optimum.c_b_final - BENCHMARK_OPTIMUM) <= 1e-4, optimum.c_b_final
    assert optimum.control[0] == pytest.approx(398 - 273.15, abs=1e-4)  # starts hot, at the bound
    assert np.all(np.diff(optimum.control) <= 1e-6)                      # and cools all the way


def test_thesis_constants_free_temperature_beats_the_probe():
    optimum = optimal_temperature(THESIS_KELVIN, ONE_HOUR, intervals=40)
    assert optimum.c_b_final >= FREE_T_PROBE
    assert np.all((optimum.control >= 24.85 - 1e-6) & (optimum.control <= 124.85 + 1e-6))


def test_thesis_constants_jacket_optimum_beats_the_probe_and_the_plant_confirms_it():
    optimum = optimal_jacket(THESIS_KELVIN, ONE_HOUR, [1.0, 0.0, 25.0], intervals=40)
    assert optimum.c_b_final >= JACKET_PROBE
    assert np.all((optimum.control >= 0.0) & (optimum.control <= 1.0))
    assert optimum.temperature[0] == 25.0
    plant = simulate_input(THESIS_KELVIN, [1.0, 0.0, 25.0], optimum.t, optimum.control, 0.05)
    assert plant[-1, 1] == pytest.approx(optimum.c_b_final, abs=1e-4)
    assert plant[-1, 1] >= JACKET_PROBE
    free = optimal_temperature(THESIS_KELVIN, ONE_HOUR, intervals=40)
    assert optimum.c_b_final < free.c_b_final   # the jacket cannot reach 124.85 °C at once


def test_path_limits_hold_and_cost_yield():
    free_jacket = optimal_jacket(THESIS_KELVIN, ONE_HOUR, [1.0, 0.0, 25.0], intervals=40)
    capped = optimal_jacket(THESIS_KELVIN, ONE_HOUR, [1.0, 0.0, 25.0], intervals=40, t_max=90.0)
    assert capped.temperature.max() <= 90.0 + 1e-6
    plant = simulate_input(THESIS_KELVIN, [1.0, 0.0, 25.0], capped.t, capped.control, 0.25)
    assert plant[:, 2].max() <= 90.0 + 0.2
    assert capped.c_b_final < free_jacket.c_b_final
    rate = 1e-3
    smooth = optimal_jacket(THESIS_KELVIN, ONE_HOUR, [1.0, 0.0, 25.0], intervals=40, rate_limit=rate)
    assert np.max(np.abs(np.diff(smooth.control))) <= rate * ONE_HOUR / 40 + 1e-7
    assert smooth.c_b_final <= free_jacket.c_b_final + 1e-9


def test_bad_limits_are_refused():
    with pytest.raises(ValueError, match="t_max must be above the initial temperature"):
        optimal_jacket(THESIS_KELVIN, ONE_HOUR, [1.0, 0.0, 25.0], intervals=4, t_max=20.0)
    with pytest.raises(ValueError, match="rate_limit must be > 0"):
        optimal_jacket(THESIS_KELVIN, ONE_HOUR, [1.0, 0.0, 25.0], intervals=4, rate_limit=0.0)
    with pytest.raises(ValueError, match="t_min must be below t_max"):
        optimal_temperature(THESIS_KELVIN, ONE_HOUR, t_min=100.0, t_max=50.0, intervals=4)


def test_table_profile_interpolates_and_holds_its_ends():
    table = profile_from_spec({"profile": "table", "points": [[0, 25], [10, 45], [20, 35]]}, SETPOINT_PROFILES)
    assert isinstance(table, Table)
    assert table(5.0) == 35.0 and table(15.0) == 40.0
    assert table(-1.0) == 25.0 and table(100.0) == 35.0
    assert np.allclose(table(np.array([0.0, 10.0, 20.0])), [25.0, 45.0, 35.0])
    assert profile_from_spec(spec_of(table), SETPOINT_PROFILES) == table
    with pytest.raises(ProfileError, match="table times must increase strictly"):
        profile_from_spec({"profile": "table", "points": [[0, 1], [0, 2]]}, SETPOINT_PROFILES)
    with pytest.raises(ProfileError, match="at least one"):
        profile_from_spec({"profile": "table", "points": []}, SETPOINT_PROFILES)
    with pytest.raises(ProfileError, match="list of \\[time, value\\] pairs"):
        profile_from_spec({"profile": "table", "points": [[0, 1, 2]]}, SETPOINT_PROFILES)


def test_optimize_command_writes_an_experiment_that_tracks_the_optimum(tmp_path, capsys):
    out = tmp_path / "optimal.yaml"
    code = cli_main(["optimize", EXPERIMENT, "--intervals", "30", "--experiment-out", str(out),
                     "--csv", str(tmp_path / "u.csv"), "--setpoint-out", str(tmp_path / "sp.yaml")])
    assert code == 0
    printed = capsys.readouterr().out
    assert "free temperature" in printed and "jacket" in printed and "plant's RK4" in printed
    experiment = load_experiment(out)
    assert experiment.setpoint_spec["profile"] == "table" and len(experiment.setpoint_spec["points"]) == 31
    assert experiment.setpoint(0.0) == 25.0
    assert experiment.controller_type == "tdof_npid" and experiment.reactor == load_experiment(EXPERIMENT).reactor
    rows = (tmp_path / "u.csv").read_text().splitlines()
    assert rows[0] == "t,C_A,C_B,T,u" and len(rows) == 32


def test_optimize_command_bad_input_is_one_line(capsys):
    assert cli_main(["optimize", "no_such.yaml"]) == 2
    assert "experiment file not found" in capsys.readouterr().err
    assert cli_main(["optimize", EXPERIMENT, "--jacket-t-max", "10"]) == 2
    assert "--jacket-t-max 10: expected a limit above the initial temperature" in capsys.readouterr().err
