"""
Realism: the experiment file's section, per-sample draws, the sensor and valve stages, the filter, chunks.

The experiment file's section (every bad setting one clear line), per-sample draws, the sensor and valve stages and the
measurement filter against hand-computed steps, Monte Carlo chunks independent of the split.
"""
import math
import subprocess
import sys
from dataclasses import replace

import numpy as np
import pytest
import yaml

from conftest import CONFIG, ROOT
from reactor_control.laws.controllers import Controller, Gains
from reactor_control.loop import montecarlo
from reactor_control.loop.experiment import ExperimentError, experiment_from_dict, load_experiment
from reactor_control.loop.protocol import START_OUTPUT, start_rows
from reactor_sim.plant.instruments import (DelayLine, plant_step_lane, positioner_lane, reading_lane,
                                           valve_position_lane)
from reactor_sim.plant.model import ReactorParameters, derivatives_lane, rk4_step, steady_input
from reactor_sim.plant.realism import (UNCERTAIN_KEYS, Realism, noise_stream, realism_from_spec, scenario_draws,
                                       setting_error)
from reactor_control.loop.simulate import run_experiment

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
    ({"actuator": {"deadband": 1.0}}, "realism.actuator.deadband: expected a fraction of the valve's range below 1"),
    ({"groups": {"ua": {"constants": ["alpha3"], "distribution": "uniform", "fraction": 0.1}}},
     "realism.groups.ua.constants: 'alpha3' is not a model constant"),
    ({"groups": {"ua": {"constants": ["alpha1"], "distribution": "uniform", "fraction": 1.0}}},
     "realism.groups.ua: the factor 1 + δ can reach 0, zero or the other sign (non-physical)"),
    ({"groups": {"ua": {"constants": ["alpha1"], "distribution": "uniform", "fraction": 0.1}},
      "uncertainty": {"alpha1": {"distribution": "uniform", "fraction": 0.1}}},
     "realism.groups.ua.constants: alpha1 is uncertain in realism.uncertainty already"),
    ({"groups": {"ua": {"constants": ["alpha1"], "distribution": "uniform", "fraction": 0.1},
                 "heat": {"constants": ["beta1"], "distribution": "uniform", "fraction": 0.1}},
      "correlations": [["ua", "heat", 1.0]]}, "realism.correlations: expected |rho| < 1"),
    ({"groups": {"ua": {"constants": ["alpha1"], "distribution": "uniform", "fraction": 0.1}},
      "correlations": [["ua", "kinetics", 0.5]]}, "realism.correlations: expected [group, group, rho] of two groups"),
    ({"uncertainty": {"disturbance.final": {"distribution": "uniform", "half_width": 0.3}}},
     "realism.uncertainty.disturbance.final: needs a step disturbance profile"),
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
    assert len(UNCERTAIN_KEYS) == 16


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
    assert positioner_lane(0.3, 0.31, 0.04) == 0.3 and positioner_lane(0.3, 0.35, 0.04) == 0.35 - 0.02
    assert positioner_lane(0.3, 0.25, 0.04) == 0.25 + 0.02 and positioner_lane(0.3, 0.9, 0.0) == 0.9
    assert valve_position_lane(0.2, 1.0, 0.5, math.inf, 0.05) == 1.0 - 0.8 * math.exp(-0.1)   # lag τ = 0.5 s
    assert valve_position_lane(0.2, 1.0, 0.0, 2.0, 0.05) == 0.2 + 0.1                       # ramp at 2/s
    assert valve_position_lane(0.2, 0.25, 0.0, 2.0, 0.05) == 0.25
    assert valve_position_lane(0.3, 0.9, 0.0, math.inf, 0.0) == 0.9
    ramp = (0.8 - 0.5 * 0.5) / 0.5                                # ramp at 0.5/s until |c − v| = ρτ, then the lag
    assert valve_position_lane(0.2, 1.0, 0.5, 0.5, ramp) == pytest.approx(0.2 + 0.5 * ramp, abs=1e-15)
    assert valve_position_lane(0.2, 1.0, 0.5, 0.5, ramp + 0.3) == pytest.approx(1.0 - 0.25 * math.exp(-0.6), abs=1e-15)


