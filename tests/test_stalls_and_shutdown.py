"""
Issue 19 (lockstep is load-proof; shutdown is bounded and loses nothing) and issue 20 (items 2, 19, 20).

Against real node processes over Fast DDS:

- lockstep waits for a node that is merely slow (SIGSTOP longer than controller_timeout, then SIGCONT: the run
  completes and equals the offline run), names a stopped process, and still stops once a node is gone;
- a recorder stopped for 6 s: the run completes with every sample in the bag (or names the recorder);
- a runner whose own ROS teardown blocks (as Fast DDS' destroy_node can) ends within its deadline, its CSV and
  JSON complete;
- kill -9 of a running `reactor-sim run` leaves no shared-memory file of a dead process in /dev/shm;
- real time: the setpoint node answers every /clock tick with its sample (sample 0 went missing: IAE NaN);
- a collected signal with a sample that never arrived is a fault (exit 5), never NaN with exit 0;
- a stopping node delivers what it queued for a lagging recorder (started by hand) before it exits.
"""
from __future__ import annotations

import contextlib
import fcntl
import json
import os
import signal
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from tests.rosgraph import STALL_LINE, NodeProcess, read_csv, ros_context, ros_env, stop_until_reported, wait_until
from tests.test_faults_processes import child_pid, experiment_file, unique

RUNNER_DOMAIN_ID = 53
NODES_DOMAIN_ID = 54


def start_runner(path: Path, *extra) -> NodeProcess:
    return NodeProcess.start([sys.executable, "-m", "reactor_sim.tools.cli", "run", str(path), *extra],
                             ros_env(RUNNER_DOMAIN_ID))


def wait_started(runner: NodeProcess) -> None:
    assert wait_until(lambda: "run started" in runner.output() or not runner.alive(), 120), runner.output()
    assert runner.alive(), runner.output()


def stop_for(pid: int, seconds: float) -> None:
    os.kill(pid, signal.SIGSTOP)
    time.sleep(seconds)
    os.kill(pid, signal.SIGCONT)


@pytest.mark.ros
def test_lockstep_waits_for_a_stopped_controller_and_completes_as_the_offline_run(tmp_path):
    """
    The controller stopped (SIGSTOP) for 6 s, three times controller_timeout (2 s), then continued.

    The plant waits (its control_input publisher stays matched: a slow node, not a gone one), the runner names the
    stopped process, and the run completes, exit 0, its trajectory the offline one bit for bit (issue 19: the NMPC run
    at load 29, the cascade at load 11 stopped on controller_timeout).
    """
    from reactor_control.loop.experiment import load_experiment
    from reactor_control.loop.simulate import run_experiment

    # 2 000 s (40 000 samples): long enough in wall time on an idle machine (~2 000 samples/s) for the stop to
    # come while the loop runs (300 s ended before it in a fresh-clone run)
    path = experiment_file(tmp_path, "pid_setpoint", unique("slow_controller"), 2000.0, controller_timeout=2.0)
    csv = tmp_path / "run.csv"
    with start_runner(path, "--json", "--csv", str(csv)) as runner:
        wait_started(runner)
        controller = child_pid(runner.pid, "controller")
        assert controller is not None
        stalled = stop_until_reported(controller, runner, STALL_LINE + "; stopped process(es): controller")
        code = runner.wait(300)
        output = runner.output()
    assert stalled, output
    assert code == 0, output
    assert "advances again after" in output
    report = json.loads(next(line for line in output.splitlines() if line.startswith("{")))
    assert report["complete"] is True and report["faults"] == []
    offline = run_experiment(load_experiment(path))
    run = read_csv(csv)
    np.testing.assert_array_equal(run["T"], offline.y)
    np.testing.assert_array_equal(run["u"], offline.u)


