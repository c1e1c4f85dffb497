"""
Recording and replaying over real DDS.

The recorder node, `reactor-sim replay`, and a lockstep run of `reactor-sim run --bag`, read back with the independent
`mcap` reader (reactor_sim.tools.bag, nodes/recorder.py).
"""
import signal
import subprocess
import time
from pathlib import Path

import pytest
from mcap.exceptions import EndOfFile
from mcap.reader import make_reader
from mcap.records import Channel, Message
from mcap.stream_reader import StreamReader

from conftest import CONFIG
from reactor_control.loop.interface import CLOCK_INTERVAL
from reactor_sim.tools import cli
from rosgraph import NodeProcess, ros_context, ros_env, spin_for, wait_until
from test_bag import EXPERIMENT, NAMESPACE, mcap_messages, write_simulated_bag

pytestmark = pytest.mark.ros

H_NS = 50_000_000
SAMPLES = 4001


def recorder_command(bag_dir, *parameters):
    return ["recorder", "--ros-args", "-r", f"__ns:={NAMESPACE}", "-r", f"/clock:={NAMESPACE}/clock",
            "-p", f"bag_dir:={bag_dir}", "-p", f"experiment_file:={EXPERIMENT}", *parameters]


def raw_messages(bag_dir):
    """{topic: [(log_time, CDR bytes)]} of a bag's MCAP file, read with the `mcap` library."""
    (storage,) = Path(bag_dir).glob("*.mcap")
    topics = {}
    with open(storage, "rb") as handle:
        for _, channel, message in make_reader(handle).iter_messages(log_time_order=False):
            topics.setdefault(channel.topic, []).append((message.log_time, message.data))
    return topics


def streamed_messages(storage):
    """
    Read {topic: [(log_time, CDR bytes)]} of an MCAP file without summary (a killed recorder's).

    Record by record until the file ends mid-record.
    """
    channels, topics = {}, {}
    with open(storage, "rb") as handle:
        with pytest.raises(EndOfFile):
            for record in StreamReader(handle).records:
                if isinstance(record, Channel):
                    channels[record.id] = record.topic
                elif isinstance(record, Message):
                    topics.setdefault(channels[record.channel_id], []).append((record.log_time, record.data))
    return topics


def own_lines(output: str) -> list[str]:
    """Output lines other than Fast DDS's own log (its shared-memory transport reports stale port locks)."""
    return [line for line in output.strip().splitlines() if "RTPS_" not in line]


def wait_recording(recorder: NodeProcess) -> None:
    assert wait_until(lambda: "recording" in recorder.output() or not recorder.alive(), 20), recorder.output()
    assert recorder.alive(), recorder.output()


@pytest.fixture(scope="module")
def simulated_bag(tmp_path_factory):
    path = tmp_path_factory.mktemp("source") / "pid_setpoint"
    write_simulated_bag(path)
    return path


