"""
The yield experiments (issue 13) through the real node graph in lockstep, equal to their offline runs.

- config/optimal_trajectory_kelvin.yaml: the TDOF-NPID tracking the jacket optimum of `reactor-sim optimize`;
- config/cascade_kelvin.yaml: the cascade node's outer loop on C_B around the same TDOF-NPID;
- config/nmpc_kelvin.yaml: the yield NMPC in the controller's place (a solve every 60 s);
- the same cascade for 120 s with a delayed (10 s), noisy (std 0.01) analyser every 5 s.

Each batch runs its first GRAPH_DURATION s here (all at once, each in its own namespace), so that the suite stays
short; the product of the whole hour is the offline run's (tests/test_yield_offline.py), and the hour through the
graph, every sample equal to offline, is `python bench/bench_graph_yield.py` (three 72 001-sample runs).
"""
from __future__ import annotations

from pathlib import Path

import yaml

import numpy as np
import pytest

from reactor_control.loop.experiment import load_experiment
from reactor_control.loop.cascade_simulation import run_cascade
from reactor_control.loop.nmpc_simulation import run_nmpc
from reactor_control.loop.simulate import run_experiment
from tests.rosgraph import read_csv, ros_env, run_experiments_through_the_graph

pytestmark = pytest.mark.ros

ROOT = Path(__file__).resolve().parents[1]
OPTIMAL = ROOT / "config" / "optimal_trajectory_kelvin.yaml"
CASCADE = ROOT / "config" / "cascade_kelvin.yaml"
NMPC = ROOT / "config" / "nmpc_kelvin.yaml"
GRAPH_DURATION = 300.0
DOMAIN_ID = 150
RUN_TIMEOUT_S = 600


def variant(path: Path, out: Path, name: str, duration: float, **cascade) -> Path:
    """Return the experiment file with another name, duration (and cascade settings), written to out/<name>.yaml."""
    data = yaml.safe_load(path.read_text())
    data.update(name=name, duration=duration)
    if cascade:
        data["cascade"].update(cascade)
    data["graph"]["namespace"] = name
    variant_path = out / f"{name}.yaml"
    variant_path.write_text(yaml.safe_dump(data))
    return variant_path


@pytest.fixture(scope="module")
def graph_runs(tmp_path_factory):
    out = tmp_path_factory.mktemp("yield_runs")
    paths = {"optimal": variant(OPTIMAL, out, "optimal", GRAPH_DURATION),
             "cascade": variant(CASCADE, out, "cascade", GRAPH_DURATION),
             "nmpc": variant(NMPC, out, "nmpc", GRAPH_DURATION),
             "analyser": variant(CASCADE, out, "cascade_analyser", 120.0, analyser_period=5.0, analyser_delay=10.0,
                                 analyser_noise=0.01, seed=3)}
    return out, paths, run_experiments_through_the_graph(paths.values(), out, ros_env(DOMAIN_ID), RUN_TIMEOUT_S)


def graph_run(graph_runs, name: str) -> tuple[dict, Path]:
    out, paths, results = graph_runs
    code, output = results[paths[name].stem]
    assert code == 0, output
    return read_csv(out / f"{paths[name].stem}.csv"), paths[name]


def test_optimal_trajectory_tracked_by_the_tdof_npid_through_the_graph_equals_offline(graph_runs):
    graph, path = graph_run(graph_runs, "optimal")
    offline = run_experiment(load_experiment(path))
    assert len(graph["T"]) == len(offline.t) == 6001
    assert np.max(np.abs(graph["T"] - offline.y)) <= 1e-9
    assert np.max(np.abs(graph["u"] - offline.u)) <= 1e-9
    assert_same_product(graph, offline)


def assert_same_product(graph, offline):
    """
    C_B of the graph equals offline on every sample the runner's monitor received.

    (The monitor waits 3 s for `concentrations` once T, ys and u are complete; on a heavily loaded machine its last
    samples may still be in flight then and stay NaN. T and u equal offline on every sample, so the run is the offline
    one.)
    """
    received = np.isfinite(graph["C_B"])
    assert received.mean() >= 0.9
    assert np.max(np.abs(graph["C_B"][received] - offline.x[received, 1])) <= 1e-12


def assert_equal_runs(graph, offline):
    assert len(graph["T"]) == len(offline.t)
    assert np.max(np.abs(graph["T"] - offline.y)) <= 1e-9
    assert np.max(np.abs(graph["u"] - offline.u)) <= 1e-9
    assert np.max(np.abs(graph["ys"] - offline.ys)) <= 1e-9
    assert_same_product(graph, offline)


def test_cascade_through_the_graph_equals_offline(graph_runs):
    graph, path = graph_run(graph_runs, "cascade")
    offline = run_cascade(load_experiment(path))
    assert_equal_runs(graph, offline)
    feedforward = load_experiment(path).setpoint(offline.t)
    assert np.max(np.abs(offline.ys - feedforward)) > 0.01       # the outer loop acts


def test_delayed_noisy_analyser_through_the_graph_equals_offline(graph_runs):
    graph, path = graph_run(graph_runs, "analyser")
    experiment = load_experiment(path)
    offline = run_cascade(experiment)
    assert_equal_runs(graph, offline)
    trim = offline.ys - experiment.setpoint(offline.t)
    k_first_reading = round(10.0 / experiment.h)
    assert np.all(trim[:k_first_reading] == 0.0) and trim[k_first_reading] != 0.0   # the delay
    assert len(np.unique(trim)) > 10                                                # a new reading every 5 s


def test_nmpc_through_the_graph_equals_offline(graph_runs):
    graph, path = graph_run(graph_runs, "nmpc")
    offline, controller = run_nmpc(load_experiment(path))
    assert len(graph["T"]) == len(offline.t)
    assert np.max(np.abs(graph["T"] - offline.y)) <= 1e-9
    assert np.max(np.abs(graph["u"] - offline.u)) <= 1e-9
    assert_same_product(graph, offline)
    assert controller.diagnostics.failures == 0 and len(controller.diagnostics.solves) == 5
