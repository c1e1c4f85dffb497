"""
Each rule once (issue 22): the plant's sample, the sample grid and the checks of a setting.

The plant's sample is read → delay, valve → RK4. Each rule is shared by every caller, and the callers' results
equal the rule's.
"""
import math

import numpy as np
import pytest
import yaml

from conftest import CONFIG
from reactor_control.laws.cascade import CascadeSettings, ProductTrim
from reactor_control.laws.nmpc import NMPCSettings
from reactor_sim.checks import SettingError, mapping, number, problem
from reactor_control.loop.experiment import ExperimentError, experiment_from_dict, load_experiment
from reactor_sim.plant.instruments import (DelayLine, actuate_lane, delay_ring, measure_lane, plant_step_lane,
                                           positioner_lane, reading_lane)
from reactor_sim.plant.model import ReactorParameters
from reactor_sim.plant.realism import setting_error
from reactor_sim.sample_grid import (is_whole_samples, sample_count, sample_of_stamp, sample_stamp_ns,
                                     sample_times, whole_samples)
from reactor_control.loop.sampled_plant import SampledPlant
from reactor_control.loop.simulate import run_experiment

pytestmark = pytest.mark.core

MINIMAL = {"name": "x", "h": 0.05, "duration": 1.0}


@pytest.mark.parametrize("delay", [0, 1, 2, 5])
def test_measure_lane_gives_the_reading_taken_delay_samples_ago(delay):
    rng = np.random.default_rng(delay)
    temperatures, draws = 50.0 + rng.standard_normal(40), rng.standard_normal(40)
    readings = [reading_lane(t, z, 0.05, 0.01) for t, z in zip(temperatures, draws)]
    ring, slot, seen = delay_ring(delay, readings[0]), 0, []
    for t, z in zip(temperatures, draws):
        y, slot = measure_lane(ring, slot, t, z, 0.05, 0.01)
        seen.append(y)
    assert seen == [readings[max(k - delay, 0)] for k in range(40)]
    line = DelayLine(delay, readings[0])
    assert [line.push(r) for r in readings] == seen


def test_actuate_lane_is_the_positioner_then_the_plant_step_and_h_zero_steps_nothing():
    row = ReactorParameters().row
    target = positioner_lane(0.3, 0.8, 0.04)
    assert actuate_lane(row, 0.1, 0.2, 48.0, 0.3, 0.3, 0.8, 0.5, 0.04, 0.5, 2.0, 0.05) == (
        *plant_step_lane(row, 0.1, 0.2, 48.0, 0.3, target, 0.5, 2.0, 0.5, 0.05), target)
    assert actuate_lane(row, 0.1, 0.2, 48.0, 0.3, 0.3, 0.8, 0.5, 0.04, 0.5, 2.0, 0.0) == (0.1, 0.2, 48.0, 0.3, target)


def test_the_sampled_plant_under_the_lanes_commands_gives_the_lanes_trajectory_bit_for_bit():
    """
    Run the same sequence in the kernel and in SampledPlant.

    Fed the kernel's u_k and d_k, the sampled plant reads the kernel's y_k and reaches its x_k and valve positions
    exactly (noise, delay 3, lag, rate limit, deadband).
    """
    spec = yaml.safe_load((CONFIG / "tdof_npid_setpoint.yaml").read_text())
    spec["realism"] = {"seed": 4, "sensor": {"noise_std": 0.05, "quantization": 0.01, "delay": 3},
                       "actuator": {"lag": 0.5, "rate_limit": 0.4, "deadband": 0.02}}
    experiment = experiment_from_dict(spec, source="e.yaml")
    result = run_experiment(experiment)
    plant = SampledPlant(experiment)
    readings, states, valves = [], [plant.x.copy()], [plant.valve]
    for k in range(len(result.t) - 1):
        readings.append(plant.reading())
        states.append(plant.step(result.u[k], result.d[k]).copy())
        valves.append(plant.valve)
    assert np.array_equal(np.array(readings), result.y_measured[:-1])
    assert np.array_equal(np.array(states), result.x)
    assert np.array_equal(np.array(valves[1:]), result.valve[1:])


