"""`reactor-sim tune` and `reactor-sim autotune`: output, params file, progress lines, one-line errors."""
import json

import pytest
import yaml

from conftest import CONFIG
from reactor_control.laws.controllers import Gains
from reactor_control.tuning.objective import assess
from reactor_sim.tools.cli import main
from reactor_control.loop.experiment import load_experiment

pytestmark = pytest.mark.core

SHORT = ["--swarm", "5", "--iterations", "2", "--seed", "3"]


def test_tune_writes_a_params_file_and_reports_both_thesis_tests(tmp_path, capsys):
    params = tmp_path / "tuned.yaml"
    assert main(["tune", *SHORT, "--tune-sigma", "--params-out", str(params), "--json"]) == 0
    out, err = capsys.readouterr()
    report = json.loads(out)
    assert err.count("iteration") == 2 and "iteration   2/2  best J" in err
    assert report["tuned"] == ["kp", "ki", "kd", "alpha", "beta", "sigma"]
    assert report["bounds"] == {"lower": [0, 0, 0, 0, 0, 0.1], "upper": [5, 20, 2, 1, 1, 10]}
    document = yaml.safe_load(params.read_text())
    values = document["/**"]["ros__parameters"]
    assert list(values) == ["controller_type", "kp", "ki", "kd", "alpha", "beta", "n", "sigma", "tf", "gap",
                            "gap_filter", "gap_kp", "gap_ki", "trip", "trip_filter", "trip_ki", "trip_exit"]
    assert values["controller_type"] == "tdof_npid"
    assert {k: values[k] for k in report["gains"]} == report["gains"]
    assert params.read_text().startswith("# controller node parameters from PSO tuning")
    assert (f"# regenerate: reactor-sim tune --controller tdof_npid --seed 3 --swarm 5 --iterations 2 --w 0 "
            f"--lower 0 0 0 0 0 --upper 5 20 2 1 1 --sigma-bounds 0.1 10 --params-out {params}\n"
            ) in params.read_text()
    setpoint = report["evaluation"]["setpoint"]
    assert setpoint["thesis"] == {"Mp": 28.46, "ts": 25.51, "IAE": 159.37}
    assert setpoint["bang_bang_bound"]["IAE"] == pytest.approx(81.56, abs=0.01)
    assert report["evaluation"]["disturbance"]["thesis"] == {"M_peak": 0.05, "t_rcy": 2.89, "IAE": 0.05}
    gains = Gains(**report["gains"])
    expected = assess(load_experiment(CONFIG / "tdof_npid_setpoint.yaml"), gains, "tdof_npid")
    assert setpoint["ours"]["IAE"] == pytest.approx(expected["IAE"], rel=1e-12)


def test_tune_defaults_are_the_recipe_that_beats_the_thesis_and_table_5_2_is_one_flag(tmp_path, capsys):
    """
    Issue 11: `reactor-sim tune` with no option runs the shipped gains' recipe, `--table-5-2` the thesis' setup.

    The recipe of the shipped tuned gains is σ tuned, Ki <= 20, seed 1 (J = 0.739 against the thesis gains' 2); the
    thesis' setup is Table 5.2 bounds, linear integral: the regenerate lines of two one-iteration runs say so.
    """
    default, thesis = tmp_path / "default.yaml", tmp_path / "thesis.yaml"
    assert main(["tune", "--swarm", "2", "--iterations", "1", "--quiet", "--params-out", str(default)]) == 0
    assert main(["tune", "--table-5-2", "--swarm", "2", "--iterations", "1", "--quiet", "--params-out",
                 str(thesis)]) == 0
    capsys.readouterr()
    shipped = (CONFIG / "tuned_tdof_npid.params.yaml").read_text().splitlines()[1]
    recipe = shipped.split("--swarm 40 --iterations 30 ")[1].replace(" --tune-sigma", "").rsplit(" --params-out", 1)[0]
    assert f"--controller tdof_npid --seed 1 --swarm 2 --iterations 1 {recipe} --params-out" in default.read_text()
    assert ("--controller tdof_npid --table-5-2 --seed 1 --swarm 2 --iterations 1 --w 0 --lower 0 0 0 0 0 "
            "--upper 5 2 2 1 1 --params-out") in thesis.read_text()
    assert yaml.safe_load(thesis.read_text())["/**"]["ros__parameters"]["sigma"] == float("inf")


