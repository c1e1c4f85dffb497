"""
Two hosts (issue 19).

The plant (and a recorder beside it) on one, the runner with controller, setpoint and disturbance on another, over UDP
only: two network namespaces of the test's own joined by a veth pair, with the private /30 below on the veth and nothing
else (no traffic leaves them). /dev/shm is shared between namespaces, so FASTDDS_BUILTIN_TRANSPORTS=UDPv4 keeps Fast DDS
off shared memory (with ROS_AUTOMATIC_DISCOVERY_RANGE=SUBNET: rmw_fastrtps' LOCALHOST range adds its own shared-memory
transport), and ROS_STATIC_PEERS names the other host.

- lockstep across the hosts equals the offline run (and the samples crossed the veth);
- real time with the link taken down for 5 s: the plant applies its fail-safe within controller_timeout, the
  loop resumes when the link is back, the episode is counted (the runner reports it, exit 5), and the
  recorder beside the plant has every sample of the plant.

The namespaces are made and removed by the test (`ip netns`, root); where that is not permitted the tests are
skipped with the reason.
"""
from __future__ import annotations

import json
import os
import re
import shutil
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import yaml

from reactor_control.loop import interface
from reactor_control.loop.experiment import load_experiment
from reactor_control.loop.simulate import run_experiment
from reactor_sim.tools.bag import read_topics, stamp_ns
from reactor_sim.tools.node_arguments import node_command
from reactor_sim.tools.node_arguments import ros_arguments
from tests.rosgraph import NodeProcess, executable, read_csv, ros_env, wait_until

pytestmark = pytest.mark.ros

ROOT = Path(__file__).resolve().parents[1]
EXPERIMENT = ROOT / "config" / "pid_setpoint.yaml"
DOMAIN_ID = 48
TAG = f"rs19{os.getpid() % 100000}"
PLANT_HOST, CONTROL_HOST = f"{TAG}p", f"{TAG}c"
PLANT_LINK, CONTROL_LINK = f"{TAG}a", f"{TAG}b"
#: the /30 on the veth pair, inside the test's namespaces only
PLANT_ADDRESS, CONTROL_ADDRESS = "10.219.19.1", "10.219.19.2"
RUN_TIMEOUT_S = 600
PARTITION_S = 5.0


def ip(*arguments: str, host: str | None = None) -> subprocess.CompletedProcess:
    command = ["ip", *(["-n", host] if host else []), *arguments]
    return subprocess.run(command, capture_output=True, text=True, timeout=30)


def netns_refusal() -> str | None:
    """Why network namespaces cannot be made here, or None."""
    if shutil.which("ip") is None:
        return "no `ip` command (iproute2)"
    probe = f"{TAG}x"
    made = ip("netns", "add", probe)
    if made.returncode != 0:
        return f"`ip netns add` not permitted: {made.stderr.strip()}"
    ip("netns", "del", probe)
    return None


@pytest.fixture(scope="module")
def hosts():
    """Two namespaces joined by a veth pair; both removed (with whatever runs in them) afterwards."""
    refusal = netns_refusal()
    if refusal:
        pytest.skip(refusal)
    try:
        for host in (PLANT_HOST, CONTROL_HOST):
            assert ip("netns", "add", host).returncode == 0
            assert ip("link", "set", "lo", "up", host=host).returncode == 0
        made = ip("link", "add", PLANT_LINK, "type", "veth", "peer", "name", CONTROL_LINK)
        assert made.returncode == 0, made.stderr
        for link, host, address in ((PLANT_LINK, PLANT_HOST, PLANT_ADDRESS),
                                    (CONTROL_LINK, CONTROL_HOST, CONTROL_ADDRESS)):
            assert ip("link", "set", link, "netns", host).returncode == 0
            assert ip("addr", "add", f"{address}/30", "dev", link, host=host).returncode == 0
            assert ip("link", "set", link, "up", host=host).returncode == 0
        yield
    finally:
        for host in (PLANT_HOST, CONTROL_HOST):
            pids = ip("netns", "pids", host).stdout.split()
            for pid in pids:
                subprocess.run(["kill", "-KILL", pid], capture_output=True)
            ip("netns", "del", host)


def host_env(peer: str) -> dict:
    return ros_env(DOMAIN_ID, ROS_AUTOMATIC_DISCOVERY_RANGE="SUBNET", ROS_STATIC_PEERS=peer,
                   FASTDDS_BUILTIN_TRANSPORTS="UDPv4")


def on_host(host: str, command: list) -> list:
    return [shutil.which("ip"), "netns", "exec", host, *command]


def received_bytes(host: str, link: str) -> int:
    return int(json.loads(ip("-s", "-j", "link", "show", link, host=host).stdout)[0]["stats64"]["rx"]["bytes"])


def start_plant(experiment_path: Path, mode: str, bag: Path | None = None) -> list[NodeProcess]:
    """
    Start the plant on the plant's host, and with ``bag`` a recorder beside it.

    The plant runs with the runner's parameters, as --node-command prints them.
    """
    experiment = load_experiment(experiment_path)
    namespace = experiment.namespace or experiment.name
    command = node_command(experiment, mode, namespace, "plant")[3:]
    env = host_env(CONTROL_ADDRESS)
    processes = [NodeProcess.start(on_host(PLANT_HOST, [executable("plant"), *command[1:]]), env, name="plant")]
    if bag is not None:
        arguments = ros_arguments("recorder", {"bag_dir": str(bag), "topics": list(interface.RECORDED_TOPICS)},
                                  namespace)
        processes.append(NodeProcess.start(on_host(PLANT_HOST, [executable("recorder"), *arguments]), env,
                                           name="recorder"))
    return processes


