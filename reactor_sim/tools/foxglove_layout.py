"""
`python -m reactor_sim.tools.foxglove_layout [NAMESPACE]`: the Foxglove layout of a loop, as JSON.

Five panels on the loop's topics (Foxglove's Layouts → Import from file): the temperatures (T, the sensor's y,
the setpoint ys), the input u, the controller's terms (e, P, I, D and u_raw of controller_state), the
diagnostics of every node and the nodes' parameters (live, through the foxglove node). The plots use each
message's header stamp, the sim time. config/foxglove_layout.json is this layout for the namespace of the thesis
PID setpoint test (`reactor-sim run config/pid_setpoint.yaml --foxglove`); topics carry the namespace, so another
loop needs its own (this command).
"""
from __future__ import annotations

import json
import sys

from reactor_control.loop.interface import DIAGNOSTICS_TOPIC

#: the namespace of config/foxglove_layout.json
SHIPPED_NAMESPACE = "pid_setpoint"
#: controller_state's position columns (reactor_sim.nodes.controller.STATE_NAMES)
CONTROLLER_STATE = ("e", "p", "i", "d", "u_raw", "u")


def plot(title: str, series) -> dict:
    return {"title": title, "paths": [{"value": path, "label": label, "enabled": True, "timestampMethod": "headerStamp"}
                                      for label, path in series],
            "showLegend": True, "legendDisplay": "floating", "showXAxisLabels": True, "showYAxisLabels": True,
            "isSynced": True, "xAxisVal": "timestamp"}


def layout(namespace: str) -> dict:
    """Return the layout of the loop in ``namespace`` ('' or '/': the root namespace)."""
    prefix = f"/{namespace.strip('/')}" if namespace.strip("/") else ""

    def state(column: str) -> str:
        return f"{prefix}/controller_state.position[{CONTROLLER_STATE.index(column)}]"

    panels = {
        "Plot!temperature": plot("Temperature, °C", [("T", f"{prefix}/true_temperature.temperature"),
                                                     ("y (sensor)", f"{prefix}/temperature.temperature"),
                                                     ("ys", f"{prefix}/setpoint.temperature")]),
        "Plot!input": plot("Input u (saturated)", [("u", f"{prefix}/control_input.position[0]")]),
        "Plot!terms": plot("Controller terms", [(name, state(column)) for name, column in
                                                (("e", "e"), ("P", "p"), ("I", "i"), ("D", "d"), ("u_raw", "u_raw"))]),
        "DiagnosticSummary!diagnostics": {"topicToRender": DIAGNOSTICS_TOPIC, "pinnedIds": [], "hardwareIdFilter": "",
                                          "sortByLevel": True},
        "Parameters!parameters": {"title": "Parameters"},
    }
    tree = {"direction": "row", "splitPercentage": 62,
            "first": {"direction": "column", "splitPercentage": 40, "first": "Plot!temperature",
                      "second": {"direction": "column", "splitPercentage": 50, "first": "Plot!input",
                                 "second": "Plot!terms"}},
            "second": {"direction": "column", "splitPercentage": 45, "first": "DiagnosticSummary!diagnostics",
                       "second": "Parameters!parameters"}}
    return {"configById": panels, "globalVariables": {}, "userNodes": {}, "playbackConfig": {"speed": 1.0},
            "layout": tree}


def text(namespace: str) -> str:
    return json.dumps(layout(namespace), indent=2, ensure_ascii=False) + "\n"


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    sys.stdout.write(text(argv[0] if argv else SHIPPED_NAMESPACE))
    return 0


if __name__ == "__main__":
    sys.exit(main())
