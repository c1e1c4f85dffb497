"""
Issue 11 against real nodes over Fast DDS.

A recorder that never dies on a stamp (case 4) or a full disk, lockstep nodes whose memory stays bounded under unique
future stamps (case 3), localhost discovery by default (case 12).
"""
from __future__ import annotations

import contextlib
import os
import shutil
import signal
import subprocess
import time
from pathlib import Path

import numpy as np
import pytest

from tests.rosgraph import OWN_NETWORK, NodeProcess, executable, ros_context, ros_env, spin_for, wait_until

pytestmark = pytest.mark.ros

NAMESPACE = f"/edges_{os.getpid()}"


def publish_until_acked(publisher, messages, timeout=20.0):
    from rclpy.duration import Duration

    for message in messages:
        publisher.publish(message)
    assert publisher.wait_for_all_acked(Duration(seconds=timeout))


def wait_matched(publisher, node_count=1, timeout=20.0):
    assert wait_until(lambda: publisher.get_subscription_count() >= node_count, timeout), "no subscriber matched"
    time.sleep(0.3)


def test_recorder_survives_negative_and_huge_stamps_and_closes_the_bag(tmp_path):
    """
    One /clock and one temperature with a negative stamp, one of each with the largest stamp (int32 s).

    The recorder keeps running, logs the negative ones at the latest sample time (counted bad_stamps), and SIGINT closes
    a bag with its metadata.yaml and every message.
    """
    import rclpy
    import rclpy.executors
    from rosbags.rosbag2 import Reader
    from rosgraph_msgs.msg import Clock
    from sensor_msgs.msg import Temperature

    from diagnostic_msgs.msg import DiagnosticArray

    from reactor_sim.ros.qos import CLOCK_QOS, DIAGNOSTICS_QOS, SAMPLE_QOS

    domain = 120
    bag = tmp_path / "stamps"
    command = ["recorder", "--ros-args", "-r", f"__ns:={NAMESPACE}", "-r", f"/clock:={NAMESPACE}/clock",
               "-p", f"bag_dir:={bag}", "-p", "topics:=[temperature, /clock]"]
    with NodeProcess.start(command, ros_env(domain)) as recorder, ros_context(domain) as context:
        node = rclpy.create_node("stamp_probe", namespace=NAMESPACE, context=context)
        clock_pub = node.create_publisher(Clock, "clock", CLOCK_QOS)
        temperature_pub = node.create_publisher(Temperature, "temperature", SAMPLE_QOS)
        wait_matched(clock_pub)
        wait_matched(temperature_pub)
        stamps = [(0, 0), (-5, 0), (1, 0), (2**31 - 1, 999_999_999), (-2**31, 0), (2, 0)]
        clocks, temperatures = [], []
        for sec, nanosec in stamps:
            clock = Clock()
            clock.clock.sec, clock.clock.nanosec = sec, nanosec
            clocks.append(clock)
            temperature = Temperature(temperature=float(sec))
            temperature.header.stamp.sec, temperature.header.stamp.nanosec = sec, nanosec
            temperatures.append(temperature)
        bad_stamps = []

        def on_diagnostics(msg):
            for status in msg.status:
                bad_stamps.extend(int(v.value) for v in status.values if v.key == "bad_stamps")

        node.create_subscription(DiagnosticArray, "/diagnostics", on_diagnostics, DIAGNOSTICS_QOS)
        executor = rclpy.executors.SingleThreadedExecutor(context=context)
        executor.add_node(node)
        publish_until_acked(clock_pub, clocks)
        assert wait_until(lambda: bad_stamps[-1:] == [2], 20, spin=spin_for(executor))
        publish_until_acked(temperature_pub, temperatures)
        assert wait_until(lambda: bad_stamps[-1:] == [4], 20, spin=spin_for(executor))
        assert recorder.alive(), recorder.output()
        recorder.signal(signal.SIGINT)
        assert recorder.wait(20) == 0, recorder.output()
        output = recorder.output()
        node.destroy_node()
    assert "Traceback" not in output and (bag / "metadata.yaml").is_file(), output
    with Reader(bag) as reader:
        logged = {}
        for connection, log_time, _ in reader.messages():
            logged.setdefault(connection.topic.rsplit("/", 1)[-1], []).append(log_time)
    largest = (2**31 - 1) * 10**9 + 999_999_999
    # a negative stamp is logged at the latest sample time the recorder has seen (of any topic; all clocks were
    # recorded before the temperatures); the reader returns them sorted by log time
    assert logged["clock"] == sorted([0, 0, 10**9, largest, largest, 2 * 10**9]), logged["clock"]
    assert logged["temperature"] == sorted([0, largest, 10**9, largest, largest, 2 * 10**9]), logged["temperature"]


