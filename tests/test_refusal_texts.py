"""
Issue 14, case 13.

The same mistake gets the same words at start (`-p name:=value`, exit 2) and at run time (`ros2 param set`, the
SetParameters reason), whether rclpy's descriptor check or the table's rule refuses it; and `ros2 param describe` shows
the range enforced (no Max inf where inf is refused). Real node processes.
"""
from __future__ import annotations

import math
import os

import pytest

from tests.ros_cli import Cli
from tests.rosgraph import NodeProcess, ros_context, ros_env

pytestmark = pytest.mark.ros

DOMAIN_ID = 204
#: (node, parameter, value on the command line, the same value at run time): beyond a closed bound (rclpy's
#: range check at run time), a wrong type (rclpy's type check), an infinity where refused, a NaN, an open
#: bound itself, a choice that is none
MISTAKES = [("controller", "kp", "-1.0", -1.0), ("controller", "kp", "fast", "fast"),
            ("controller", "kp", ".inf", math.inf), ("controller", "kp", ".nan", math.nan),
            ("controller", "sigma", "0.0", 0.0), ("controller", "controller_type", "pidd", "pidd"),
            ("plant", "failsafe_u", "1.5", 1.5), ("setpoint", "profile", "stepp", "stepp")]


def test_a_mistake_gets_the_same_words_at_start_and_at_run_time():
    env = ros_env(DOMAIN_ID)
    namespace = f"/words_{os.getpid()}"
    starts = [NodeProcess.start([node, "--ros-args", "-r", f"__ns:={namespace}_{i}", "-p", f"{name}:={text}"], env)
              for i, (node, name, text, _) in enumerate(MISTAKES)]
    live = {node: NodeProcess.start([node, "--ros-args", "-r", f"__ns:={namespace}_{node}"], env)
            for node in sorted({node for node, *_ in MISTAKES})}
    try:
        at_start = []
        for process, (node, *_) in zip(starts, MISTAKES):
            assert process.wait(timeout=120) == 2, process.output()
            lines = process.output().strip().splitlines()
            assert len(lines) == 1 and lines[0].startswith(f"{node}: error: "), lines
            at_start.append(lines[0].removeprefix(f"{node}: error: "))
        with ros_context(DOMAIN_ID) as context:
            cli = Cli(context)
            try:
                at_run_time = []
                for node, name, _, value in MISTAKES:
                    result, = cli.param_set(f"{namespace}_{node}/{node}", **{name: value})
                    assert not result.successful, (node, name, value)
                    at_run_time.append(result.reason)
                kp = cli.describe(f"{namespace}_controller/controller", "kp").floating_point_range[0]
            finally:
                cli.close()
    finally:
        for process in [*starts, *live.values()]:
            process.kill_group()
    assert at_start == at_run_time, "\n".join(f"{a!r} | {b!r}" for a, b in zip(at_start, at_run_time))
    assert at_start[0] == f"kp: -1.0 out of range [0.0, {kp.to_value!r}]"
    assert (kp.from_value, kp.to_value) == (0.0, 1.7976931348623157e308)