@pytest.mark.ros
def test_lockstep_plant_waits_for_a_stopped_controller_and_stops_once_it_is_gone():
    """
    A lockstep loop started by hand (controller_timeout 1 s).

    The controller stopped for 4 s is waited for (WARN naming the slow node), the loop then goes on; the controller
    ended (its endpoints leave the graph): the plant stops the experiment within a few seconds, exit 3, naming the input
    and that its node is gone.
    """
    namespace = unique("gone")
    env = ros_env(NODES_DOMAIN_ID)
    common = ["--ros-args", "-r", f"__ns:=/{namespace}"]
    with ros_context(NODES_DOMAIN_ID) as context, contextlib.ExitStack() as stack:
        from tests.test_faults_processes import Probe

        probe = Probe(context, f"/{namespace}")
        stack.callback(probe.close)
        plant = stack.enter_context(NodeProcess.start(["plant", *common, "-p", "controller_timeout:=1.0",
                                                       "-p", "end_time:=.inf"], env))
        for name in ("setpoint", "disturbance"):
            stack.enter_context(NodeProcess.start([name, *common], env))
        controller = stack.enter_context(NodeProcess.start(["controller", *common], env))
        assert probe.wait(lambda: len(probe.temperatures) >= 50, 120), plant.output()
        stop_for(controller.pid, 4.0)
        seen = len(probe.temperatures)
        assert probe.wait(lambda: len(probe.temperatures) >= seen + 50, 60), plant.output()
        assert plant.alive(), plant.output()
        assert any("its publisher is matched (a slow node, not a gone one)" in s.message for s in probe.statuses)
        controller.signal(signal.SIGINT)
        assert controller.wait(30) == 0, controller.output()
        ended = time.monotonic()
        assert wait_until(lambda: not plant.alive(), 30), plant.output()
        seconds = time.monotonic() - ended
        code = plant.wait(1)
        output = plant.output()
    assert code == 3, output
    assert "lockstep: no control_input for sample t = " in output
    assert "no publisher of it matched for controller_timeout 1.0 s (its node is gone): experiment stopped" \
        in output
    assert seconds < 10.0


@pytest.mark.ros
def test_lockstep_run_with_the_recorder_stopped_for_6_s_keeps_every_sample_or_names_the_recorder(tmp_path, capsys):
    """
    Issue 20, item 19.

    The recorder of a lockstep `run --bag` stopped (SIGSTOP) 6 s: the loop stalled to a controller_timeout exit 1 and
    the recorder was not named. Now the loop is never stopped for it; the run ends with every sample in the bag (analyze
    = simulate, exit 0), or, if the recorder's input was lost in delivery, with exit 5 and one fault naming the
    recorder.
    """
    from reactor_sim.tools import cli

    path = experiment_file(tmp_path, "pid_setpoint", unique("slow_recorder"), 300.0, controller_timeout=2.0)
    bag = tmp_path / "bag"
    with start_runner(path, "--json", "--bag", str(bag)) as runner:
        wait_started(runner)
        recorder = child_pid(runner.pid, "recorder")
        assert recorder is not None
        stop_for(recorder, 6.0)
        code = runner.wait(300)
        output = runner.output()
    report = json.loads(next(line for line in output.splitlines() if line.startswith("{")))
    if code == 5:
        assert len(report["faults"]) == 1 and report["faults"][0].startswith("the recorder had the samples up to")
        return
    assert code == 0, output
    assert report["complete"] is True
    assert cli.main(["simulate", str(path)]) == 0
    simulated = capsys.readouterr().out
    assert cli.main(["analyze", str(bag)]) == 0
    assert capsys.readouterr().out.splitlines()[1:] == simulated.splitlines()[1:]


@pytest.mark.ros
def test_a_runner_whose_own_teardown_blocks_ends_within_its_deadline_with_its_results(tmp_path):
    """
    A runner whose monitor node blocks in destroy_node for ever writes its CSV and JSON and exits 0.

    Fast DDS can block for ever in node.destroy_node() (issue 6502; `reactor-sim run` sat at 0 % CPU with its samples
    collected and no CSV). The runner's monitor node here blocks in destroy_node for ever (a test subclass, run as
    `reactor-sim run` in its own process): the CSV and the JSON are written before the teardown, the runner says what it
    left behind and exits 0 within TEARDOWN_S of the end.
    """
    from reactor_sim.tools.runner import TEARDOWN_S

    path = experiment_file(tmp_path, "pid_setpoint", unique("blocked_teardown"), 100.0)
    csv = tmp_path / "run.csv"
    script = tmp_path / "blocking_runner.py"
    script.write_text(
        "import sys, threading\n"
        "from reactor_sim.tools import cli, runner\n"
        "from reactor_sim.tools.monitor import Monitor\n"
        "class BlockingMonitor(Monitor):\n"
        "    def create_node(self, context):\n"
        "        node = super().create_node(context)\n"
        "        node.destroy_node = threading.Event().wait\n"
        "        return node\n"
        "runner.Graph.MONITOR = BlockingMonitor\n"
        "sys.exit(cli.main(sys.argv[1:]))\n")
    with NodeProcess.start([sys.executable, str(script), "run", str(path), "--json", "--csv", str(csv)],
                           ros_env(RUNNER_DOMAIN_ID)) as runner:
        assert wait_until(lambda: '"complete"' in runner.output() or not runner.alive(), 300), runner.output()
        results_at = time.monotonic()
        code = runner.wait(TEARDOWN_S + 20)
        seconds = time.monotonic() - results_at
        output = runner.output()
    assert code == 0, output
    assert f"the runner's own ROS node did not tear down within {TEARDOWN_S:g} s" in output
    assert seconds < TEARDOWN_S + 10
    report = json.loads(next(line for line in output.splitlines() if line.startswith("{")))
    assert report["complete"] is True
    run = read_csv(csv)
    assert len(run["t"]) == 2001 and not any(np.isnan(values).any() for values in run.values())


