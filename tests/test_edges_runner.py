"""
Issue 11 against `reactor-sim run`.

Malformed messages never crash the monitor (case 5), a lockstep loop takes samples only from its own members (case 6), a
run whose data are not the experiment's never ends 0 (case 8), children die with their runner and the shared memory of
dead children is reclaimed (case 11).
"""
from __future__ import annotations

import json
import os
import signal
import sys
import time
from pathlib import Path

import pytest

from tests.rosgraph import OWN_NETWORK, NodeProcess, processes_with, ros_context, ros_env, wait_until
from tests.test_faults_processes import child_pid, experiment_file, unique

pytestmark = pytest.mark.ros

DOMAIN_ID = 127


def start_runner(path: Path, *extra, prefix=(), **env) -> NodeProcess:
    return NodeProcess.start([*prefix, sys.executable, "-m", "reactor_sim.tools.cli", "run", str(path), *extra],
                             ros_env(DOMAIN_ID, **env))


def wait_started(runner: NodeProcess) -> None:
    assert wait_until(lambda: "run started" in runner.output() or not runner.alive(), 120), runner.output()
    assert runner.alive(), runner.output()


def test_malformed_messages_never_crash_the_monitor(tmp_path):
    """
    Real time (a hand-published value is an override there).

    One JointState with an empty `position` on control_input, disturbance, controller_state and concentrations each; the
    runner's monitor ignores them, warns of the override, the run ends with its metrics and no traceback.
    """
    import rclpy
    from sensor_msgs.msg import JointState

    from reactor_sim.ros.qos import SAMPLE_QOS

    name = unique("malformed")
    path = experiment_file(tmp_path, "pid_setpoint", name, 10.0, mode="realtime")
    with ros_context(DOMAIN_ID) as context:
        node = rclpy.create_node("malformed_publisher", namespace=f"/{name}", context=context)
        publishers = [node.create_publisher(JointState, topic, SAMPLE_QOS)
                      for topic in ("control_input", "disturbance", "controller_state", "concentrations")]
        with start_runner(path, "--json", "--csv", str(tmp_path / "run.csv")) as runner:
            wait_started(runner)
            empty = JointState()
            empty.header.stamp.sec = 2
            for publisher in publishers:
                publisher.publish(empty)
            assert wait_until(lambda: not runner.alive(), 120), runner.output()
            code = runner.wait(1.0)
            output = runner.output()
        node.destroy_node()
    assert "Traceback" not in output, output
    assert code == 0, output
    assert f"publishers on /{name}/control_input" in output and "overrides the graph's (real time)" in output
    report = json.loads(next(line for line in output.splitlines() if line.startswith("{")))
    assert report["complete"] is True and report["faults"] == []
    assert f"/{name}/control_input" in report["overrides"]
    assert report["malformed_messages"].get("control_input") == 1
    assert report["metrics"]["IAE"] > 0


