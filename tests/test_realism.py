"""Realism: the experiment file's section (every bad setting one clear line), per-sample draws, the sensor and
valve stages and the measurement filter against hand-computed steps, Monte Carlo chunks independent of the split."""
import math
import subprocess
import sys
from dataclasses import replace

import numpy as np
import pytest
import yaml

from conftest import CONFIG, ROOT
from reactor_control.core.controllers import Controller, Gains
from reactor_sim.core import montecarlo
from reactor_sim.core.experiment import ExperimentError, experiment_from_dict, load_experiment
from reactor_sim.core.instruments import DelayLine, lag_coefficient, reading_lane, valve_lane
from reactor_sim.core.model import ReactorParameters, rk4_step
from reactor_sim.core.realism import (UNCERTAIN_KEYS, Realism, noise_stream, realism_from_spec, scenario_draws,
                                      setting_error)
from reactor_sim.core.simulate import run_experiment

pytestmark = pytest.mark.core

SETPOINT = yaml.safe_load((CONFIG / "tdof_npid_setpoint.yaml").read_text())
EIGHT = ("a10", "a20", "gamma1", "gamma2", "alpha1", "alpha2", "beta1", "beta2")


def with_realism(realism, base=SETPOINT, **changes):
    return experiment_from_dict(dict(base, realism=realism, **changes), source="e.yaml")


@pytest.mark.parametrize("realism,message", [
    ({"sensor": {"noise_std": -0.05}}, "realism.sensor.noise_std: expected a non-negative number, got -0.05"),
    ({"sensor": {"noise_std": ".nan"}}, "realism.sensor.noise_std: expected a non-negative finite number"),
    ({"sensor": {"quantization": -0.1}}, "realism.sensor.quantization: expected a non-negative number"),
    ({"sensor": {"delay": -1}}, "realism.sensor.delay: expected a whole number of samples >= 0, got -1"),
    ({"sensor": {"delay": 1.5}}, "realism.sensor.delay: expected a whole number of samples"),
    ({"sensor": {"noise": 0.05}}, "realism.sensor.noise: unknown key; expected one of"),
    ({"actuator": {"lag": -0.5}}, "realism.actuator.lag: expected a non-negative number, got -0.5"),
    ({"actuator": {"rate_limit": 0}}, "realism.actuator.rate_limit: expected a number > 0"),
    ({"actuator": {"tau": 0.5}}, "realism.actuator.tau: unknown key"),
    ({"colour": 1}, "realism.colour: unknown key; expected one of"),
    ({"seed": -1}, "realism.seed: expected an integer >= 0"),
    ({"sensor": [0.05]}, "realism.sensor: expected a mapping"),
    ({"uncertainty": {"a11": {"distribution": "uniform", "fraction": 0.1}}}, "realism.uncertainty.a11: unknown key"),
    ({"uncertainty": {"a10": {"distribution": "cauchy", "fraction": 0.1}}},
     "realism.uncertainty.a10.distribution: expected one of ['uniform', 'normal'], got 'cauchy'"),
    ({"uncertainty": {"a10": 0.1}}, "realism.uncertainty.a10: expected a mapping with 'distribution'"),
    ({"uncertainty": {"a10": {"distribution": "uniform", "fraction": -0.1}}},
     "realism.uncertainty.a10.fraction: expected a non-negative number"),
    ({"uncertainty": {"a10": {"distribution": "uniform", "fraction": 1.2}}},
     "realism.uncertainty.a10: can draw -0.22, zero or the other sign of the nominal 1.1 (non-physical)"),
    ({"uncertainty": {"alpha2": {"distribution": "uniform", "half_width": 0.2}}},
     "realism.uncertainty.alpha2: can draw 0.0901, zero or the other sign of the nominal -0.1099"),
    ({"uncertainty": {"beta1": {"distribution": "normal", "fraction": 0.4}}},
     "realism.uncertainty.beta1: can draw -0.29924, zero or the other sign"),
    ({"uncertainty": {"beta1": {"distribution": "normal", "fraction": 0.1, "truncation": ".inf"}}},
     "realism.uncertainty.beta1.truncation: expected a finite number of σ > 0 (an untruncated normal"),
    ({"uncertainty": {"beta1": {"distribution": "normal", "std": 0.1, "fraction": 0.1}}},
     "realism.uncertainty.beta1: expected exactly one of 'fraction' (relative) or 'std' (absolute)"),
    ({"uncertainty": {"beta1": {"distribution": "uniform", "std": 0.1}}}, "realism.uncertainty.beta1.std: unknown key"),
    ({"uncertainty": {"initial_state.C_A": {"distribution": "uniform", "half_width": 0.1}}},
     "realism.uncertainty.initial_state.C_A: can draw -0.1, a negative concentration"),
])
def test_every_bad_realism_setting_gets_one_clear_line(tmp_path, realism, message):
    realism = yaml.safe_load(yaml.safe_dump(realism).replace("'.nan'", ".nan").replace("'.inf'", ".inf"))
    path = tmp_path / "bad.yaml"
    path.write_text(yaml.safe_dump(dict(SETPOINT, realism=realism)))
    with pytest.raises(ExperimentError) as info:
        load_experiment(path)
    text = str(info.value)
    assert text.startswith(f"{path}: ") and message in text and "\n" not in text