def dead_files(directory: Path, before: set) -> list[str]:
    """
    Fast DDS files in directory, new since ``before``, that no living process holds.

    A segment or port whose lock file nobody holds, or a port queue without any lock file
    (reactor_sim.tools.shm_cleanup's rule).
    """
    dead = []
    for path in sorted(directory.glob("fastrtps_*")):
        if path.name in before or path.name.endswith("_el"):
            continue
        lock = directory / f"{path.name}_el"
        if not lock.exists():
            dead.append(path.name)
            continue
        with contextlib.suppress(OSError), open(lock, "rb") as handle:
            try:
                fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except OSError:
                continue   # a living process holds it
            dead.append(path.name)
    return dead


@pytest.mark.ros
def test_kill_9_of_a_running_runner_leaves_no_shared_memory_of_the_dead(tmp_path):
    """
    Issue 20, item 20.

    Kill -9 of `reactor-sim run` left 24 /dev/shm/fastrtps_* files (the runner's own segment, its port and the port
    queues its dying writers re-created) until the next run. The runner's reaper (reactor_sim.tools.shm_cleanup, own
    session, fed the node pids through a pipe) waits for the nodes to stop after the runner's death and reclaims them:
    within seconds no file of a dead process is left.
    """
    shm = Path("/dev/shm")
    before = {path.name for path in shm.glob("fastrtps_*")}
    path = experiment_file(tmp_path, "pid_setpoint", unique("kill_runner_shm"), 2000.0)
    runner = start_runner(path)
    try:
        wait_started(runner)
        nodes = [child_pid(runner.pid, name) for name in ("plant", "controller", "setpoint", "disturbance")]
        assert None not in nodes
        assert len(set(shm.glob("fastrtps_*")) - {shm / name for name in before}) > 0
        os.kill(runner.pid, signal.SIGKILL)
        runner.wait(10)
        assert wait_until(lambda: not any(Path(f"/proc/{pid}").exists() for pid in nodes), 30)
        assert wait_until(lambda: not dead_files(shm, before), 30), dead_files(shm, before)
    finally:
        runner.kill_group()


@pytest.mark.ros
def test_setpoint_node_in_real_time_answers_every_clock_tick():
    """
    Issue 20, item 2.

    Real-time runs printed IAE NaN with complete: true; the setpoint node published on a timer of its own at the newest
    /clock time, so a sample whose tick fell between two timer events had no setpoint (sample 0 among them, and the gap
    filler fills forward only). Now each /clock tick is answered with its sample: 200 ticks at 400 Hz (eight times 1/h)
    give 200 setpoints, stamped alike, with the profile's values.
    """
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from rosgraph_msgs.msg import Clock
    from sensor_msgs.msg import Temperature

    from reactor_sim.ros.qos import CLOCK_QOS, SAMPLE_QOS

    namespace = unique("rt_setpoint")
    with ros_context(NODES_DOMAIN_ID) as context, NodeProcess.start(
            ["setpoint", "--ros-args", "-r", f"__ns:=/{namespace}", "-r", f"/clock:=/{namespace}/clock",
             "-p", "lockstep:=false", "-p", "h:=0.05"], ros_env(NODES_DOMAIN_ID)) as setpoint:
        node = rclpy.create_node("ticker", namespace=f"/{namespace}", context=context)
        executor = SingleThreadedExecutor(context=context)
        executor.add_node(node)
        received = {}
        node.create_subscription(Temperature, "setpoint", lambda m: received.__setitem__(
            m.header.stamp.sec * 10**9 + m.header.stamp.nanosec, m.temperature), SAMPLE_QOS)
        clock = node.create_publisher(Clock, "clock", CLOCK_QOS)
        assert wait_until(lambda: clock.get_subscription_count() >= 1 and received, 60,
                          spin=lambda s: executor.spin_once(timeout_sec=s)), setpoint.output()
        stamps = [round(k * 0.05 * 1e9) for k in range(200)]
        for stamp in stamps:
            tick = Clock()
            tick.clock.sec, tick.clock.nanosec = divmod(stamp, 10**9)
            clock.publish(tick)
            executor.spin_once(timeout_sec=0.0025)
        assert wait_until(lambda: all(s in received for s in stamps), 30,
                          spin=lambda s: executor.spin_once(timeout_sec=s)), \
            f"{sum(s in received for s in stamps)} of 200 ticks answered"
        node.destroy_node()
    assert [received[s] for s in stamps] == [50.0] * 200   # the thesis step 25 -> 50 °C at t = 0