@pytest.mark.skipif(shutil.which("unshare") is None, reason="needs unshare(1) and mount for a small tmpfs")
def test_full_disk_during_recording_is_one_line_and_exit_1(tmp_path):
    """
    `reactor-sim record` into a 256 KiB tmpfs (own mount namespace) fed 8 KB messages until the disk is full.

    The recorder stops with one error line naming the bag and ENOSPC, exit 1, no traceback.
    """
    import rclpy
    from sensor_msgs.msg import JointState

    from reactor_sim.ros.qos import SAMPLE_QOS

    domain = 121
    disk = tmp_path / "disk"
    disk.mkdir()
    script = (f"mount -t tmpfs -o size=256k tmpfs {disk} || exit 99; exec {executable('reactor-sim')} record "
              f"{disk}/bag --topics control_input --namespace {NAMESPACE}")
    popen = subprocess.Popen(["unshare", "-m", "sh", "-c", script], env=ros_env(domain), stdout=subprocess.PIPE,
                             stderr=subprocess.PIPE, text=True, start_new_session=True)
    try:
        with ros_context(domain) as context:
            node = rclpy.create_node("disk_filler", namespace=NAMESPACE, context=context)
            publisher = node.create_publisher(JointState, "control_input", SAMPLE_QOS)
            if not wait_until(lambda: publisher.get_subscription_count() >= 1 or popen.poll() is not None, 30):
                pytest.fail("the recorder never subscribed")
            if popen.poll() == 99:
                pytest.skip("cannot mount a tmpfs here")
            message = JointState(name=["u"], position=list(np.arange(1000.0)))
            k = 0
            while popen.poll() is None and k < 2000:
                message.header.stamp.sec = k
                publisher.publish(message)
                k += 1
                time.sleep(0.005)
            node.destroy_node()
        out, err = popen.communicate(timeout=30)
    finally:
        if popen.poll() is None:
            os.killpg(popen.pid, signal.SIGKILL)
            popen.wait()
    lines = [line for line in err.splitlines() if line.startswith("recorder: error") or "Traceback" in line
             or line.startswith("reactor-sim")]
    assert popen.returncode == 1, err
    assert "Traceback" not in err, err
    assert len(lines) == 1 and lines[0].startswith(f"recorder: error: {disk}/bag: cannot write the bag (No space "
                                                   f"left on device): recording stopped at sim time "), err


def test_unique_future_stamps_keep_controller_and_plant_memory_bounded():
    """
    Each node holds at most MAX_LOOKAHEAD + 2 future samples of 300 000 setpoints and 150 000 disturbances.

    300 000 setpoints to the controller and 150 000 disturbances to the plant, each with a unique future stamp (as at 5
    kHz): each node holds at most MAX_LOOKAHEAD + 2 of them and counts the rest ignored; the samples of the lookahead
    window are still held and paired.
    """
    import rclpy
    from sensor_msgs.msg import JointState, Temperature

    from reactor_sim.nodes.controller import ControllerNode
    from reactor_sim.nodes.plant import PlantNode
    from reactor_sim.ros.stamps import MAX_LOOKAHEAD

    rclpy.init(args=["--ros-args", "-r", f"__ns:={NAMESPACE}", "-p", "running:=false"], domain_id=122)
    try:
        controller, plant = ControllerNode(), PlantNode()  # not spun: their callbacks are called directly
        setpoint = Temperature(temperature=50.0)
        for k in range(300_000):
            setpoint.header.stamp.sec, setpoint.header.stamp.nanosec = 10 + k // 20, (k % 20) * 50_000_000 + 1
            controller.on_setpoint(setpoint)
        for k in range(300_000):
            setpoint.header.stamp.sec, setpoint.header.stamp.nanosec = 10 + k // 20, (k % 20) * 50_000_000
            controller.on_setpoint(setpoint)
        disturbance = JointState(name=["d"], position=[0.5])
        for k in range(150_000):
            disturbance.header.stamp.sec, disturbance.header.stamp.nanosec = 10 + k // 20, (k % 20) * 50_000_000
            plant.on_disturbance(disturbance)
        assert len(controller.setpoints) == 0 and len(plant.disturbances) == 0
        for k in range(MAX_LOOKAHEAD + 10):  # the window from sample 0: MAX_LOOKAHEAD + 2 samples held
            setpoint.header.stamp.sec, setpoint.header.stamp.nanosec = divmod(k * 50_000_000, 10**9)
            controller.on_setpoint(setpoint)
            disturbance.header.stamp.sec, disturbance.header.stamp.nanosec = divmod(k * 50_000_000, 10**9)
            plant.on_disturbance(disturbance)
        assert sorted(controller.setpoints) == [k * 50_000_000 for k in range(MAX_LOOKAHEAD + 2)]
        assert sorted(plant.disturbances) == [k * 50_000_000 for k in range(MAX_LOOKAHEAD + 2)]
        assert controller.diagnostics.counts["ignored_setpoint_stamp"] == 600_000 + 8
        assert plant.diagnostics.counts["ignored_disturbance_stamp"] == 150_000 + 8
        controller.destroy_node()
        plant.destroy_node()
    finally:
        rclpy.try_shutdown()


