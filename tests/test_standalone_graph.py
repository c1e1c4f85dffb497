"""
Issue 14: the nodes started alone, as `ros2 run reactor_sim <node>`, form the thesis PID setpoint experiment.

Started in four terminals (no parameters, no namespace, any order, any delay between them), the lockstep trajectory
equals `reactor-sim simulate config/pid_setpoint.yaml` to 1e-9 °C. A plant without a controller waits (its
controller_timeout counts only once the loop has run). Real processes over Fast DDS, observed by a probe subscribing as
`ros2 topic echo` would (default QoS: reliable, volatile).
"""
from __future__ import annotations

import time

import numpy as np
import pytest

from reactor_control.loop.experiment import load_experiment
from reactor_control.loop.simulate import run_experiment
from tests.rosgraph import NodeProcess, ros_context, ros_env, wait_until
from conftest import CONFIG

pytestmark = pytest.mark.ros

DOMAIN_ID = 161
ORDERS = {
    "plant_first": [("plant", 3.0), ("disturbance", 0.5), ("setpoint", 1.0), ("controller", 0.0)],
    "controller_first": [("controller", 1.0), ("setpoint", 0.5), ("plant", 2.5), ("disturbance", 0.0)],
}

#: the topic of each node the probe records (discovery of a participant can take a few seconds)
WATCHED = {"plant": "/temperature", "controller": "/control_input", "setpoint": "/setpoint"}
#: the controller answers sample 0 once the plant and this probe read control_input: an answer sent before the
#: probe matched would be gone (volatile), and the plant stops re-publishing a sample once it is answered
EXTRA_ARGUMENTS = {"controller": ["--ros-args", "-p", "min_readers:=[2, 0]"]}


class Probe:
    """temperature, control_input and setpoint by sample index k, from a default-QoS subscription."""

    def __init__(self, context, h: float):
        import rclpy
        from rclpy.executors import SingleThreadedExecutor
        from sensor_msgs.msg import JointState, Temperature

        from reactor_sim.ros.qos import SAMPLE_QOS
        from reactor_sim.ros.stamps import stamp_ns

        self.node = rclpy.create_node("probe", context=context)
        self.executor = SingleThreadedExecutor(context=context)
        self.executor.add_node(self.node)
        self.y, self.u, self.ys = {}, {}, {}

        def keep(store, read):
            return lambda msg: store.setdefault(round(stamp_ns(msg.header.stamp) / (h * 1e9)), read(msg))

        for topic, kind, store, read in (("temperature", Temperature, self.y, lambda m: m.temperature),
                                         ("control_input", JointState, self.u, lambda m: m.position[0]),
                                         ("setpoint", Temperature, self.ys, lambda m: m.temperature)):
            self.node.create_subscription(kind, f"/{topic}", keep(store, read), SAMPLE_QOS)   # reliable, volatile

    def spin(self, seconds: float) -> None:
        self.executor.spin_once(timeout_sec=seconds)

    def close(self) -> None:
        self.executor.shutdown()
        self.node.destroy_node()


@pytest.mark.parametrize("order", sorted(ORDERS))
def test_four_nodes_started_alone_in_any_order_give_the_offline_pid_setpoint_run(order):
    experiment = load_experiment(CONFIG / "pid_setpoint.yaml")
    offline = run_experiment(experiment)
    last = experiment.steps
    env = ros_env(DOMAIN_ID)
    processes = {}
    try:
        with ros_context(DOMAIN_ID) as context:
            probe = Probe(context, experiment.h)
            try:
                for name, delay in ORDERS[order]:
                    processes[name] = NodeProcess.start([name, *EXTRA_ARGUMENTS.get(name, [])], env)
                    if name in WATCHED:     # the probe must not join late (a sample sent before is gone)
                        assert wait_until(lambda: probe.node.count_publishers(WATCHED[name]) == 1, 60,
                                          spin=probe.spin), f"the probe never saw {name}'s {WATCHED[name]}"
                    deadline = time.monotonic() + delay
                    while time.monotonic() < deadline:
                        probe.spin(0.05)
                    assert all(p.alive() for p in processes.values()), {n: p.output() for n, p in processes.items()}
                assert wait_until(lambda: all(last in s for s in (probe.y, probe.u, probe.ys)), 300, spin=probe.spin), (
                    f"stuck at sample {max(probe.u, default=None)}", {n: p.output() for n, p in processes.items()})
            finally:
                probe.close()
        y = np.array([probe.y[k] for k in range(last + 1)])
        u = np.array([probe.u[k] for k in range(last + 1)])
        assert np.max(np.abs(y - offline.x[:, 2])) <= 1e-9
        assert np.max(np.abs(u - offline.u)) <= 1e-9
        assert probe.ys[0] == 50.0 and probe.y[0] == 25.0
        assert all(p.alive() for p in processes.values()), "a node ended by itself"
    finally:
        outputs = {name: p.output() for name, p in processes.items()}
        for process in processes.values():
            process.kill_group()
    assert all(p.popen.returncode == 0 for p in processes.values()), outputs
