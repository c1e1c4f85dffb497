"""
Issue 5, faults of the running graph: real node processes over Fast DDS, killed, stopped and doubled.

- real time, controller silent: the plant applies the fail-safe u, reports it on `diagnostics`, resumes;
- lockstep, controller stuck (SIGSTOP): waited for (a slow node), named; killed while stopped: exit 1 at once;
- kill -9 of the controller or of the plant: the runner exits 1 naming the node;
- temperature beyond safety_limit: diagnostics ERROR alarm, the runner exits 1 with the reason;
- SIGKILL of the recorder: the bag's messages up to its last flush stay readable (mcap reader).
"""
from __future__ import annotations

import os
import re
import signal
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import yaml

from tests.rosgraph import STALL_LINE, NodeProcess, ros_context, ros_env, stop_until_reported, wait_until

pytestmark = pytest.mark.ros

ROOT = Path(__file__).resolve().parents[1]
DOMAIN_ID = 65


def unique(name: str) -> str:
    """Return a namespace of this test session: two sessions at once on the domain do not see each other's graph."""
    return f"{name}_{os.getpid()}"


def experiment_file(tmp_path, base: str, name: str, duration: float, **graph) -> Path:
    """config/<base>.yaml shortened to ``duration`` s, in namespace ``name``, with extra graph settings."""
    data = yaml.safe_load((ROOT / "config" / f"{base}.yaml").read_text())
    data.update(name=name, duration=duration)
    data["graph"] = {**data.get("graph", {}), "namespace": name, **graph}
    path = tmp_path / f"{name}.yaml"
    path.write_text(yaml.safe_dump(data))
    return path


def start_runner(path: Path, *extra) -> NodeProcess:
    return NodeProcess.start([sys.executable, "-m", "reactor_sim.tools.cli", "run", str(path), *extra],
                             ros_env(DOMAIN_ID))


def child_pid(parent: int, executable: str) -> int | None:
    """PID of the child of ``parent`` running the node executable ``executable``."""
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            ppid = int((entry / "stat").read_text().rsplit(")", 1)[1].split()[1])
            command = (entry / "cmdline").read_bytes().split(b"\0")
        except OSError:
            continue
        if ppid == parent and len(command) > 1 and command[1].endswith(f"/{executable}".encode()):
            return int(entry.name)
    return None


class Probe:
    """A node in the test process that counts a namespace's temperature samples and keeps its diagnostics."""

    def __init__(self, context, namespace: str):
        import rclpy
        from diagnostic_msgs.msg import DiagnosticArray
        from rclpy.executors import SingleThreadedExecutor
        from sensor_msgs.msg import Temperature

        from reactor_control.loop.ros_names import status_node
        from reactor_sim.ros.qos import DIAGNOSTICS_QOS, SAMPLE_QOS

        self.node = rclpy.create_node("probe", namespace=namespace, context=context)
        self.executor = SingleThreadedExecutor(context=context)
        self.executor.add_node(self.node)
        self.temperatures: list[tuple[float, float]] = []  # (wall time, T)
        self.statuses = []
        self.node.create_subscription(Temperature, "temperature",
                                      lambda m: self.temperatures.append((time.monotonic(), m.temperature)),
                                      SAMPLE_QOS)
        self.node.create_subscription(DiagnosticArray, "/diagnostics", lambda m: self.statuses.extend(
            s for s in m.status if status_node(s.name, namespace)), DIAGNOSTICS_QOS)

    def spin(self, seconds: float) -> None:
        self.executor.spin_once(timeout_sec=seconds)

    def wait(self, predicate, timeout: float) -> bool:
        return wait_until(predicate, timeout, spin=self.spin)

    def close(self) -> None:
        self.node.destroy_node()
        self.executor.shutdown()


def run_and_fault(tmp_path, name: str, fault, duration: float = 2000.0, **graph):
    """
    Start `reactor-sim run`, apply fault(runner) once 20 samples went through, and return how it ended.

    The run is a PID setpoint experiment (of 40001 samples: the run is still going however fast the graph is); returns
    (exit code, runner output, seconds from the fault to the runner's exit).
    """
    name = unique(name)
    path = experiment_file(tmp_path, "pid_setpoint", name, duration, **graph)
    with ros_context(DOMAIN_ID) as context:
        probe = Probe(context, f"/{name}")
        runner = start_runner(path)
        try:
            assert probe.wait(lambda: len(probe.temperatures) >= 20 or not runner.alive(), 60.0), runner.output()
            assert runner.alive(), runner.output()
            fault(runner)
            faulted = time.monotonic()
            code = runner.wait(timeout=30.0)
            return code, runner.output(), time.monotonic() - faulted
        finally:
            runner.kill_group()
            probe.close()


