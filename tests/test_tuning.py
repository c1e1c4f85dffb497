"""
PSO tuning: the shipped tuned TDOF-NPID beats the thesis row on both tests without chattering.

It comes within 3 % of the bang-bang bound; a seeded PSO run reproduces itself; the objective and chatter measure
behave.
"""
import numpy as np
import pytest
import yaml

from conftest import CONFIG
from reactor_control.laws.controllers import Gains
from reactor_control.tuning.objective import (CHATTER_LIMIT, Objective, Penalties, assess, bang_bang_bound,
                                              chatter_count, total_variation)
from reactor_control.tuning.pso import PSOSettings, minimize
from reactor_control.loop.experiment import load_experiment
from reactor_control.loop.simulate import run_experiment

pytestmark = pytest.mark.core

THESIS_SETPOINT = load_experiment(CONFIG / "tdof_npid_setpoint.yaml")
THESIS_DISTURBANCE = load_experiment(CONFIG / "tdof_npid_disturbance.yaml")


def shipped_gains() -> Gains:
    document = yaml.safe_load((CONFIG / "tuned_tdof_npid.params.yaml").read_text())
    parameters = document["/**"]["ros__parameters"]
    assert parameters["controller_type"] == "tdof_npid"
    return Gains(**{name: float(parameters[name]) for name in Gains.field_names() if name in parameters})


@pytest.fixture(scope="module")
def shipped_figures():
    gains = shipped_gains()
    return (assess(THESIS_SETPOINT, gains, "tdof_npid"), assess(THESIS_DISTURBANCE, gains, "tdof_npid"))


def test_shipped_gains_beat_every_thesis_setpoint_metric(shipped_figures):
    setpoint, _ = shipped_figures
    thesis = THESIS_SETPOINT.reference
    assert (thesis["Mp"], thesis["ts"], thesis["IAE"]) == (28.46, 25.51, 159.37)
    assert setpoint["Mp"] < thesis["Mp"] and setpoint["ts"] < thesis["ts"] and setpoint["IAE"] < thesis["IAE"]
    assert setpoint["Mp"] < 1.0 and setpoint["ts"] == pytest.approx(6.7)


def test_shipped_gains_beat_every_thesis_disturbance_metric(shipped_figures):
    _, disturbance = shipped_figures
    thesis = THESIS_DISTURBANCE.reference
    assert (thesis["M_peak"], thesis["t_rcy"], thesis["IAE"]) == (0.05, 2.89, 0.05)
    assert disturbance["M_peak"] < thesis["M_peak"]
    assert disturbance["t_rcy"] < thesis["t_rcy"]
    assert disturbance["IAE"] < thesis["IAE"]


def test_shipped_gains_do_not_chatter(shipped_figures):
    for figures in shipped_figures:
        assert not figures["diverged"]
        assert figures["chatter"] <= CHATTER_LIMIT


def test_shipped_setpoint_iae_within_3_percent_of_bang_bang_bound(shipped_figures):
    bound = bang_bang_bound(THESIS_SETPOINT)
    assert bound["IAE"] == pytest.approx(81.56, abs=0.01) and bound["Mp"] == 0.0
    assert bound["IAE"] <= shipped_figures[0]["IAE"] <= 1.03 * bound["IAE"]


def test_shipped_experiment_files_carry_the_shipped_gains():
    for test in ("setpoint", "disturbance"):
        experiment = load_experiment(CONFIG / f"tuned_tdof_npid_{test}.yaml")
        thesis = load_experiment(CONFIG / f"tdof_npid_{test}.yaml")
        assert experiment.gains == shipped_gains() and experiment.controller_type == "tdof_npid"
        assert experiment.reference == thesis.reference
        assert experiment.initial_state == thesis.initial_state and experiment.setpoint_spec == thesis.setpoint_spec


def short_run(seed):
    objective = Objective([THESIS_SETPOINT, THESIS_DISTURBANCE], "tdof_npid", tune_sigma=True)
    lower, upper = objective.default_bounds()
    upper[1] = 20.0
    return minimize(objective, lower, upper, PSOSettings(swarm_size=6, iterations=3), seed=seed)


def test_seeded_pso_run_reproduces_itself():
    first, second = short_run(7), short_run(7)
    assert np.array_equal(first.best_position, second.best_position)
    assert first.best_cost == second.best_cost and first.best_cost_history == second.best_cost_history
    assert np.all(np.diff(first.best_cost_history) <= 0)
    assert first.evaluations == 18


