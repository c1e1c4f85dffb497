"""
Issue 11, bad input without a ROS graph.

The inputs of the adversarial probe that hung, grew without bound or ended in a traceback, each fed as the issue gives
it. Every one is one line on stderr, exit 2, nothing started (subprocess.Popen spied), or a finite, defined result.
"""
from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from conftest import CONFIG
from reactor_sim import bounded_yaml
from reactor_sim.plant import metrics
from reactor_control.loop.experiment import ExperimentError, experiment_from_text, load_experiment
from reactor_sim.tools import cli
from reactor_sim.tools.bag import EXPERIMENT_KEY, BagWriter

pytestmark = pytest.mark.core

BASE = (CONFIG / "pid_setpoint.yaml").read_text()
#: 10 nested levels of 9 aliases each: 9**10 = 3.5e9 strings once expanded.
ALIAS_BOMB = "a0: &a0 [x, x, x, x, x, x, x, x, x]\n" + "".join(
    f"a{i}: &a{i} [{', '.join([f'*a{i - 1}'] * 9)}]\n" for i in range(1, 10)) + "description: *a9\n"
BOMB = BASE.replace('description: "Thesis setpoint test (Table 5.4): PID-TL, 25 -> 50 degC at t = 0, integral '
                    'preset to u = 0."\n', "") + ALIAS_BOMB


def one_line_error(argv, capsys, monkeypatch, command=None) -> str:
    """Run `reactor-sim ARGV` in this process: exit 2, one line on stderr, nothing on stdout, no node started."""
    monkeypatch.setattr(subprocess, "Popen", lambda *a, **k: pytest.fail("a node was started"))
    code = cli.main(argv)
    out, err = capsys.readouterr()
    assert code == 2, err
    assert out == "" and err.count("\n") == 1 and "Traceback" not in err, err
    assert err.startswith(f"reactor-sim {command or argv[0]}: error: "), err
    return err.strip()


def write(tmp_path, name, text) -> Path:
    path = tmp_path / name
    path.write_text(text)
    return path


# --- 1, 2: bounded input ------------------------------------------------------------------------------------
@pytest.mark.parametrize("argv", [["simulate", "{}"], ["run", "{}"], ["analyze", "BAG", "--experiment", "{}"],
                                  ["record", "NEW", "--experiment", "{}"]])
def test_alias_bomb_experiment_is_refused_by_every_command(tmp_path, capsys, monkeypatch, argv):
    path = write(tmp_path, "bomb.yaml", BOMB)
    argv = [a.replace("{}", str(path)).replace("BAG", str(tmp_path)).replace("NEW", str(tmp_path / "new"))
            for a in argv]
    err = one_line_error(argv, capsys, monkeypatch)
    assert err.endswith(f"{path}: not valid YAML: alias *a0 refused (aliases are not allowed in experiment "
                        f"files) (line 20, column 10)"), err
    assert not (tmp_path / "new").exists()


def simulated_bag(path, experiment_text: str):
    writer = BagWriter(path)
    writer.set_custom_data(EXPERIMENT_KEY, experiment_text)
    writer.add_topic("/pid_setpoint/temperature", "sensor_msgs/msg/Temperature")
    from test_bag import _stamped
    writer.write("/pid_setpoint/temperature", 0, _stamped("sensor_msgs/msg/Temperature", 0, temperature=25.0,
                                                          variance=0.0))
    writer.close()
    return path


def test_alias_bomb_stored_in_a_bag_is_refused_by_analyze_and_ignored_by_replay(tmp_path, capsys, monkeypatch):
    from reactor_sim.tools.bag import open_reader
    from reactor_sim.tools.commands.replay import recorded_namespace

    bag = simulated_bag(tmp_path / "bomb_bag", BOMB)
    err = one_line_error(["analyze", str(bag)], capsys, monkeypatch)
    assert "stored experiment" in err and "alias *a0 refused" in err, err
    reader = open_reader(bag)
    try:
        assert recorded_namespace(reader) == "/pid_setpoint"  # the topics' prefix; the bomb never expanded
    finally:
        reader.close()
    with pytest.raises(ExperimentError, match="alias"):
        experiment_from_text(BOMB, "stored")


