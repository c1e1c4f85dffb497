"""
rosbag2 bags without a ROS graph.

The writer read back by the independent `mcap` reader, analyze against simulate, and the errors for missing, empty,
unfinished and truncated bags (reactor_sim.tools.bag).
"""
import json
import shutil
from pathlib import Path

import numpy as np
import pytest
import yaml
from mcap.exceptions import EndOfFile
from mcap.reader import make_reader
from mcap.records import Channel, Message
from mcap.stream_reader import StreamReader
from mcap_ros2.decoder import DecoderFactory

from conftest import CONFIG
from reactor_sim.tools import cli
from reactor_sim.tools.bag import EXPERIMENT_KEY, TYPESTORE, BagError, BagWriter
from reactor_control.loop.experiment import load_experiment
from reactor_control.loop.simulate import run_experiment

pytestmark = pytest.mark.core

EXPERIMENT = CONFIG / "pid_setpoint.yaml"
NAMESPACE = "/pid_setpoint"
SIGNAL_TOPICS = {"temperature": "sensor_msgs/msg/Temperature", "setpoint": "sensor_msgs/msg/Temperature",
                 "control_input": "sensor_msgs/msg/JointState", "clock": "rosgraph_msgs/msg/Clock"}


def _stamped(msgtype, ns, **fields):
    types = TYPESTORE.types
    sec, nanosec = divmod(ns, 10**9)
    time = types["builtin_interfaces/msg/Time"](sec=sec, nanosec=nanosec)
    if msgtype == "rosgraph_msgs/msg/Clock":
        message = types[msgtype](clock=time)
    else:
        message = types[msgtype](header=types["std_msgs/msg/Header"](stamp=time, frame_id=""), **fields)
    return TYPESTORE.serialize_cdr(message, msgtype)


def write_simulated_bag(path, experiment_path=EXPERIMENT, store_experiment=True, flush_every=None, truth=False,
                        namespace=NAMESPACE, kept=lambda topic, k: True):
    """
    Return a bag of the offline simulation of an experiment, as the graph would publish it (stamps t_k = k·h).

    Temperature is what the controller read (the sensor's reading), with ``truth`` also true_temperature; sample k of a
    topic only where kept(topic name, k).
    """
    experiment = load_experiment(experiment_path)
    result = run_experiment(experiment)
    measured = result.y if result.y_measured is None else result.y_measured
    writer = BagWriter(path)
    if store_experiment:
        writer.set_custom_data(EXPERIMENT_KEY, Path(experiment_path).read_text())
    topics = {**SIGNAL_TOPICS, **({"true_temperature": "sensor_msgs/msg/Temperature"} if truth else {})}
    for name, msgtype in topics.items():
        writer.add_topic(f"{namespace}/{name}", msgtype)
    empty = np.array([], dtype=float)
    for k in range(len(result.t)):
        ns = round(k * experiment.h * 1e9)
        messages = {"clock": lambda: _stamped("rosgraph_msgs/msg/Clock", ns),
                    "temperature": lambda: _stamped("sensor_msgs/msg/Temperature", ns,
                                                    temperature=float(measured[k]), variance=0.0),
                    "true_temperature": lambda: _stamped("sensor_msgs/msg/Temperature", ns,
                                                         temperature=float(result.y[k]), variance=0.0),
                    "setpoint": lambda: _stamped("sensor_msgs/msg/Temperature", ns,
                                                 temperature=float(result.ys[k]), variance=0.0),
                    "control_input": lambda: _stamped("sensor_msgs/msg/JointState", ns, name=["u"],
                                                      position=np.array([float(result.u[k])]), velocity=empty,
                                                      effort=empty)}
        for name in topics:
            if kept(name, k):
                writer.write(f"{namespace}/{name}", ns, messages[name]())
        if flush_every and k % flush_every == flush_every - 1:
            writer.flush()
    writer.close()
    return result


def mcap_messages(bag_dir):
    """(topic, log_time, decoded message) of the bag's MCAP file, read with the `mcap` library."""
    (storage,) = Path(bag_dir).glob("*.mcap")
    with open(storage, "rb") as handle:
        reader = make_reader(handle, decoder_factories=[DecoderFactory()])
        return [(channel.topic, message.log_time, decoded)
                for schema, channel, message, decoded in reader.iter_decoded_messages(log_time_order=False)]


def run_cli(argv, capsys):
    code = cli.main(argv)
    captured = capsys.readouterr()
    return code, captured.out, captured.err


@pytest.fixture(scope="module")
def simulated_bag(tmp_path_factory):
    path = tmp_path_factory.mktemp("bags") / "pid_setpoint"
    result = write_simulated_bag(path)
    return path, result