def test_pso_finds_the_minimum_of_a_quadratic_and_respects_bounds():
    target = np.array([0.3, -1.2, 2.0])
    seen = []

    def cost(x):
        seen.append(x.copy())
        return np.sum((x - target) ** 2, axis=1)

    result = minimize(cost, [-2, -2, -2], [2, 2, 1.5], PSOSettings(swarm_size=20, iterations=60), seed=3)
    assert np.allclose(result.best_position, [0.3, -1.2, 1.5], atol=1e-3)
    assert all(np.all(x >= -2) and np.all(x <= np.array([2, 2, 1.5])) for x in seen)
    assert len(seen) == 60 and seen[0].shape == (20, 3)


def test_pso_treats_nan_cost_as_worst_and_rejects_bad_bounds():
    result = minimize(lambda x: np.where(x[:, 0] > 0.5, np.nan, x[:, 0]), [0.0], [1.0],
                      PSOSettings(swarm_size=8, iterations=5), seed=0)
    assert result.best_position[0] <= 0.5 and np.isfinite(result.best_cost)
    with pytest.raises(ValueError, match="lower < upper"):
        minimize(lambda x: x[:, 0], [1.0], [0.0])
    with pytest.raises(ValueError, match="swarm size"):
        PSOSettings(swarm_size=0)


def test_objective_is_one_per_experiment_for_the_files_own_gains():
    objective = Objective([THESIS_SETPOINT, THESIS_DISTURBANCE], "tdof_npid")
    thesis = THESIS_SETPOINT.gains
    row = [[thesis.kp, thesis.ki, thesis.kd, thesis.alpha, thesis.beta]]
    # the setpoint file has σ = inf (the objective's default σ); the disturbance file has σ = 2, which
    # barely matters at its tiny errors
    assert objective(np.array(row))[0] == pytest.approx(2.0, abs=1e-3)


def test_objective_batch_equals_single_rows_and_penalties_add():
    plain = Objective([THESIS_SETPOINT], "npid", tune_sigma=True)
    rows = np.array([[1.8512, 0.4491, 0.5954, 25.0], [3.0, 1.0, 0.2, 1.0], [0.5, 0.1, 0.0, 5.0]])
    batch = plain(rows)
    assert np.allclose(batch, [plain(row[None, :])[0] for row in rows], rtol=1e-12)
    limited = Objective([THESIS_SETPOINT], "npid", tune_sigma=True, penalties=Penalties(overshoot_limit=5.0))
    mp = np.array([assess(THESIS_SETPOINT, Gains(**plain.gains_dict(row)), "npid")["Mp"] for row in rows])
    assert np.allclose(limited(rows) - batch, np.maximum(mp - 5.0, 0.0), atol=1e-9)
    effort = Objective([THESIS_SETPOINT], "npid", tune_sigma=True, penalties=Penalties(effort_weight=0.5))
    result = run_experiment(THESIS_SETPOINT, gains=plain.gains(rows), controller_type="npid")
    assert np.allclose(effort(rows) - batch, 0.5 * total_variation(result.u), atol=1e-9)


def test_objective_rejects_bad_settings():
    with pytest.raises(ValueError, match="PSO tunes one of"):
        Objective([THESIS_SETPOINT], "pid")
    with pytest.raises(ValueError, match="w must be"):
        Objective([THESIS_SETPOINT], "npid", w=-1.0)
    with pytest.raises(ValueError, match="overshoot limit"):
        Penalties(overshoot_limit=float("nan"))


def test_chatter_count_separates_smooth_from_chattering_inputs():
    t = np.arange(4001) * 0.05
    smooth = 0.29 + 0.7 * np.exp(-t / 3.0) * np.cos(t)          # a damped oscillation: a few reversals
    chattering = np.where(np.arange(4001) % 2 == 0, 0.0, 1.0)   # bang-bang every sample
    tiny_ripple = 0.3 + 1e-4 * (-1.0) ** np.arange(4001)        # below the threshold: not chatter
    counts = chatter_count(np.stack([smooth, chattering, tiny_ripple]))
    assert counts[0] <= CHATTER_LIMIT and counts[1] == 3999 and counts[2] == 0
    # thesis gains with the filter time of eq. 4.1b as printed: the NPID loop chatters
    npid = load_experiment(CONFIG / "npid_setpoint.yaml")
    assert chatter_count(run_experiment(npid).u) <= CHATTER_LIMIT
    assert chatter_count(run_experiment(npid.with_changes(derivative_filter="time_constant")).u) > 1000
