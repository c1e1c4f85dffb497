"""
rosbag2 bags (metadata.yaml + MCAP storage, CDR messages, message definitions embedded), with `rosbags`.

The `rosbags` library writes and reads the format, so `ros2 bag info` / `ros2 bag play`, Foxglove and
PlotJuggler open our bags, and we read bags `ros2 bag record` made (MCAP or sqlite3).

Conventions of the bags the recorder writes:
- topics under their fully resolved names (``/<namespace>/temperature``, the namespace's ``clock``, ...);
- a sample's log time is its own stamp (``header.stamp``, or ``clock`` of rosgraph_msgs/Clock: SAMPLE_TOPICS),
  so every sample sits on the sim-time axis at t_k = k·h; any other message (diagnostics, whose stamps are
  the nodes' clocks) gets the latest sample time the recorder has seen, so the whole bag keeps one time axis
  (a recording of none of our sample topics uses the recorder's clock);
- the experiment file's text in the metadata's ``custom_data`` under EXPERIMENT_KEY, which lets `analyze`
  compute the experiment's own metrics.
"""
from __future__ import annotations

import struct
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from rosbags.interfaces import Qos, QosDurability, QosHistory, QosLiveliness, QosReliability, QosTime
from rosbags.rosbag2 import Reader, ReaderError, StoragePlugin, Writer
from rosbags.serde import SerdeError
from rosbags.typesys import Stores, TypesysError, get_typestore

from reactor_sim.errors import UserError
from reactor_sim import bounded_yaml
from reactor_control.loop.experiment import Experiment, ExperimentError, experiment_from_text
from reactor_control.loop.interface import TOPIC_TYPES

EXPERIMENT_KEY = "reactor_sim.experiment"
EXPERIMENT_FILE_KEY = "reactor_sim.experiment_file"
GRID_TOLERANCE_NS = 1000
#: what reading a damaged bag raises inside rosbags (TypeError: an MCAP file that ends right after its magic).
READ_ERRORS = (ReaderError, SerdeError, OSError, EOFError, ValueError, KeyError, IndexError, AssertionError,
               struct.error, TypeError)
#: metadata.yaml is read by the bounded reader first (reactor_sim.bounded_yaml; it holds the stored experiment)
MAX_METADATA_BYTES = 16 << 20

TYPESTORE = get_typestore(Stores.ROS2_JAZZY)


class BagError(UserError):
    """A bag that cannot be written or read; the message names the bag and what is wrong."""


def base_name(topic: str) -> str:
    return topic.rstrip("/").rsplit("/", 1)[-1]


def topic_type(topic: str) -> str | None:
    """Return the message type of one of our topics by its last name component (None for other topics)."""
    return TOPIC_TYPES.get(base_name(topic))