def test_bad_realism_through_the_command_line_is_one_line_exit_2(tmp_path):
    path = tmp_path / "bad.yaml"
    path.write_text(yaml.safe_dump(dict(SETPOINT, realism={"actuator": {"lag": -0.5}})))
    result = subprocess.run([sys.executable, "-m", "reactor_sim.tools.cli", "montecarlo", str(path), "--samples", "2"],
                            cwd=ROOT, capture_output=True, text=True)
    assert result.returncode == 2
    assert result.stderr.strip() == (f"reactor-sim montecarlo: error: {path}: realism.actuator.lag: expected a "
                                     "non-negative number, got -0.5")


def test_live_setting_reasons():
    assert setting_error("noise_std", -1.0) == "expected a non-negative number, got -1.0"
    assert setting_error("lag", math.nan).startswith("expected a non-negative finite number")
    assert setting_error("rate_limit", 0.0) == "expected a number > 0 (inf: none)"
    assert setting_error("rate_limit", math.inf) == "" and setting_error("lag", 0.5) == ""


def test_draws_depend_only_on_seed_and_sample_index():
    realism = with_realism({"seed": 7, "uncertainty": {k: {"distribution": "uniform", "fraction": 0.1}
                                                       for k in EIGHT}}).realism
    nominal = ReactorParameters()
    whole = scenario_draws(realism, nominal, (0.0, 0.0, 25.0), np.arange(10))
    part = scenario_draws(realism, nominal, (0.0, 0.0, 25.0), [7, 3])
    for name in EIGHT:
        values = whole.constant(name)
        assert np.array_equal(part.constant(name), values[[7, 3]])
        assert np.all(np.abs(values / getattr(nominal, name) - 1.0) <= 0.1) and np.std(values) > 0
    assert np.all(whole.constant("e1") == nominal.e1) and np.all(whole.initial_state == [0.0, 0.0, 25.0])
    # another uncertain entry leaves the draws of the others as they were
    more = realism_from_spec({"seed": 7, "uncertainty": {**{k: {"distribution": "uniform", "fraction": 0.1}
                                                            for k in EIGHT},
                                                         "initial_state.T": {"distribution": "normal", "std": 0.5}}},
                             nominal, (0.0, 0.0, 25.0))
    again = scenario_draws(more, nominal, (0.0, 0.0, 25.0), np.arange(10))
    assert np.array_equal(again.constant("a10"), whole.constant("a10"))
    assert np.all(np.abs(again.initial_state[:, 2] - 25.0) <= 1.5) and len(set(again.initial_state[:, 2])) == 10
    other_seed = scenario_draws(Realism(seed=8, uncertainty=realism.uncertainty), nominal, (0, 0, 25), [3])
    assert other_seed.constant("a10")[0] != whole.constant("a10")[3]
    assert len(UNCERTAIN_KEYS) == 14