def test_fifo_experiment_file_and_fifo_mcap_are_refused_without_blocking(tmp_path, capsys, monkeypatch):
    fifo = tmp_path / "fifo.yaml"
    os.mkfifo(fifo)
    assert one_line_error(["simulate", str(fifo)], capsys, monkeypatch).endswith(
        f"{fifo}: the experiment file is a FIFO, not a regular file")
    good = simulated_bag(tmp_path / "good", BASE)
    bag = tmp_path / "fifo_bag"
    bag.mkdir()
    shutil.copy(good / "metadata.yaml", bag / "metadata.yaml")
    os.mkfifo(bag / "good.mcap")
    for command in ("analyze", "replay"):
        assert one_line_error([command, str(bag)], capsys, monkeypatch).endswith(
            f"{bag}/good.mcap: the bag's storage file is not a regular file; refused")


def test_100_mb_experiment_file_is_refused_after_reading_one_mib(tmp_path, capsys, monkeypatch):
    path = tmp_path / "huge.yaml"
    with open(path, "w") as handle:
        handle.write(BASE + "# ")
        handle.truncate(100 * 2**20)
    for command in ("simulate", "run"):
        assert one_line_error([command, str(path)], capsys, monkeypatch).endswith(
            f"{path}: the experiment file is larger than {bounded_yaml.MAX_BYTES} bytes; refused")


def test_bounded_yaml_reads_yaml_1_2_floats_refuses_duplicates_depth_and_long_integers():
    assert bounded_yaml.loads("a: 1.0e12\nb: 1e12\nc: -2.5E-3\nd: 12\ne: .inf\nf: 0x1F\n", "s") == \
        {"a": 1e12, "b": 1e12, "c": -2.5e-3, "d": 12, "e": float("inf"), "f": 31}
    assert isinstance(bounded_yaml.loads("a: 1.0e12", "s")["a"], float)
    with pytest.raises(bounded_yaml.BoundedYAMLError, match=r"^s: not valid YAML: duplicate key 'h' \(line 2"):
        bounded_yaml.loads("h: 0.05\nh: 0.1\n", "s")
    with pytest.raises(bounded_yaml.BoundedYAMLError, match="nested deeper than 32 levels"):
        bounded_yaml.loads("x: " + "[" * 40 + "]" * 40, "s")
    with pytest.raises(bounded_yaml.BoundedYAMLError, match="integer of 500 digits"):
        bounded_yaml.loads("x: " + "9" * 500, "s")


# --- the traceback list --------------------------------------------------------------------------------------
GRAPH = "graph: {mode: lockstep, namespace: pid_setpoint}"
TRACEBACK_CASES = {
    "h_1e-320": (BASE.replace("h: 0.05", "h: 1e-320"), "h: expected a sample time of at least 1e-06 s, got 1e-320"),
    "400_digit_integer": (BASE.replace("duration: 200.0", "duration: " + "9" * 400),
                          "duration: expected a positive number, got 9999"),
    "duration_1e12": (BASE.replace("duration: 200.0", "duration: 1e12"),
                      "duration: expected at most 2000000 samples of h = 0.05 (100000 s), got 1000000000000.0"),
    "duration_1.0e12": (BASE.replace("duration: 200.0", "duration: 1.0e12"),
                        "duration: expected at most 2000000 samples of h = 0.05 (100000 s), got 1000000000000.0"),
    "mixed_key_types": (BASE + "1: 2\n", "1: expected a key that is a string, got int 1"),
    "namespace_1abc": (BASE.replace(GRAPH, "graph: {namespace: 1abc}"),
                       "graph.namespace: expected a ROS name (ASCII letters, digits, _ and /; token '1abc' starts "
                       "with a digit), got '1abc'"),
    "namespace_double_slash": (BASE.replace(GRAPH, "graph: {namespace: a//b}"), "empty token ('//')), got 'a//b'"),
    "namespace_unicode": (BASE.replace(GRAPH, "graph: {namespace: réacteur}"),
                          "token 'réacteur' has a character other than ASCII letters, digits and _"),
    "name_300_characters": (BASE.replace("name: pid_setpoint", "name: " + "n" * 300).replace(GRAPH, ""),
                            "name: expected a ROS name (ASCII letters, digits, _ and /; 300 characters, at most "
                            "100), got 'nnnn"),
    "controller_timeout_soon": (BASE.replace(GRAPH, "graph: {controller_timeout: soon}"),
                                "graph.controller_timeout: expected a positive number, got 'soon'"),
    "controller_timeout_0": (BASE.replace(GRAPH, "graph: {controller_timeout: 0}"),
                             "graph.controller_timeout: expected a positive number, got 0"),
    "controller_timeout_nan": (BASE.replace(GRAPH, "graph: {controller_timeout: .nan}"),
                               "graph.controller_timeout: expected a positive number, got nan"),
    "safety_limit_-1": (BASE.replace(GRAPH, "graph: {safety_limit: -1}"),
                        "graph.safety_limit: expected a positive number, got -1"),
    "real_time_factor_1e9": (BASE.replace(GRAPH, "graph: {real_time_factor: 1e9}"),
                             "graph.real_time_factor: expected a number in [0.001, 1000], got 1000000000.0"),
    "duplicate_keys": (BASE + "h: 0.1\n", "not valid YAML: duplicate key 'h' (line 20, column 1)"),
}