def continuous_valve_step(plant, x, v, target, lag, rate_limit, d, h, substeps):
    """Return the reference: RK4 of [C_A, C_B, T, v] with dv/dt = clip((c − v)/τ, −ρ, ρ), h/substeps at a time."""
    def f(s):
        slope = (target - s[3]) / lag if lag > 0 else 0.0
        return np.array([*derivatives_lane(plant, s[0], s[1], s[2], s[3], d), min(max(slope, -rate_limit), rate_limit)])
    s, dt = np.array([*x, v]), h / substeps
    for _ in range(substeps):
        k1 = f(s)
        k2 = f(s + 0.5 * dt * k1)
        k3 = f(s + 0.5 * dt * k2)
        s = s + dt / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + f(s + dt * k3))
    return s[:3], s[3]


@pytest.mark.parametrize("lag,rate_limit,deadband", [(0.5, math.inf, 0.0), (0.5, 0.5, 0.0), (0.2, 2.0, 0.02)])
def test_the_valve_step_is_the_continuous_valve_within_1e_6(lag, rate_limit, deadband):
    """
    plant_step_lane is within 1e-6 °C of the plant with the valve as a finely sub-stepped fourth state.

    plant_step_lane (exact valve path, RK4 read at its stage times, split at the end of a ramp) against the plant with
    the valve as a fourth state sub-stepped 100 times finer: within 1e-6 °C over 200 steps of h = 0.05 s with commands
    that jump every sample; the old stage (the step's end position held over the whole step) is 1e-3 off.
    """
    plant, h = ReactorParameters().row, 0.05
    rng = np.random.default_rng(18)
    x, v, target = np.array([0.0, 0.0, 50.0]), 0.29, 0.29
    reference, reference_v, old, old_v = x.copy(), v, x.copy(), v
    worst = worst_old = 0.0
    for k in range(200):
        u = float(np.clip(0.29 + 0.3 * math.sin(0.05 * k) + 0.2 * rng.standard_normal(), 0.0, 1.0))
        target = positioner_lane(target, u, deadband)
        *x, v = plant_step_lane(plant, *x, v, target, lag, rate_limit, 0.5, h)
        reference, reference_v = continuous_valve_step(plant, reference, reference_v, target, lag, rate_limit, 0.5, h,
                                                       100)
        old_v = valve_position_lane(old_v, target, lag, rate_limit, h)
        old = np.array(rk4_step(old, old_v, 0.5, h, ReactorParameters()))
        worst, worst_old = max(worst, abs(x[2] - reference[2])), max(worst_old, abs(old[2] - reference[2]))
    assert worst <= 1e-6 and abs(v - reference_v) <= 1e-8
    assert worst_old > 1e-3


