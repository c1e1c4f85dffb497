"""
Relay autotuning on the model.

Ku = 4d/(πa), Pu from the limit cycle, the sampling limit of the ideal relay, the hysteresis dependence, and the
Tyreus-Luyben rules with their factors.
"""
import numpy as np
import pytest

from reactor_control.laws.relay import RelayError, rule_description, tyreus_luyben
from reactor_control.tuning.relay import RelaySettings, relay_test
from reactor_sim.plant.model import ReactorParameters, steady_input

pytestmark = pytest.mark.core


def test_ideal_relay_oscillates_at_the_sampling_limit():
    for amplitude in (0.1, 0.2):
        result = relay_test(settings=RelaySettings(hysteresis=0.0, amplitude=amplitude))
        assert result.pu == pytest.approx(2 * 0.05)
        # the relay switches at every sample; the output swings by what one step of held input moves it
        switches = np.count_nonzero(np.diff(result.u[-200:]))
        assert switches == 199
        assert result.ku == pytest.approx(4 * amplitude / (np.pi * result.output_amplitude))


def test_limit_cycle_measures_the_relay_not_the_plant():
    results = [relay_test(settings=RelaySettings(hysteresis=eps, amplitude=0.1)) for eps in (0.05, 0.1, 0.2)]
    periods = [r.pu for r in results]
    gains = [r.ku for r in results]
    assert periods == sorted(periods) and periods[-1] > 3 * periods[0]
    assert gains == sorted(gains, reverse=True)
    for result in results:
        assert result.output_amplitude >= result.hysteresis        # a ≈ ε plus one step's overshoot
        assert result.pu == pytest.approx(round(result.pu / 0.05) * 0.05)   # whole samples
        assert result.cycles >= 10


def test_relay_output_stays_on_bias_plus_minus_d():
    result = relay_test(settings=RelaySettings(hysteresis=0.05, amplitude=0.2))
    bias = float(steady_input(50.0, ReactorParameters()))
    assert result.bias == pytest.approx(bias)
    assert set(np.round(result.u, 12)) == {round(bias - 0.2, 12), round(bias + 0.2, 12)}
    y = result.y[len(result.y) // 2:]
    assert abs(0.5 * (y.max() + y.min()) - 50.0) < 0.05          # the cycle is centred on the setpoint


def test_bad_relay_settings_are_rejected():
    with pytest.raises(RelayError, match="within \\[0, 1\\]"):
        relay_test(settings=RelaySettings(amplitude=0.5))
    with pytest.raises(RelayError, match="hysteresis"):
        relay_test(settings=RelaySettings(hysteresis=-0.1))
    with pytest.raises(RelayError, match="no sustained limit cycle"):
        relay_test(settings=RelaySettings(hysteresis=0.2, duration=2.0))


def test_tyreus_luyben_rules_name_their_factors():
    thesis = tyreus_luyben(5.66, 0.25, "thesis")       # eq. 5.3 with the thesis' Ku, Pu: Table 5.3's PID row
    assert thesis["kp"] == pytest.approx(1.7684, abs=5e-4)
    assert thesis["ki"] == pytest.approx(3.2153, abs=2e-3)
    assert thesis["kd"] == pytest.approx(0.0702, abs=1e-4)
    pid = tyreus_luyben(5.66, 0.25, "pid")
    assert pid["kp"] == pytest.approx(5.66 / 2.2) and pid["ki"] == pytest.approx(5.66 / 2.2 / 0.55)
    assert pid["kd"] == pytest.approx(5.66 / 2.2 * 0.25 / 6.3)
    pi = tyreus_luyben(5.66, 0.25, "pi")
    assert pi == {"kp": pytest.approx(5.66 / 3.2), "ki": pytest.approx(5.66 / 3.2 / 0.55), "kd": 0.0}
    assert rule_description("thesis") == "Kp = Ku/3.2, Ti = 2.2·Pu, Td = Pu/6.3"
    assert rule_description("pi").endswith("no derivative")
    with pytest.raises(ValueError, match="rule must be one of"):
        tyreus_luyben(1.0, 1.0, "ziegler")
    with pytest.raises(ValueError, match="Ku and Pu"):
        tyreus_luyben(0.0, 1.0)