@contextlib.contextmanager
def unspun_realtime_controller(*parameters: str):
    """Yield a real-time ControllerNode (not spun: its callbacks are called directly) and the stamps it publishes."""
    import rclpy

    from reactor_sim.nodes.controller import ControllerNode

    arguments = ["--ros-args", "-r", f"__ns:={NAMESPACE}", "-p", "lockstep:=false"]
    for parameter in parameters:
        arguments += ["-p", parameter]
    rclpy.init(args=arguments, domain_id=122)
    try:
        controller = ControllerNode()
        answered = []
        controller.publish = answered.append
        yield controller, answered
        controller.destroy_node()
    finally:
        rclpy.try_shutdown()


def test_realtime_temperature_before_any_setpoint_is_answered_when_the_first_setpoint_comes():
    """
    Real time: sample 0's temperature before any setpoint is answered, stamped 0, once the first setpoint comes.

    Beside two CPU burners the setpoint of sample 0 came second, the controller never answered sample 0 and the run
    ended with exit 5 ("1 sample(s) of control_input never arrived (t = 0 s)"). Later samples are answered at once.
    """
    from sensor_msgs.msg import Temperature

    with unspun_realtime_controller() as (controller, answered):
        temperature = Temperature(temperature=25.0)
        controller.on_temperature(temperature)
        assert answered == []
        controller.on_setpoint(Temperature(temperature=50.0))
        assert answered == [0] and controller.u > 0.0
        controller.on_setpoint(Temperature(temperature=50.0))
        assert answered == [0]                 # answered once
        temperature.header.stamp.nanosec = 50_000_000
        controller.on_temperature(temperature)
        assert answered == [0, 50_000_000]


def test_held_controller_answers_nothing_until_released_then_the_held_sample_at_once():
    """
    hold_output := true (a restarted node, until the runner's readers have matched it): no sample is answered.

    Released through the parameter service's path (set_parameters), the sample held meanwhile is answered at once,
    stamped with its own stamp, and later ones as they come; a rejected type leaves the hold as it was.
    """
    from rclpy.parameter import Parameter
    from sensor_msgs.msg import Temperature

    with unspun_realtime_controller("hold_output:=true") as (controller, answered):
        controller.on_setpoint(Temperature(temperature=50.0))
        temperature = Temperature(temperature=25.0)
        temperature.header.stamp.nanosec = 50_000_000
        controller.on_temperature(temperature)
        assert answered == []
        result = controller.set_parameters([Parameter("hold_output", Parameter.Type.STRING, "no")])[0]
        assert not result.successful and controller.hold_output is True and answered == []
        assert controller.set_parameters([Parameter("hold_output", Parameter.Type.BOOL, False)])[0].successful
        assert answered == [50_000_000] and controller.u > 0.0
        temperature.header.stamp.nanosec = 100_000_000
        controller.on_temperature(temperature)
        assert answered == [50_000_000, 100_000_000]


def domain_ports(pid: int, domain: int) -> set[int]:
    """Return the UDP ports of the domain (7400 + 250·domain + 0..249) bound in the network namespace of process pid."""
    base = 7400 + 250 * domain
    lines = (Path(f"/proc/{pid}/net/udp").read_text().splitlines()[1:]
             + Path(f"/proc/{pid}/net/udp6").read_text().splitlines()[1:])
    ports = {int(line.split()[1].rsplit(":", 1)[1], 16) for line in lines}
    return {port for port in ports if base <= port < base + 250}


