"""
Issue 5, bad configuration: broken experiment files and params files, bad parameter values at start and at run time.

Each gives one clear line naming the file, the key and what was expected (no traceback); a broken experiment file starts
no node; a node refuses a bad start value (exit 2) and keeps its configuration when a run-time value is rejected.
"""
from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

from tests.rosgraph import NodeProcess, ros_context, ros_env, wait_until

pytestmark = pytest.mark.ros

ROOT = Path(__file__).resolve().parents[1]
DOMAIN_ID = 66
PID = yaml.safe_load((ROOT / "config" / "pid_setpoint.yaml").read_text())


def broken(tmp_path, name: str, text: str | None = None, **changes) -> Path:
    path = tmp_path / f"{name}.yaml"
    if text is None:
        data = {**PID, **changes}
        text = yaml.safe_dump({k: v for k, v in data.items() if v is not None})
    path.write_text(text)
    return path


EXPERIMENT_CASES = {
    "syntax_error": (dict(text="name: x\nh: [0.05\nduration: 10\n"), "not valid YAML"),
    "unknown_key": (dict(controler={"type": "pid"}), "controler: unknown key; expected one of ["),
    "wrong_type": (dict(h="fast"), "h: expected a positive number, got 'fast'"),
    "negative_gain": (dict(controller={**PID["controller"], "gains": {**PID["controller"]["gains"], "kp": -1.0}}),
                      "controller.gains: kp"),
    "unknown_controller": (dict(controller={**PID["controller"], "type": "pidd"}),
                           "controller.type: expected one of ['pid', 'npid', 'tdof_npid'], got 'pidd'"),
    "bad_mode": (dict(graph={"mode": "fast"}), "graph.mode: expected one of ['lockstep', 'realtime'], got 'fast'"),
    "bad_respawn": (dict(graph={"respawn": "yes"}), "graph.respawn: expected true or false, got 'yes'"),
    "missing_key": (dict(h=None), "h: expected a value (required key missing)"),
}


@pytest.mark.parametrize("case", sorted(EXPERIMENT_CASES))
def test_broken_experiment_file_gives_one_line_and_starts_no_node(tmp_path, monkeypatch, capsys, case):
    from reactor_sim.tools import cli

    changes, expected = EXPERIMENT_CASES[case]
    path = broken(tmp_path, case, **changes)
    started = []
    monkeypatch.setattr(subprocess, "Popen", lambda *a, **k: started.append(a) or pytest.fail("a node was started"))
    code = cli.main(["run", str(path)])
    err = capsys.readouterr().err
    assert code == 2, err
    assert started == []
    assert err.count("\n") == 1 and "Traceback" not in err, err
    assert err.startswith(f"reactor-sim run: error: {path}: ") and expected in err, err


def test_missing_experiment_file_gives_one_line_and_starts_no_node(tmp_path, monkeypatch, capsys):
    from reactor_sim.tools import cli

    monkeypatch.setattr(subprocess, "Popen", lambda *a, **k: pytest.fail("a node was started"))
    path = tmp_path / "nowhere.yaml"
    assert cli.main(["run", str(path)]) == 2
    assert capsys.readouterr().err == f"reactor-sim run: error: {path}: experiment file not found\n"


def test_broken_experiment_file_through_the_command_line(tmp_path):
    """The same through the installed command: exit 2, one line on stderr, nothing on stdout."""
    path = broken(tmp_path, "cli_unknown_key", plant={"initial_state": [0, 0, 25], "temprature": 3})
    result = subprocess.run([sys.executable, "-m", "reactor_sim.tools.cli", "run", str(path)], capture_output=True,
                            text=True, timeout=60, env=ros_env(DOMAIN_ID))
    assert result.returncode == 2 and result.stdout == ""
    assert result.stderr == (f"reactor-sim run: error: {path}: plant.temprature: unknown key; expected one of "
                             f"['arrhenius_unit', 'initial_state', 'parameters']\n")


PARAMS_CASES = {
    "syntax_error": ("/**:\n  ros__parameters:\n    kp: [1.0, 2.0\n", "not valid YAML"),
    "unknown_key": ("/**:\n  ros__parameters:\n    kpp: 1.0\n", "kpp: unknown parameter of node controller"),
    "wrong_type": ("/**:\n  ros__parameters:\n    kp: fast\n", "kp: expected a double, got 'fast'"),
    "out_of_range": ("/**:\n  ros__parameters:\n    kp: -1.0\n",
                     "kp: -1.0 out of range [0.0, 1.7976931348623157e+308]"),
    "bad_value": ("/**:\n  ros__parameters:\n    controller_type: pidd\n",
                  "controller_type='pidd': expected one of ['pid', 'npid', 'tdof_npid']"),  # the run-time wording
}