def kill_child(executable: str, sig=signal.SIGKILL):
    def fault(runner):
        pid = child_pid(runner.pid, executable)
        assert pid is not None, f"no {executable} child"
        os.kill(pid, sig)
    return fault


def test_kill_9_of_the_controller_ends_the_run_naming_it(tmp_path):
    code, output, seconds = run_and_fault(tmp_path, "kill_controller", kill_child("controller"))
    assert code == 1, output
    assert "reactor-sim run: error: node 'controller' exited with code -9 during the experiment" in output
    assert seconds < 15.0


def test_kill_9_of_the_plant_ends_the_run_naming_it(tmp_path):
    code, output, seconds = run_and_fault(tmp_path, "kill_plant", kill_child("plant"))
    assert code == 1, output
    assert "reactor-sim run: error: node 'plant' exited with code -9 during the experiment" in output
    assert seconds < 15.0


def test_lockstep_stuck_controller_is_waited_for_and_its_death_reported_at_once(tmp_path):
    """
    SIGSTOP freezes the controller (alive, silent, its endpoints matched).

    Lockstep waits for it past its controller_timeout, the runner names it as stopped; SIGKILL of the stopped controller
    (a peer now gone) ends the run at once with exit 1 naming it.
    """
    def fault(runner):
        pid = child_pid(runner.pid, "controller")
        # stopped past the stall report (> 5 s, > controller_timeout 3 s), then killed
        assert stop_until_reported(pid, runner, STALL_LINE + "; stopped process(es): controller", signal.SIGKILL), \
            runner.output()

    code, output, seconds = run_and_fault(tmp_path, "stuck_controller", fault, controller_timeout=3.0)
    assert code == 1, output
    assert "reactor-sim run: error: node 'controller' exited with code -9 during the experiment" in output
    assert "alarm from" not in output
    assert seconds < 15.0         # from the kill


def test_temperature_beyond_safety_limit_raises_an_error_alarm_and_fails_the_run(tmp_path):
    """
    PID 25 -> 50 °C overshoots to about 67.7 °C (Mp 70.96 %).

    A 60 °C safety_limit trips at the first sample beyond it (the one the offline run puts there), with that temperature
    in the alarm. The runner's monitor is the diagnostics reader that sees it: it reports an alarm only for a
    DiagnosticStatus of level ERROR, as "alarm from <status.name>: <status.message>" (a probe of the test's own may not
    have discovered the plant's diagnostics publisher yet when an unloaded lockstep run trips, some 30 ms after the
    start).
    """
    from reactor_control.loop.experiment import load_experiment
    from reactor_control.loop.simulate import run_experiment

    name = unique("safety")
    path = experiment_file(tmp_path, "pid_setpoint", name, 20.0, safety_limit=60.0)
    with ros_context(DOMAIN_ID) as context:
        probe = Probe(context, f"/{name}")
        runner = start_runner(path)
        try:
            code = None
            assert probe.wait(lambda: not runner.alive(), 90.0)
            code = runner.wait(timeout=1.0)
        finally:
            runner.kill_group()
            probe.close()
    output = runner.output()
    offline = run_experiment(load_experiment(path))
    k = int(np.flatnonzero(offline.y > 60.0)[0])
    reason = (f"temperature {offline.y[k]} °C at t = {k * 0.05:g} s beyond safety_limit 60.0 °C: "
              f"integration stopped")
    assert code == 1, output
    assert f"reactor-sim run: error: alarm from /{name}/plant: {reason}" in output
    assert all(t <= 60.0 for _, t in probe.temperatures)


