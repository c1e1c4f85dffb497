"""The yield experiments (issue 13) through the real node graph in lockstep: one batch hour each, equal to the
offline run, and the product they make.

- config/optimal_trajectory_kelvin.yaml: the TDOF-NPID tracking the jacket optimum of `reactor-sim optimize`
  (C_B(t_f) >= 0.605; the thesis trajectory gives 0.594);
- config/cascade_kelvin.yaml: the cascade node's outer loop on C_B around the same TDOF-NPID (within 0.5 % of
  the jacket-limited optimum 0.608454);
- config/nmpc_kelvin.yaml: the yield NMPC in the controller's place (within 0.5 % of the optimum, no fallback);
- the same cascade for 120 s with a delayed (10 s), noisy (std 0.01) analyser every 5 s: the analyser's path
  through the graph equals offline too.

All run at once, each in its own namespace.
"""
from __future__ import annotations

import sys
from pathlib import Path

import yaml

import numpy as np
import pytest

from reactor_sim.core.experiment import load_experiment
from reactor_sim.core.cascade_simulation import run_cascade
from reactor_sim.core.nmpc_simulation import run_nmpc
from reactor_sim.core.simulate import run_experiment
from tests.rosgraph import NodeProcess, ros_env
from tests.test_graph_lockstep import read_csv

pytestmark = pytest.mark.ros

ROOT = Path(__file__).resolve().parents[1]
OPTIMAL = ROOT / "config" / "optimal_trajectory_kelvin.yaml"
CASCADE = ROOT / "config" / "cascade_kelvin.yaml"
NMPC = ROOT / "config" / "nmpc_kelvin.yaml"
#: C_B(t_f) of the jacket-limited optimum (reactor-sim optimize, 360 intervals; plant RK4 the same)
JACKET_OPTIMUM = 0.608454
DOMAIN_ID = 150
RUN_TIMEOUT_S = 900


@pytest.fixture(scope="module")
def graph_runs(tmp_path_factory):
    out = tmp_path_factory.mktemp("yield_runs")
    env = ros_env(DOMAIN_ID)
    runs = {}
    for path in (OPTIMAL, CASCADE, NMPC, analyser_variant(out)):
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


def analyser_variant(out: Path) -> Path:
    """config/cascade_kelvin.yaml for 120 s with a delayed, noisy analyser every 5 s."""
    data = yaml.safe_load(CASCADE.read_text())
    data.update(name="cascade_analyser", duration=120.0)
    data["cascade"].update(analyser_period=5.0, analyser_delay=10.0, analyser_noise=0.01, seed=3)
    data["graph"]["namespace"] = "cascade_analyser"
    path = out / "cascade_analyser.yaml"
    path.write_text(yaml.safe_dump(data))
    return path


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
    assert_same_product(graph, offline)
    assert offline.x[-1, 1] >= 0.605


def assert_same_product(graph, offline):
    """C_B of the graph equals offline on every sample the runner's monitor received. (The monitor waits 3 s
    for `concentrations` once T, ys and u are complete; on a heavily loaded machine its last samples may still
    be in flight then and stay NaN. T and u equal offline on every sample, so the run is the offline one.)"""
    received = np.isfinite(graph["C_B"])
    assert received.mean() >= 0.9
    assert np.max(np.abs(graph["C_B"][received] - offline.x[received, 1])) <= 1e-12


def assert_equal_runs(graph, offline):
    assert len(graph["T"]) == len(offline.t)
    assert np.max(np.abs(graph["T"] - offline.y)) <= 1e-9
    assert np.max(np.abs(graph["u"] - offline.u)) <= 1e-9
    assert np.max(np.abs(graph["ys"] - offline.ys)) <= 1e-9
    assert_same_product(graph, offline)


def test_cascade_through_the_graph_equals_offline_within_half_a_percent_of_the_optimum(graph_runs):
    graph = graph_run(graph_runs, CASCADE)
    offline = run_cascade(load_experiment(CASCADE))
    assert_equal_runs(graph, offline)
    assert offline.x[-1, 1] >= (1 - 0.005) * JACKET_OPTIMUM
    feedforward = load_experiment(CASCADE).setpoint(offline.t)
    assert np.max(np.abs(offline.ys - feedforward)) > 0.01       # the outer loop acts


def test_delayed_noisy_analyser_through_the_graph_equals_offline(graph_runs):
    out, _ = graph_runs
    path = out / "cascade_analyser.yaml"
    graph = graph_run(graph_runs, path)
    experiment = load_experiment(path)
    offline = run_cascade(experiment)
    assert_equal_runs(graph, offline)
    trim = offline.ys - experiment.setpoint(offline.t)
    k_first_reading = round(10.0 / experiment.h)
    assert np.all(trim[:k_first_reading] == 0.0) and trim[k_first_reading] != 0.0   # the delay
    assert len(np.unique(trim)) > 10                                                # a new reading every 5 s


def test_nmpc_through_the_graph_equals_offline_within_half_a_percent_of_the_optimum(graph_runs):
    graph = graph_run(graph_runs, NMPC)
    offline, controller = run_nmpc(load_experiment(NMPC))
    assert len(graph["T"]) == len(offline.t)
    assert np.max(np.abs(graph["T"] - offline.y)) <= 1e-9
    assert np.max(np.abs(graph["u"] - offline.u)) <= 1e-9
    assert_same_product(graph, offline)
    assert controller.diagnostics.failures == 0 and len(controller.diagnostics.solves) == 60
    assert offline.x[-1, 1] >= (1 - 0.005) * JACKET_OPTIMUM
