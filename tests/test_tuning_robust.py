"""
Robust tuning objective.

Risk measures, and J of the file's own controller is exactly m (one per test) on every sampled plant, whatever the noise
and the plant, so the tuner compares candidates plant by plant.
"""
import numpy as np
import pytest
import yaml

from conftest import CONFIG
from reactor_control.tuning.robust import ScenarioObjective, risk
from reactor_control.loop import montecarlo
from reactor_control.loop.experiment import experiment_from_dict

pytestmark = pytest.mark.core

EIGHT = ("a10", "a20", "gamma1", "gamma2", "alpha1", "alpha2", "beta1", "beta2")


def short(test):
    data = yaml.safe_load((CONFIG / f"realistic_tdof_npid_{test}.yaml").read_text())
    data["duration"] = 10.0
    return experiment_from_dict(data, source=f"{test}.yaml")


def test_risk_measures():
    values = np.arange(1.0, 21.0)[None, :]
    assert risk(values, "mean")[0] == 10.5
    assert risk(values, "p95")[0] == 19.0
    assert risk(values, "cvar")[0] == 19.5                        # mean of the worst 10 %: 19 and 20
    assert risk(np.array([[1.0, np.nan]]), "mean")[0] == np.inf    # a NaN run counts as lost


def test_the_files_own_controller_scores_one_per_test_on_every_plant():
    experiments = [short("setpoint"), short("disturbance")]
    objective = ScenarioObjective(experiments, scenarios=4, risk_measure="mean", effort_weight=0.0, peak_weight=1.0,
                                  tune_sigma=True, sigma=2.0)
    thesis = experiments[0].gains
    position = [[thesis.kp, thesis.ki, thesis.kd, thesis.alpha, thesis.beta, 2.0, 0.0]]
    assert objective.names == ("kp", "ki", "kd", "alpha", "beta", "sigma", "tf")
    costs = objective.scenario_costs(position)
    # setpoint with the disturbance file's σ = 2 differs from the file's σ = inf; the disturbance test is the file's
    disturbance_only = ScenarioObjective(experiments[1:], scenarios=4, effort_weight=0.0, peak_weight=1.0,
                                         tune_sigma=True, sigma=2.0)
    assert np.array_equal(disturbance_only.scenario_costs(position), np.full((1, 4), 2.0))
    assert costs.shape == (1, 4) and np.all(np.isfinite(costs))
    travel = montecarlo.run_chunk(experiments[1], experiments[1].gains, "tdof_npid", np.arange(4)).figures["travel"]
    with_effort = ScenarioObjective(experiments[1:], scenarios=4, effort_weight=0.01, tune_sigma=True, sigma=2.0)
    assert with_effort.scenario_costs(position)[0] == pytest.approx(1.0 + 0.01 * travel, rel=1e-12)


def test_a_filtered_candidate_is_cheaper_than_the_noisy_thesis_loop():
    objective = ScenarioObjective([short("setpoint")], scenarios=4, risk_measure="cvar", effort_weight=0.01)
    thesis = short("setpoint").gains
    thesis_row = [thesis.kp, thesis.ki, thesis.kd, thesis.alpha, thesis.beta, 0.0]
    filtered = [1.0, 0.15, 1.4, 0.0, 0.4, 3.8]
    cost = objective([thesis_row, filtered])
    assert cost[1] < cost[0]