def test_an_ideal_valve_step_is_the_exact_model_bit_for_bit():
    plant = ReactorParameters().row
    step = plant_step_lane(plant, 0.0, 0.0, 25.0, 0.0, 0.7, 0.0, math.inf, 0.3, 0.05)
    assert step[:3] == tuple(rk4_step([0.0, 0.0, 25.0], 0.7, 0.3, 0.05, ReactorParameters())) and step[3] == 0.7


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
                              duration=0.2)      # protocol thesis (the file's): the integral preset to 0
    result = run_experiment(experiment)
    z = noise_stream(4, 0, 5)
    reactor, h, gains = experiment.reactor, experiment.h, experiment.gains
    controller = Controller("tdof_npid", gains, h)
    x = np.array(experiment.initial_state)
    r = [x[2] + 0.05 * z[0]]
    controller.reset(50.0, r[0], integral=0.0)
    valve = 0.0
    for k in range(4):
        assert result.x[k, 2] == x[2]
        if k:
            r.append(x[2] + 0.05 * z[k])
        y = r[max(k - 1, 0)]
        assert result.y_measured[k] == y
        u = controller.update(50.0, y).u
        assert result.u[k] == u and result.valve[k] == valve
        *x, valve = plant_step_lane(reactor.row, *x, valve, u, 0.5, math.inf, 0.0, h)
        x = np.array(x)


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
    from reactor_sim.plant import metrics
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
    """
    Without noise the thesis' band (2 % of M_peak) is unchanged.

    With σ the band is at least 2σ of the reading error, on the true temperature, in evaluate (simulate, run) and in the
    Monte Carlo figures alike.
    """
    from reactor_sim.plant import metrics
    from reactor_control.loop.experiment import evaluate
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
    """
    On plants that cannot hold 50 °C, every controller is at least the physical bound; the tuned gains reach it.

    On the plants of the independent stress set whose valve range cannot hold 50 °C against d = 1 (u0 < 0), every
    controller's M_peak and IAE are at least those of the plant with the valve held at u = 0 (the comparison bound of
    montecarlo.physical_bound), and the thesis' and the robust gains both come within 1e-8 °C of it at p50.
    """
    from reactor_sim.tools.params_file import load_controller_params
    experiment = load_experiment(CONFIG / "stress_independent_tdof_npid_disturbance.yaml")
    robust = load_controller_params(CONFIG / "robust_tdof_npid.params.yaml")
    for controller_type, gains in ((experiment.controller_type, experiment.gains), robust):
        figures = montecarlo.run_chunk(experiment, gains, controller_type, np.arange(60)).figures
        lost = ~figures["holdable"]
        assert 0.2 < np.mean(lost) < 0.5 and np.all(np.isnan(figures["M_peak_bound"][~lost]))
        assert np.all(figures["M_peak"][lost] >= figures["M_peak_bound"][lost] - 1e-12)
        assert np.all(figures["IAE"][lost] >= figures["IAE_bound"][lost])
        assert np.median(figures["M_peak"][lost] - figures["M_peak_bound"][lost]) < 1e-8   # the lagged valve leaves
        # u_s at t = 0 (the bound's is at its limit from the start): every controller a hair above it


def test_the_cascade_loop_on_a_sampled_plant_is_the_monte_carlo_lane_bit_for_bit():
    """
    run_cascade(sample=i) steps plant i of the realism as lane i of montecarlo.simulate_scenarios does.

    Constants, noise stream, valve: with the outer gain 0 the two loops are the same, bit for bit in T and u.
    """
    from reactor_control.loop.cascade_simulation import run_cascade
    spec = yaml.safe_load((CONFIG / "cascade_kelvin.yaml").read_text())
    spec["cascade"]["gain"] = 0.0
    realism = yaml.safe_load((CONFIG / "realistic_tdof_npid_setpoint.yaml").read_text())["realism"]
    experiment = experiment_from_dict(dict(spec, duration=30.0, realism=realism), source="e.yaml")
    lanes = montecarlo.simulate_scenarios(experiment, experiment.gains, experiment.controller_type, [3, 7])
    for lane, sample in enumerate((3, 7)):
        run = run_cascade(experiment, sample)
        assert np.array_equal(run.x, lanes.x[lane]) and np.array_equal(run.u, lanes.u[lane])
        assert np.array_equal(run.y_measured, lanes.y_measured[lane])
        assert np.allclose(run.valve, lanes.valve[lane], rtol=0.0, atol=1e-15)   # the valve's path in the kernel
        # may round its last bit otherwise (the compiler's choice); the state it drives is the same bit for bit
    assert not np.array_equal(lanes.x[0], lanes.x[1])


