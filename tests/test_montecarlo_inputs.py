"""
Issues 20 and 22 on `reactor-sim montecarlo` and `tune --scenarios`.

Every bad input is one line, exit 2, before any work; diverged runs are counted apart, never as good figures; --json is
strict JSON; a small study runs in this process with no Dask; a cluster's workers compile on a cold numba cache.
"""
from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap
import time

import numpy as np
import pytest
import yaml

from conftest import CONFIG, ROOT
from test_edges_input import ALIAS_BOMB
from reactor_control.loop import montecarlo
from reactor_control.loop.experiment import experiment_from_dict
from reactor_sim.tools import cli

pytestmark = pytest.mark.core

EIGHT = ("a10", "a20", "gamma1", "gamma2", "alpha1", "alpha2", "beta1", "beta2")


def study_data(duration=30.0, **realism):
    data = yaml.safe_load((CONFIG / "tdof_npid_setpoint.yaml").read_text())
    data["duration"] = duration
    data["realism"] = {"seed": 5, "sensor": {"noise_std": 0.05}, **realism}
    return data


def write(tmp_path, data, name="study.yaml"):
    path = tmp_path / name
    path.write_text(yaml.safe_dump(data))
    return path


def refused(argv, capsys) -> str:
    """`reactor-sim ARGV` in this process: exit 2, one line, nothing on stdout, no Dask imported for it."""
    started = time.monotonic()
    code = cli.main(argv)
    out, err = capsys.readouterr()
    assert code == 2, err
    assert out == "" and err.count("\n") == 1 and "Traceback" not in err, err
    assert time.monotonic() - started < 30.0
    return err.strip()


@pytest.mark.parametrize("option, words", [
    (["--temperature-limit", "nan"], "--temperature-limit must be a finite temperature > 0 °C, got nan"),
    (["--temperature-limit", "-1"], "--temperature-limit must be a finite temperature > 0 °C, got -1.0"),
    (["--temperature-limit", "inf"], "--temperature-limit must be a finite temperature > 0 °C, got inf"),
    (["--samples", "100000000"], "--samples must be in [1, 100000]"),
    (["--samples", "0"], "--samples must be in [1, 100000]"),
    (["--chunk", "100000000"], "--chunk must be in [1, 100000]"),
    (["--seed", "-1"], "--seed must be in [0, 2**63)"),
])
def test_a_bad_montecarlo_option_is_one_line_before_any_work(tmp_path, capsys, option, words):
    err = refused(["montecarlo", str(write(tmp_path, study_data())), *option], capsys)
    assert words in err, err


@pytest.mark.parametrize("spread, words", [
    ({"distribution": "uniform", "half_width": 30.0}, "can draw T(0) in [-5, 55] °C, which reaches -7.083…0 °C"),
    ({"distribution": "normal", "std": 10.0}, "can draw T(0) in [-5, 55] °C, which reaches -7.083…0 °C"),
    ({"distribution": "uniform", "half_width": 1e308}, "beyond the temperature limit 1e+07 °C"),
])
def test_an_initial_temperature_spread_into_the_singular_band_or_beyond_the_limit_is_refused(tmp_path, capsys,
                                                                                             spread, words):
    path = write(tmp_path, study_data(uncertainty={"initial_state.T": spread}))
    err = refused(["montecarlo", str(path)], capsys)
    assert f"{path}: realism.uncertainty.initial_state.T: " in err and words in err, err
    err = refused(["tune", "--scenarios", "2", "--swarm", "2", "--iterations", "1", "--workers", "1",
                   "--experiments", str(path)], capsys)
    assert words in err, err


def test_an_alias_bomb_params_file_is_refused_without_expanding_it(tmp_path, capsys):
    bomb = tmp_path / "bomb.params.yaml"
    bomb.write_text("/**:\n  ros__parameters:\n    controller_type: pid\n" + textwrap.indent(ALIAS_BOMB, "    "))
    err = refused(["montecarlo", str(write(tmp_path, study_data())), "--params", str(bomb)], capsys)
    assert f"{bomb}: not valid YAML: alias *a0 refused" in err, err


def test_scenario_seed_minus_one_names_the_option_before_any_work(capsys):
    err = refused(["tune", "--scenarios", "2", "--scenario-seed", "-1"], capsys)
    assert err == "reactor-sim tune: error: --scenario-seed must be in [0, 2**63), got -1", err


def test_diverged_runs_have_no_figures_and_are_counted_apart():
    """
    Half the runs of a real study flagged diverged with flawless figures (Mp 0, IAE 0).

    The summary is that of the other half exactly, and says how many diverged.
    """
    experiment = experiment_from_dict(study_data(uncertainty={k: {"distribution": "uniform", "fraction": 0.1}
                                                              for k in EIGHT}), source="study.yaml")
    study = montecarlo.run_chunk(experiment, experiment.gains, "tdof_npid", np.arange(8))
    others = montecarlo.ChunkResult(study.indices[4:], {k: v[4:] for k, v in study.figures.items()},
                                    study.envelope_t, study.envelope_y[4:])
    for key in ("Mp", "ts", "IAE", "travel", "reversals"):
        study.figures[key][:4] = 0.0
    study.figures["diverged"][:4] = True
    summary = montecarlo.summarize(experiment, study)
    reference = montecarlo.summarize(experiment, others)
    assert summary["diverged_share"] == 0.5 and reference["diverged_share"] == 0.0
    assert summary["runs"] == 8 and summary["runs_measured"] == 4
    assert summary["metrics"] == reference["metrics"]
    assert summary["metrics"]["Mp"]["p5"] > 10.0          # not the diverged runs' 0