@pytest.mark.ros
@pytest.mark.xfail(strict=False, reason="an empty bag once (1 of 3 runs, with two other suites on the same domain; "
                                        "3 of 3 alone): kept non-blocking until shown stable under load")
def test_a_stopping_node_delivers_its_queued_samples_to_a_lagging_recorder(tmp_path):
    """
    Issue 20, item 8.

    `reactor-sim record` started by hand lagged behind a lockstep run on a loaded machine; the runner stopped the nodes
    and the samples still queued in their writers were lost (the bag ended at 195.6 s of 200 s). A stopping node now
    lets its readers acknowledge what it published (at most 3 s, node_runtime.deliver_pending): 2 050 disturbance
    samples sent while the recorder was stopped (SIGSTOP) all reach the bag although the node got SIGINT before the
    recorder went on.
    """
    import rclpy
    from rosgraph_msgs.msg import Clock

    from reactor_sim.ros.qos import CLOCK_QOS
    from reactor_sim.tools.bag import read_topics

    namespace = unique("deliver")
    env = ros_env(NODES_DOMAIN_ID)
    bag = tmp_path / "bag"
    ticks = list(range(0, 2050, 41))                  # lookahead 40: samples 0 .. 2049, each once
    with ros_context(NODES_DOMAIN_ID) as context, NodeProcess.start(
            ["disturbance", "--ros-args", "-r", f"__ns:=/{namespace}", "-r", f"/clock:=/{namespace}/clock"],
            env) as disturbance, NodeProcess.start(
            [sys.executable, "-m", "reactor_sim.tools.cli", "record", str(bag), "--topics", "disturbance",
             "--namespace", namespace], env) as recorder:
        node = rclpy.create_node("ticker", namespace=f"/{namespace}", context=context)
        clock = node.create_publisher(Clock, "clock", CLOCK_QOS)
        topic = f"/{namespace}/disturbance"
        assert wait_until(lambda: "recording" in recorder.output() and clock.get_subscription_count() >= 1
                          and node.count_subscribers(topic) >= 1 and node.count_publishers(topic) >= 1, 60), \
            recorder.output()
        time.sleep(1.0)                                # the recorder's reader matched by the node's writer too
        os.kill(recorder.pid, signal.SIGSTOP)
        for k in ticks:
            tick = Clock()
            tick.clock.sec, tick.clock.nanosec = divmod(round(k * 0.05 * 1e9), 10**9)
            clock.publish(tick)
            time.sleep(0.01)
        time.sleep(2.0)                                # the node has published them all by now
        disturbance.signal(signal.SIGINT)
        time.sleep(0.3)
        os.kill(recorder.pid, signal.SIGCONT)
        assert disturbance.wait(30) == 0, disturbance.output()
        recorder.signal(signal.SIGINT)
        assert recorder.wait(30) == 0, recorder.output()
        node.destroy_node()
    samples, _ = read_topics(bag, lambda topic, msgtype: topic.endswith("/disturbance"))
    stamps = {m.header.stamp.sec * 10**9 + m.header.stamp.nanosec
              for m in samples[f"/{namespace}/disturbance"].messages}
    assert stamps == {round(k * 0.05 * 1e9) for k in range(2050)}, f"{len(stamps)} of 2050 samples in the bag"


@pytest.mark.core
def test_a_collected_signal_with_a_missing_sample_is_a_fault_never_nan_with_exit_0():
    """
    Each signal with samples that never arrived is one fault line with how many and where; the run exits 5.

    What `run` checks after the gap filling (real time fills forward only, so a missing sample 0 stays NaN; lockstep
    --csv took the concentrations of the last 3 s of waiting as NaN): each signal with samples that never arrived is one
    fault line with how many and where, so the run exits 5 with complete: false.
    """
    from reactor_sim.tools.commands.run import filled, missing_samples
    from reactor_sim.tools.monitor import Samples

    n = 11
    t = np.arange(n) * 0.5
    ys = np.full(n, 50.0)
    ys[0] = np.nan
    x = np.zeros((n, 3))
    x[7:, 0] = np.nan
    samples = Samples(t=t, y=np.ones(n), ys=filled(ys), u=np.ones(n), d=np.zeros(n), u_raw=np.ones(n), x=x)
    assert missing_samples(samples, full_record=False) == [
        "1 sample(s) of setpoint never arrived (t = 0 s): the runner's monitor missed them"]
    assert missing_samples(samples, full_record=True)[1] == \
        "4 sample(s) of concentrations never arrived (t = 3.5 s ... 5 s): the runner's monitor missed them"
    samples.ys[0] = 50.0
    assert missing_samples(samples, full_record=False) == []