def test_a_bumpless_start_gives_u0_the_steady_input_of_each_plant():
    """
    protocol: bumpless (the default) starts every plant's u at its own steady input, whatever the gains.

    At t = 0 every plant's u is its own steady input at the setpoint and disturbance before the test, whatever the gains
    (no free feedforward); the thesis' start presets the integral instead, so its u(0) carries −Kp·α·ys.
    """
    base = yaml.safe_load((CONFIG / "realistic_tdof_npid_disturbance.yaml").read_text())
    base["realism"].pop("sensor")
    experiment = experiment_from_dict(base, source="e.yaml")
    assert experiment.protocol == "bumpless" and experiment.gains.alpha > 0
    result = montecarlo.simulate_scenarios(experiment, experiment.gains, "tdof_npid", np.arange(8))
    plants = scenario_draws(experiment.realism, experiment.reactor, experiment.initial_state, np.arange(8))
    steady = np.array([steady_input(50.0, ReactorParameters(**dict(zip(ReactorParameters.field_names()[:-1], row))))
                       for row in plants.plant[:, :11]])
    assert np.allclose(result.u[:, 0], steady, rtol=0.0, atol=1e-12) and len(set(result.u[:, 0])) == 8
    assert np.allclose(result.valve[:, 0], steady, rtol=0.0, atol=1e-12)
    single = run_experiment(experiment)
    assert abs(single.u[0] - steady_input(50.0, experiment.reactor)) <= 1e-12
    thesis = experiment_from_dict(dict(base, protocol="thesis", controller=dict(base["controller"],
                                                                                initial_output="steady")))
    kp, alpha = experiment.gains.kp, experiment.gains.alpha
    assert run_experiment(thesis).u[0] == pytest.approx(steady_input(50.0, experiment.reactor) - kp * alpha * 50.0,
                                                        abs=1e-12)


def test_a_bumpless_setpoint_step_meets_the_full_setpoint_response():
    """
    Before the setpoint step the loop held 25 °C at its steady input, clipped onto the valve.

    25 °C needs u0 < 0: u = 0; the controller's state is that loop's, so the step at t = 0 gives P = Kp·(1 − α)·25 + the
    derivative kick of the step, and the preset is refused under this protocol.
    """
    base = yaml.safe_load((CONFIG / "realistic_tdof_npid_setpoint.yaml").read_text())
    experiment = experiment_from_dict(dict(base, realism={}), source="e.yaml")
    assert experiment.setpoint_before == 25.0 and experiment.initial_output == 0.0
    result = run_experiment(experiment)
    g = experiment.gains
    derivative = g.kd * (1.0 - g.beta) * 25.0 / (1.0 / g.n + experiment.h)
    u_raw = g.kp * (1.0 - g.alpha) * 25.0 + derivative + g.ki * experiment.h * 25.0
    assert result.u_raw[0] == pytest.approx(u_raw, rel=1e-12)
    with pytest.raises(ExperimentError, match="controller.initial_output: expected no preset with protocol: bumpless"):
        experiment_from_dict(dict(base, controller=dict(base["controller"], initial_output=0.0)), source="e.yaml")


def test_shared_factor_draws_keep_the_coolant_temperature_fixed():
    """
    A group scales its constants by one factor.

    −α1/α2 (the jacket's coolant temperature) is the nominal one on every plant, while the independent form spreads it
    over 32–48 °C; correlated groups follow their ρ.
    """
    nominal = ReactorParameters()
    grouped = realism_from_spec({"groups": {"heat_transfer": {"constants": ["alpha1", "alpha2"],
                                                              "distribution": "uniform", "fraction": 0.1},
                                            "heating": {"constants": ["beta1", "beta2"], "distribution": "normal",
                                                        "fraction": 0.05, "truncation": 3}},
                                 "correlations": [["heat_transfer", "heating", 0.8]]}, nominal, (0.0, 0.0, 50.0))
    plants = scenario_draws(grouped, nominal, (0.0, 0.0, 50.0), np.arange(4000))
    coolant = -plants.constant("alpha1") / plants.constant("alpha2")
    assert np.allclose(coolant, nominal.alpha1 / -nominal.alpha2, rtol=1e-14, atol=0.0)
    ua = plants.constant("alpha1") / nominal.alpha1
    assert np.all(np.abs(ua - 1.0) <= 0.1) and np.std(ua) > 0.05
    assert np.allclose(plants.constant("beta2") / nominal.beta2, plants.constant("beta1") / nominal.beta1, rtol=1e-14)
    assert 0.7 < np.corrcoef(ua, plants.constant("beta1"))[0, 1] < 0.9
    independent = realism_from_spec({"uncertainty": {k: {"distribution": "uniform", "fraction": 0.1}
                                                     for k in ("alpha1", "alpha2")}}, nominal, (0.0, 0.0, 50.0))
    spread = scenario_draws(independent, nominal, (0.0, 0.0, 50.0), np.arange(4000))
    coolant = -spread.constant("alpha1") / spread.constant("alpha2")
    assert coolant.min() < 33.0 and coolant.max() > 47.0


