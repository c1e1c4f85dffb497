"""
Issue 11, case 9: offline runs that leave the model's domain.

The Celsius Arrhenius law's overflow band (−7.08…0 °C) made the step NaN and the run was reported as "|T| exceeded 1e7"
with metrics of a frozen trajectory; T(0) = −5 °C ran 200 s frozen with exit 0; h = 50 s gave T = −4064 °C with no
warning; `simulate --json` of a diverged run printed a warning line before the JSON and had no field saying so.
"""
from __future__ import annotations

import json
import math

import numpy as np
import pytest

from conftest import CONFIG
from reactor_control.loop.experiment import ExperimentError, experiment_from_text
from reactor_sim.plant.model import (RK4_REAL_STABILITY_LIMIT, ReactorParameters, arrhenius_singular_band,
                                     rate_constants, rk4_amplification, rk4_stable_step, rk4_step,
                                     singular_start_error)
from reactor_control.loop.simulate import run_experiment
from reactor_sim.tools import cli

pytestmark = pytest.mark.core

BASE = (CONFIG / "pid_setpoint.yaml").read_text()


def variant(tmp_path, old: str, new: str):
    assert old in BASE
    path = tmp_path / "variant.yaml"
    path.write_text(BASE.replace(old, new))
    return path


def simulate_json(path, capsys) -> tuple[int, dict, str]:
    code = cli.main(["simulate", "--json", str(path)])
    out, err = capsys.readouterr()
    return code, json.loads(out), err


def test_the_singular_band_is_where_exp_overflows():
    low, high = arrhenius_singular_band(ReactorParameters())
    assert low == pytest.approx(-41800.0 / 8.3143 / math.log(np.finfo(float).max)) and high == 0.0
    assert low == pytest.approx(-7.0831, abs=1e-4)
    assert arrhenius_singular_band(ReactorParameters(arrhenius_unit="kelvin")) == pytest.approx(
        (low - 273.15, -273.15))
    with np.errstate(all="ignore"):
        inside = rk4_step([1.0, 0.5, 0.5 * low], 0.5, 0.0, 0.05, ReactorParameters())
    assert not np.all(np.isfinite(inside)) and not np.all(np.isfinite(rate_constants(0.99 * low, ReactorParameters())))
    assert np.all(np.isfinite(rate_constants(1.01 * low, ReactorParameters())))  # finite (if absurd) below the band
    assert singular_start_error(-5.0, ReactorParameters()) and singular_start_error(0.0, ReactorParameters())
    assert singular_start_error(0.01, ReactorParameters()) is None
    assert singular_start_error(-5.0, ReactorParameters(arrhenius_unit="kelvin")) is None


def test_an_initial_temperature_in_the_band_is_refused_in_one_line(tmp_path, capsys):
    path = variant(tmp_path, "initial_state: [0.0, 0.0, 25.0]", "initial_state: [0.0, 0.0, -5.0]")
    code = cli.main(["simulate", str(path)])
    out, err = capsys.readouterr()
    assert code == 2 and out == "" and err.count("\n") == 1, err
    assert ("plant.initial_state: T(0) = -5 °C lies in -7.083…0 °C, where the celsius Arrhenius law "
            "exp(-E/(R·T)) overflows") in err
    with pytest.raises(ExperimentError, match="T\\(0\\) = -5 °C"):
        experiment_from_text(BASE.replace("[0.0, 0.0, 25.0]", "[0.0, 0.0, -5.0]"), "inline")
    kelvin = BASE.replace("[0.0, 0.0, 25.0]", "[0.0, 0.0, -5.0]").replace("celsius", "kelvin")
    assert experiment_from_text(kelvin, "inline").initial_state[2] == -5.0


def test_a_run_into_the_band_is_reported_diverged_with_time_cause_and_no_metric(tmp_path, capsys):
    path = variant(tmp_path, "disturbance: {profile: constant, value: 0.0}",
                   "disturbance: {profile: constant, value: -10.0}")
    code, report, err = simulate_json(path, capsys)
    assert code == 1
    assert report["diverged"]["time"] == pytest.approx(5.1)
    assert "non-finite state" in report["diverged"]["cause"] and "-7.083…0 °C" in report["diverged"]["cause"]
    assert report["metrics"] == {"Mp": None, "ts": None, "IAE": None, "IAEU": None}
    assert set(report["undefined"].values()) == {"the run diverged at t = 5.1 s"}
    assert err.count("\n") == 1 and err.startswith("reactor-sim simulate: error: pid_setpoint: the run diverged "
                                                   "at t = 5.1 s: the step from T = 0.08312 °C gave a non-finite")
    result = run_experiment(experiment_from_text(path.read_text(), str(path)))
    frozen = result.y[int(round(5.1 / 0.05)):]
    assert np.all(frozen == frozen[0]) and 0.0 < frozen[0] < 0.1 and np.all(np.isfinite(result.x))


def test_a_run_beyond_1e7_names_that_cause(tmp_path, capsys):
    path = variant(tmp_path, "disturbance: {profile: constant, value: 0.0}",
                   "disturbance: {profile: constant, value: 1e7}")
    code, report, err = simulate_json(path, capsys)
    assert code == 1 and report["diverged"]["time"] == pytest.approx(1.05)
    assert report["diverged"]["cause"].startswith("|T| = 1.04e+07 °C exceeded 1e+07 °C"), report
    assert report["warnings"] == []


def test_an_undiverged_run_says_so_and_its_metrics_are_unchanged(capsys):
    code, report, err = simulate_json(CONFIG / "pid_setpoint.yaml", capsys)
    assert code == 0 and err == "" and report["diverged"] is None and report["warnings"] == []
    assert report["metrics"]["IAE"] == pytest.approx(292.5785, abs=1e-4)  # README, Table 5.4 row


def test_a_step_beyond_rk4_stability_is_warned_with_the_limit(tmp_path, capsys):
    limit, where = rk4_stable_step(ReactorParameters(), [[0.0, 0.0, 25.0], [0.0, 0.0, 50.0]])
    assert limit == pytest.approx(RK4_REAL_STABILITY_LIMIT / 0.1099, rel=1e-3) and where["u"] == 0.0
    assert rk4_amplification(limit * where["lambda"]) <= 1.0 < rk4_amplification(1.02 * limit * where["lambda"])
    for h, grows in ((0.98 * limit, False), (1.02 * limit, True)):   # the valve shut: T(t) → 39.3 °C
        x = np.array([0.0, 0.0, 25.0])
        errors = []
        for _ in range(400):
            x = rk4_step(x, 0.0, 0.0, h, ReactorParameters())
            errors.append(abs(x[2] - 4.3145 / 0.1099))
        assert (not errors[-1] <= errors[0]) == grows, (h, errors[0], errors[-1])
    path = variant(tmp_path, "h: 0.05\nduration: 200.0", "h: 50.0\nduration: 1000.0")
    code, report, err = simulate_json(path, capsys)
    assert code == 0 and len(report["warnings"]) == 1
    assert report["warnings"][0].startswith("h = 50 s exceeds RK4's stability limit for this plant, about 25.3 s")
    assert err.count("\n") == 1 and err.startswith("warning: pid_setpoint: h = 50 s exceeds RK4's stability")
    code, report, err = simulate_json(variant(tmp_path, "h: 0.05\nduration: 200.0", "h: 20.0\nduration: 200.0"),
                                      capsys)
    assert report["warnings"] == [] and err == ""
