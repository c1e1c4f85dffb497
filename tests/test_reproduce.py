"""`reactor-sim reproduce`: the thesis tables, with the figures the README states."""
import json
import subprocess
import sys

import pytest

from conftest import ROOT

pytestmark = pytest.mark.core

# Our figures (offline, defaults: filter coefficient N, appendix-B start) and how close the README says they are.
EXPECTED = {
    "setpoint": {
        "pid": {"Mp": (70.96, 0.01), "ts": (43.9, 0.01), "IAE": (292.58, 0.01)},
        "npid": {"Mp": (40.55, 0.01), "ts": (20.55, 0.01), "IAE": (148.81, 0.01)},
        "tdof_npid": {"Mp": (27.76, 0.01), "ts": (27.3, 0.01), "IAE": (159.37, 0.01)},
    },
    "disturbance": {
        "pid": {"M_peak": (0.0957, 1e-4), "t_rcy": (1.9, 0.01), "IAE": (0.0765, 1e-4)},
        "npid": {"M_peak": (0.1043, 1e-4), "t_rcy": (16.3, 0.01), "IAE": (0.5473, 1e-4)},
        "tdof_npid": {"M_peak": (0.00497, 1e-5), "t_rcy": (35.5, 0.01), "IAE": (0.0542, 1e-4)},
    },
}


@pytest.fixture(scope="module")
def report(tmp_path_factory):
    out = tmp_path_factory.mktemp("out")
    result = subprocess.run([sys.executable, "-m", "reactor_sim.tools.cli", "reproduce", "--out", str(out), "--json"],
                            cwd=ROOT, capture_output=True, text=True, check=True)
    return json.loads(result.stdout)


def test_pid_setpoint_row_matches_thesis(report):
    row = next(r for r in report["tables"]["setpoint"] if r["controller"] == "pid")
    assert row["ours"]["Mp"] == pytest.approx(row["thesis"]["Mp"], abs=0.01)      # 70.96 %
    assert row["ours"]["ts"] == pytest.approx(row["thesis"]["ts"], rel=0.01)      # 43.9 vs 44.10 s
    assert row["ours"]["IAE"] == pytest.approx(row["thesis"]["IAE"], rel=0.005)   # 292.6 vs 293.73


def test_tdof_npid_setpoint_iae_matches_thesis(report):
    row = next(r for r in report["tables"]["setpoint"] if r["controller"] == "tdof_npid")
    assert row["ours"]["IAE"] == pytest.approx(159.37, abs=0.01)


def test_npid_setpoint_row_within_documented_tolerance(report):
    row = next(r for r in report["tables"]["setpoint"] if r["controller"] == "npid")
    for key, tolerance in (("Mp", 0.02), ("ts", 0.04), ("IAE", 0.001)):
        assert row["ours"][key] == pytest.approx(row["thesis"][key], rel=tolerance)


def test_all_figures_as_documented(report):
    for test, rows in report["tables"].items():
        for row in rows:
            for key, (value, tolerance) in EXPECTED[test][row["controller"]].items():
                assert row["ours"][key] == pytest.approx(value, abs=tolerance), (test, row["controller"], key)


def test_figures_written(report):
    from pathlib import Path
    for figure in report["figures"]:
        assert Path(figure).stat().st_size > 20000


def test_exponential_trajectory_yield_needs_kelvin():
    from reactor_control.loop.experiment import evaluate, load_experiment
    from reactor_control.loop.simulate import run_experiment
    from conftest import CONFIG
    figures = {}
    for unit in ("kelvin", "celsius"):
        experiment = load_experiment(CONFIG / f"exponential_trajectory_{unit}.yaml")
        result = run_experiment(experiment)
        assert len(result.t) == 72001 and result.t[-1] == pytest.approx(3600.0)
        figures[unit] = evaluate(experiment, result.t, result.ys, result.y, result.u, result.x[:, :2])
        assert abs(figures[unit]["final_error"]) < 1e-3
    assert figures["kelvin"]["yield_B"] == pytest.approx(0.594, abs=0.005)
    assert figures["kelvin"]["C_A_final"] == pytest.approx(0.351, abs=0.005)
    assert figures["celsius"]["yield_B"] < 1e-9 and figures["celsius"]["C_A_final"] > 0.999999


def test_eq_4_1b_filter_time_makes_npid_chatter():
    """With Tf = Td/N (below h for the thesis gains) the NPID disturbance loop never settles; with 1/N it does."""
    import numpy as np
    from reactor_control.loop.experiment import evaluate, load_experiment
    from reactor_control.loop.simulate import run_experiment
    from conftest import CONFIG
    experiment = load_experiment(CONFIG / "npid_disturbance.yaml")
    assert experiment.gains.kd / experiment.gains.kp / experiment.gains.n < experiment.h
    as_printed = experiment.with_changes(derivative_filter="time_constant")
    result = run_experiment(as_printed)
    figures = evaluate(as_printed, result.t, result.ys, result.y, result.u)
    assert figures["t_rcy"] is None and figures["IAE"] > 2 * 0.59
    tail = result.u[-400:]
    assert np.sum(np.abs(np.diff(tail))) > 1.0          # u keeps switching in the last 20 s
    default = run_experiment(experiment)
    assert np.sum(np.abs(np.diff(default.u[-400:]))) < 1e-6