def test_the_holdable_share_is_its_closed_form():
    """
    P(0 <= u0 <= 1) from the sum-of-uniforms CDF.

    66.22 % for the independent ±10 % set against d = 1 (33.78 % cannot hold 50 °C), 100 % with UA shared; and against
    40 000 sampled plants of mixed groups, constants and a drawn disturbance magnitude, within 3 standard errors.
    """
    base = yaml.safe_load((CONFIG / "realistic_tdof_npid_disturbance.yaml").read_text())
    stress = load_experiment(CONFIG / "stress_independent_tdof_npid_disturbance.yaml")
    assert montecarlo.holdable_share(stress) == pytest.approx(0.662184, abs=1e-6)
    assert montecarlo.holdable_share(load_experiment(CONFIG / "realistic_tdof_npid_disturbance.yaml")) == 1.0
    mixed = experiment_from_dict(dict(base, realism={
        "groups": {"ua": {"constants": ["alpha1", "alpha2"], "distribution": "uniform", "fraction": 0.3}},
        "uncertainty": {"beta1": {"distribution": "uniform", "fraction": 0.5},
                        "beta2": {"distribution": "uniform", "fraction": 0.5},
                        "disturbance.final": {"distribution": "uniform", "half_width": 0.5}}}), source="e.yaml")
    share = montecarlo.holdable_share(mixed)
    plants = scenario_draws(mixed.realism, mixed.reactor, mixed.initial_state, np.arange(40000))
    u0 = montecarlo.steady_input_rows(50.0, plants.plant, plants.profile_finals["disturbance.final"])
    sampled = np.mean((u0 >= 0.0) & (u0 <= 1.0))
    assert 0.5 < share < 0.9 and abs(sampled - share) <= 3.0 * math.sqrt(share * (1.0 - share) / 40000)
    assert montecarlo.uniform_sum_cdf(0.0, [1.0, 1.0], 1.0) == 0.5
    assert montecarlo.uniform_sum_cdf(0.0, [-2.0], -1.0) == 0.5


def test_gap_path_by_hand():
    """
    Inside ±gap the gap path adds nothing (the main path's P = Kp·((1 − α)·ys − y) alone).

    Beyond it P gains Kg·e_g and the integral Kgi·h·e_g, e_g the error beyond the gap of the gap path's own filtered
    reading.
    """
    gains = Gains(kp=0.5, ki=0.1, tf=4.0, gap=0.1, gap_filter=0.1, gap_kp=2.0, gap_ki=3.0)
    controller = Controller("pid", gains, 0.05)
    controller.reset(50.0, 50.0)
    quiet = controller.update(50.0, 50.05)                        # y_g = 50.0167: inside the gap
    filtered = (4.0 * 50.0 + 0.05 * 50.05) / 4.05
    assert quiet.proportional == pytest.approx(0.5 * (50.0 - filtered), rel=1e-12)
    assert quiet.integral == pytest.approx(0.1 * 0.05 * (50.0 - filtered), rel=1e-12)
    out = controller.update(50.0, 50.6)                           # y_g = 50.2111: 0.1111 beyond the gap
    gap_y = (0.1 * (0.1 * 50.0 + 0.05 * 50.05) / 0.15 + 0.05 * 50.6) / 0.15
    beyond = (50.0 - gap_y) + 0.1
    filtered = (4.0 * filtered + 0.05 * 50.6) / 4.05
    assert beyond < 0 and out.proportional == pytest.approx(0.5 * (50.0 - filtered) + 2.0 * beyond, rel=1e-12)
    assert out.integral - quiet.integral == pytest.approx(0.1 * 0.05 * (50.0 - filtered) + 3.0 * 0.05 * beyond,
                                                          rel=1e-12)
    off = Controller("pid", Gains(kp=0.5, gap=0.1), 0.05)                # no gap gains: the path is off
    off.reset(50.0, 50.0)
    assert off.update(50.0, 50.6).proportional == 0.5 * (50.0 - 50.6)