@pytest.mark.parametrize("choice, multicast", [({}, False), ({"ROS_AUTOMATIC_DISCOVERY_RANGE": "SUBNET"}, True)])
def test_node_started_alone_defaults_to_localhost_discovery(choice, multicast):
    """
    A plant started as `ros2 run` would opens no socket on the discovery multicast port; SUBNET keeps it.

    With ROS_AUTOMATIC_DISCOVERY_RANGE unset the plant opens no socket on the discovery multicast port 7400 + 250·domain
    (localhost discovery); a user's SUBNET is kept (the port is open). The plant runs in a network namespace of its own
    with only loopback, so SUBNET multicast leaves nothing.
    """
    domain = 123 if multicast else 124
    env = {k: v for k, v in ros_env(domain).items()
           if k not in ("ROS_AUTOMATIC_DISCOVERY_RANGE", "ROS_STATIC_PEERS", "ROS_LOCALHOST_ONLY")}
    env.update(choice)
    with NodeProcess.start([*OWN_NETWORK, executable("plant"), "--ros-args", "-r", f"__ns:={NAMESPACE}", "-p",
                            "running:=false"], env) as plant:
        # the participant is up once its unicast ports (7400 + 250·domain + 10 + ...) are bound
        assert wait_until(lambda: any(port >= 7410 + 250 * domain for port in domain_ports(plant.pid, domain)),
                          30), plant.output()
        time.sleep(1.0)
        assert plant.alive(), plant.output()
        assert (7400 + 250 * domain in domain_ports(plant.pid, domain)) == multicast


def fastdds_files() -> set[str]:
    return {p.name for p in Path("/dev/shm").iterdir() if "fastrtps" in p.name}


def test_shared_memory_files_of_sigkilled_nodes_are_reclaimed_and_a_living_nodes_kept():
    """
    After kill -9 of a node, reclaim_dead_segments removes exactly the Fast DDS files no living process holds.

    With the shared-memory transport (SUBNET discovery, as a user may choose) two nodes create Fast DDS files in
    /dev/shm; after kill -9 of one, reclaim_dead_segments removes exactly the files no living process holds locked: the
    living node's stay, and once it is killed too, every file goes.
    """
    from reactor_sim.tools.shm_cleanup import reclaim_dead_segments

    if fastdds_files():
        pytest.skip("/dev/shm already holds Fast DDS files of other processes (run under `isolated`)")
    env = ros_env(125, ROS_AUTOMATIC_DISCOVERY_RANGE="SUBNET")
    plant = NodeProcess.start([*OWN_NETWORK, executable("plant"), "--ros-args", "-r", f"__ns:={NAMESPACE}", "-p",
                               "running:=false"], env)
    controller = NodeProcess.start([*OWN_NETWORK, executable("controller"), "--ros-args", "-r", f"__ns:={NAMESPACE}"],
                                   env)
    try:
        assert wait_until(lambda: len([n for n in fastdds_files() if n.endswith("_el")]) >= 3, 30), fastdds_files()
        time.sleep(1.0)
        before = fastdds_files()
        assert reclaim_dead_segments() == [] and fastdds_files() == before  # both alive: nothing is touched
        os.killpg(plant.pid, signal.SIGKILL)
        plant.wait(10)
        removed = reclaim_dead_segments()
        assert removed and set(removed) <= before, (removed, before)
        left = fastdds_files()
        assert left == before - set(removed) and any(n.endswith("_el") for n in left), left
        assert controller.alive(), controller.output()
        os.killpg(controller.pid, signal.SIGKILL)
        controller.wait(10)
        reclaim_dead_segments()
        assert fastdds_files() == set()
    finally:
        plant.kill_group()
        controller.kill_group()


def test_a_node_started_through_the_launcher_dies_with_its_parent(tmp_path):
    """
    The runner's launcher (reactor_sim.tools.child_process).

    A node whose parent is SIGKILLed gets SIGTERM and stops (exit 0, a node's Ctrl-C); the same node under a parent that
    lives keeps running.
    """
    import sys

    from tests.rosgraph import processes_with

    namespace = f"{NAMESPACE}_orphan"
    command = [executable('plant'), '--ros-args', '-r', f'__ns:={namespace}', '-p', 'running:=false']
    script = ("import subprocess, sys, time\n"
              "from reactor_sim.tools.child_process import launcher\n"
              f"child = subprocess.Popen(launcher({command!r}))\n"
              "print(child.pid, flush=True)\n"
              "time.sleep(600)\n")
    parent = subprocess.Popen([sys.executable, "-c", script], env=ros_env(126), stdout=subprocess.PIPE, text=True,
                              start_new_session=True)
    try:
        node_pid = int(parent.stdout.readline())
        assert wait_until(lambda: node_pid in processes_with(f"__ns:={namespace}"), 30)
        time.sleep(1.0)
        assert node_pid in processes_with(f"__ns:={namespace}")  # alive while its parent lives
        parent.kill()
        parent.wait(10)
        assert wait_until(lambda: node_pid not in processes_with(f"__ns:={namespace}"), 30), \
            "the node outlived its killed parent"
    finally:
        with __import__("contextlib").suppress(ProcessLookupError):
            os.killpg(parent.pid, signal.SIGKILL)
        for pid in processes_with(f"__ns:={namespace}"):
            with __import__("contextlib").suppress(ProcessLookupError):
                os.kill(pid, signal.SIGKILL)