def test_realtime_silent_controller_gets_the_failsafe_u_and_the_plant_resumes():
    """
    Plant alone in real time at 50 °C.

    The test is the controller: u = 1 (heating), then silence for 2 s (> controller_timeout 0.5 s), then u = 1 again.
    The plant reports the fail-safe (WARN, counted), cools with failsafe_u = 0 while the controller is silent, reports
    OK and heats again when it is back.
    """
    from diagnostic_msgs.msg import DiagnosticStatus
    from sensor_msgs.msg import JointState

    from reactor_sim.ros.qos import SAMPLE_QOS

    env = ros_env(DOMAIN_ID)
    name = unique("failsafe")
    plant = NodeProcess.start(["plant", "--ros-args", "-r", f"__ns:=/{name}", "-r", f"/clock:=/{name}/clock",
                               "-p", "lockstep:=false", "-p", "initial_state:=[0.0,0.0,50.0]",
                               "-p", "controller_timeout:=0.5"], env)
    try:
        with ros_context(DOMAIN_ID) as context:
            probe = Probe(context, f"/{name}")
            publisher = probe.node.create_publisher(JointState, "control_input", SAMPLE_QOS)
            msg = JointState(name=["u"], position=[1.0])
            assert probe.wait(lambda: publisher.get_subscription_count() > 0 and probe.temperatures, 30.0), \
                plant.output()

            def control(seconds):
                # at least seconds, until the plant's last status seen is OK (a loaded machine: the plant alone may have
                # engaged its fail-safe before this controller began, its statuses delivered late)
                start = time.monotonic()
                while time.monotonic() < start + seconds or (
                        not (probe.statuses and probe.statuses[-1].level == DiagnosticStatus.OK)
                        and time.monotonic() < start + 60.0):
                    publisher.publish(msg)
                    probe.spin(0.05)

            def silence(seconds):
                end = time.monotonic() + seconds
                while time.monotonic() < end:
                    probe.spin(0.05)

            marks, seen = [time.monotonic()], []
            for phase, seconds in ((control, 1.5), (silence, 2.0), (control, 1.5)):
                phase(seconds)
                marks.append(time.monotonic())
                seen.append(len(probe.statuses))
            probe.spin(0.5)
            probe.close()
    finally:
        plant.kill_group()
    samples = np.array(probe.temperatures)

    def slope(start, end):
        inside = (samples[:, 0] > start) & (samples[:, 0] < end)
        return np.polyfit(samples[inside, 0], samples[inside, 1], 1)[0]

    heating, failsafe, back = slope(marks[0] + 0.3, marks[1]), slope(marks[1] + 0.8, marks[2]), \
        slope(marks[2] + 0.3, marks[3])
    assert heating > 0.5 and back > 0.5, (heating, back)
    assert failsafe < -0.5, failsafe

    def engaged(status) -> int:
        return int({kv.key: kv.value for kv in status.values}.get("failsafe_engaged", 0))

    before = max((engaged(s) for s in probe.statuses[:seen[0]]), default=0)   # 1 if the plant began in fail-safe
    warnings = [s for s in probe.statuses[seen[0]:] if s.level == DiagnosticStatus.WARN]
    assert warnings and warnings[0].message == "no control_input for 0.5 s: fail-safe u = 0.0"
    assert engaged(warnings[0]) == before + 1      # the silence is one episode, counted
    after = probe.statuses[probe.statuses.index(warnings[0]):]
    assert any(s.level == DiagnosticStatus.OK and s.message == "control_input is back" for s in after)
    assert "fail-safe ended" in plant.output()


def test_sigkill_of_the_recorder_keeps_the_messages_up_to_the_last_flush(tmp_path):
    """
    The recorder alone records `temperature`.

    The test publishes 100 samples, waits past two flush periods, publishes 50 more and kills the recorder with SIGKILL
    at once. The MCAP file (read by the independent `mcap` stream reader) holds at least the first 100 samples, in
    order, with their values; reactor_sim.tools.bag refuses the unfinished bag with a clear error saying where the
    messages are.
    """
    from mcap.stream_reader import StreamReader
    from mcap.records import Message
    from sensor_msgs.msg import Temperature

    from reactor_sim.tools.bag import BagError, open_reader
    from reactor_sim.ros.qos import SAMPLE_QOS
    from reactor_sim.ros.stamps import set_stamp

    bag = tmp_path / "killed_bag"
    name = unique("killed")
    recorder = NodeProcess.start(["recorder", "--ros-args", "-r", f"__ns:=/{name}", "-p", f"bag_dir:={bag}",
                                  "-p", "topics:=[temperature]", "-p", "flush_period:=0.5"], ros_env(DOMAIN_ID))
    try:
        with ros_context(DOMAIN_ID) as context:
            probe = Probe(context, f"/{name}")
            publisher = probe.node.create_publisher(Temperature, "temperature", SAMPLE_QOS)
            # two readers: the probe's own and the recorder's
            assert probe.wait(lambda: publisher.get_subscription_count() >= 2, 30.0), recorder.output()
            msg = Temperature()
            for k in range(150):
                set_stamp(msg.header.stamp, k * 50_000_000)
                msg.temperature = 25.0 + k
                publisher.publish(msg)
                if k == 99:
                    probe.spin(0.0)
                    time.sleep(1.5)
            os.kill(recorder.pid, signal.SIGKILL)
            probe.close()
        recorder.wait(timeout=5.0)
    finally:
        recorder.kill_group()
    files = sorted(bag.glob("*.mcap"))
    assert len(files) == 1 and not (bag / "metadata.yaml").exists(), (list(bag.iterdir()), recorder.output())
    values = []
    with open(files[0], "rb") as stream:
        try:
            for record in StreamReader(stream, skip_magic=False).records:
                if isinstance(record, Message):
                    from rclpy.serialization import deserialize_message
                    values.append(deserialize_message(record.data, Temperature).temperature)
        except Exception:  # the chunk being written when the recorder died is cut off: what precedes it counts
            pass
    assert len(values) >= 100, len(values)
    assert values == [25.0 + k for k in range(len(values))]
    with pytest.raises(BagError, match="unfinished bag .*the messages up to its last flush are in"):
        open_reader(bag)


