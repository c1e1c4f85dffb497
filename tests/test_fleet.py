"""
Fleets and discovery (issue 19), with real processes.

- simple discovery's participant limit on LOCALHOST (participant ids 0..31 held, so the loop's get 32 and more):
  `--discovery-server never` names it in one line within seconds (not a 60 s stall), `auto` runs the loop
  through a server of its own and equals the offline run (loops that start at once and hit the limit all the
  same start again through one: bench/bench_fleet.py --independent);
- ROS_DISCOVERY_SERVER naming a port where no server listens: one line, within seconds;
- `reactor-sim fleet` of two experiments through its discovery server: each loop equals its offline run;
- a node started by hand with ROS_DISCOVERY_SERVER (as `ros2 run` would): a client that shares none of its topics
  learns nothing of them, a super client (ROS_SUPER_CLIENT=TRUE, what the ros2 CLI needs) sees them.
The 16-loop fleet beside CPU burners is bench/bench_fleet.py (minutes, not for the suite).
"""
from __future__ import annotations

import contextlib
import json
import os
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from reactor_control.loop.experiment import load_experiment
from reactor_control.loop.simulate import run_experiment
from reactor_sim.tools import discovery_server
from reactor_sim.tools.discovery_server import DiscoveryServer, free_udp_port
from tests.rosgraph import NodeProcess, read_csv, ros_env, wait_until

pytestmark = pytest.mark.ros

ROOT = Path(__file__).resolve().parents[1]
PID = ROOT / "config" / "pid_setpoint.yaml"
NPID = ROOT / "config" / "npid_setpoint.yaml"
CLI = [sys.executable, "-m", "reactor_sim.tools.cli"]
RUN_TIMEOUT_S = 600


def equals_offline(csv: Path, path: Path) -> bool:
    graph, offline = read_csv(csv), run_experiment(load_experiment(path))
    return len(graph["T"]) == len(offline.t) and np.max(np.abs(graph["T"] - offline.y)) <= 1e-9 \
        and np.max(np.abs(graph["u"] - offline.u)) <= 1e-9


@contextlib.contextmanager
def participant_ids_held(domain_id: int, count: int):
    """
    UDP sockets on the metatraffic unicast ports of participant ids 0..count-1.

    Fast DDS gives the next participants of the domain the ids above.
    """
    sockets = []
    try:
        for i in range(count):
            held = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            held.bind(("0.0.0.0", discovery_server.PORT_BASE + discovery_server.DOMAIN_GAIN * domain_id
                       + discovery_server.METATRAFFIC_UNICAST_OFFSET + discovery_server.PARTICIPANT_GAIN * i))
            sockets.append(held)
        yield
    finally:
        for held in sockets:
            held.close()


def run(arguments: list, env: dict, timeout: float = RUN_TIMEOUT_S) -> tuple[int, str, float]:
    started = time.monotonic()
    result = subprocess.run([*CLI, *arguments], env=env, capture_output=True, text=True, timeout=timeout)
    return result.returncode, result.stdout + result.stderr, time.monotonic() - started


def test_participant_limit_named_in_one_line_and_auto_runs_through_an_own_server(tmp_path):
    domain = 42
    assert discovery_server.participant_ids(domain) == []
    with participant_ids_held(domain, discovery_server.SIMPLE_LOCALHOST_SLOTS):
        code, output, wall = run(["run", str(PID), "--discovery-server", "never"], ros_env(domain))
        assert code == 1, output
        errors = [line for line in output.splitlines() if "error:" in line]
        assert len(errors) == 1 and "participant limit of simple discovery on LOCALHOST" in errors[0], output
        assert wall < 40, wall            # named as soon as two of the loop's participants have ids >= 32
        code, output, _ = run(["run", str(PID), "--json", "--csv", str(tmp_path / "auto.csv")], ros_env(domain))
    assert code == 0, output
    assert "32 participants on domain 42 on this host already: the loop runs through a discovery server of its " \
           "own" in output
    assert next(json.loads(line) for line in output.splitlines() if line.startswith("{"))["complete"]
    assert equals_offline(tmp_path / "auto.csv", PID)


def test_no_discovery_server_at_the_address_is_named_in_one_line():
    port = free_udp_port()
    code, output, wall = run(["run", str(PID)], ros_env(43, ROS_DISCOVERY_SERVER=f"127.0.0.1:{port}"))
    assert code == 1, output
    assert f"error: no discovery server listens on 127.0.0.1:{port} (ROS_DISCOVERY_SERVER)" in output
    assert wall < 30, wall


def test_fleet_through_its_discovery_server_equals_offline(tmp_path):
    code, output, _ = run(["fleet", str(PID), str(NPID), "--discovery-server", "always", "--out", str(tmp_path)],
                          ros_env(44))
    assert code == 0, output
    assert "2 loops through the discovery server 127.0.0.1:" in output
    for path in (PID, NPID):
        namespace = load_experiment(path).namespace
        assert f"/{namespace} ({path.name}): exit 0" in output
        assert json.loads((tmp_path / f"{namespace}.json").read_text())["complete"]
        assert equals_offline(tmp_path / f"{namespace}.csv", path), path


def topics_seen(env_extra: dict, domain: int, wanted: str, timeout: float) -> bool:
    """
    Whether an rclpy participant with the discovery variables ``env_extra`` learns of ``wanted`` within timeout.

    The participant is of this process, with no endpoint of its own on the topic.
    """
    import rclpy

    saved = {key: os.environ.get(key) for key in env_extra}
    os.environ.update(env_extra)
    context = rclpy.Context()
    rclpy.init(context=context, domain_id=domain)
    try:
        node = rclpy.create_node("probe", context=context)
        return wait_until(lambda: wanted in dict(node.get_topic_names_and_types()), timeout, interval=0.2)
    finally:
        rclpy.try_shutdown(context=context)
        for key, value in saved.items():
            if value is None:
                os.environ.pop(key, None)
            else:
                os.environ[key] = value


def test_hand_started_node_through_a_discovery_server_is_seen_by_a_super_client():
    domain = 45
    with DiscoveryServer() as server:
        env = ros_env(domain, ROS_DISCOVERY_SERVER=server.address)
        with NodeProcess.start(["plant", "--ros-args", "-r", "__ns:=/by_hand", "-p", "running:=false"], env):
            variables = {"ROS_DISCOVERY_SERVER": server.address}
            assert topics_seen({**variables, "ROS_SUPER_CLIENT": "TRUE"}, domain, "/by_hand/temperature", 60)
            assert not topics_seen({**variables, "ROS_SUPER_CLIENT": "FALSE"}, domain, "/by_hand/temperature", 5)