def test_the_sample_grid_rule_and_its_users_agree():
    assert is_whole_samples(0.3, 0.1) and 0.3 / 0.1 != 3 and whole_samples(0.3, 0.1, "period") == 3
    assert not is_whole_samples(0.07, 0.05)
    with pytest.raises(ValueError, match=r"^analyser_delay: expected a whole number of samples h = 0.05, got 0.07$"):
        whole_samples(0.07, 0.05, "analyser_delay")
    assert sample_count(200.0, 0.05) == 4000 and len(sample_times(0.05, 200.0)) == 4001
    assert sample_times(0.05, 200.0)[-1] == 4000 * 0.05
    assert load_experiment(CONFIG / "pid_setpoint.yaml").steps == sample_count(200.0, 0.05)
    stamp = sample_stamp_ns(7, 0.05)
    assert stamp == 350_000_000 and sample_of_stamp(stamp, 0.05) == 7 and sample_of_stamp(stamp + 1, 0.05) is None
    with pytest.raises(ValueError, match="^analyser_period: expected a whole number of samples h = 0.05, got 0.07$"):
        ProductTrim(CascadeSettings(((0.0, 0.1),), analyser_period=0.07), 0.05)
    with pytest.raises(ExperimentError, match=r"^e.yaml: duration: expected a whole number of samples h = 0.05"):
        experiment_from_dict(dict(MINIMAL, duration=1.01), source="e.yaml")


def test_one_error_type_and_one_message_form():
    assert problem("realism.sensor.delay", "an integer >= 0", 1.5) == \
        "realism.sensor.delay: expected an integer >= 0, got 1.5"
    assert problem("a", "b", "x" * 100) == f"a: expected b, got {repr('x' * 100)[:60]}... (102 characters)"
    with pytest.raises(SettingError, match=r"^gain: expected a finite number >= 0, got -1$"):
        CascadeSettings(((0.0, 0.1),), gain=-1)
    with pytest.raises(SettingError, match=r"^safe_u: expected a number in \[0, 1\], got 1.5$"):
        NMPCSettings(safe_u=1.5)
    assert number(3, "k", "a number > 0", low=0.0, above=True) == 3.0
    for bad in (0, True, "3", math.nan, math.inf, 10 ** 400):
        with pytest.raises(SettingError, match=r"^k: expected a number > 0, got "):
            number(bad, "k", "a number > 0", low=0.0, above=True)
    with pytest.raises(SettingError, match=r"^realism.sensor.1: expected a key that is a string, got int 1$"):
        mapping({1: 2}, "realism.sensor", {"delay"})
    assert issubclass(ExperimentError, SettingError)
    assert setting_error("noise_std", -1.0) == "expected a non-negative number, got -1.0"


@pytest.mark.parametrize("section, message", [
    ({"realism": {"sensor": {"noise_std": 10 ** 400}}},
     "realism.sensor.noise_std: expected a non-negative finite number, got 1000"),
    ({"cascade": {"product_reference": [[0, 0.1]], "gain": 10 ** 400}},
     "cascade.gain: expected a finite number >= 0, got 1000"),
    ({"nmpc": {"period": 10 ** 400}}, "nmpc.period: expected a finite number > 0, got 1000"),
    ({"realism": {"actuator": {"lag": 10 ** 400}}}, "realism.actuator.lag: expected a non-negative finite number"),
])
def test_an_integer_beyond_the_float_range_is_refused_in_one_line_in_every_section(section, message):
    """
    Refuse a YAML integer beyond the float range in one line.

    realism, cascade and nmpc took such an integer to float() and died with OverflowError; every section now reads
    numbers by the one rule (checks.as_float: no number).
    """
    with pytest.raises(ExperimentError) as error:
        experiment_from_dict(dict(MINIMAL, **section), source="e.yaml")
    assert str(error.value).startswith(f"e.yaml: {message}") and "\n" not in str(error.value)
