"""
`reactor-sim run` as a user meets it.

A bad file stops it before any node starts; Ctrl-C or SIGTERM stops every child within seconds; a killed node, a silent
controller in lockstep or a safety alarm ends the run with exit 1 and the reason (real processes over Fast DDS, own
domain ids).
"""
from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import yaml

from tests.rosgraph import NodeProcess, processes_with, ros_env, wait_until

pytestmark = pytest.mark.ros

ROOT = Path(__file__).resolve().parents[1]
PID_SETPOINT = ROOT / "config" / "pid_setpoint.yaml"
RUN = [sys.executable, "-m", "reactor_sim.tools.cli", "run"]
NODES = ("plant", "controller", "setpoint", "disturbance")


def experiment_file(tmp_path, **graph) -> Path:
    data = yaml.safe_load(PID_SETPOINT.read_text())
    data["graph"].update(graph)
    path = tmp_path / "experiment.yaml"
    path.write_text(yaml.safe_dump(data))
    return path


def node_pids(namespace: str) -> dict[str, int]:
    pids = {}
    for name in NODES:
        found = [pid for pid in processes_with(f"__ns:=/{namespace}")
                 if f"bin/{name} " in Path(f"/proc/{pid}/cmdline").read_bytes().replace(b"\0", b" ").decode()]
        if found:
            pids[name] = found[0]
    return pids


def start_run(arguments, domain_id, namespace) -> tuple[NodeProcess, dict]:
    """Start the runner; wait until its graph runs; return it and its four nodes' pids."""
    runner = NodeProcess.start([*RUN, *arguments, "--namespace", namespace, "--domain-id", str(domain_id)],
                               ros_env(domain_id))
    assert wait_until(lambda: "run started" in runner.output(), timeout=60), runner.output()
    pids = node_pids(namespace)
    assert len(pids) == 4, pids
    return runner, pids


def exit_code(runner: NodeProcess, timeout: float) -> int:
    try:
        return runner.wait(timeout=timeout)
    except subprocess.TimeoutExpired:
        pytest.fail(f"runner still running after {timeout} s:\n{runner.output()}")


def test_bad_experiment_file_is_one_line_and_starts_nothing(tmp_path):
    path = tmp_path / "bad.yaml"
    data = yaml.safe_load(PID_SETPOINT.read_text())
    data["controller"]["gains"]["kp"] = -1.0
    path.write_text(yaml.safe_dump(data))
    result = subprocess.run([*RUN, str(path), "--namespace", "bad_file_ns", "--domain-id", "20"],
                            env=ros_env(20), capture_output=True, text=True, timeout=60)
    assert result.returncode == 2
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and str(path) in lines[0] and "kp" in lines[0], result.stderr
    assert not processes_with("__ns:=/bad_file_ns")
    missing = subprocess.run([*RUN, str(tmp_path / "none.yaml")], env=ros_env(20), capture_output=True, text=True)
    assert missing.returncode == 2 and "not found" in missing.stderr and len(missing.stderr.splitlines()) == 1


@pytest.mark.parametrize("sig, domain_id", [(signal.SIGINT, 21), (signal.SIGTERM, 22)],
                         ids=["ctrl-c", "sigterm"])
def test_signal_stops_every_child(sig, domain_id):
    namespace = f"stop_{sig.name.lower()}"
    runner, pids = start_run([str(PID_SETPOINT), "--mode", "realtime"], domain_id, namespace)
    try:
        time.sleep(0.5)
        runner.signal(sig)
        started = time.monotonic()
        code = exit_code(runner, 15)
        assert time.monotonic() - started < 10
        assert code == 130, runner.output()
        assert "interrupted" in runner.output()
        assert wait_until(lambda: not processes_with(f"__ns:=/{namespace}"), timeout=2)
        for pid in pids.values():
            with pytest.raises(ProcessLookupError):
                os.kill(pid, 0)
    finally:
        runner.kill_group()
        for pid in processes_with(f"__ns:=/{namespace}"):
            os.killpg(pid, signal.SIGKILL)


def test_killed_node_fails_the_run_naming_it():
    namespace = "kill_controller"
    runner, pids = start_run([str(PID_SETPOINT), "--mode", "realtime"], 23, namespace)
    try:
        time.sleep(0.5)
        os.kill(pids["controller"], signal.SIGKILL)
        code = exit_code(runner, 20)
        assert code == 1
        assert "node 'controller' exited with code -9" in runner.output()
        assert wait_until(lambda: not processes_with(f"__ns:=/{namespace}"), timeout=2)
    finally:
        runner.kill_group()
        for pid in processes_with(f"__ns:=/{namespace}"):
            os.killpg(pid, signal.SIGKILL)


def test_lockstep_waits_for_a_stuck_controller_and_ctrl_c_stops_every_node(tmp_path):
    """
    A stopped (SIGSTOP) controller is a slow node in lockstep, not a gone one.

    Past three times its controller_timeout the run still waits and names it; SIGTERM then stops every node (the frozen
    one too).
    """
    namespace = "stuck_controller"
    path = experiment_file(tmp_path, controller_timeout=1.0)
    data = yaml.safe_load(path.read_text())
    data["duration"] = 20000.0
    path.write_text(yaml.safe_dump(data))
    runner, pids = start_run([str(path), "--mode", "lockstep"], 24, namespace)
    try:
        time.sleep(0.5)
        os.kill(pids["controller"], signal.SIGSTOP)
        assert wait_until(lambda: "stopped process(es): controller" in runner.output() or not runner.alive(), 60)
        time.sleep(3.0)
        assert runner.alive(), runner.output()
        runner.signal(signal.SIGTERM)
        code = exit_code(runner, 60)
        assert code == 130, runner.output()
        assert "controller did not stop on SIGINT" not in runner.output()
        assert wait_until(lambda: not processes_with(f"__ns:=/{namespace}"), timeout=2)
    finally:
        runner.kill_group()
        for pid in processes_with(f"__ns:=/{namespace}"):
            os.killpg(pid, signal.SIGKILL)


def test_safety_limit_alarm_ends_the_run(tmp_path):
    """PID overshoots to ~67 °C after the 25 → 50 °C step: a 40 °C limit raises the plant's ERROR alarm."""
    namespace = "safety_alarm"
    path = experiment_file(tmp_path, safety_limit=40.0)
    runner = NodeProcess.start([*RUN, str(path), "--namespace", namespace, "--domain-id", "25"], ros_env(25))
    try:
        code = exit_code(runner, 60)
        assert code == 1, runner.output()
        assert "alarm from /safety_alarm/plant" in runner.output() and "beyond safety_limit 40" in runner.output()
        assert not processes_with(f"__ns:=/{namespace}")
    finally:
        runner.kill_group()