def test_noise_stream_is_the_same_drawn_at_once_or_sample_by_sample():
    whole = noise_stream(3, 5, 1000)
    generator = np.random.default_rng([3, 1, 5])
    pieces = np.concatenate([generator.standard_normal(1) for _ in range(400)] + [generator.standard_normal(600)])
    assert np.array_equal(whole, pieces)
    assert not np.array_equal(whole, noise_stream(3, 6, 1000))


def test_sensor_and_valve_stages_by_hand():
    assert reading_lane(50.0, 0.4, 0.05, 0.0) == 50.0 + 0.05 * 0.4
    assert reading_lane(50.013, 0.0, 0.0, 0.02) == pytest.approx(50.02) and reading_lane(50.0, 1.0, 0.0, 0.0) == 50.0
    line = DelayLine(2, 1.0)
    assert [line.push(v) for v in (1.0, 2.0, 3.0, 4.0, 5.0)] == [1.0, 1.0, 1.0, 2.0, 3.0]
    a = lag_coefficient(0.05, 0.5)
    assert a == 1.0 - math.exp(-0.1) and lag_coefficient(0.05, 0.0) == 1.0
    v1 = valve_lane(0.0, 1.0, a, math.inf)
    assert v1 == a and valve_lane(v1, 1.0, a, math.inf) == v1 + a * (1.0 - v1)
    assert valve_lane(0.2, 1.0, 1.0, 2.0 * 0.05) == 0.2 + 0.1                     # 2/s·0.05 s
    assert valve_lane(0.2, 0.0, 1.0, 0.1) == 0.2 - 0.1
    assert valve_lane(0.2, 0.25, 1.0, 0.1) == 0.25 and valve_lane(0.3, 0.9123, 1.0, math.inf) == 0.9123


def test_measurement_filter_by_hand():
    gains = Gains(kp=2.0, ki=0.5, kd=0.0, tf=1.0)
    controller = Controller("pid", gains, 0.05)
    controller.reset(50.0, 49.0)
    readings = [49.0, 50.0, 48.0]
    filtered, integral = 49.0, 0.0
    for y in readings:
        out = controller.update(50.0, y)
        filtered = (1.0 * filtered + 0.05 * y) / 1.05
        integral += 0.5 * 0.05 * (50.0 - filtered)
        assert out.proportional == pytest.approx(2.0 * (50.0 - filtered), rel=1e-14)
        assert out.integral == pytest.approx(integral, rel=1e-14)
    unfiltered = Controller("pid", Gains(kp=2.0, ki=0.5), 0.05)
    unfiltered.reset(50.0, 49.0)
    assert unfiltered.update(50.0, 48.0).proportional == 2.0 * (50.0 - 48.0)   # tf = 0: the reading itself


def test_closed_loop_with_sensor_and_valve_by_hand():
    experiment = with_realism({"seed": 4, "sensor": {"noise_std": 0.05, "delay": 1}, "actuator": {"lag": 0.5}},
                              duration=0.2)
    result = run_experiment(experiment)
    z = noise_stream(4, 0, 5)
    reactor, h, gains = experiment.reactor, experiment.h, experiment.gains
    controller = Controller("tdof_npid", gains, h)
    x = np.array(experiment.initial_state)
    r = [x[2] + 0.05 * z[0]]
    controller.reset(50.0, r[0], integral=0.0)
    valve, a = 0.0, 1.0 - math.exp(-h / 0.5)
    for k in range(4):
        assert result.x[k, 2] == x[2]
        if k:
            r.append(x[2] + 0.05 * z[k])
        y = r[max(k - 1, 0)]
        assert result.y_measured[k] == y
        u = controller.update(50.0, y).u
        assert result.u[k] == u
        valve = valve + a * (u - valve)
        assert result.valve[k] == valve
        x = rk4_step(x, valve, 0.0, h, reactor)


