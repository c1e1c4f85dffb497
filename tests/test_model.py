"""The reactor model: RK4 against scipy's solve_ivp, u0(T), parameter validation (lanes: test_lanes.py)."""
import numpy as np
import pytest
from scipy.integrate import solve_ivp

from reactor_sim.plant.model import ReactorParameters, derivatives, rate_constants, rk4_step, steady_input

pytestmark = pytest.mark.core


def rk4_trajectory(params, x0, u, d, h, steps):
    x = np.asarray(x0, dtype=float)
    out = [x]
    for _ in range(steps):
        x = rk4_step(x, u, d, h, params)
        out.append(x)
    return np.array(out)


@pytest.mark.parametrize("unit,x0,u,d", [
    ("kelvin", [1.0, 0.0, 90.0], 0.6, 0.0),   # reactions active: C_A falls, C_B rises
    ("kelvin", [1.0, 0.0, 25.0], 1.0, 0.5),
    ("celsius", [1.0, 0.0, 25.0], 0.3, 0.0),  # as in the thesis code
    ("celsius", [0.0, 0.0, 50.0], 0.0, 1.0),
])
def test_rk4_matches_solve_ivp_open_loop(unit, x0, u, d):
    params = ReactorParameters(arrhenius_unit=unit)
    h, steps = 0.05, 4000
    ours = rk4_trajectory(params, x0, u, d, h, steps)
    t = np.arange(steps + 1) * h
    reference = solve_ivp(lambda _t, x: derivatives(x, u, d, params), (0, t[-1]), x0, method="DOP853",
                          t_eval=t, rtol=1e-12, atol=1e-12)
    assert reference.success
    difference = np.abs(ours - reference.y.T)
    assert difference[:, 2].max() < 1e-8          # temperature, °C
    assert difference[:, :2].max() < 1e-10        # concentrations
    if unit == "kelvin" and x0[2] == 90.0:
        assert ours[-1, 0] < 0.9 * x0[0] and ours[-1, 1] > 0.05   # the reaction really ran


def test_celsius_arrhenius_barely_reacts_kelvin_does():
    k1_c, _ = rate_constants(50.0, ReactorParameters())
    k1_k, _ = rate_constants(50.0, ReactorParameters(arrhenius_unit="kelvin"))
    assert k1_c < 1e-20 and k1_k > 1e-4   # 1.6e-22 against 4.6e-4 per (kmol/m³)·s at 50 °C


def test_steady_input_holds_temperature():
    params = ReactorParameters()
    for temperature in (25.0, 50.0, 80.0):
        u0 = steady_input(temperature, params)
        assert derivatives([0.0, 0.0, temperature], u0, 0.0, params)[2] == pytest.approx(0.0, abs=1e-12)
    assert steady_input(50.0, params) == pytest.approx((5.495 - 4.3145) / (1.4962 + 0.0515 * 50))


def test_parameters_immutable_and_validated():
    params = ReactorParameters()
    assert params.gamma2 == 83.6   # appendix A code (Table 5.1 prints 86.6)
    with pytest.raises(Exception):
        params.a10 = 2.0
    with pytest.raises(ValueError, match="arrhenius_unit"):
        ReactorParameters(arrhenius_unit="fahrenheit")
    with pytest.raises(ValueError, match="alpha1"):
        ReactorParameters(alpha1=float("nan"))