def test_tune_scenarios_writes_the_filter_and_the_robust_options_to_the_params_file(tmp_path, capsys):
    from reactor_sim.tools.cli import main

    paths = []
    for test in ("setpoint", "disturbance"):
        data = yaml.safe_load((CONFIG / f"realistic_tdof_npid_{test}.yaml").read_text())
        data["duration"] = 5.0
        paths.append(tmp_path / f"{test}.yaml")
        paths[-1].write_text(yaml.safe_dump(data))
    params = tmp_path / "robust.yaml"
    assert main(["tune", "--scenarios", "2", "--swarm", "2", "--iterations", "1", "--workers", "1", "--quiet",
                 "--json", "--experiments", *map(str, paths), "--params-out", str(params), "--gap-path",
                 "--trip", "--holdout-samples", "3"]) == 0
    report = __import__("json").loads(capsys.readouterr().out)
    assert report["scenarios"] == 2 and report["risk"] == "cvar" and report["effort_weight"] == 0.01
    assert report["tuned"] == ["kp", "ki", "kd", "alpha", "beta", "sigma", "tf", "n", "gap", "gap_filter", "gap_kp",
                               "gap_ki", "trip", "trip_filter", "trip_ki", "trip_exit"] \
        and 0.0 <= report["gains"]["tf"] <= 5.0 and 0.06 <= report["gains"]["trip"] <= 0.2
    values = yaml.safe_load(params.read_text())["/**"]["ros__parameters"]
    assert values["tf"] == report["gains"]["tf"] and values["gap_ki"] == report["gains"]["gap_ki"]
    assert values["trip_exit"] == report["gains"]["trip_exit"]
    assert ("--scenarios 2 --risk cvar --scenario-seed 1 --peak-weight 0 --filter-bounds 0 5 --gap-path --trip "
            "--reversal-limit 10 --holdout-seed 0 --effort-weight 0.01") in params.read_text()
    # tuned on seed 1 (the files' realism.seed + 1), judged on 3 plants of seed 0 with p50/p95 and their SE
    holdout = report["holdout"]
    assert holdout["seed"] == 0 and report["scenario_seed"] == 1 and holdout["samples"] == 3
    disturbance = holdout["tests"]["realistic_tdof_npid_disturbance"]
    assert set(disturbance) == {"file", "tuned"} and {"p50", "p50_se", "p95", "p95_se"} <= set(
        disturbance["tuned"]["M_peak"]) and "reversals" in disturbance["tuned"]


@pytest.mark.parametrize("seeds", [["--scenario-seed", "4", "--holdout-seed", "4"], ["--scenario-seed", "0"]])
def test_tune_refuses_to_judge_on_the_plants_it_tuned_on(capsys, seeds):
    """
    The held-out seed must differ from the tuning seed (the files' realism.seed 0 is the default held-out seed).

    Exit 2 with one line, before any simulation.
    """
    from reactor_sim.tools.cli import main

    assert main(["tune", "--scenarios", "2", "--swarm", "2", "--iterations", "1", "--workers", "1", *seeds]) == 2
    out, err = capsys.readouterr()
    seed = seeds[1]
    assert out == "" and err.strip() == (f"reactor-sim tune: error: --holdout-seed {seed} is the tuning seed "
                                         f"(--scenario-seed {seed}): held-out figures need plants the swarm was not "
                                         "tuned on")


def test_the_chatter_constraint_prices_reversals_above_the_limit():
    """
    R(θ) adds CHATTER_PENALTY per reversal (per 200 s, p50 over the plants) above the limit in each test.

    The noisy thesis loop (thousands) pays for them, a limit of inf prices none.
    """
    experiments = [short("disturbance")]
    thesis = experiments[0].gains
    position = [[thesis.kp, thesis.ki, thesis.kd, thesis.alpha, thesis.beta, 0.0]]
    limited = ScenarioObjective(experiments, scenarios=4, risk_measure="mean")
    free = ScenarioObjective(experiments, scenarios=4, risk_measure="mean", reversal_limit=float("inf"))
    cost, reversals = limited.costs_and_reversals(position)
    assert reversals[0, 0] > 1000          # per 200 s: the thesis' gains under 0.05 °C noise
    assert limited(position)[0] == pytest.approx(free(position)[0] + (reversals[0, 0] - 10.0), rel=1e-12)


def test_montecarlo_refuses_a_study_on_the_seed_the_gains_were_tuned_on(capsys):
    """config/robust_tdof_npid.params.yaml was tuned on seed 1: a study of seed 1 with it is refused (exit 2)."""
    from reactor_sim.tools.cli import main

    params = CONFIG / "robust_tdof_npid.params.yaml"
    assert main(["montecarlo", str(CONFIG / "realistic_tdof_npid_disturbance.yaml"), "--samples", "2", "--seed", "1",
                 "--params", str(params), "--quiet"]) == 2
    out, err = capsys.readouterr()
    assert out == "" and err.strip() == (f"reactor-sim montecarlo: error: {params}: tuned on the plants of seed 1 "
                                         "(its header), the seed of this study: figures on them measure the fit, not "
                                         "the gains; use another --seed")
