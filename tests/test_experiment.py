"""Experiment files: the thesis files load; every broken file gives one clear error naming file and key."""
import json
import subprocess
import sys

import pytest

from conftest import CONFIG, ROOT
from reactor_control.loop.experiment import ExperimentError, load_experiment

pytestmark = pytest.mark.core

GOOD = (CONFIG / "pid_setpoint.yaml").read_text()


def test_thesis_files_load():
    for path in sorted(CONFIG.glob("*_setpoint.yaml")) + sorted(CONFIG.glob("*_disturbance.yaml")):
        experiment = load_experiment(path)
        assert experiment.h == 0.05 and experiment.steps == 4000


@pytest.mark.parametrize("text,message", [
    ("name: x\nh: [0.05\n", "not valid YAML"),
    (GOOD.replace("h: 0.05", "h: -0.05"), "h: expected a positive number"),
    (GOOD.replace("h: 0.05", "h: fast"), "h: expected a positive number, got 'fast'"),
    (GOOD.replace("duration: 200.0", "duration: 200.01"), "duration: expected a whole number of samples"),
    (GOOD + "colour: red\n", "colour: unknown key"),
    (GOOD.replace("type: pid", "type: pi"), "controller.type: expected one of"),
    (GOOD.replace("kp: 1.7684", "kp: -1.7684"), "kp must be finite and >= 0"),
    (GOOD.replace("kp: 1.7684", "kq: 1.7684"), "controller.gains.kq: unknown key"),
    (GOOD.replace("initial_state: [0.0, 0.0, 25.0]", "initial_state: [0.0, 25.0]"), "plant.initial_state"),
    (GOOD.replace("arrhenius_unit: celsius", "arrhenius_unit: rankine"), "plant.arrhenius_unit"),
    (GOOD.replace("profile: step", "profile: stair"), "setpoint.profile: unknown profile"),
    (GOOD.replace("kind: setpoint", "kind: speed"), "metrics.kind"),
    (GOOD.replace("mode: lockstep", "mode: turbo"), "graph.mode"),
    ("- a\n- b\n", "expected a mapping"),
])
def test_broken_files(tmp_path, text, message):
    path = tmp_path / "broken.yaml"
    path.write_text(text)
    with pytest.raises(ExperimentError, match=message) as info:
        load_experiment(path)
    assert str(path) in str(info.value)


def test_missing_file():
    with pytest.raises(ExperimentError, match="not found"):
        load_experiment("/nonexistent/experiment.yaml")


def test_cli_reports_one_line_error(tmp_path):
    path = tmp_path / "bad.yaml"
    path.write_text(GOOD.replace("kp: 1.7684", "kp: .nan"))
    result = subprocess.run([sys.executable, "-m", "reactor_sim.tools.cli", "simulate", str(path)], cwd=ROOT,
                            capture_output=True, text=True)
    assert result.returncode == 2
    assert "Traceback" not in result.stderr and "controller.gains.kp" in result.stderr
    assert len(result.stderr.strip().splitlines()) == 1


def test_simulate_json_csv_and_plot(tmp_path):
    csv_path, png = tmp_path / "run.csv", tmp_path / "run.png"
    result = subprocess.run([sys.executable, "-m", "reactor_sim.tools.cli", "simulate",
                             str(CONFIG / "pid_setpoint.yaml"), "--json", "--csv", str(csv_path), "--plot", str(png)],
                            cwd=ROOT,
                            capture_output=True, text=True, check=True)
    report = json.loads(result.stdout)
    assert report["metrics"]["Mp"] == pytest.approx(70.96, abs=0.01)
    assert len(csv_path.read_text().splitlines()) == 4002
    assert png.stat().st_size > 10000