def test_independent_reader_finds_every_sample_with_its_definition(simulated_bag):
    path, result = simulated_bag
    metadata = yaml.safe_load((path / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert metadata["storage_identifier"] == "mcap"
    assert metadata["message_count"] == 4 * 4001
    assert metadata["custom_data"][EXPERIMENT_KEY] == EXPERIMENT.read_text()
    with open(path / "pid_setpoint.mcap", "rb") as handle:
        summary = make_reader(handle).get_summary()
    schemas = {s.name: s for s in summary.schemas.values()}
    assert schemas["sensor_msgs/msg/Temperature"].encoding == "ros2msg"
    assert b"float64 temperature" in schemas["sensor_msgs/msg/Temperature"].data
    assert {c.message_encoding for c in summary.channels.values()} == {"cdr"}
    temperature = [(t, m) for topic, t, m in mcap_messages(path) if topic == f"{NAMESPACE}/temperature"]
    assert len(temperature) == 4001
    assert [t for t, _ in temperature] == [round(k * 0.05 * 1e9) for k in range(4001)]
    assert np.array_equal([m.temperature for _, m in temperature], result.y)


def test_analyze_prints_exactly_what_simulate_prints(simulated_bag, capsys, tmp_path):
    path, _ = simulated_bag
    _, simulated, _ = run_cli(["simulate", str(EXPERIMENT)], capsys)
    code, analyzed, err = run_cli(["analyze", str(path), "--plot", str(tmp_path / "cmp.png")], capsys)
    assert code == 0 and err == ""
    assert analyzed.splitlines()[1:len(simulated.splitlines())] == simulated.splitlines()[1:]
    assert (tmp_path / "cmp.png").stat().st_size > 10_000
    _, simulated_json, _ = run_cli(["simulate", str(EXPERIMENT), "--json"], capsys)
    _, analyzed_json, _ = run_cli(["analyze", str(path), "--json"], capsys)
    ours, theirs = json.loads(analyzed_json), json.loads(simulated_json)
    assert ours["metrics"] == theirs["metrics"] and ours["undefined"] == theirs["undefined"]
    assert ours["source"] == f"bag {path}"


def test_analyze_measures_a_noisy_run_on_the_true_temperature_when_the_bag_has_it(tmp_path, capsys):
    noisy = CONFIG / "realistic_tdof_npid_setpoint.yaml"
    _, simulated, _ = run_cli(["simulate", str(noisy), "--json"], capsys)
    for truth in (True, False):
        write_simulated_bag(tmp_path / str(truth), noisy, truth=truth, namespace="/realistic")
        code, analyzed, err = run_cli(["analyze", str(tmp_path / str(truth)), "--json"], capsys)
        assert code == 0, err
        same = json.loads(analyzed)["metrics"] == json.loads(simulated)["metrics"]
        assert same is truth   # without true_temperature: measured on the noisy reading, as a real plant's bag


def test_analyze_of_three_bags_prints_the_comparison_table(tmp_path, capsys):
    bags, files = [], []
    for controller in ("tdof_npid", "npid", "pid"):
        bags.append(tmp_path / controller)
        files.append(CONFIG / f"{controller}_setpoint.yaml")
        write_simulated_bag(bags[-1], files[-1], store_experiment=controller != "npid")
    code, out, _ = run_cli(["analyze", *map(str, bags), "--plot", str(tmp_path / "fig57.png")], capsys)
    assert code == 2
    per_bag = [arg for f in files for arg in ("--experiment", str(f))]
    code, out, _ = run_cli(["analyze", *map(str, bags), *per_bag, "--plot", str(tmp_path / "fig57.png")], capsys)
    assert code == 0
    table = out[out.index("Table 5.4"):].splitlines()
    assert [row.split()[0] for row in table[3:6]] == ["TDOF-NPID", "NPID", "PID"]
    assert (tmp_path / "fig57.png").is_file()
    code, _, err = run_cli(["analyze", *map(str, bags), *per_bag[:4]], capsys)
    assert code == 2 and "once per bag" in err


def test_bag_without_experiment_needs_the_experiment_file(tmp_path, capsys):
    write_simulated_bag(tmp_path / "bare", store_experiment=False)
    code, _, err = run_cli(["analyze", str(tmp_path / "bare")], capsys)
    assert code == 2 and "--experiment" in err and len(err.splitlines()) == 1
    code, out, _ = run_cli(["analyze", str(tmp_path / "bare"), "--experiment", str(EXPERIMENT)], capsys)
    assert code == 0 and "70.96" in out


def test_writer_refuses_to_overwrite(simulated_bag):
    path, _ = simulated_bag
    before = sorted((p.name, p.stat().st_size) for p in path.iterdir())
    with pytest.raises(BagError, match="exists already"):
        BagWriter(path)
    assert sorted((p.name, p.stat().st_size) for p in path.iterdir()) == before


def test_flushed_chunks_survive_without_summary(tmp_path):
    """What a killed recorder leaves: no metadata.yaml, an MCAP without summary; chunks flushed are readable."""
    write_simulated_bag(tmp_path / "whole", flush_every=500)
    data = (tmp_path / "whole" / "whole.mcap").read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[:len(data) // 2])
    stamps, temperature_channels = [], set()
    with open(cut, "rb") as handle, pytest.raises(EndOfFile):
        for record in StreamReader(handle).records:
            if isinstance(record, Channel) and record.topic == f"{NAMESPACE}/temperature":
                temperature_channels.add(record.id)
            if isinstance(record, Message) and record.channel_id in temperature_channels:
                stamps.append(record.log_time)
    assert len(stamps) % 500 == 0 and 500 <= len(stamps) < 4001
    assert stamps == [round(k * 0.05 * 1e9) for k in range(len(stamps))]


def test_replay_namespace_renaming():
    from reactor_sim.tools.commands.replay import renamed
    assert renamed("/pid_setpoint/temperature", "/pid_setpoint", "/other") == "/other/temperature"
    assert renamed("/pid_setpoint/clock", "/pid_setpoint", "") == "/clock"
    assert renamed("/pid_setpoint_2/temperature", "/pid_setpoint", "/other") == "/pid_setpoint_2/temperature"
    assert renamed("/rosout", "/pid_setpoint", "/other") == "/rosout"
    # a bag of a loop in the root namespace (issue 20, item 8: `replay --namespace /rp` renamed nothing)
    assert renamed("/temperature", "", "/rp") == "/rp/temperature"
    assert renamed("/clock", "", "/rp") == "/rp/clock"
    assert renamed("/diagnostics", "", "/rp") == "/diagnostics"
    assert renamed("/diagnostics", "/pid_setpoint", "/rp") == "/diagnostics"


def test_analyze_of_a_bag_lacking_samples_names_them_and_exits_5(tmp_path, capsys):
    """
    Issue 20, item 8.

    A recorder started by hand missed the setpoint of 0-10 s and stopped recording at 195.6 s; analyze printed Mp 94.72
    % (the true 70.96 %) with a note and exit 0. Now: the metrics, then one line naming what the bag lacks, exit 5;
    --json says complete: false with the same faults.
    """
    bag = tmp_path / "partial"
    write_simulated_bag(bag, namespace="", kept=lambda name, k: k * 0.05 < 195.6 and (name != "setpoint" or k >= 200))
    code, out, err = run_cli(["analyze", str(bag)], capsys)
    assert code == 5, err
    assert "Mp (%)" in out
    (line,) = [line for line in err.splitlines() if "error" in line]
    assert line == (f"reactor-sim analyze: error: {bag}: incomplete bag, the metrics are not the experiment's: "
                    "temperature: 89 of 4001 samples missing (t = 195.6 .. 200 s); setpoint: 289 of 4001 samples "
                    "missing (t = 0 .. 9.95 s, 195.6 .. 200 s); control_input: 89 of 4001 samples missing "
                    "(t = 195.6 .. 200 s)")
    code, out, _ = run_cli(["analyze", str(bag), "--json"], capsys)
    report = json.loads(out)
    assert code == 5 and report["complete"] is False and len(report["faults"]) == 3
    whole = tmp_path / "whole"
    write_simulated_bag(whole, namespace="")
    code, out, _ = run_cli(["analyze", str(whole), "--json"], capsys)
    assert code == 0 and json.loads(out)["complete"] is True and json.loads(out)["metrics"]["Mp"] == \
        pytest.approx(70.96, abs=0.01)


def _bad_bag_error(argv, capsys):
    code, out, err = run_cli(argv, capsys)
    assert code == 2 and out == ""
    assert len(err.strip().splitlines()) == 1 and "Traceback" not in err
    return err


@pytest.mark.parametrize("command", ["analyze", "replay"])
def test_missing_empty_unfinished_and_truncated_bags_are_one_line_errors(simulated_bag, tmp_path, capsys, command):
    path, _ = simulated_bag
    assert "no such bag" in _bad_bag_error([command, str(tmp_path / "nowhere")], capsys)
    (tmp_path / "plain").mkdir()
    assert "not a rosbag2 bag" in _bad_bag_error([command, str(tmp_path / "plain")], capsys)
    empty = BagWriter(tmp_path / "empty")
    empty.add_topic(f"{NAMESPACE}/temperature", "sensor_msgs/msg/Temperature")
    empty.close()
    assert "empty bag" in _bad_bag_error([command, str(tmp_path / "empty")], capsys)
    unfinished = tmp_path / "unfinished"
    unfinished.mkdir()
    shutil.copy(path / "pid_setpoint.mcap", unfinished / "unfinished.mcap")
    assert "unfinished bag" in _bad_bag_error([command, str(unfinished)], capsys)
    truncated = tmp_path / "truncated"
    truncated.mkdir()
    shutil.copy(path / "metadata.yaml", truncated / "metadata.yaml")
    data = (path / "pid_setpoint.mcap").read_bytes()
    (truncated / "pid_setpoint.mcap").write_bytes(data[:len(data) - 100])
    assert "truncated or corrupt" in _bad_bag_error([command, str(truncated)], capsys)
