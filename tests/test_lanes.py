"""
The compiled closed loop over lanes (reactor_control.loop.simulate.closed_loop_lanes) against the one-loop API.

Lanes that differ in gains, law options, model constants, initial state, integral preset and profile
samples each give, to the bit, what the Controller object and rk4_step give stepped one sample at a
time from Python; numba's compile cache goes where the user can write.
"""
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from reactor_control.laws.controllers import Controller, Gains, law_rows
from reactor_control.loop.experiment import load_experiment
from reactor_sim.plant.model import ReactorParameters, rk4_step
from reactor_control.loop.simulate import lane_outputs, run_experiment, run_lanes

pytestmark = pytest.mark.core

ROOT = Path(__file__).resolve().parents[1]
H = 0.05
STEPS = 400


def stepped(params, x0, controller, integral, ys, d, steps=STEPS):
    """Return the loop one sample at a time through the Python-facing API."""
    x = np.asarray(x0, dtype=float)
    controller.reset(ys[0], x[2], integral=integral)
    xs, us = [], []
    for k in range(steps + 1):
        xs.append(x)
        us.append(controller.update(ys[k], x[2]).u)
        if k < steps:
            x = rk4_step(x, us[-1], d[k], H, params)
    return np.array(xs), np.array(us)


def test_lanes_differing_in_everything_equal_single_loops():
    rng = np.random.default_rng(7)
    lanes = 6
    types = ["pid", "npid", "tdof_npid", "tdof_npid", "npid", "pid"]
    options = [("coefficient", "none"), ("time_constant", "clamping"), ("coefficient", "clamping"),
               ("time_constant", "none"), ("coefficient", "none"), ("coefficient", "clamping")]
    params = [ReactorParameters(arrhenius_unit=unit, beta1=1.4962 * scale, alpha2=-0.1099 * scale)
              for unit, scale in zip(["kelvin", "celsius"] * 3, rng.uniform(0.8, 1.2, lanes))]
    x0 = np.column_stack([rng.uniform(0, 1, lanes), rng.uniform(0, 0.2, lanes), rng.uniform(20, 90, lanes)])
    integral = rng.uniform(0, 0.5, lanes)
    t = np.arange(STEPS + 1) * H
    ys = 50.0 + rng.uniform(-20, 20, (lanes, 1)) * (t >= 2.0)
    d = rng.normal(0, 0.5, (lanes, STEPS + 1))
    controllers, rows = [], []
    for i in range(lanes):
        gains = Gains(kp=rng.uniform(0.5, 5), ki=rng.uniform(0, 5), kd=rng.uniform(0, 1), alpha=rng.uniform(0, 1),
                      beta=rng.uniform(0, 1), n=rng.uniform(5, 20), sigma=rng.uniform(0.5, 10))
        filter_form, anti_windup = options[i]
        controllers.append(Controller(types[i], gains, H, derivative_filter=filter_form, anti_windup=anti_windup))
        rows.append(law_rows(types[i], gains, H, filter_form, anti_windup)[0])
    x, u, u_raw, diverged = run_lanes(np.array([p.row for p in params]), np.array(rows), x0, integral, ys, d, H)
    assert x.shape == (lanes, STEPS + 1, 3) and u.shape == u_raw.shape == (lanes, STEPS + 1)
    assert not diverged.any()
    for i in range(lanes):
        xs, us = stepped(params[i], x0[i], controllers[i], integral[i], ys[i], d[i])
        np.testing.assert_array_equal(x[i], xs)
        np.testing.assert_array_equal(u[i], us)