def test_graph_connects_only_once_both_ends_of_every_link_have_matched():
    """
    The monitor's readiness (Monitor.connected) takes reader-side matches too, the nodes' and its own.

    A writer can match a reader before the reader matches it, and a volatile reader drops what comes before (the
    monitor lost setpoint samples 0 ... 0.55 s of a real-time run beside two CPU burners): with every writer reported
    matched, the graph is not connected while a node reports a reader with no matched publisher or while the monitor's
    own readers have not matched the graph's publishers; a best-effort publisher (which no reliable reader matches) is
    not waited for.
    """
    import rclpy
    from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from sensor_msgs.msg import JointState, Temperature

    from reactor_control.loop.experiment import load_experiment
    from reactor_sim.ros.qos import SAMPLE_QOS
    from reactor_sim.tools.monitor import Monitor

    namespace = unique("both_ends")
    experiment = load_experiment(Path(__file__).resolve().parents[1] / "config" / "pid_setpoint.yaml")
    monitor = Monitor(experiment, "realtime", namespace, False, False)
    with ros_context(DOMAIN_ID) as context:
        node = monitor.create_node(context)
        executor = SingleThreadedExecutor(context=context)
        executor.add_node(node)

        def report(reader_counts: dict) -> None:
            statuses = {}
            for (name, topic), count in monitor.expected_readers().items():
                statuses.setdefault(name, []).append(KeyValue(key=f"subscribers {topic}", value=str(count)))
            for (name, topic), count in reader_counts.items():
                statuses[name].append(KeyValue(key=f"publishers /{namespace}/{topic}", value=str(count)))
            monitor.on_diagnostics(DiagnosticArray(status=[
                DiagnosticStatus(name=f"/{namespace}/{name}", values=values) for name, values in statuses.items()]))

        matched = {("controller", "temperature"): 1, ("controller", "setpoint"): 1,
                   ("plant", "control_input"): 1, ("plant", "disturbance"): 1}
        report(matched)
        assert not monitor.connected()          # the monitor's own readers have matched nothing yet
        writers = rclpy.create_node("writers", namespace=f"/{namespace}", context=context)
        executor.add_node(writers)
        keep = [writers.create_publisher(Temperature, topic, SAMPLE_QOS) for topic in ("true_temperature", "setpoint")]
        keep.append(writers.create_publisher(JointState, "control_input", SAMPLE_QOS))
        assert wait_until(lambda: executor.spin_once(timeout_sec=0.05) or monitor.connected(), 30)
        report({**matched, ("controller", "setpoint"): 0})
        assert not monitor.connected()          # a node's reader without its writer
        report(matched)
        assert monitor.connected()
        keep.append(writers.create_publisher(Temperature, "setpoint", QoSProfile(
            depth=10, reliability=ReliabilityPolicy.BEST_EFFORT)))
        keep.append(writers.create_publisher(Temperature, "setpoint", SAMPLE_QOS))
        assert wait_until(lambda: executor.spin_once(timeout_sec=0.05) or
                          node.count_publishers(f"/{namespace}/setpoint") == 3, 30)
        assert not monitor.connected()          # the second reliable setpoint publisher: 1 matched of 2 needed
        report({**matched, ("controller", "setpoint"): 2})
        assert wait_until(lambda: executor.spin_once(timeout_sec=0.05) or monitor.connected(), 30)
        executor.shutdown()
        writers.destroy_node()
        node.destroy_node()


@pytest.mark.parametrize("intruder", ["second_controller", "nan_control_input", "foreign_setpoint"])
def test_foreign_publisher_in_a_lockstep_loop_stops_the_run_with_exit_4(tmp_path, intruder):
    """
    A second controller in the namespace of a lockstep run stops the runner with exit 4, naming it.

    A second controller started in the namespace of a lockstep run, NaN control_input at 1 kHz stamped with the plant's
    current sample, foreign finite setpoints: the runner stops with exit 4 naming the topic and the publishers, instead
    of ending 0 with an IAE of another experiment.
    """
    import rclpy
    from sensor_msgs.msg import JointState, Temperature

    from reactor_sim.ros.qos import SAMPLE_QOS

    name = unique(f"foreign_{intruder}")
    path = experiment_file(tmp_path, "pid_setpoint", name, 2000.0)
    topic = "setpoint" if intruder == "foreign_setpoint" else "control_input"
    with ros_context(DOMAIN_ID) as context, start_runner(path) as runner:
        wait_started(runner)
        node = rclpy.create_node("intruder", namespace=f"/{name}", context=context)
        second = None
        if intruder == "second_controller":
            second = NodeProcess.start(["controller", "--ros-args", "-r", f"__ns:=/{name}"], ros_env(DOMAIN_ID))
            assert wait_until(lambda: not runner.alive(), 120), runner.output()
            second.kill_group()
        else:
            message = Temperature(temperature=1e300) if topic == "setpoint" else \
                JointState(name=["u"], position=[float("nan")])
            publisher = node.create_publisher(type(message), topic, SAMPLE_QOS)
            k = 0
            while runner.alive() and k < 120_000:
                message.header.stamp.sec, message.header.stamp.nanosec = divmod(k * 50_000_000, 10**9)
                publisher.publish(message)
                k += 1
                time.sleep(0.001)
        node.destroy_node()
        code = runner.wait(30)
        output = runner.output()
    assert code == 4, output
    assert "Traceback" not in output
    error = [line for line in output.splitlines() if line.startswith("reactor-sim run: error:")]
    assert len(error) == 1 and f"publishers on /{name}/{topic} (" in error[0], output
    assert error[0].endswith("a node outside this run publishes into the lockstep loop; run stopped (its samples "
                             "would be taken for the experiment's)"), error


