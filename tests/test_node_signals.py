"""
Issue 14, case 14.

Every node stopped by one, two or three SIGINTs, or SIGTERM, in quick succession exits 0 with no traceback (as Ctrl-C
pressed twice, or `ros2 launch` forwarding SIGINT to a process group whose members already got one). Real node
processes; the signals arrive while the node spins and while it shuts down.
"""
from __future__ import annotations

import os
import signal
import time

import pytest

from tests.rosgraph import NodeProcess, ros_context, ros_env, wait_until

pytestmark = pytest.mark.ros

DOMAIN_ID = 160
NODES = ("plant", "controller", "setpoint", "disturbance")
PATTERNS = {
    "one_sigint": [signal.SIGINT],
    "two_sigints": [signal.SIGINT, signal.SIGINT],
    "three_sigints": [signal.SIGINT, signal.SIGINT, signal.SIGINT],
    "sigterm_then_sigint": [signal.SIGTERM, signal.SIGINT],
    "sigterm_twice": [signal.SIGTERM, signal.SIGTERM],
}


@pytest.mark.parametrize("pattern", sorted(PATTERNS))
def test_node_stopped_by_repeated_signals_exits_0_without_traceback(pattern):
    namespace = f"signals_{pattern}_{os.getpid()}"
    env = ros_env(DOMAIN_ID)
    processes = [NodeProcess.start([name, "--ros-args", "-r", f"__ns:=/{namespace}"], env) for name in NODES]
    try:
        with ros_context(DOMAIN_ID) as context:
            import rclpy

            probe = rclpy.create_node("probe", namespace=f"/{namespace}", context=context)
            try:
                assert wait_until(lambda: probe.count_publishers("/diagnostics") == len(NODES), 60), \
                    [p.output() for p in processes]
            finally:
                probe.destroy_node()
        time.sleep(0.5)  # every node spinning
        for index, sig in enumerate(PATTERNS[pattern]):
            for process in processes:       # to the process group, as launch and a terminal do
                os.killpg(process.pid, sig)
            time.sleep(0.03 * index)
        codes = [process.wait(timeout=30) for process in processes]
        outputs = {name: process.output() for name, process in zip(NODES, processes)}
        assert codes == [0] * len(NODES), (codes, outputs)
        for name, text in outputs.items():
            assert "Traceback" not in text and "terminate called" not in text, (name, text)
    finally:
        for process in processes:
            process.kill_group()