def test_respawned_controller_picks_up_without_a_bump(tmp_path):
    """
    A controller killed with --respawn is restarted, the run completes, and u has no kick at the restart.

    PID holding 50 °C against d = 1 (lockstep), kill -9 of the controller with --respawn once the loop has settled: the
    runner restarts it, the run completes (exit 0) with every sample. Up to the kill the trajectory is the offline one;
    at the first sample of the new controller u moves by at most one integral step Ki·h·|e| from the u it was started
    from, the last u the runner collected (no proportional or derivative kick from the plant's current state), and the
    temperature stays within 0.01 °C of the offline run. That u is the previous sample's, or, when the dead
    controller's answer to this very sample reached the runner but not the plant (which then asks again), that answer,
    the offline u of this sample: beside two CPU burners both came (restart at sample 102: u = u_prev + Ki·h·e
    exactly; at sample 111: u = u_offline + Ki·h·e exactly, 1.58 Ki·h·|e| from u_prev, the loop's own motion).
    """
    from reactor_control.loop.experiment import load_experiment
    from reactor_control.loop.simulate import run_experiment
    from tests.rosgraph import read_csv

    csv = tmp_path / "respawn.csv"
    name = unique("respawn")
    # 4001 samples: the kill at ~100 lands mid-run however fast the graph runs (~1000 samples/s unloaded)
    path = experiment_file(tmp_path, "pid_disturbance", name, 200.0)
    with ros_context(DOMAIN_ID) as context:
        probe = Probe(context, f"/{name}")
        runner = start_runner(path, "--respawn", "--csv", str(csv))
        try:
            assert probe.wait(lambda: len(probe.temperatures) >= 100 or not runner.alive(), 60.0), runner.output()
            os.kill(child_pid(runner.pid, "controller"), signal.SIGKILL)
            code = runner.wait(timeout=60.0)
        finally:
            runner.kill_group()
            probe.close()
    output = runner.output()
    assert code == 0, output
    assert "node 'controller' exited with code -9; respawned (1/5, bumpless from u = " in output
    graph = read_csv(csv)
    experiment = load_experiment(path)
    offline = run_experiment(experiment)
    assert np.all(np.isfinite(graph["T"])) and np.all(np.isfinite(graph["u"])) and len(graph["u"]) == 4001
    # the new controller's first sample is the first u that differs from the offline run; when the loop had
    # settled so far that the bumpless restart reproduces the offline u to 1e-12, there is no step to find
    differs = np.flatnonzero(np.abs(graph["u"] - offline.u) > 1e-12)
    restart = int(differs[0]) if len(differs) else len(graph["u"]) - 1
    assert restart >= 50  # the probe counted 100 temperature messages (re-published samples included)
    assert np.max(np.abs(graph["T"][:restart + 1] - offline.y[:restart + 1])) <= 1e-9
    error = graph["ys"][restart] - graph["T"][restart]
    jump = min(abs(graph["u"][restart] - graph["u"][restart - 1]), abs(graph["u"][restart] - offline.u[restart]))
    bound = experiment.gains.ki * experiment.h * abs(error)
    drift = np.max(np.abs(graph["T"] - offline.y))
    print(f"respawn at sample {restart}: |u - u_start| = {jump:.3g} <= Ki*h*|e| = {bound:.3g}; "
          f"max |T - T_offline| = {drift:.3g} degC")
    assert jump <= bound + 1e-12, (jump, error)
    assert drift <= 0.01


