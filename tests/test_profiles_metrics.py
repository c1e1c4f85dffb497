"""Profiles as pure functions of time, and the thesis metrics (with undefined values said so)."""
import math

import numpy as np
import pytest

from reactor_sim.plant import metrics
from reactor_sim.plant.profiles import (DISTURBANCE_PROFILES, SETPOINT_PROFILES, Exponential, Noise, ProfileError,
                                        profile_from_spec, spec_of)

pytestmark = pytest.mark.core


def test_setpoint_profiles():
    step = profile_from_spec({"profile": "step", "initial": 25, "final": 50, "time": 10}, SETPOINT_PROFILES)
    assert step(9.99) == 25.0 and step(10.0) == 50.0
    np.testing.assert_array_equal(step(np.array([0.0, 10.0, 20.0])), [25.0, 50.0, 50.0])
    schedule = profile_from_spec({"profile": "schedule", "initial": 25, "steps": [[5, 40], [10, 30]]},
                                 SETPOINT_PROFILES)
    assert [schedule(t) for t in (0, 5, 7, 10, 99)] == [25, 40, 40, 30, 30]
    trajectory = Exponential()
    assert trajectory(0.0) == 125.0 and trajectory(3600.0) == pytest.approx(54.0 + 71.0 * math.exp(-90))  # eq. 3.20
    assert spec_of(schedule)["steps"] == [[5.0, 40.0], [10.0, 30.0]]


def test_disturbance_profiles():
    pulse = profile_from_spec({"profile": "pulse", "amplitude": 2, "start": 1, "width": 0.5}, DISTURBANCE_PROFILES)
    assert [pulse(t) for t in (0.9, 1.0, 1.49, 1.5)] == [0, 2, 2, 0]
    ramp = profile_from_spec({"profile": "ramp", "slope": 0.5, "start": 2, "final": 1}, DISTURBANCE_PROFILES)
    assert [ramp(t) for t in (0, 3, 10)] == [0, 0.5, 1.0]
    sine = profile_from_spec({"profile": "sine", "amplitude": 1, "period": 4}, DISTURBANCE_PROFILES)
    assert sine(1.0) == pytest.approx(1.0)
    noise = Noise(std=1.0, seed=7, interval=0.1)
    t = np.arange(0, 10, 0.05)
    np.testing.assert_array_equal(noise(t), Noise(std=1.0, seed=7, interval=0.1)(t))   # pure function of (seed, t)
    assert noise(0.05) == noise(0.0) and noise(0.1) != noise(0.0)                     # held over the interval
    assert abs(np.mean(noise(np.arange(0, 1000, 0.1)))) < 0.1


@pytest.mark.parametrize("spec,message", [
    ({"profile": "square"}, "unknown profile 'square'"),
    ({"profile": "step", "final": "hot"}, "setpoint.final: expected a number"),
    ({"profile": "step", "heigth": 3}, "setpoint.heigth: unknown key"),
    ({"profile": "step", "final": float("nan")}, "expected a finite number"),
    ({"profile": "schedule", "steps": [[5, 1], [5, 2]]}, "increase strictly"),
    ({"profile": "schedule", "steps": [5, 1]}, "list of \\[time, value\\] pairs"),
])
def test_bad_profile_specs(spec, message):
    with pytest.raises(ProfileError, match=message):
        profile_from_spec(spec, SETPOINT_PROFILES, "setpoint")


def test_step_metrics_on_a_known_response():
    t = np.arange(0, 10.01, 0.01)
    y = 1.0 - np.exp(-t) * np.cos(3 * t)        # overshooting step response to 1
    m = metrics.setpoint_metrics(t, np.ones_like(t), y)
    assert m["Mp"] == pytest.approx(100 * (y.max() - 1.0))
    outside = np.abs(y - 1.0) > 0.02
    assert m["ts"] == pytest.approx(t[np.nonzero(outside)[0][-1] + 1])
    assert m["IAE"] == pytest.approx(np.trapezoid(np.abs(1 - y), t))
    assert metrics.settling_time(t, y, 0.0, 1.0, base="step") == m["ts"]   # step = final value here


def test_iae_is_the_appendix_trapezoid():
    h = 0.05
    e = np.random.default_rng(1).normal(size=4001)
    t = np.arange(4001) * h
    appendix = 0.5 * h * (abs(e[0]) + 2 * np.sum(np.abs(e[1:-1])) + abs(e[-1]))
    assert metrics.iae(t, e, np.zeros_like(e)) == pytest.approx(appendix, rel=1e-12)
    u = np.full(4001, 0.5)
    assert metrics.iaeu(t, e, 0 * e, u, 0.3, w=2.0) == pytest.approx(appendix + 2 * 0.2 * 200.0, rel=1e-12)


@pytest.mark.parametrize("samples", [1, 2, 9, 129, 137, 258, 4001, 20001])
def test_trapezoid_is_numpys_expression_to_the_bit(samples):
    rng = np.random.default_rng(samples)
    t = np.cumsum(rng.random(samples))
    values = np.abs(rng.normal(0.0, 10.0, (3, 4, samples)))
    numpy_trapezoid = np.sum(0.5 * np.diff(t) * (values[..., 1:] + values[..., :-1]), axis=-1)
    np.testing.assert_array_equal(metrics.trapezoid(values, t), numpy_trapezoid)
    assert metrics.trapezoid(values[1, 2], t) == numpy_trapezoid[1, 2]
    with pytest.raises(ValueError, match="one time per sample"):
        metrics.trapezoid(values, t[:-1])


def test_never_settling_is_undefined_not_a_number():
    t = np.arange(0, 10, 0.1)
    y = 1.0 + 0.5 * np.sin(t)
    m = metrics.setpoint_metrics(t, np.ones_like(t), y)
    assert m["ts"] is None and "never settles" in m["undefined"]["ts"]
    d = metrics.disturbance_metrics(t, np.ones_like(t), y)
    assert d["t_rcy"] is None and "never recovers" in d["undefined"]["t_rcy"]


def test_disturbance_metrics():
    t = np.arange(0, 20, 0.05)
    y = 50 + 0.1 * t * np.exp(-t)
    m = metrics.disturbance_metrics(t, np.full_like(t, 50.0), y)
    assert m["M_peak"] == pytest.approx(0.1 * np.exp(-1), rel=1e-3)
    assert 0.1 * m["t_rcy"] * np.exp(-m["t_rcy"]) == pytest.approx(0.02 * m["M_peak"], rel=0.05)


def test_batched_metrics():
    t = np.arange(0, 10.01, 0.01)
    y = np.stack([1 - np.exp(-t), 1 - np.exp(-2 * t)])
    ts = metrics.settling_time(t, y, 0.0, 1.0)
    assert ts[0] == pytest.approx(-np.log(0.02), abs=0.011) and ts[1] == pytest.approx(-np.log(0.02) / 2, abs=0.011)