def rosbags_qos(profile) -> Qos:
    """Return an rclpy QoSProfile as the rosbags Qos stored in metadata.yaml (offered_qos_profiles)."""
    def duration(value) -> QosTime:
        nanoseconds = value.nanoseconds
        return QosTime(nanoseconds // 10**9, nanoseconds % 10**9)

    return Qos(history=QosHistory(int(profile.history)), depth=int(profile.depth),
               reliability=QosReliability(int(profile.reliability)),
               durability=QosDurability(int(profile.durability)), deadline=duration(profile.deadline),
               lifespan=duration(profile.lifespan), liveliness=QosLiveliness(int(profile.liveliness)),
               liveliness_lease_duration=duration(profile.liveliness_lease_duration),
               avoid_ros_namespace_conventions=bool(profile.avoid_ros_namespace_conventions))


class BagWriter:
    """
    A new rosbag2 directory written as messages arrive: serialized CDR bytes, as published.

    The MCAP storage buffers the current chunk in memory only: ``flush()`` closes that chunk and hands it to
    the operating system, so memory stays flat over a long run and a killed recorder loses at most the
    messages since the last flush. ``close()`` writes the MCAP summary and metadata.yaml.
    """

    def __init__(self, path):
        self.path = Path(path)
        if self.path.exists():
            raise BagError(f"{self.path}: exists already; not overwriting it (choose a new bag directory)")
        self._writer = Writer(self.path, version=9, storage_plugin=StoragePlugin.MCAP)
        try:
            self._writer.open()
        except OSError as error:
            raise BagError(f"{self.path}: cannot create the bag directory: {error.strerror}") from None
        self._connections = {}
        self.message_count = 0

    def add_topic(self, topic: str, msgtype: str, offered_qos=()) -> None:
        """Register a topic (its message definition and hash, from the ROS 2 Jazzy type store, go into the bag)."""
        try:
            self._connections[topic] = self._writer.add_connection(
                topic, msgtype, typestore=TYPESTORE, offered_qos_profiles=[rosbags_qos(q) for q in offered_qos])
        except TypesysError as error:
            raise BagError(f"{topic}: cannot record type {msgtype}: {_one_line(error)}") from None

    def write(self, topic: str, log_time_ns: int, data: bytes) -> None:
        self._writer.write(self._connections[topic], int(log_time_ns), data)
        self.message_count += 1

    def set_custom_data(self, key: str, value: str) -> None:
        self._writer.set_custom_data(key, value)

    def flush(self) -> None:
        """Close the pending MCAP chunk (if it holds messages) and push the file buffer to the OS."""
        storage = self._writer.storage
        if storage.chunk.msgs:
            storage.close_chunk()
        storage.bio.flush()

    def close(self) -> None:
        self._writer.close()


@dataclass
class TopicSamples:
    """One topic's decoded messages, in bag order."""

    topic: str
    msgtype: str
    messages: list = field(default_factory=list)


@dataclass
class BagRun:
    """One experiment run read back from a bag: samples on the sim-time axis."""

    path: Path
    experiment: Experiment
    t: np.ndarray
    ys: np.ndarray
    y: np.ndarray
    u: np.ndarray
    notes: list = field(default_factory=list)
    #: what the bag lacks of the experiment's samples, one line a signal (empty: every sample is there)
    gaps: list = field(default_factory=list)


def check_bag_files(path: Path) -> None:
    """
    Raise BagError unless ``path`` is a bag directory that is safe to read.

    Its metadata.yaml passes the bounded reader (regular file, size, no aliases, depth, unique keys) and its storage
    files are regular files: nothing that could block (a FIFO) or expand without bound reaches the rosbags reader.
    """
    try:
        if not path.exists():
            raise BagError(f"{path}: no such bag")
        if not path.is_dir():
            raise BagError(f"{path}: not a rosbag2 bag (not a directory)")
        if not (path / "metadata.yaml").exists():
            storage = sorted(p.name for p in path.iterdir() if p.suffix in (".mcap", ".db3"))
            if storage:
                raise BagError(f"{path}: unfinished bag (no metadata.yaml; the recorder was killed before closing "
                               f"it); the messages up to its last flush are in {storage[0]}")
            raise BagError(f"{path}: not a rosbag2 bag (no metadata.yaml)")
        metadata = bounded_yaml.loads(bounded_yaml.read_text(path / "metadata.yaml", "bag metadata",
                                                             MAX_METADATA_BYTES),
                                      str(path / "metadata.yaml"), MAX_METADATA_BYTES)
        info = metadata.get("rosbag2_bagfile_information", {}) if isinstance(metadata, dict) else {}
        files = info.get("relative_file_paths", []) if isinstance(info, dict) else []
        for name in files if isinstance(files, list) else []:
            storage = path / str(name)
            if storage.exists() and not storage.is_file():
                raise BagError(f"{storage}: the bag's storage file is not a regular file; refused")
    except bounded_yaml.BoundedYAMLError as error:
        raise BagError(str(error)) from None
    except OSError as error:
        raise BagError(f"{path}: cannot read the bag: {error.strerror or error}") from None


def open_reader(path) -> Reader:
    """Return an open rosbags Reader of a bag directory, or BagError saying why the bag cannot be read."""
    path = Path(path)
    check_bag_files(path)
    try:
        reader = Reader(path)
        reader.open()
    except READ_ERRORS as error:
        raise BagError(f"{path}: cannot read the bag (truncated or corrupt?): {_one_line(error)}") from None
    if reader.message_count == 0:
        reader.close()
        raise BagError(f"{path}: empty bag (no messages)")
    return reader


def custom_data(reader: Reader) -> dict:
    return dict(getattr(reader.storage.metadata, "custom", None) or {})


def read_topics(path, wanted) -> tuple[dict, dict]:
    """Decode the messages of the topics ``wanted(topic, msgtype)`` selects: ({topic: TopicSamples}, custom_data)."""
    reader = open_reader(path)
    try:
        connections = [c for c in reader.connections if wanted(c.topic, c.msgtype)]
        samples = {c.topic: TopicSamples(c.topic, c.msgtype) for c in connections}
        for connection, _, data in reader.messages(connections=connections):
            samples[connection.topic].messages.append(TYPESTORE.deserialize_cdr(data, connection.msgtype))
        return samples, custom_data(reader)
    except READ_ERRORS as error:
        raise BagError(f"{path}: truncated or corrupt bag: {_one_line(error)}") from None
    finally:
        reader.close()


def stamp_ns(message) -> int:
    stamp = message.header.stamp
    return int(stamp.sec) * 10**9 + int(stamp.nanosec)


def bag_experiment(path, custom: dict, experiment: Experiment | None) -> Experiment:
    """Return the experiment given on the command line, else the one stored in the bag."""
    if experiment is not None:
        return experiment
    text = custom.get(EXPERIMENT_KEY)
    if text is None:
        raise BagError(f"{path}: the bag holds no experiment (custom_data {EXPERIMENT_KEY}); "
                       "name its experiment file with --experiment")
    try:
        return experiment_from_text(text, f"{path} ({custom.get(EXPERIMENT_FILE_KEY, 'stored experiment')})")
    except ExperimentError as error:
        raise BagError(str(error)) from None


def _candidates(samples: dict, name: str, namespace: str | None) -> list:
    return [s for topic, s in samples.items() if topic.rsplit("/", 1)[-1] == name
            and (namespace is None or topic.strip("/").rsplit("/", 1)[0] == namespace.strip("/"))]


def _find_topic(path, samples: dict, name: str, namespace: str | None) -> TopicSamples:
    candidates = _candidates(samples, name, namespace)
    if not candidates:
        where = f" in namespace {namespace}" if namespace is not None else ""
        raise BagError(f"{path}: no {name} topic ({TOPIC_TYPES[name]}){where} in the bag")
    if len(candidates) > 1:
        raise BagError(f"{path}: several {name} topics ({', '.join(c.topic for c in candidates)}); "
                       "choose one with --namespace")
    if not candidates[0].messages:
        raise BagError(f"{path}: topic {candidates[0].topic} holds no messages")
    return candidates[0]


def _by_stamp(topic: TopicSamples, value) -> dict:
    """{stamp ns: value} of a topic; a sample re-published (lockstep retry) keeps its last value."""
    return {stamp_ns(message): value(message) for message in topic.messages}


def _joint_value(topic: TopicSamples, joint: str):
    def value(message):
        names = list(message.name)
        if joint in names:
            return float(message.position[names.index(joint)])
        if len(message.position) == 1:
            return float(message.position[0])
        raise BagError(f"{topic.topic}: a message has no joint {joint!r} (names {names})")
    return value


def read_run(path, experiment: Experiment | None = None, namespace: str | None = None) -> BagRun:
    """
    Return the run's temperature y, setpoint ys and input u on the samples all three cover, by header stamp.

    y is the plant's true_temperature where the bag has it (a run with sensor noise is measured on the truth,
    as the runner measures it), else the temperature the controller read (a bag of a real plant). Times are
    placed on the experiment's grid t_k = k·h when every stamp lies on it (within 1 µs), so the metrics are
    those `simulate` computes for the same samples.
    """
    path = Path(path)
    names = ("temperature", "true_temperature", "setpoint", "control_input")
    samples, custom = read_topics(path, lambda topic, msgtype: base_name(topic) in names
                                  and TOPIC_TYPES[base_name(topic)] == msgtype)
    experiment = bag_experiment(path, custom, experiment)
    if namespace is None and experiment.namespace and any(
            t.strip("/").rsplit("/", 1)[0] == experiment.namespace for t in samples):
        namespace = experiment.namespace
    truth = any(topic.messages for topic in _candidates(samples, "true_temperature", namespace))
    y = _by_stamp(_find_topic(path, samples, "true_temperature" if truth else "temperature", namespace),
                  lambda m: float(m.temperature))
    ys = _by_stamp(_find_topic(path, samples, "setpoint", namespace), lambda m: float(m.temperature))
    control = _find_topic(path, samples, "control_input", namespace)
    u = _by_stamp(control, _joint_value(control, "u"))
    stamps = np.array(sorted(set(y) & set(ys) & set(u)), dtype=np.int64)
    if len(stamps) < 2:
        raise BagError(f"{path}: fewer than two samples with temperature, setpoint and control_input stamped alike")
    notes, gaps = [], []
    expected = experiment.steps + 1
    if len(stamps) != expected:
        notes.append(f"{path}: {len(stamps)} complete samples of the experiment's {expected}; "
                     f"metrics over t = {stamps[0] / 1e9:g} .. {stamps[-1] / 1e9:g} s")
    step_ns = experiment.h * 1e9
    k = np.rint(stamps / step_ns).astype(np.int64)
    if np.all(np.abs(stamps - k * step_ns) <= GRID_TOLERANCE_NS):
        t = k * experiment.h
        gaps = [gap for name, signal in (("temperature", y), ("setpoint", ys), ("control_input", u))
                if (gap := grid_gap(name, signal, experiment))]
    else:
        t = stamps / 1e9
    return BagRun(path=path, experiment=experiment, t=t, ys=np.array([ys[s] for s in stamps]),
                  y=np.array([y[s] for s in stamps]), u=np.array([u[s] for s in stamps]), notes=notes, gaps=gaps)


def grid_gap(name: str, signal: dict, experiment: Experiment) -> str:
    """
    Return what the samples of one signal lack of the experiment's grid, in one line ('' if nothing).

    The signal is {stamp ns: value}, the grid t_k = k·h, k = 0 .. steps; the line says how many, and the first stretches
    of missing sample times.
    """
    step_ns = experiment.h * 1e9
    present = np.zeros(experiment.steps + 1, dtype=bool)
    for stamp in signal:
        k = int(round(stamp / step_ns))
        if 0 <= k <= experiment.steps and abs(stamp - k * step_ns) <= GRID_TOLERANCE_NS:
            present[k] = True
    missing = np.flatnonzero(~present)
    if not missing.size:
        return ""
    breaks = np.flatnonzero(np.diff(missing) > 1)
    starts, ends = missing[np.r_[0, breaks + 1]], missing[np.r_[breaks, missing.size - 1]]
    stretches = [f"{a * experiment.h:g} s" if a == b else f"{a * experiment.h:g} .. {b * experiment.h:g} s"
                 for a, b in zip(starts[:3], ends[:3])]
    more = f" and {len(starts) - 3} more stretches" if len(starts) > 3 else ""
    return (f"{name}: {missing.size} of {experiment.steps + 1} samples missing (t = {', '.join(stretches)}"
            f"{more})")


def _one_line(error) -> str:
    text = " ".join(str(error).split())
    return text or type(error).__name__
