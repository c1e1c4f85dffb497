"""The PID / NPID / TDOF-NPID law against hand-computed steps; bumpless changes; validation (lanes: test_lanes.py)."""
import math
import re
from dataclasses import replace

import numpy as np
import pytest

from reactor_control.laws.controllers import Controller, Gains, gain_errors, nonlinear_gain

pytestmark = pytest.mark.core

H = 0.1


def make(controller_type, **gains):
    return Controller(controller_type, Gains(**{"kp": 2.0, "ki": 1.0, "kd": 0.5, "n": 10.0, **gains}), H)


def test_pid_hand_computed_steps():
    c = make("pid")
    c.reset(ys=1.0, y=0.0)
    out = c.update(1.0, 0.0)
    # e = 1: P = 2, I = 1·0.1·1 = 0.1, D = 0 (no kick at the first sample), u_raw = 2.1 -> u = 1
    assert ((out.proportional, out.integral, out.derivative, out.u_raw, out.u)
            == pytest.approx((2.0, 0.1, 0.0, 2.1, 1.0)))
    out = c.update(1.0, 0.5)
    # e = 0.5: P = 1, I = 0.15, D = (Tf·0 + Kd·(0.5 − 1))/(Tf + h) with Tf = 1/N = 0.1 -> −1.25
    assert (out.proportional, out.integral, out.derivative) == pytest.approx((1.0, 0.15, -1.25))
    assert out.u_raw == pytest.approx(-0.1) and out.u == 0.0
    out = c.update(1.0, 0.5)
    # D decays: 0.1·(−1.25)/0.2 = −0.625
    assert out.derivative == pytest.approx(-0.625) and out.integral == pytest.approx(0.2)


def test_time_constant_filter_form():
    c = Controller("pid", Gains(kp=2.0, ki=0.0, kd=0.5, n=10.0), H, derivative_filter="time_constant")
    c.reset(1.0, 0.0)
    c.update(1.0, 0.0)
    out = c.update(1.0, 0.5)
    tf = 0.5 / 2.0 / 10.0   # Td/N, eq. 4.1b
    assert out.derivative == pytest.approx(0.5 * -0.5 / (tf + H))


def test_npid_gaussian_integral():
    c = make("npid", sigma=1.0)
    c.reset(1.0, 0.0)
    out = c.update(1.0, 0.0)
    assert out.integral == pytest.approx(0.1 * math.exp(-0.5))        # eq. 4.5-4.6 with e = 1, σ = 1
    assert nonlinear_gain(3.0, np.inf) == 1.0


def test_tdof_npid_setpoint_weights():
    c = make("tdof_npid", alpha=0.2, beta=0.5, sigma=np.inf)
    c.reset(1.0, 0.0)
    out = c.update(1.0, 0.0)
    assert out.proportional == pytest.approx(2.0 * 0.8)                 # Kp·((1 − α)ys − y), eq. 4.10
    out = c.update(1.0, 0.5)
    assert out.proportional == pytest.approx(2.0 * 0.3)
    assert out.derivative == pytest.approx(0.5 * (0.0 - 0.5) / 0.2)     # D on (1 − β)ys − y
    pid = make("pid", alpha=0.2, beta=0.5)                              # weights ignored by PID
    pid.reset(1.0, 0.0)
    assert pid.update(1.0, 0.0).proportional == pytest.approx(2.0)


def test_integral_preset_is_the_thesis_start():
    c = make("pid")
    c.reset(ys=50.0, y=50.0, integral=0.29)
    assert c.update(50.0, 50.0).u == pytest.approx(0.29 + 0.0)


def test_gaussian_gain_does_not_overflow():
    """k(e) for |e| beyond 1e154, where e² overflows: 1 for σ = inf, exp(−(e/σ)²/2) when σ² overflows too."""
    assert nonlinear_gain(1e200, np.inf) == 1.0
    assert nonlinear_gain(1e200, 1e200) == pytest.approx(math.exp(-0.5), rel=1e-15)
    assert nonlinear_gain(1e200, 1.0) == 0.0
    assert nonlinear_gain(3.0, 2.0) == math.exp(-9.0 / 8.0)


def test_controller_is_one_loop():
    with pytest.raises(ValueError, match="one loop"):
        Controller("pid", Gains(kp=np.array([1.0, 2.0])), H)


def test_gain_and_type_change_is_bumpless():
    c = make("pid")
    c.reset(50.0, 40.0)
    for y in (40.0, 41.0, 42.5):
        before = c.update(50.0, y)
    c.configure(gains=replace(c.gains, kp=5.0, kd=0.1, alpha=0.3, beta=0.2, sigma=4.0), controller_type="tdof_npid")
    after = c.update(50.0, 42.5)
    # same measurement: the output moves only by the new integral increment, not by the new Kp
    assert abs(after.u_raw - before.u_raw) < 1.0 * H * 7.5 + 1e-9
    assert c.controller_type == "tdof_npid" and c.gains.kp == 5.0


def test_track_restarts_at_given_output():
    c = make("pid")
    c.track(0.4, ys=50.0, y=49.0)
    out = c.update(50.0, 49.0)
    assert out.u_raw == pytest.approx(0.4 + 1.0 * H * 1.0)


def test_clamping_anti_windup():
    plain, clamped = make("pid"), Controller("pid", Gains(kp=2.0, ki=1.0, kd=0.0), H, anti_windup="clamping")
    for c in (plain, clamped):
        c.reset(10.0, 0.0)
        for _ in range(20):
            out = c.update(10.0, 0.0)
    assert plain.last.integral == pytest.approx(20.0) and clamped.last.integral == 0.0
    assert out.u == 1.0


@pytest.mark.parametrize("gains,message", [
    (Gains(kp=-1.0), "kp must be finite and >= 0"),
    (Gains(ki=float("nan")), "ki must be finite"),
    (Gains(n=0.0), "n must be finite and > 0"),
    (Gains(sigma=0.0), "sigma must be > 0"),
    (Gains(alpha=1.5), "alpha must be in [0, 1]"),
])
def test_bad_gains_rejected_with_reason(gains, message):
    assert any(message in e for e in gain_errors(gains))
    with pytest.raises(ValueError, match=re.escape(message)):
        Controller("pid", gains, H)


def test_bad_type_and_options_rejected():
    with pytest.raises(ValueError, match="controller_type"):
        Controller("pi", Gains(), H)
    with pytest.raises(ValueError, match="derivative_filter"):
        Controller("pid", Gains(), H, derivative_filter="exact")
    with pytest.raises(ValueError, match="sample time"):
        Controller("pid", Gains(), 0.0)
    c = make("pid")
    with pytest.raises(ValueError, match="kp"):
        c.configure(gains=replace(c.gains, kp=-2.0))
    assert c.gains.kp == 2.0   # a rejected change keeps the previous configuration