@pytest.mark.parametrize("case", sorted(TRACEBACK_CASES))
@pytest.mark.parametrize("command", ["run", "simulate"])
def test_experiment_that_gave_a_traceback_is_one_line_before_any_node(tmp_path, capsys, monkeypatch, case,
                                                                      command):
    text, expected = TRACEBACK_CASES[case]
    path = write(tmp_path, f"{case}.yaml", text)
    err = one_line_error([command, str(path)], capsys, monkeypatch)
    assert err.startswith(f"reactor-sim {command}: error: {path}: ") and expected in err, err


def test_non_utf8_experiment_names_the_file_and_the_byte(tmp_path, capsys, monkeypatch):
    path = tmp_path / "latin1.yaml"
    path.write_bytes(BASE.replace("Thesis", "Th\xe9sis").encode("latin-1"))
    assert one_line_error(["simulate", str(path)], capsys, monkeypatch) == (
        f"reactor-sim simulate: error: {path}: not UTF-8 text: byte 0xe9 at offset 35 (line 2)")


def test_yaml_1_2_float_in_an_experiment_is_a_number(tmp_path):
    path = write(tmp_path, "floats.yaml", BASE.replace("h: 0.05", "h: 5.0e-2").replace("duration: 200.0",
                                                                                       "duration: 2.0e2"))
    experiment = load_experiment(path)
    assert experiment.h == 0.05 and experiment.duration == 200.0 and experiment.steps == 4000


@pytest.mark.parametrize("argv, expected", [
    (["run", "EXP", "--csv", "DIR"], "--csv DIR: is a directory; give a file name"),
    (["simulate", "EXP", "--csv", "DIR"], "--csv DIR: is a directory; give a file name"),
    (["simulate", "EXP", "--plot", "DIR"], "--plot DIR: is a directory; give a file name ending in .png"),
    (["analyze", "DIR", "--plot", "DIR"], "--plot DIR: is a directory; give a file name ending in .png"),
    (["run", "EXP", "--domain-id", "-1"], "--domain-id -1: expected a ROS domain id in [0, 232]"),
    (["run", "EXP", "--domain-id", "300"], "--domain-id 300: expected a ROS domain id in [0, 232]"),
    (["run", "EXP", "--namespace", "1abc"], "--namespace: '1abc' is not a ROS namespace: token '1abc' starts with "
                                            "a digit"),
    (["run", "EXP", "--bag", "DIR"], "--bag DIR: exists already; not overwriting it (choose a new bag directory)"),
    (["replay", "DIR", "--namespace", "a//b"], "--namespace: 'a//b' is not a ROS namespace: empty token ('//')"),
    (["record", "DIR/new", "--namespace", "é"], "--namespace: 'é' is not a ROS namespace: token 'é' has a "
                                                "character other than ASCII letters, digits and _"),
])
def test_bad_command_line_values_are_one_line_before_any_work(tmp_path, capsys, monkeypatch, argv, expected):
    directory = tmp_path / "out"
    directory.mkdir()
    argv = [a.replace("EXP", str(CONFIG / "pid_setpoint.yaml")).replace("DIR", str(directory)) for a in argv]
    err = one_line_error(argv, capsys, monkeypatch)
    assert err.endswith(expected.replace("DIR", str(directory))), err
    assert list(directory.iterdir()) == [] and not (tmp_path / "out.png").exists()