def runner(experiment_path: Path, csv: Path, *extra: str) -> NodeProcess:
    command = [sys.executable, "-m", "reactor_sim.tools.cli", "run", str(experiment_path), "--external", "plant",
               "--json", "--csv", str(csv), *extra]
    return NodeProcess.start(on_host(CONTROL_HOST, command), host_env(PLANT_ADDRESS), name="runner")


def test_lockstep_across_two_hosts_equals_offline(hosts, tmp_path):
    before = received_bytes(PLANT_HOST, PLANT_LINK)
    plant = start_plant(EXPERIMENT, "lockstep")
    try:
        run = runner(EXPERIMENT, tmp_path / "run.csv")
        code = run.wait(RUN_TIMEOUT_S)
        assert code == 0, run.output()
    finally:
        for process in plant:
            process.kill_group()
    graph = read_csv(tmp_path / "run.csv")
    offline = run_experiment(load_experiment(EXPERIMENT))
    assert len(graph["T"]) == len(offline.t) == 4001
    assert np.max(np.abs(graph["T"] - offline.y)) <= 1e-9
    assert np.max(np.abs(graph["u"] - offline.u)) <= 1e-9
    # every control_input of the 4001 samples reached the plant over the veth (a JointState is > 100 bytes)
    assert received_bytes(PLANT_HOST, PLANT_LINK) - before > 4001 * 100


def realtime_experiment(tmp_path: Path) -> Path:
    """pid_setpoint for 40 s of sim time at twice real time (20 s of wall time), controller_timeout 1 s."""
    spec = yaml.safe_load(EXPERIMENT.read_text())
    spec.update(name="two_hosts_realtime", duration=40.0)
    spec["graph"] = {"mode": "realtime", "real_time_factor": 2.0, "namespace": "two_hosts",
                     "controller_timeout": 1.0}
    spec.pop("reference", None)
    path = tmp_path / "two_hosts_realtime.yaml"
    path.write_text(yaml.safe_dump(spec))
    return path


def test_realtime_partition_gives_failsafe_then_resumes_and_the_plant_record_is_complete(hosts, tmp_path):
    path = realtime_experiment(tmp_path)
    experiment = load_experiment(path)
    bag = tmp_path / "plant_bag"
    plant = start_plant(path, "realtime", bag)
    try:
        run = runner(path, tmp_path / "run.csv")
        assert wait_until(lambda: "run started" in run.output() or not run.alive(), RUN_TIMEOUT_S), run.output()
        time.sleep(4.0)
        assert ip("link", "set", PLANT_LINK, "down", host=PLANT_HOST).returncode == 0
        time.sleep(PARTITION_S)
        assert ip("link", "set", PLANT_LINK, "up", host=PLANT_HOST).returncode == 0
        code = run.wait(RUN_TIMEOUT_S)
        output = run.output()
    finally:
        for process in plant[::-1]:   # the recorder first: it drains, then closes the bag
            process.kill_group()
    assert code == 5, output          # the run's data are not the controller's alone: fail-safe episodes
    report = json.loads(next(line for line in output.splitlines() if line.startswith("{")))
    # one episode for the partition; a second where the loop stalls again while Fast DDS repairs the backlog
    # at its next heartbeat (seen once in a fresh-clone run)
    assert any(re.search(r"fail-safe u [12] time\(s\)", fault) for fault in report["faults"]), report["faults"]

    samples, _ = read_topics(bag, lambda topic, msgtype: topic in ("/two_hosts/true_temperature",
                                                                   "/two_hosts/control_input",
                                                                   "/diagnostics"))
    h_ns = round(experiment.h * 1e9)
    plant_k = sorted({round(stamp_ns(m) / h_ns) for m in samples["/two_hosts/true_temperature"].messages})
    assert plant_k == list(range(experiment.steps + 1))            # no sample of the plant's record lost
    answered = sorted({round(stamp_ns(m) / h_ns) for m in samples["/two_hosts/control_input"].messages})
    assert answered[-1] == experiment.steps                         # the loop answered again, to the last sample
    plant_statuses = [(stamp_ns(m), s) for m in samples["/diagnostics"].messages for s in m.status
                      if s.name == "/two_hosts/plant"]
    counts = [int(v.value) for _, s in plant_statuses for v in s.values if v.key == "failsafe_engaged"]
    assert max(counts) in (1, 2)                                    # each episode counted (as the runner said)
    # the fail-safe held from controller_timeout (1 s) after the link went down until control_input came back:
    # an episode of PARTITION_S - 1 s of wall time and more (a fail-safe later than the timeout would make it
    # shorter); the loop resumes when the writers resend what the partition held back, at their next heartbeat
    # (Fast DDS: every 3 s), so up to 4 s more
    engaged_ns = min(stamp for stamp, s in plant_statuses if "fail-safe" in s.message)
    ended_ns = min(stamp for stamp, s in plant_statuses if s.message == "control_input is back" and stamp > engaged_ns)
    episode_s = (ended_ns - engaged_ns) * 1e-9 / experiment.real_time_factor
    assert PARTITION_S - 1.0 - 0.5 <= episode_s <= PARTITION_S - 1.0 + 4.0, episode_s
