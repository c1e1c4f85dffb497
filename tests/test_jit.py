"""
reactor_sim.jit: the same source interpreted and compiled gives the same closed loop to the bit.

A process runs single-lane closed loops interpreted, without importing numba, until it has run
simulate.INTERPRETED_STEPS samples or something compiled; then every call runs machine code. The interpreted runs
are made in a new process (once compiled, a process stays compiled), the compiled ones here.
"""
from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from conftest import CONFIG
from reactor_control.loop.experiment import experiment_from_text, load_experiment
from reactor_control.loop.simulate import run_experiment

pytestmark = pytest.mark.core

ROOT = Path(__file__).resolve().parents[1]
#: the law of each controller type, a realistic plant (sensor noise, quantisation, delay, valve lag, rate limit,
#: deadband), a disturbance test and an exponential trajectory
CASES = ("pid_setpoint", "npid_disturbance", "tdof_npid_setpoint", "realistic_tdof_npid_disturbance",
         "exponential_trajectory_celsius")

INTERPRETED = """
import json, sys
import numpy as np
from reactor_control.loop import simulate
from reactor_control.loop.experiment import experiment_from_text
from reactor_sim import jit
simulate.INTERPRETED_STEPS = 10**9
out = {}
for path in json.loads(sys.argv[1]):
    result = simulate.run_experiment(experiment_from_text(open(path).read(), path))
    out[path] = [result.x.tolist(), result.u.tolist(), result.y.tolist()]
out["numba imported"] = "numba" in sys.modules
out["compiled"] = jit.is_compiled()
json.dump(out, sys.stdout)
"""


def interpreted_runs(paths: list[str]) -> dict:
    done = subprocess.run([sys.executable, "-c", INTERPRETED, json.dumps(paths)], cwd=ROOT, capture_output=True,
                          text=True, check=True)
    return json.loads(done.stdout)


def test_interpreted_closed_loops_equal_the_compiled_ones_to_the_bit_without_importing_numba():
    paths = [str(CONFIG / f"{name}.yaml") for name in CASES]
    interpreted = interpreted_runs(paths)
    assert interpreted["numba imported"] is False and interpreted["compiled"] is False
    for path in paths:
        compiled = run_experiment(load_experiment(path))
        x, u, y = (np.array(a) for a in interpreted[path])
        assert np.array_equal(x, compiled.x) and np.array_equal(u, compiled.u) and np.array_equal(y, compiled.y), path


def test_a_run_whose_interpreted_step_overflows_is_run_compiled_with_the_compiled_result(tmp_path):
    """
    A run into the Arrhenius band (math.exp overflows: OverflowError interpreted, inf compiled) is made again compiled.

    Its frozen lane and every sample equal the compiled run's: the lane freezes at t = 5.1 s as simulate reports.
    """
    text = (CONFIG / "pid_setpoint.yaml").read_text()
    text = text.replace("disturbance: {profile: constant, value: 0.0}",
                        "disturbance: {profile: constant, value: -10.0}")
    assert "value: -10.0" in text
    path = tmp_path / "into_the_band.yaml"
    path.write_text(text)
    interpreted = interpreted_runs([str(path)])
    assert interpreted["compiled"] is True
    compiled = run_experiment(experiment_from_text(text, str(path)))
    x, u, y = (np.array(a) for a in interpreted[str(path)])
    assert np.array_equal(x, compiled.x) and np.array_equal(u, compiled.u) and np.array_equal(y, compiled.y)
    frozen = y[int(round(5.1 / 0.05)):]
    assert np.all(frozen == frozen[0]) and 0.0 < frozen[0] < 0.1