def test_bag_truncated_right_after_the_mcap_magic_is_one_line(tmp_path, capsys, monkeypatch):
    good = simulated_bag(tmp_path / "good", BASE)
    bag = tmp_path / "magic"
    bag.mkdir()
    shutil.copy(good / "metadata.yaml", bag / "metadata.yaml")
    (bag / "good.mcap").write_bytes((good / "good.mcap").read_bytes()[:8])
    for command in ("analyze", "replay"):
        err = one_line_error([command, str(bag)], capsys, monkeypatch)
        assert f"{bag}: cannot read the bag (truncated or corrupt?)" in err, err


@pytest.mark.skipif(shutil.which("unshare") is None, reason="needs unshare(1) to drop root's file access")
def test_bag_directory_of_mode_000_is_one_line(tmp_path):
    """Run as an unprivileged user (a user namespace without a mapping: root's files are 'other' there)."""
    bag = simulated_bag(tmp_path / "mode0", BASE)
    os.chmod(bag, 0)
    try:
        for command in ("analyze", "replay"):
            result = subprocess.run(["unshare", "-U", sys.executable, "-m", "reactor_sim.tools.cli", command,
                                     str(bag)], capture_output=True, text=True, timeout=60)
            if "unshare failed" in result.stderr:
                pytest.skip(result.stderr.strip())
            assert result.returncode == 2 and result.stdout == "", result.stderr
            assert result.stderr == f"reactor-sim {command}: error: {bag}: cannot read the bag: Permission denied\n"
    finally:
        os.chmod(bag, 0o755)


# --- 10: metrics of downward steps and schedules ------------------------------------------------------------
def test_downward_step_overshoot_below_the_new_setpoint_is_its_mp():
    """
    50 → 40 °C at t = 5.

    y dips to 39 (1 °C below, 10 % of the 10 °C step), then settles at t = 8: ts is 3 s, from the step.
    """
    t = np.arange(0, 20.01, 0.5)
    ys = np.where(t >= 5, 40.0, 50.0)
    y = np.where(t <= 5, 50.0, np.where(t < 8, 39.0, 40.0))
    m = metrics.setpoint_metrics(t, ys, y)
    assert m["Mp"] == pytest.approx(10.0) and m["ts"] == pytest.approx(3.0)
    assert "steps" not in m and m["undefined"] == {}


def test_schedule_is_measured_step_by_step(tmp_path):
    """
    25 → 50 at t = 0 and 50 → 40 at t = 100 (the PID loop).

    Each step on its own stretch, as a single step experiment gives it; Mp and ts are the worst step's (not 112.9 %
    against the final setpoint from t = 0).
    """
    schedule = write(tmp_path, "schedule.yaml", BASE.replace(
        "setpoint: {profile: step, initial: 25.0, final: 50.0, time: 0.0}",
        "setpoint: {profile: schedule, initial: 25.0, steps: [[0.0, 50.0], [100.0, 40.0]]}"))
    down = write(tmp_path, "down.yaml", BASE
                 .replace("initial_state: [0.0, 0.0, 25.0]", "initial_state: [0.0, 0.0, 50.0]")
                 .replace("initial: 25.0, final: 50.0", "initial: 50.0, final: 40.0")
                 .replace("initial_output: 0.0", "initial_output: steady"))
    from reactor_control.loop.experiment import evaluate
    from reactor_control.loop.simulate import run_experiment

    def measured(path):
        experiment = load_experiment(path)
        result = run_experiment(experiment)
        return evaluate(experiment, result.t, result.ys, result.y, result.u)

    whole, single_down, single_up = measured(schedule), measured(down), measured(CONFIG / "pid_setpoint.yaml")
    first, second = whole["steps"]
    assert (first["t"], first["from"], first["to"]) == (0.0, 25.0, 50.0)
    assert first["Mp"] == pytest.approx(single_up["Mp"]) and first["ts"] == pytest.approx(single_up["ts"])
    assert (second["t"], second["to"]) == (100.0, 40.0) and abs(second["from"] - 50.0) < 0.01
    assert second["Mp"] == pytest.approx(single_down["Mp"], rel=1e-3) and second["Mp"] > 7.0
    assert second["ts"] == pytest.approx(single_down["ts"])
    assert whole["Mp"] == pytest.approx(70.96, abs=0.01) and whole["ts"] == pytest.approx(43.9)
