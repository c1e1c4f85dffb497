"""
The values the nodes start with when given no parameters.

Together they form the thesis PID setpoint experiment (config/pid_setpoint.yaml, Table 5.4: PID-TL, 25 → 50 °C at t = 0,
200 s), so that `ros2 run reactor_sim plant`, `controller`, `setpoint` and `disturbance` started alone, in any order,
give the trajectory of `reactor-sim simulate config/pid_setpoint.yaml` (tests/test_standalone_graph.py;
tests/test_node_defaults.py checks these values against the file).

Every field of every profile has a value (``profile_field_defaults``), so that `ros2 param get` and
`ros2 param dump` show what a profile switch would use, and no switch ever publishes a value the
parameters do not show.
"""
from __future__ import annotations

import math
from dataclasses import MISSING, fields

from reactor_sim.plant.profiles import DISTURBANCE_PROFILES, PAIR_FIELDS, SETPOINT_PROFILES

H = 0.05
PLANT = {"h": H, "initial_state": [0.0, 0.0, 25.0], "end_time": 200.0}
CONTROLLER = {"controller_type": "pid", "kp": 1.7684, "ki": 3.2153, "kd": 0.0702, "alpha": 0.0, "beta": 0.0,
              "n": 10.0, "sigma": math.inf, "initial_output": 0.0, "h": H}
SETPOINT = {"profile": "step", "initial": 25.0, "final": 50.0, "time": 0.0}
DISTURBANCE = {"profile": "constant", "value": 0.0}


def profile_field_defaults(kinds: dict, spec: dict) -> dict:
    """
    Every field of every profile in ``kinds`` -> its start value.

    The one in ``spec`` (the profile the node starts with), else the default of the first profile of ``kinds`` that has
    the field (an integer stays an integer); the [time, value] pair fields (a schedule's ``steps``, a table's
    ``points``) flattened to [t0, v0, ...], by default one pair (``time``, ``final``): a ROS parameter cannot be an
    empty array of doubles in a params file.
    """
    integers, values = set(), {}
    for cls in kinds.values():
        for f in fields(cls):
            if isinstance(f.default, int) and not isinstance(f.default, bool):
                integers.add(f.name)
            if f.name not in values and f.default is not MISSING:
                values[f.name] = f.default
    values.update({name: value for name, value in spec.items() if name != "profile"})
    for name in PAIR_FIELDS:
        if name in values:
            pairs = [float(v) for pair in values[name] or () for v in pair]
            values[name] = pairs or [float(values.get("time", 0.0)), float(values.get("final", 0.0))]
    return {name: value if name in PAIR_FIELDS else int(value) if name in integers else float(value)
            for name, value in values.items()}


SETPOINT_FIELDS = profile_field_defaults(SETPOINT_PROFILES, SETPOINT)
DISTURBANCE_FIELDS = profile_field_defaults(DISTURBANCE_PROFILES, DISTURBANCE)
