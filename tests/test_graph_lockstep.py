"""
The thesis experiments through the real node graph in lockstep give the offline simulator's trajectory.

The graph is separate processes over Fast DDS; max |ΔT| <= 1e-9 °C over all 4001 samples.

All six run at once, each in its own namespace on one domain: each matching its own offline run also
shows that the graphs do not talk across namespaces.
"""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from reactor_sim.tools.report import metrics_json
from reactor_control.loop.experiment import evaluate, load_experiment
from reactor_control.loop.simulate import run_experiment
from tests.rosgraph import read_csv, ros_env, run_experiments_through_the_graph

pytestmark = pytest.mark.ros

ROOT = Path(__file__).resolve().parents[1]
EXPERIMENTS = [ROOT / "config" / f"{controller}_{test}.yaml" for controller in ("pid", "npid", "tdof_npid")
               for test in ("setpoint", "disturbance")]
DOMAIN_ID = 10
RUN_TIMEOUT_S = 600  # six 4000-step runs at once; ~50 s on an idle 2-core machine, over 240 s under load 15


@pytest.fixture(scope="module")
def graph_runs(tmp_path_factory):
    """reactor-sim run --csv of every thesis experiment, concurrently, in namespaces ns_<name>."""
    out = tmp_path_factory.mktemp("graph_runs")
    return out, run_experiments_through_the_graph(EXPERIMENTS, out, ros_env(DOMAIN_ID), RUN_TIMEOUT_S)


def test_the_thesis_experiments_have_4000_steps():
    assert all(load_experiment(p).steps == 4000 for p in EXPERIMENTS)


@pytest.mark.parametrize("path", EXPERIMENTS, ids=lambda p: p.stem)
def test_lockstep_graph_equals_offline_simulator(graph_runs, path):
    out, results = graph_runs
    code, output = results[path.stem]
    assert code == 0, output
    graph = read_csv(out / f"{path.stem}.csv")
    offline = run_experiment(load_experiment(path))
    assert len(graph["T"]) == len(offline.t) == 4001
    assert np.all(np.isfinite(graph["T"])) and np.all(np.isfinite(graph["u"]))
    assert np.max(np.abs(graph["T"] - offline.y)) <= 1e-9
    assert np.max(np.abs(graph["u"] - offline.u)) <= 1e-9
    assert np.max(np.abs(graph["ys"] - offline.ys)) == 0.0
    assert np.max(np.abs(graph["C_A"] - offline.x[:, 0])) <= 1e-12
    assert np.max(np.abs(graph["d"] - offline.d)) == 0.0
    assert np.max(np.abs(graph["u_raw"] - offline.u_raw)) <= 1e-9     # controller_state's u_raw, not its u


@pytest.mark.parametrize("path", EXPERIMENTS, ids=lambda p: p.stem)
def test_run_prints_the_metrics_of_simulate(graph_runs, path):
    """`run --json` prints the metrics `simulate --json` prints (same experiment, same trajectory)."""
    _, results = graph_runs
    code, output = results[path.stem]
    assert code == 0, output
    graph = json.loads(output.strip().splitlines()[-1])
    experiment = load_experiment(path)
    offline = run_experiment(experiment)
    expected = metrics_json(experiment, evaluate(experiment, offline.t, offline.ys, offline.y, offline.u), "simulate")
    assert graph["metrics"].keys() == expected["metrics"].keys()
    for key, value in expected["metrics"].items():
        assert graph["metrics"][key] == pytest.approx(value, rel=1e-9, abs=1e-12), key
    assert graph["undefined"] == expected["undefined"]
    assert graph["source"] == "ROS graph, lockstep"