def test_trip_by_hand():
    """
    Shut the valve while the trip holds, the integral lowered meanwhile.

    The trip holds from the first sample its filtered reading is more than b above ys until the first it is less than
    c above, the integral lowered by Kt·h a sample meanwhile; otherwise the output is the law's own.
    """
    gains = Gains(kp=0.5, ki=0.1, trip=0.1, trip_filter=0.1, trip_ki=2.0, trip_exit=0.02)
    controller, plain = Controller("pid", gains, 0.05), Controller("pid", Gains(kp=0.5, ki=0.1), 0.05)
    controller.track(0.4, 50.0, 50.0)
    plain.track(0.4, 50.0, 50.0)
    trip_y, held, lowered = 50.0, False, 0.0
    for y, tripped in ((50.05, False), (50.6, True), (50.1, True), (49.9, True), (49.9, True), (49.9, False)):
        trip_y = (0.1 * trip_y + 0.05 * y) / 0.15
        held = trip_y - 50.0 > 0.1 if not held else trip_y - 50.0 >= 0.02
        assert held == tripped                                          # the rule, by hand, on these readings
        out, law = controller.update(50.0, y), plain.update(50.0, y)
        lowered += 2.0 * 0.05 if tripped else 0.0
        assert out.integral == pytest.approx(law.integral - lowered, rel=1e-12)
        assert out.u == (0.0 if tripped else pytest.approx(min(max(law.u_raw - lowered, 0.0), 1.0), rel=1e-12))


@pytest.mark.parametrize("off", [Gains(trip=0.0, trip_filter=0.3, trip_ki=0.5, trip_exit=0.05), Gains(trip=1e6)])
def test_a_trip_that_is_off_or_never_fires_leaves_the_law_bit_for_bit(off):
    """
    Leave the law as it was, bit for bit, with the trip off or never reached.

    The shipped robust gains on noisy plants (disturbance test): the trip off (b = 0, its other settings whatever) or
    never reached gives the trajectories of the law without it, bit for bit.
    """
    experiment = load_experiment(CONFIG / "realistic_tdof_npid_disturbance.yaml")
    base = Gains(kp=0.18, ki=0.0086, kd=1.3, alpha=0.82, beta=0.001, n=0.49, sigma=8.95, tf=7.96, gap=0.05,
                 gap_filter=0.3, gap_ki=0.027)
    without = montecarlo.simulate_scenarios(experiment, base, "tdof_npid", np.arange(4))
    changed = {name: getattr(off, name) for name in ("trip", "trip_filter", "trip_ki", "trip_exit")}
    with_trip = montecarlo.simulate_scenarios(experiment, replace(base, **changed), "tdof_npid", np.arange(4))
    assert np.array_equal(without.u, with_trip.u) and np.array_equal(without.x, with_trip.x)


def test_a_tripping_loop_offline_is_the_controller_object_bit_for_bit():
    """
    Step the trip alike in the closed loop over lanes and in the Controller.

    The Controller is what the node runs: u alike, and the valve shut while the trip holds (it trips at the
    disturbance step).
    """
    experiment = load_experiment(CONFIG / "realistic_tdof_npid_disturbance.yaml")
    gains = Gains(kp=0.18, ki=0.0086, kd=0.8, alpha=0.82, n=0.49, sigma=8.95, tf=9.0, trip=0.09, trip_filter=0.06,
                  trip_ki=0.05, trip_exit=0.05)
    lane = montecarlo.simulate_scenarios(experiment, gains, "tdof_npid", np.arange(1))
    plants = scenario_draws(experiment.realism, experiment.reactor, experiment.initial_state, [0])
    controller = Controller("tdof_npid", gains, experiment.h)
    controller.track(float(start_rows(experiment, plants.plant)[0, START_OUTPUT]), 50.0, lane.y_measured[0, 0])
    replayed = np.array([controller.update(50.0, y).u for y in lane.y_measured[0]])
    assert np.array_equal(replayed, lane.u[0])
    assert np.count_nonzero(lane.u[0, :40] == 0.0) >= 5                  # tripped at the step: shut for samples