def test_second_plant_in_the_namespace_is_detected_and_stops_the_run(tmp_path):
    """
    A second plant started by mistake in the namespace of a running experiment.

    The running plant sees two publishers on its temperature topic, stops integrating and raises an ERROR (so does the
    second one if it looks before the runner ends the graph); the runner exits 1 with the reason.
    """
    name = unique("two_plants")
    # 40001 samples: the run is still going when the second plant (a new process, ~1-2 s to start) appears;
    # the detection ends it long before its end
    path = experiment_file(tmp_path, "pid_setpoint", name, 2000.0)
    with ros_context(DOMAIN_ID) as context:
        probe = Probe(context, f"/{name}")
        runner = start_runner(path)
        second = None
        try:
            assert probe.wait(lambda: len(probe.temperatures) >= 20 or not runner.alive(), 60.0), runner.output()
            second = NodeProcess.start(["plant", "--ros-args", "-r", f"__ns:=/{name}", "-r",
                                        f"/clock:=/{name}/clock", "-p", "running:=false"], ros_env(DOMAIN_ID))
            assert probe.wait(lambda: not runner.alive(), 60.0)
            code = runner.wait(timeout=1.0)
            from diagnostic_msgs.msg import DiagnosticStatus
            alarms = [s for s in probe.statuses if s.level == DiagnosticStatus.ERROR]
        finally:
            runner.kill_group()
            if second is not None:
                second.kill_group()
            probe.close()
    output = runner.output()
    assert code == 1, output
    assert (f"reactor-sim run: error: alarm from /{name}/plant: 2 publishers on /{name}/temperature: "
            "another plant runs in this namespace; integration stopped") in output
    assert alarms and alarms[0].name == f"/{name}/plant" and "another plant" in alarms[0].message


def test_realtime_killed_controller_failsafe_then_respawned_controller_takes_over(tmp_path):
    """
    Real time (factor 4) at 50 °C with d = 1, --respawn.

    Kill -9 of the controller; the plant reports the fail-safe after controller_timeout, the runner restarts the
    controller, the plant reports that control_input is back, and the run ends normally (exit 0, metrics printed).
    """
    from diagnostic_msgs.msg import DiagnosticStatus

    name = unique("realtime_respawn")
    # 120 s at factor 4: 30 s of wall time, so a controller restarted on a loaded machine (seconds to load its
    # machine code and be discovered) still answers the last sample (a 30 s run ended first in a fresh-clone suite)
    path = experiment_file(tmp_path, "pid_disturbance", name, 120.0, mode="realtime",
                           real_time_factor=4.0, controller_timeout=1.0)
    with ros_context(DOMAIN_ID) as context:
        probe = Probe(context, f"/{name}")
        runner = start_runner(path, "--respawn", "--json")
        try:
            assert probe.wait(lambda: len(probe.temperatures) >= 40 or not runner.alive(), 60.0), runner.output()
            os.kill(child_pid(runner.pid, "controller"), signal.SIGKILL)
            assert probe.wait(lambda: not runner.alive(), 90.0)
            code = runner.wait(timeout=1.0)
        finally:
            runner.kill_group()
            probe.close()
    output = runner.output()
    assert code == 5, output  # the metrics are printed, but the fail-safe episode is not the experiment's
    # the kill's episode; on a loaded machine a restarted controller may stall past the 1 s timeout once more
    episodes = re.search(r"reactor-sim run: error: the plant applied the fail-safe u (\d+) time\(s\)", output)
    assert episodes and int(episodes.group(1)) >= 1, output
    assert "node 'controller' exited with code -9; respawned (1/5, bumpless from u = " in output
    plant = [s for s in probe.statuses if s.name == f"/{name}/plant"]
    failsafe = next(i for i, s in enumerate(plant) if s.level == DiagnosticStatus.WARN)
    assert plant[failsafe].message == "no control_input for 1.0 s: fail-safe u = 0.0"
    assert any(s.level == DiagnosticStatus.OK and s.message == "control_input is back" for s in plant[failsafe:])
    assert '"source": "ROS graph, realtime"' in output