def test_without_realism_the_loop_is_bit_for_bit_the_exact_one():
    experiment = load_experiment(CONFIG / "tdof_npid_setpoint.yaml")
    result = run_experiment(experiment)
    assert result.y_measured is None and result.valve is None
    assert result.y[-1] == run_experiment(experiment.with_changes(realism=Realism())).y[-1]


def test_noise_reaches_the_controller_metrics_use_the_true_temperature():
    experiment = with_realism({"sensor": {"noise_std": 0.05}})
    result = run_experiment(experiment)
    assert np.std(result.y_measured - result.y) == pytest.approx(0.05, rel=0.05)
    chunk = montecarlo.run_chunk(experiment, experiment.gains, "tdof_npid", [0])
    from reactor_sim.core import metrics
    assert chunk.figures["IAE"][0] == metrics.iae(result.t, result.ys, result.y)   # sample 0: stream 0
    assert chunk.figures["travel"][0] == metrics.total_variation(result.u) > 100   # the noisy thesis loop


def test_monte_carlo_chunks_do_not_depend_on_the_split():
    uncertainty = {k: {"distribution": "uniform", "fraction": 0.1} for k in EIGHT}
    experiment = with_realism({"seed": 2, "sensor": {"noise_std": 0.05}, "actuator": {"lag": 0.5},
                               "uncertainty": uncertainty}, duration=20.0)
    one = montecarlo.run_chunk(experiment, experiment.gains, "tdof_npid", np.arange(6))
    split = montecarlo.merge([montecarlo.run_chunk(experiment, experiment.gains, "tdof_npid", np.arange(4, 6)),
                              montecarlo.run_chunk(experiment, experiment.gains, "tdof_npid", np.arange(0, 4))])
    for key in one.figures:
        assert np.array_equal(one.figures[key], split.figures[key], equal_nan=True), key
    assert np.array_equal(one.envelope_y, split.envelope_y)
    assert len(set(one.figures["IAE"])) == 6


def test_disturbance_test_starts_each_plant_at_its_own_steady_state():
    experiment = experiment_from_dict(dict(yaml.safe_load((CONFIG / "tdof_npid_disturbance.yaml").read_text()),
                                           disturbance={"profile": "constant", "value": 0.0},
                                           realism={"uncertainty": {"alpha1": {"distribution": "uniform",
                                                                               "fraction": 0.1}}}))
    result = montecarlo.simulate_scenarios(experiment, experiment.gains, "pid", np.arange(5))   # α = 0: u = I
    assert len(set(result.u[:, 0])) == 5 and np.max(np.abs(result.y - 50.0)) < 1e-9


def test_percentiles_count_an_unsettled_run_as_the_worst():
    summary = montecarlo.percentile_summary([1.0, 2.0, np.nan] + [3.0] * 17)
    assert summary["p5"] == 1.0 and summary["p50"] == 3.0 and summary["p95"] == 3.0 and summary["worst"] is None
    assert montecarlo.percentile_summary([np.nan] * 2 + [1.0] * 18)["p95"] is None


