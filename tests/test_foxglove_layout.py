"""
The shipped Foxglove layout (config/foxglove_layout.json) is the generated one.

Its plots read topics and fields the loop has.
"""
from __future__ import annotations

import json

import pytest

from conftest import ROOT
from reactor_control.loop import interface
from reactor_sim.tools import foxglove_layout

pytestmark = pytest.mark.core


def test_the_shipped_layout_is_the_generated_one_for_the_pid_setpoint_namespace():
    shipped = (ROOT / "config" / "foxglove_layout.json").read_text()
    assert shipped == foxglove_layout.text(foxglove_layout.SHIPPED_NAMESPACE)
    assert foxglove_layout.SHIPPED_NAMESPACE == "pid_setpoint"


def test_every_plot_path_is_a_field_of_a_table_topic_in_the_namespace():
    layout = json.loads(foxglove_layout.text("r1"))
    state = next(t for t in interface.TOPICS if t.base == "controller_state")
    assert f"name [{', '.join(foxglove_layout.CONTROLLER_STATE)}]" in state.content
    paths = [path["value"] for key, panel in layout["configById"].items() if key.startswith("Plot!")
             for path in panel["paths"]]
    fields = {"Temperature": "temperature", "JointState": "position"}
    for path in paths:
        topic, field = path.split(".", 1)
        assert topic.startswith("/r1/") and interface.TOPIC_TYPES[topic[4:]].endswith(tuple(fields)), path
        assert field.split("[")[0] == fields[interface.TOPIC_TYPES[topic[4:]].rsplit("/", 1)[1]], path
    assert len(paths) == 9 and "DiagnosticSummary!diagnostics" in layout["configById"]
