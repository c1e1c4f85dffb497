"""The thesis experiments through the real node graph (separate processes over Fast DDS) in lockstep give
the offline simulator's trajectory: max |ΔT| <= 1e-9 °C over all 4001 samples.

All six run at once, each in its own namespace on one domain: each matching its own offline run also
shows that the graphs do not talk across namespaces.
"""
from __future__ import annotations

import csv
import json
import sys
from pathlib import Path

import numpy as np
import pytest

from reactor_sim.tools.report import metrics_json
from reactor_sim.core.experiment import evaluate, load_experiment
from reactor_sim.core.simulate import run_experiment
from tests.rosgraph import NodeProcess, ros_env

pytestmark = pytest.mark.ros

ROOT = Path(__file__).resolve().parents[1]
EXPERIMENTS = [ROOT / "config" / f"{controller}_{test}.yaml" for controller in ("pid", "npid", "tdof_npid")
               for test in ("setpoint", "disturbance")]
DOMAIN_ID = 10
RUN_TIMEOUT_S = 240


def read_csv(path) -> dict:
    with open(path) as handle:
        rows = list(csv.DictReader(handle))
    return {key: np.array([float(row[key]) for row in rows]) for key in rows[0]}


@pytest.fixture(scope="module")
def graph_runs(tmp_path_factory):
    """reactor-sim run --csv of every thesis experiment, concurrently, in namespaces ns_<name>."""
    out = tmp_path_factory.mktemp("graph_runs")
    env = ros_env(DOMAIN_ID)
    runs = {}
    for path in EXPERIMENTS:
        name = path.stem
        command = [sys.executable, "-m", "reactor_sim.tools.cli", "run", str(path), "--mode", "lockstep", "--json",
                   "--namespace", f"ns_{name}", "--csv", str(out / f"{name}.csv")]
        runs[name] = NodeProcess.start(command, env)
    results = {}
    try:
        for name, process in runs.items():
            code = process.wait(timeout=RUN_TIMEOUT_S)
            results[name] = (code, process.output())
    finally:
        for process in runs.values():
            process.kill_group()
    return out, results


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
