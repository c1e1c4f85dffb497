"""
Fleet planning and discovery arithmetic without ROS (issue 19).

The RTPS port of a participant id, the ROS_DISCOVERY_SERVER forms, a fleet's namespaces, the participant limit's
arithmetic, and every bad fleet input refused in one line before any process starts (exit 2).
"""
from __future__ import annotations

import os
import socket
from pathlib import Path

import pytest

from reactor_control.loop.experiment import load_experiment
from reactor_sim.tools import cli, discovery_server, fleet
from reactor_sim.tools.node_arguments import node_command

pytestmark = pytest.mark.core

ROOT = Path(__file__).resolve().parents[1]
PID = ROOT / "config" / "pid_setpoint.yaml"
NPID = ROOT / "config" / "npid_setpoint.yaml"


def test_participant_id_of_a_metatraffic_unicast_port():
    # RTPS 9.6.1.1: 7400 + 250 * domain + 10 + 2 * id
    assert discovery_server.participant_id(7410, 0) == 0
    assert discovery_server.participant_id(7400 + 250 * 42 + 10 + 2 * 33, 42) == 33
    assert discovery_server.participant_id(7411, 0) is None             # a user unicast port
    assert discovery_server.participant_id(7400 + 250 * 43 + 10, 42) is None   # the next domain's
    assert discovery_server.MAX_PARTICIPANTS == 120


def test_participant_ids_read_from_this_namespace_sockets():
    domain = 46
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as held:
        held.bind(("127.0.0.1", 7400 + 250 * domain + 10 + 2 * 7))
        assert 7 in discovery_server.participant_ids(domain)
        assert discovery_server.participant_ids(domain, [os.getpid()]) == [7]
        assert discovery_server.participant_ids(domain, []) == []


def test_server_addresses_of_ros_discovery_server_values():
    assert discovery_server.server_addresses("127.0.0.1:11811") == [("127.0.0.1", 11811)]
    assert discovery_server.server_addresses(";10.0.0.2") == [("10.0.0.2", 11811)]
    assert discovery_server.server_addresses("UDPv4:127.0.0.1:1234;[::1]:5678") == [("127.0.0.1", 1234),
                                                                                    ("::1", 5678)]


def test_fleet_plan_namespaces():
    pid, npid = load_experiment(PID), load_experiment(NPID)
    loops = fleet.plan([(PID, pid), (NPID, npid)], copies=2)
    assert [loop.namespace for loop in loops] == ["pid_setpoint_1", "pid_setpoint_2", "npid_setpoint_1",
                                                  "npid_setpoint_2"]
    assert [loop.namespace for loop in fleet.plan([(PID, pid)])] == ["pid_setpoint"]
    with pytest.raises(ValueError, match="both run in namespace /pid_setpoint"):
        fleet.plan([(PID, pid), (PID, pid)])


def test_a_fleet_of_seven_loops_passes_the_simple_discovery_limit():
    """
    5 participants a loop (four nodes, the runner).

    Six loops fit in ids 0..31, seven do not; participants already on the domain count too.
    """
    loops = fleet.plan([(PID, load_experiment(PID))], copies=7)
    domain = 46
    assert discovery_server.LOOP_PARTICIPANTS == 5
    assert fleet.needs_server(loops, domain)
    assert not fleet.needs_server(loops[:6], domain)
    held = [socket.socket(socket.AF_INET, socket.SOCK_DGRAM) for _ in range(3)]
    try:
        for i, one in enumerate(held):
            one.bind(("127.0.0.1", 7400 + 250 * domain + 10 + 2 * i))
        assert fleet.needs_server(loops[:6], domain)       # 3 + 30 participants: ids up to 32
    finally:
        for one in held:
            one.close()


def test_fleet_command_passes_each_loop_its_namespace_domain_and_csv(tmp_path):
    loop = fleet.plan([(PID, load_experiment(PID))], copies=3)[2]
    command = fleet.loop_command(loop, "lockstep", 44, str(tmp_path))
    assert command[command.index("--namespace") + 1] == "pid_setpoint_3"
    assert command[command.index("--domain-id") + 1] == "44"
    assert command[command.index("--csv") + 1] == str(tmp_path / "pid_setpoint_3.csv")


def test_node_command_for_another_host_is_the_runner_s_parameters():
    command = node_command(load_experiment(PID), "lockstep", "pid_setpoint", "plant")
    assert command[:4] == ["ros2", "run", "reactor_sim", "plant"]
    assert "__ns:=/pid_setpoint" in command and "running:=false" in command and "lockstep:=true" in command
    with pytest.raises(ValueError, match="--node-command nmpc: this experiment runs the nodes plant, controller, "
                                         "setpoint, disturbance"):
        node_command(load_experiment(PID), "lockstep", "pid_setpoint", "nmpc")


def test_run_external_node_not_of_the_experiment_is_refused_before_any_node(capsys):
    assert cli.main(["run", str(PID), "--external", "cascade"]) == 2
    assert capsys.readouterr().err.strip() == ("reactor-sim run: error: --external cascade: this experiment runs the "
                                               "nodes plant, controller, setpoint, disturbance")


@pytest.mark.parametrize("arguments, message", [
    (["--copies", "0"], "--copies 0: expected a number of loops >= 1"),
    (["--out", "/nonexistent/dir"], "--out /nonexistent/dir: no such directory"),
    (["--domain-id", "300"], "--domain-id 300: expected a ROS domain id in [0, 232]"),
    ([str(PID)], "both run in namespace /pid_setpoint"),
    (["missing.yaml"], "missing.yaml"),
])
def test_bad_fleet_input_is_refused_in_one_line_before_any_node(arguments, message, capsys, monkeypatch):
    started = []
    monkeypatch.setattr(fleet, "run_fleet", lambda *a, **k: started.append(a))
    assert cli.main(["fleet", str(PID), *arguments]) == 2
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1 and message in lines[0], lines
    assert not started