def test_a_study_whose_every_run_diverges_reports_it_and_no_figure(tmp_path):
    data = study_data(duration=60.0)
    data["disturbance"] = {"profile": "step", "initial": 0.0, "final": 1e7, "time": 20.0}
    run = subprocess.run([sys.executable, "-m", "reactor_sim.tools.cli", "montecarlo", str(write(tmp_path, data)),
                          "--samples", "6", "--chunk", "3", "--json", "--quiet"], cwd=ROOT, capture_output=True,
                         text=True, timeout=300)
    assert run.returncode == 0, run.stderr
    (summary,) = json.loads(run.stdout, parse_constant=lambda name: pytest.fail(f"{name} in --json"))
    assert summary["diverged_share"] == 1.0 and summary["unsafe_share"] == 1.0 and summary["runs_measured"] == 0
    assert all(value is None for metric in summary["metrics"].values() for value in metric.values())
    text = subprocess.run([sys.executable, "-m", "reactor_sim.tools.cli", "montecarlo", str(write(tmp_path, data)),
                           "--samples", "6", "--quiet"], cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert "diverged: 100.0% of the runs" in text.stdout and "Mp (%)            undefined" in text.stdout


def test_json_is_strict_with_every_non_finite_number_null_and_named(tmp_path):
    runs = tmp_path / "runs.json"
    run = subprocess.run([sys.executable, "-m", "reactor_sim.tools.cli", "montecarlo",
                          str(write(tmp_path, study_data())), "--samples", "4", "--json", "--quiet", "--runs",
                          str(runs)], cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert run.returncode == 0, run.stderr
    strict = {"parse_constant": lambda name: pytest.fail(f"{name} in the JSON")}
    (summary,) = json.loads(run.stdout, **strict)
    assert summary["gains"]["sigma"] is None and summary["realism"]["actuator"]["rate_limit"] is None
    assert summary["non_finite"] == {"gains.sigma": "inf", "realism.actuator.rate_limit": "inf"}
    assert len(json.loads(runs.read_text(), **strict)) == 4


SMALL_STUDY = textwrap.dedent("""
    import sys
    from reactor_sim.tools import cli
    code = cli.main(["montecarlo", sys.argv[1], "--samples", "200", "--quiet"])
    print("exit", code, "distributed imported:", "distributed" in sys.modules)
""")


def test_a_small_study_runs_in_process_without_dask(tmp_path):
    run = subprocess.run([sys.executable, "-c", SMALL_STUDY, str(write(tmp_path, study_data()))], cwd=ROOT,
                         capture_output=True, text=True, timeout=300)
    assert run.stdout.strip().endswith("exit 0 distributed imported: False"), run.stdout + run.stderr
    assert "200 plants" in run.stdout and "8787" not in run.stderr


COLD_CACHE_CLUSTER = textwrap.dedent("""
    import numba   # as a bench script does: numba imported by __main__, which every spawned worker re-imports
    from reactor_sim.tools.dask_engine import Connection, engine

    def compile_here(x):
        return numba.njit(lambda y: y + 1)(x)    # a compilation in the worker: numba re-reads its environment

    if __name__ == "__main__":
        with engine(Connection(workers=2)) as cluster:
            print("results", cluster.map(compile_here, [(1,), (2,)]))
""")


def test_a_cluster_worker_compiles_after_numba_was_imported_by_main(tmp_path):
    script = tmp_path / "bench_like.py"
    script.write_text(COLD_CACHE_CLUSTER)
    run = subprocess.run([sys.executable, str(script)], cwd=ROOT, capture_output=True, text=True, timeout=300,
                         env={**os.environ, "PYTHONPATH": str(ROOT)})
    assert run.stdout.strip() == "results [2, 3]", run.stdout + run.stderr[-3000:]
    assert "NUMBA_NUM_THREADS" not in run.stderr


def test_robust_tuning_whose_every_candidate_diverges_reports_no_gains(tmp_path):
    data = study_data(duration=60.0)
    data["disturbance"] = {"profile": "step", "initial": 0.0, "final": 1e7, "time": 20.0}
    run = subprocess.run([sys.executable, "-m", "reactor_sim.tools.cli", "tune", "--scenarios", "1", "--swarm", "2",
                          "--iterations", "1", "--workers", "1", "--no-filter", "--quiet", "--experiments",
                          str(write(tmp_path, data))], cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert run.returncode == 1 and run.stdout == "", run.stdout + run.stderr
    assert run.stderr == ("reactor-sim tune: error: no gain set of the 2 × 1 evaluated gave a finite cost (J = inf): "
                          "every one diverged or never settled on some sampled plant; no gains are reported\n")


def test_in_process_on_this_machine_unless_workers_or_a_scheduler_are_asked_for():
    from reactor_sim.tools.dask_engine import Connection, InProcess, engine, runs_in_process

    for connection in (Connection(), Connection(workers=1)):
        with engine(connection) as where:
            assert isinstance(where, InProcess), connection
    assert not runs_in_process(Connection(workers=2))
    assert not runs_in_process(Connection(scheduler="tls://127.0.0.1:8786"))