def test_bands_under_noise_are_at_least_the_sensor_noise_floor():
    """Without noise the thesis' band (2 % of M_peak) is unchanged; with σ the band is at least 2σ of the
    reading error, on the true temperature, in evaluate (simulate, run) and in the Monte Carlo figures alike."""
    from reactor_sim.core import metrics
    from reactor_sim.core.experiment import evaluate
    assert Realism().band_floor == 0.0
    assert Realism(noise_std=0.05).band_floor == pytest.approx(0.1)
    assert Realism(noise_std=0.03, quantization=0.12).band_floor == pytest.approx(2 * math.sqrt(0.03 ** 2 + 0.0012))
    t = np.arange(0.0, 10.0, 0.5)
    y = 50.0 + np.where(t < 2.0, 1.0, 0.05 * np.cos(3 * t))            # peak 1 °C, then a 0.05 °C ripple
    assert metrics.recovery_time(t, y, 50.0) != metrics.recovery_time(t, y, 50.0)        # NaN: never within 0.02
    assert metrics.recovery_time(t, y, 50.0, floor=0.1) == 2.0
    base = yaml.safe_load((CONFIG / "realistic_tdof_npid_disturbance.yaml").read_text())
    noisy = experiment_from_dict(dict(base, realism={"sensor": {"noise_std": 0.05}}), source="e.yaml")
    exact = experiment_from_dict({k: v for k, v in base.items() if k != "realism"}, source="e.yaml")
    for experiment in (noisy, exact):
        r = run_experiment(experiment)
        figures = evaluate(experiment, r.t, r.ys, r.y, r.u)
        width = max(0.02 * figures["M_peak"], experiment.realism.band_floor)
        k = np.searchsorted(r.t, figures["t_rcy"])
        assert np.all(np.abs(r.y[k:] - 50.0) <= width) and abs(r.y[k - 1] - 50.0) > width
        chunk = montecarlo.run_chunk(experiment.with_changes(realism=replace(experiment.realism, uncertainty={})),
                                     experiment.gains, experiment.controller_type, [0])
        assert chunk.figures["t_rcy"][0] == figures["t_rcy"]
    assert figures["t_rcy"] == 35.5    # the exact loop: the thesis' t_rcy of Table 5.5 (test_reproduce)


def test_an_unholdable_plant_is_lost_to_physics_whatever_the_controller():
    """On the plants of the held-fixed set whose valve range cannot hold 50 °C against d = 1 (u0 < 0), every
    controller's M_peak and IAE are at least those of the plant with the valve held at u = 0 (the comparison
    bound of montecarlo.physical_bound), and the thesis' and the robust gains both come within 1e-9 °C of it at p50."""
    from reactor_control.tools.params_file import load_controller_params
    experiment = load_experiment(CONFIG / "realistic_tdof_npid_disturbance.yaml")
    robust = load_controller_params(CONFIG / "robust_tdof_npid.params.yaml")
    for controller_type, gains in ((experiment.controller_type, experiment.gains), robust):
        figures = montecarlo.run_chunk(experiment, gains, controller_type, np.arange(60)).figures
        lost = ~figures["holdable"]
        assert 0.2 < np.mean(lost) < 0.5 and np.all(np.isnan(figures["M_peak_bound"][~lost]))
        assert np.all(figures["M_peak"][lost] >= figures["M_peak_bound"][lost] - 1e-12)
        assert np.all(figures["IAE"][lost] >= figures["IAE_bound"][lost])
        assert np.median(figures["M_peak"][lost] - figures["M_peak_bound"][lost]) < 1e-9


def test_the_cascade_loop_on_a_sampled_plant_is_the_monte_carlo_lane_bit_for_bit():
    """run_cascade(sample=i) steps plant i of the realism (constants, noise stream, valve) as lane i of
    montecarlo.simulate_scenarios does: with the outer gain 0 the two loops are the same, bit for bit."""
    from reactor_sim.core.cascade_simulation import run_cascade
    spec = yaml.safe_load((CONFIG / "cascade_kelvin.yaml").read_text())
    spec["cascade"]["gain"] = 0.0
    realism = yaml.safe_load((CONFIG / "realistic_tdof_npid_setpoint.yaml").read_text())["realism"]
    experiment = experiment_from_dict(dict(spec, duration=30.0, realism=realism), source="e.yaml")
    lanes = montecarlo.simulate_scenarios(experiment, experiment.gains, experiment.controller_type, [3, 7])
    for lane, sample in enumerate((3, 7)):
        run = run_cascade(experiment, sample)
        assert np.array_equal(run.x, lanes.x[lane]) and np.array_equal(run.u, lanes.u[lane])
        assert np.array_equal(run.y_measured, lanes.y_measured[lane]) and np.array_equal(run.valve, lanes.valve[lane])
    assert not np.array_equal(lanes.x[0], lanes.x[1])