def test_shared_rows_broadcast_over_lanes():
    experiment = load_experiment(ROOT / "config" / "tdof_npid_setpoint.yaml")
    kp = np.array([0.5, 1.1, 3.0])
    batch = run_experiment(experiment, gains=Gains(**{**experiment.gains.as_dict(), "kp": kp}))
    assert batch.x.shape == (3, 4001, 3) and batch.diverged.shape == (3,)
    for i, value in enumerate(kp):
        single = run_experiment(experiment, gains=Gains(**{**experiment.gains.as_dict(), "kp": float(value)}))
        np.testing.assert_array_equal(batch.x[i], single.x)
        np.testing.assert_array_equal(batch.u_raw[i], single.u_raw)
    with pytest.raises(ValueError, match="lanes"):
        run_lanes(ReactorParameters().row, np.zeros((2, 9)), np.zeros((3, 3)), 0.0, [50.0, 50.0], [0.0, 0.0], H)


def test_one_lane_compiled_runs_the_serial_kernel_and_never_touches_the_parallel_one():
    code = ("from reactor_control.loop import simulate; from reactor_control.loop.experiment import load_experiment; "
            "simulate.INTERPRETED_STEPS = 0; simulate.run_experiment(load_experiment('config/pid_setpoint.yaml')); "
            "print(len(simulate.closed_loop_lanes_serial.signatures), len(simulate.closed_loop_lanes.signatures))")
    out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, check=True)
    assert out.stdout.split() == ["1", "0"]


def test_outputs_are_reused_when_given():
    experiment = load_experiment(ROOT / "config" / "tdof_npid_setpoint.yaml")
    kp = np.array([0.5, 1.1, 3.0])
    gains = Gains(**{**experiment.gains.as_dict(), "kp": kp})
    outputs = lane_outputs(3, 4001)
    reused = run_experiment(experiment, gains=gains, outputs=outputs)
    assert reused.x is outputs[0] and reused.u is outputs[1]
    fresh = run_experiment(experiment, gains=gains)
    np.testing.assert_array_equal(reused.x, fresh.x)
    np.testing.assert_array_equal(reused.u_raw, fresh.u_raw)
    with pytest.raises(ValueError, match=r"lane_outputs\(3, 4001\)"):
        run_experiment(experiment, gains=gains, outputs=lane_outputs(2, 4001))


def test_divergence_freezes_the_lane_and_flags_it():
    rows = law_rows("pid", Gains(kp=1.0), H)
    x, u, _, diverged = run_lanes(ReactorParameters().row, rows, [[0.0, 0.0, 25.0], [0.0, 0.0, 25.0]], 0.0,
                                  np.full(101, 50.0), np.array([np.zeros(101), np.full(101, 1e9)]), H, 1e3)
    assert diverged.tolist() == [False, True]
    frozen = x[1, :, 2]
    assert np.all(np.abs(frozen) <= 1e3) and frozen[-1] == frozen[1] and np.all(np.isfinite(u[1]))


def test_numba_cache_goes_to_the_user_cache_directory(tmp_path):
    env = {k: v for k, v in os.environ.items() if k != "NUMBA_CACHE_DIR"}
    code = ("import numba; from reactor_sim import jit; from reactor_control.laws.controllers import nonlinear_gain; "
            "jit.compiled(nonlinear_gain)(1.0, 2.0); print(numba.config.CACHE_DIR)")
    out = subprocess.run([sys.executable, "-c", code], env={**env, "XDG_CACHE_HOME": str(tmp_path)}, cwd=ROOT,
                         capture_output=True, text=True, check=True).stdout.split()[-1]
    assert out == str(tmp_path / "reactor_sim" / "numba")
    assert list((tmp_path / "reactor_sim" / "numba").rglob("*.nbi"))      # numba's cache index, written there
    readonly = tmp_path / "readonly"
    readonly.mkdir(mode=0o500)
    out = subprocess.run([sys.executable, "-c", "import reactor_sim.jit as j; print(j.CACHE_DIR)"],
                         env={**env, "XDG_CACHE_HOME": str(readonly / "cache")}, cwd=ROOT, capture_output=True,
                         text=True, check=True).stdout.split()[-1]
    if os.geteuid() != 0:      # root writes anywhere
        assert out.startswith(os.path.join(__import__("tempfile").gettempdir(), "reactor_sim-numba-"))