def test_tune_text_report_shows_thesis_rows_and_bound(capsys):
    assert main(["tune", "--controller", "npid", *SHORT, "--quiet", "--overshoot-limit", "10",
                 "--experiments", str(CONFIG / "npid_setpoint.yaml")]) == 0
    out, err = capsys.readouterr()
    assert err == ""
    assert "tuned npid (seed 3, swarm 5 × 2 iterations" in out
    assert "thesis                 41.27       19.85       148.8" in out
    assert "bang-bang bound            0         6.7       81.56" in out
    assert "no chattering means ≤ 10" in out


@pytest.mark.parametrize("argv,message", [
    (["tune", "--upper", "5", "2"], "--upper needs 5 values (kp ki kd alpha beta), got 2"),
    (["tune", "--upper", "5", "2", "2", "2", "1"], "α and β are setpoint weights in [0, 1]"),
    (["tune", "--lower", "-1", "0", "0", "0", "0"], "gains cannot be negative"),
    (["tune", "--swarm", "0"], "swarm size must be an integer >= 1"),
    (["tune", "--w", "-1"], "IAEU weight w must be finite and >= 0"),
    (["tune", "--experiments", "missing.yaml"], "missing.yaml: experiment file not found"),
    (["tune", "--experiments", str(CONFIG / "exponential_trajectory_kelvin.yaml")],
     "needs a setpoint or disturbance test"),
    (["tune", "--tune-sigma", "--sigma-bounds", "0", "5"], "σ must stay > 0"),
    (["tune", "--tune-sigma", "--table-5-2"], "--tune-sigma: cannot be combined with --sigma or --table-5-2"),
    (["tune", "--params-out", "/nonexistent/dir/p.yaml", *SHORT], "directory /nonexistent/dir does not exist"),
    (["tune", "--apply", "controller", *SHORT], "--apply needs a fully qualified node name"),
    (["autotune", "--amplitude", "0.5"], "must lie within [0, 1]"),
    (["autotune", "--hysteresis", "0.2", "--duration", "1"], "no sustained limit cycle"),
])
def test_bad_input_is_one_line_exit_2(argv, message, capsys):
    assert main(argv + (["--quiet"] if argv[0] == "tune" else [])) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and message in err[0] and err[0].startswith(f"reactor-sim {argv[0]}: error:")


def test_autotune_reports_ku_pu_and_tyreus_luyben_gains(tmp_path, capsys):
    params = tmp_path / "pid.yaml"
    assert main(["autotune", "--hysteresis", "0.05", "--amplitude", "0.2", "--rule", "pid", "--json",
                 "--params-out", str(params)]) == 0
    report = json.loads(capsys.readouterr().out)
    assert report["pu"] == pytest.approx(0.4) and report["ku"] == pytest.approx(0.8 / (3.14159265 * report[
        "output_amplitude"]), rel=1e-6)
    assert report["rule_formula"] == "Kp = Ku/2.2, Ti = 2.2·Pu, Td = Pu/6.3"
    assert report["gains"]["kp"] == pytest.approx(report["ku"] / 2.2)
    assert report["evaluation"]["setpoint"]["thesis"]["IAE"] == 293.73
    values = yaml.safe_load(params.read_text())["/**"]["ros__parameters"]
    assert values["controller_type"] == "pid" and values["kp"] == pytest.approx(report["gains"]["kp"])
    assert main(["autotune", "--hysteresis", "0"]) == 0
    out = capsys.readouterr().out
    assert "Pu = 0.1 s" in out and "Pu = 2h, the sampling limit" in out and "Kp = Ku/3.2" in out
