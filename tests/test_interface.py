"""
The interface table (reactor_control.loop.interface) and what follows from it, without ROS.

The README's tables, the rule and wording of each refusal, the experiment file's graph section, the topic lists.
"""
from __future__ import annotations

import math
import re
import sys

import pytest

from conftest import ROOT
from reactor_control.loop import interface
from reactor_control.loop.experiment import ExperimentError, experiment_from_dict
from reactor_sim.tools import interface_doc

pytestmark = pytest.mark.core

BASE = {"name": "graph_keys", "h": 0.05, "duration": 1.0}


def test_readme_interface_tables_are_the_generated_ones():
    text = (ROOT / "README.md").read_text()
    assert interface_doc.generated(text) == text, "run: python -m reactor_sim.tools.interface_doc"
    assert interface_doc.main(["--check"]) == 0


def test_every_node_of_the_table_is_an_executable_and_every_topic_talks_between_table_nodes():
    scripts = set(re.findall(r'"(\w+) = reactor_\w+\.[\w.]+:main"', (ROOT / "setup.py").read_text()))
    assert set(interface.NODES) <= scripts
    for topic in interface.TOPICS:
        assert set(topic.publishers) | set(topic.subscribers) <= set(interface.NODES), topic.name
        assert topic.qos in ("sample", "clock", "diagnostics"), topic.name
    assert {service.node for service in interface.SERVICES} <= set(interface.NODES)


def test_each_parameter_is_declared_once_per_node_with_a_default_it_accepts():
    for node, entries in interface.NODES.items():
        names = [entry.name for entry in entries]
        assert len(names) == len(set(names)), node
        for entry in entries:
            nan = isinstance(entry.default, float) and math.isnan(entry.default)
            assert entry.default is None or nan or entry.problem(entry.default) is None, (node, entry.name)


@pytest.mark.parametrize("node, name, value, words", [
    ("controller", "kp", -1.0, "kp: -1.0 out of range [0.0, 1.7976931348623157e+308]"),
    ("controller", "kp", "fast", "kp: expected a double, got 'fast'"),
    ("controller", "kp", math.inf, "kp=inf: expected a finite number >= 0"),
    ("controller", "sigma", math.inf, None),
    ("controller", "sigma", 0.0, "sigma=0.0: expected a number > 0"),
    ("controller", "controller_type", "pidd", "controller_type='pidd': expected one of ['pid', 'npid', 'tdof_npid']"),
    ("setpoint", "lookahead", 101, "lookahead: 101 out of range [0, 100]"),
    ("relay_autotuner", "cycles", 0, "cycles=0: expected an integer >= 1"),
    ("nmpc", "max_iterations", 10 ** 9, None),                  # no arbitrary Max: the range is open
    ("plant", "failsafe_u", 1.0 + 1e-7, None),                  # rclpy's tolerance at the edges of a range
    ("plant", "end_time", math.inf, None),
    ("plant", "controller_timeout", math.inf, "controller_timeout=inf: expected a finite number >= 0.001"),
])
def test_a_refusal_names_the_parameter_and_what_it_accepts(node, name, value, words):
    assert interface.parameter(node, name).problem(value) == words


def test_descriptor_ranges_are_closed_where_ros_can_say_it_and_the_rest_is_in_words():
    cycles = interface.parameter("relay_autotuner", "cycles")
    assert cycles.descriptor_range is None and cycles.constraints == "an integer >= 1"
    assert cycles.problem(2 ** 63) == f"cycles={2 ** 63}: expected an integer >= 1"   # beyond a ROS integer
    assert interface.parameter("setpoint", "lookahead").descriptor_range == (0, interface.MAX_LOOKAHEAD)
    safety = interface.parameter("plant", "safety_limit")
    assert safety.descriptor_range == (0.0, math.inf) and safety.constraints == "a number > 0"
    assert interface.parameter("plant", "failsafe_u").constraints == ""
    assert [interface_doc.allowed(interface.parameter(*key)) for key in (
        ("plant", "safety_limit"), ("plant", "controller_timeout"), ("relay_autotuner", "cycles"),
        ("controller", "alpha"), ("controller", "initial_output"))] == [
            "(0, inf]", "[0.001, inf)", "[1, inf)", "[0, 1]", "finite"]


def test_every_descriptor_range_is_the_range_enforced():
    """
    Issue 14, case 13.

    What `ros2 param describe` shows is enforced: each end of a double's descriptor range is accepted (or refused in
    words, an open bound), an infinite end only where infinity is accepted, and beyond each finite end is refused.
    """
    for node, entries in interface.NODES.items():
        for entry in entries:
            if entry.type != "double" or entry.descriptor_range is None:
                continue
            for end, beyond in zip(entry.descriptor_range, (-math.inf, math.inf)):
                if entry.problem(end):
                    assert entry.above and end == entry.low and entry.constraints, (node, entry.name, end)
                if math.isfinite(end) and end != beyond:
                    assert entry.problem(beyond), (node, entry.name, beyond)
                assert math.isfinite(end) or entry.problem(end) is None, (node, entry.name, end)
    kp = interface.parameter("controller", "kp")
    assert kp.descriptor_range == (0.0, sys.float_info.max) and kp.problem(math.inf)


def test_unknown_parameter_names_the_node_and_its_parameters():
    with pytest.raises(KeyError, match="kpp: no parameter of node controller; expected one of"):
        interface.parameter("controller", "kpp")


@pytest.mark.parametrize("graph, message", [
    ({"controller_timeout": 0.0005}, "graph.controller_timeout: expected a finite number of seconds >= 0.001"),
    ({"real_time_factor": 1e4}, "graph.real_time_factor: expected a number in [0.001, 1000], got 10000.0"),
    ({"mode": "fast"}, "graph.mode: expected one of ['lockstep', 'realtime'], got 'fast'"),
    ({"controler_timeout": 1.0}, "graph.controler_timeout: unknown key; expected one of"),
])
def test_graph_section_is_checked_against_the_table_in_one_line_naming_the_key(graph, message):
    with pytest.raises(ExperimentError) as error:
        experiment_from_dict(dict(BASE, graph=graph), source="bad.yaml")
    assert str(error.value).startswith(f"bad.yaml: {message}") and "\n" not in str(error.value)
    assert set(interface.GRAPH[i].name for i in range(len(interface.GRAPH))) >= {"mode", "respawn", "safety_limit"}


def test_graph_section_accepts_what_the_plant_accepts():
    experiment = experiment_from_dict(dict(BASE, graph={"controller_timeout": 3, "safety_limit": 60.0,
                                                        "real_time_factor": 2, "respawn": True}))
    assert experiment.real_time_factor == 2.0 and experiment.graph["respawn"] is True


def test_topic_lists_follow_from_the_table():
    from reactor_sim.tools.bag import topic_type

    assert interface.RECORDED_TOPICS == tuple(t.name for t in interface.TOPICS)
    assert set(interface.SAMPLE_TOPICS) == {t.base for t in interface.TOPICS} - {"diagnostics"}
    assert topic_type("/ns/clock") == "rosgraph_msgs/msg/Clock" and topic_type("/ns/other") is None
