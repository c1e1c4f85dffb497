"""The yield experiments (issue 13) through the real node graph in lockstep: one batch hour each, equal to the
offline run, and the product they make.

- config/optimal_trajectory_kelvin.yaml: the TDOF-NPID tracking the jacket optimum of `reactor-sim optimize`
  (C_B(t_f) >= 0.605; the thesis trajectory gives 0.594).

All run at once, each in its own namespace.
"""
from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

from reactor_sim.core.experiment import load_experiment
from reactor_sim.core.simulate import run_experiment
from tests.rosgraph import NodeProcess, ros_env
from tests.test_graph_lockstep import read_csv

ROOT = Path(__file__).resolve().parents[1]
OPTIMAL = ROOT / "config" / "optimal_trajectory_kelvin.yaml"
EXPERIMENTS = [OPTIMAL]
DOMAIN_ID = 150
RUN_TIMEOUT_S = 900


@pytest.fixture(scope="module")
def graph_runs(tmp_path_factory):
    out = tmp_path_factory.mktemp("yield_runs")
    env = ros_env(DOMAIN_ID)
    runs = {}
    for path in EXPERIMENTS:
        command = [sys.executable, "-m", "reactor_sim.tools.cli", "run", str(path), "--mode", "lockstep", "--json",
                   "--namespace", f"ns_{path.stem}", "--csv", str(out / f"{path.stem}.csv")]
        runs[path.stem] = NodeProcess.start(command, env)
    results = {}
    try:
        for name, process in runs.items():
            code = process.wait(timeout=RUN_TIMEOUT_S)
            results[name] = (code, process.output())
    finally:
        for process in runs.values():
            process.kill_group()
    return out, results


def graph_run(graph_runs, path) -> dict:
    out, results = graph_runs
    code, output = results[path.stem]
    assert code == 0, output
    return read_csv(out / f"{path.stem}.csv")


def test_optimal_trajectory_tracked_by_the_tdof_npid_through_the_graph_equals_offline(graph_runs):
    graph = graph_run(graph_runs, OPTIMAL)
    offline = run_experiment(load_experiment(OPTIMAL))
    assert len(graph["T"]) == len(offline.t) == 72001
    assert np.max(np.abs(graph["T"] - offline.y)) <= 1e-9
    assert np.max(np.abs(graph["u"] - offline.u)) <= 1e-9
    assert np.max(np.abs(graph["C_B"] - offline.x[:, 1])) <= 1e-12
    assert graph["C_B"][-1] >= 0.605
    assert offline.x[-1, 1] >= 0.605