@pytest.mark.parametrize("case", sorted(PARAMS_CASES) + ["missing_file"])
def test_broken_params_file_gives_one_line_and_the_node_does_not_start(tmp_path, case):
    """
    `controller --ros-args --params-file FILE` (as `ros2 run reactor_sim controller` with a tuned file).

    Exit 2 before the node spins, one line naming the file, the key and the expectation.
    """
    path = tmp_path / f"{case}.params.yaml"
    if case == "missing_file":
        expected = "params file not found"
    else:
        text, expected = PARAMS_CASES[case]
        path.write_text(text)
    with NodeProcess.start(["controller", "--ros-args", "--params-file", str(path)], ros_env(DOMAIN_ID)) as node:
        code = node.wait(timeout=30.0)
        output = node.output()
    lines = [line for line in output.splitlines() if "RTPS_TRANSPORT_SHM" not in line]
    assert code == 2, output
    assert "Traceback" not in output, output
    assert len(lines) == 1 and lines[0].startswith("controller: error: ") and str(path) in lines[0], output
    assert expected in lines[0], output


def test_tuned_params_file_starts_the_controller(tmp_path):
    """The params file `reactor-sim tune` writes is accepted as it is (the check refuses only bad files)."""
    with NodeProcess.start(["controller", "--ros-args", "-r", f"__ns:=/tuned_params_{os.getpid()}", "--params-file",
                            str(ROOT / "config" / "tuned_tdof_npid.params.yaml")], ros_env(DOMAIN_ID)) as node:
        with pytest.raises(subprocess.TimeoutExpired):
            node.wait(timeout=4.0)
        assert node.alive(), node.output()


@pytest.mark.parametrize("argument, expected", [
    ("failsafe_u:=1.5", "failsafe_u"),
    ("controller_timeout:=0.0", "controller_timeout"),
    ("initial_state:=[0.0,25.0]", "initial_state=[0.0, 25.0]: expected three finite numbers [C_A, C_B, T]"),
    ("arrhenius_unit:=rankine", "arrhenius_unit='rankine': expected one of ['celsius', 'kelvin']"),
    ("initial_state:=[0.0,0.0,-5.0]", "T(0) = -5 °C lies in -7.083…0 °C, where the celsius Arrhenius law"),
])
def test_bad_start_parameter_of_the_plant_gives_one_line_and_exit_2(argument, expected):
    with NodeProcess.start(["plant", "--ros-args", "-p", argument], ros_env(DOMAIN_ID)) as node:
        code = node.wait(timeout=30.0)
        output = node.output()
    lines = [line for line in output.splitlines() if "RTPS_TRANSPORT_SHM" not in line]
    assert code == 2 and "Traceback" not in output, output
    assert len(lines) == 1 and lines[0].startswith("plant: error: ") and expected in lines[0], output


def test_run_time_rejection_names_parameter_value_and_range_and_keeps_the_configuration():
    """
    A SetParameters call on a running controller.

    Out-of-range, NaN, unknown law, σ = 0 rejected with the name, the value and what is allowed; an atomic change with
    one bad value changes nothing.
    """
    import rclpy
    from rcl_interfaces.srv import GetParameters, SetParameters, SetParametersAtomically
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.parameter import Parameter, parameter_value_to_python

    with NodeProcess.start(["controller", "--ros-args", "-r", f"__ns:=/runtime_params_{os.getpid()}",
                            "-p", "kp:=1.7684",
                            "-p", "controller_type:=npid", "-p", "sigma:=2.0"], ros_env(DOMAIN_ID)) as node, \
            ros_context(DOMAIN_ID) as context:
        client_node = rclpy.create_node("param_client", context=context)
        executor = SingleThreadedExecutor(context=context)
        executor.add_node(client_node)

        def call(kind, service, request):
            client = client_node.create_client(kind, f"/runtime_params_{os.getpid()}/controller/{service}")
            assert client.wait_for_service(timeout_sec=30.0), node.output()
            future = client.call_async(request)
            executor.spin_until_future_complete(future, timeout_sec=30.0)
            return future.result()

        cases = [("kp", -1.0), ("ki", float("nan")), ("controller_type", "pidd"), ("sigma", 0.0), ("n", 0.0)]
        results = call(SetParameters, "set_parameters", SetParameters.Request(
            parameters=[Parameter(name, value=value).to_parameter_msg() for name, value in cases])).results
        atomic = call(SetParametersAtomically, "set_parameters_atomically", SetParametersAtomically.Request(
            parameters=[Parameter("kp", value=3.0).to_parameter_msg(),
                        Parameter("sigma", value=-1.0).to_parameter_msg()])).result
        values = call(GetParameters, "get_parameters", GetParameters.Request(
            names=["kp", "ki", "controller_type", "sigma", "n"])).values
        wait_until(lambda: True, 0.0)
        client_node.destroy_node()
        executor.shutdown()
        assert node.alive()
    reasons = [r.reason for r in results]
    assert not any(r.successful for r in results) and not atomic.successful
    assert reasons[0] == "kp: -1.0 out of range [0.0, 1.7976931348623157e+308]"       # the words a start value gets
    assert reasons[1] == "ki=nan: expected a finite number >= 0"
    assert reasons[2] == "controller_type='pidd': expected one of ['pid', 'npid', 'tdof_npid']"
    assert reasons[3] == "sigma=0.0: expected a number > 0"
    assert reasons[4] == "n=0.0: expected a finite number > 0"
    assert atomic.reason.startswith("sigma=-1.0") or "sigma" in atomic.reason
    assert [parameter_value_to_python(v) for v in values] == [1.7684, 3.2153, "npid", 2.0, 10.0]