def test_replay_reproduces_the_temperature_topic_and_the_recorder_records_it_all(simulated_bag, tmp_path, capsys):
    """
    Replay with --clock (the replay's own clock, one tick per sample time) into a probe and a recorder.

    The probe gets every temperature sample, the recorder a byte-identical copy of every topic, clock included, and
    reports on diagnostics that it has recorded up to the last sample (t = 200 s).
    """
    import rclpy
    from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
    from diagnostic_msgs.msg import DiagnosticArray
    from rosgraph_msgs.msg import Clock
    from sensor_msgs.msg import JointState, Temperature

    env = ros_env(34)
    recorded = tmp_path / "recorded"
    with NodeProcess.start(recorder_command(recorded), env) as recorder, ros_context(34) as context:
        wait_recording(recorder)
        node = rclpy.create_node("probe", context=context)
        executor = rclpy.executors.SingleThreadedExecutor(context=context)
        executor.add_node(node)
        received = []
        keep_all = QoSProfile(history=HistoryPolicy.KEEP_ALL, reliability=ReliabilityPolicy.RELIABLE)
        node.create_subscription(Temperature, f"{NAMESPACE}/temperature", received.append, keep_all)
        for name, msgtype in (("setpoint", Temperature), ("control_input", JointState), ("clock", Clock)):
            node.create_subscription(msgtype, f"{NAMESPACE}/{name}", lambda message: None, keep_all)
        recorded_until = []

        def on_diagnostics(message):
            for status in message.status:
                if status.name == f"{NAMESPACE}/recorder":
                    values = {v.key: v.value for v in status.values}
                    recorded_until.append(int(values["recorded_until_ns"]))
        node.create_subscription(DiagnosticArray, "/diagnostics", on_diagnostics, 100)
        with NodeProcess.start(["reactor-sim", "replay", str(simulated_bag), "--rate", "20", "--clock",
                                "--subscribers", "2", "--delay", "15"], env) as replay:
            while replay.alive():
                executor.spin_once(timeout_sec=0.05)
            assert replay.wait(1) == 0, replay.output()
        wait_until(lambda: len(received) >= SAMPLES and recorded_until[-1:] == [200 * 10**9], 60.0, interval=0.5,
                   spin=spin_for(executor))    # the probe's backlog of 4 × 4001 samples, taken one by one
        assert recorded_until[-1:] == [200 * 10**9], "the recorder never reported the last sample recorded"
        recorder.signal(signal.SIGINT)
        assert recorder.wait(20) == 0, recorder.output()
        node.destroy_node()
    replayed = [(t, m) for topic, t, m in mcap_messages(simulated_bag) if topic == f"{NAMESPACE}/temperature"]
    assert [(m.header.stamp.sec * 10**9 + m.header.stamp.nanosec, m.temperature) for m in received] == \
        [(t, m.temperature) for t, m in replayed]
    original, copy = raw_messages(simulated_bag), raw_messages(recorded)
    for topic, messages in original.items():
        assert copy[topic] == messages, topic
    code = cli.main(["simulate", str(EXPERIMENT)])
    simulated = capsys.readouterr().out
    code = cli.main(["analyze", str(recorded)])
    analyzed = capsys.readouterr().out
    assert code == 0 and analyzed.splitlines()[1:] == simulated.splitlines()[1:]


def test_sigterm_closes_the_bag_and_sigkill_leaves_the_flushed_chunks(simulated_bag, tmp_path):
    env = ros_env(35)
    terminated, killed = tmp_path / "terminated", tmp_path / "killed"
    with NodeProcess.start(recorder_command(terminated), env) as term_recorder, \
            NodeProcess.start(recorder_command(killed, "-p", "flush_period:=0.2"), env) as kill_recorder:
        wait_recording(term_recorder)
        wait_recording(kill_recorder)
        with NodeProcess.start(["reactor-sim", "replay", str(simulated_bag), "--rate", "10", "--subscribers", "2",
                                "--delay", "15"], env) as replay:
            assert wait_until(lambda: (killed / "killed.mcap").stat().st_size > 100_000, 30), replay.output()
            term_recorder.signal(signal.SIGTERM)
            assert term_recorder.wait(20) == 0, term_recorder.output()
            time.sleep(1.0)
            kill_recorder.signal(signal.SIGKILL)
            assert kill_recorder.wait(5) == -signal.SIGKILL
    original = raw_messages(simulated_bag)

    closed = raw_messages(terminated)
    assert (terminated / "metadata.yaml").is_file()
    counts = {topic: len(messages) for topic, messages in closed.items() if topic in original}
    assert 0 < counts[f"{NAMESPACE}/temperature"] < SAMPLES
    for topic, messages in closed.items():
        if topic in original:
            assert messages == original[topic][:len(messages)], f"{topic}: not the first {len(messages)} messages"
    # each topic has its own reader: on a loaded machine their deliveries drift by a few samples (2 seen beside two
    # CPU burners; 10 samples are 50 ms of the replay at rate 10)
    assert max(counts.values()) - min(counts.values()) <= 10, counts

    assert not (killed / "metadata.yaml").exists()
    survived = streamed_messages(killed / "killed.mcap")
    temperature = survived[f"{NAMESPACE}/temperature"]
    assert counts[f"{NAMESPACE}/temperature"] < len(temperature) < SAMPLES
    for topic, messages in survived.items():
        if topic in original:
            assert messages == original[topic][:len(messages)], f"{topic}: not the first {len(messages)} messages"
    print(f"SIGTERM at sample {counts[f'{NAMESPACE}/temperature']}: bag closed with {sum(counts.values())} messages; "
          f"SIGKILL ~1 s later: {sum(map(len, survived.values()))} messages readable "
          f"({len(temperature)} temperature samples) from the flushed chunks")