def test_realtime_failsafe_episode_is_reported_with_exit_5(tmp_path):
    """
    Real time, the controller stopped (SIGSTOP) longer than controller_timeout.

    The plant applies the fail-safe u; the run prints its metrics but says so on stderr and in the JSON (complete:
    false) and ends with exit 5 instead of 0.
    """
    name = unique("failsafe")
    path = experiment_file(tmp_path, "pid_setpoint", name, 12.0, mode="realtime", controller_timeout=0.5)
    with start_runner(path, "--json") as runner:
        wait_started(runner)
        controller = child_pid(runner.pid, "controller")
        assert controller is not None
        time.sleep(1.0)
        os.kill(controller, signal.SIGSTOP)
        time.sleep(2.0)
        os.kill(controller, signal.SIGCONT)
        assert wait_until(lambda: not runner.alive(), 120), runner.output()
        code = runner.wait(1.0)
        output = runner.output()
    assert code == 5, output
    assert "reactor-sim run: error: the plant applied the fail-safe u 1 time(s)" in output
    report = json.loads(next(line for line in output.splitlines() if line.startswith("{")))
    assert report["complete"] is False and report["faults"][0].startswith("the plant applied the fail-safe u 1")


def test_children_die_with_a_sigkilled_runner(tmp_path):
    """
    Kill -9 of the runner.

    Every node it started gets SIGTERM from the kernel (PR_SET_PDEATHSIG, set by the launcher) and stops, so the next
    run in the namespace finds no leftover publishers.
    """
    name = unique("orphans")
    path = experiment_file(tmp_path, "pid_setpoint", name, 2000.0)
    runner = start_runner(path)
    try:
        wait_started(runner)
        nodes = processes_with(f"__ns:=/{name}")
        assert len(nodes) == 4, nodes
        runner.popen.send_signal(signal.SIGKILL)
        runner.wait(10)
        assert wait_until(lambda: not processes_with(f"__ns:=/{name}"), 30), processes_with(f"__ns:=/{name}")
    finally:
        runner.kill_group()
        for pid in processes_with(f"__ns:=/{name}"):
            os.kill(pid, signal.SIGKILL)


def test_shared_memory_of_a_killed_and_respawned_controller_is_reclaimed(tmp_path):
    """
    After kill -9 of the controller, the runner respawns it and reclaims the dead one's Fast DDS files.

    With the shared-memory transport (SUBNET discovery, in a network namespace of its own with only loopback) kill -9 of
    the controller leaves its Fast DDS files; the runner respawns it and reclaims the files of the dead one, and after
    the run nothing is left in /dev/shm.
    """
    from tests.test_edges_nodes import fastdds_files

    before = fastdds_files()  # files of other processes (other tests) are not this run's
    name = unique("shm")
    path = experiment_file(tmp_path, "pid_setpoint", name, 400.0)
    with start_runner(path, "--respawn", prefix=OWN_NETWORK, ROS_AUTOMATIC_DISCOVERY_RANGE="SUBNET") as runner:
        wait_started(runner)
        assert wait_until(lambda: len(fastdds_files() - before) > 0, 30)
        controller = child_pid(runner.pid, "controller")
        os.kill(controller, signal.SIGKILL)
        assert wait_until(lambda: not runner.alive(), 180), runner.output()
        code = runner.wait(1.0)
        output = runner.output()
    assert code == 0, output
    assert "respawned (1/5" in output
    # the dead nodes' files are reclaimed by the runner's reaper as the nodes stop: at most a few seconds later
    assert wait_until(lambda: fastdds_files() - before == set(), 10), fastdds_files() - before