def test_recorder_refuses_an_existing_bag_directory(tmp_path):
    existing = tmp_path / "existing"
    existing.mkdir()
    (existing / "keep.txt").write_text("precious")
    recorder = NodeProcess.start(recorder_command(existing), ros_env(36))
    with recorder:
        assert recorder.wait(20) == 2
        output = recorder.output()
    assert own_lines(output) == [
        f"recorder: error: {existing}: exists already; not overwriting it (choose a new bag directory)"]
    assert [p.name for p in existing.iterdir()] == ["keep.txt"]
    assert (existing / "keep.txt").read_text() == "precious"


def test_record_command_refuses_an_existing_bag_directory(tmp_path):
    run = subprocess.run(["reactor-sim", "record", str(tmp_path), "--namespace", "pid_setpoint"], env=ros_env(36),
                         capture_output=True, text=True, timeout=60)
    assert run.returncode == 2 and run.stdout == ""
    assert own_lines(run.stderr) == [
        f"recorder: error: {tmp_path}: exists already; not overwriting it (choose a new bag directory)"]


def test_lockstep_run_bag_holds_every_sample_and_analyze_matches_simulate(tmp_path, capsys):
    """
    Every sample of every sample topic, and /clock at every CLOCK_INTERVAL-th and the last.

    The runner stops the graph only once the recorder has written every topic up to the last sample.
    """
    bag = tmp_path / "run"
    run = subprocess.run(["reactor-sim", "run", str(CONFIG / "pid_setpoint.yaml"), "--bag", str(bag),
                          "--domain-id", "37"], env=ros_env(37), capture_output=True, text=True, timeout=180)
    assert run.returncode == 0, run.stdout + run.stderr
    assert (bag / "metadata.yaml").is_file()
    messages = mcap_messages(bag)
    every_sample = {k * H_NS for k in range(SAMPLES)}
    ticks = {k * H_NS for k in range(SAMPLES) if k % CLOCK_INTERVAL == 0 or k == SAMPLES - 1}
    for name in ("temperature", "true_temperature", "setpoint", "control_input", "concentrations", "disturbance",
                 "controller_state", "clock"):
        expected = ticks if name == "clock" else every_sample
        stamps = {t for topic, t, _ in messages if topic == f"{NAMESPACE}/{name}"}
        missing = sorted(expected - stamps)
        assert not missing, f"{name}: {len(missing)} of the {SAMPLES} samples missing, from t = {missing[0] / 1e9} s"
    cli.main(["simulate", str(CONFIG / "pid_setpoint.yaml")])
    simulated = capsys.readouterr().out
    assert cli.main(["analyze", str(bag)]) == 0
    analyzed = capsys.readouterr().out
    assert analyzed.splitlines()[1:] == simulated.splitlines()[1:]


def test_stamp_read_from_the_cdr_bytes_is_the_message_stamp():
    from diagnostic_msgs.msg import DiagnosticArray
    from rclpy.serialization import serialize_message
    from rosgraph_msgs.msg import Clock
    from sensor_msgs.msg import JointState, Temperature

    from reactor_sim.tools.recorder import cdr_stamp_ns

    for cls in (Temperature, JointState, DiagnosticArray):
        message = cls()
        message.header.stamp.sec, message.header.stamp.nanosec = 3600, 999_999_999
        assert cdr_stamp_ns(serialize_message(message)) == 3_600_999_999_999
    clock = Clock()
    clock.clock.sec, clock.clock.nanosec = 199, 950_000_000
    assert cdr_stamp_ns(serialize_message(clock)) == 199_950_000_000
