"""
Realism in the node graph.

With seeded sensor noise, quantisation, delay, valve lag and rate limit and the controller's measurement filter, a
lockstep run equals the offline run bit for bit (true T, u); the plant's noise and lag change live through `ros2 param
set` (SetParameters), a bad value is refused with its reason.
"""
from __future__ import annotations

import math
import sys

import numpy as np
import pytest
import rclpy
import yaml
from rcl_interfaces.srv import GetParameters, SetParameters
from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter import Parameter
from sensor_msgs.msg import Temperature

from conftest import CONFIG, ROOT
from reactor_control.loop.experiment import load_experiment
from reactor_control.loop.simulate import run_experiment
from reactor_sim.ros.qos import SAMPLE_QOS
from reactor_sim.ros.stamps import stamp_ns
from tests.rosgraph import NodeProcess, read_csv, ros_context, ros_env, wait_until

pytestmark = pytest.mark.ros
LOCKSTEP_DOMAIN, LIVE_DOMAIN, BUMPLESS_DOMAIN = 140, 141, 38
REALISM = {"seed": 5, "sensor": {"noise_std": 0.05, "quantization": 0.01, "delay": 2},
           "actuator": {"lag": 0.5, "rate_limit": 2.0}}


def test_seeded_noise_in_lockstep_equals_the_offline_run_bit_for_bit(tmp_path):
    data = yaml.safe_load((CONFIG / "tdof_npid_setpoint.yaml").read_text())
    data.update(duration=30.0, realism=REALISM)
    data["controller"]["gains"]["tf"] = 0.4
    path = tmp_path / "noisy.yaml"
    path.write_text(yaml.safe_dump(data))
    out = tmp_path / "graph.csv"
    command = [sys.executable, "-m", "reactor_sim.tools.cli", "run", str(path), "--mode", "lockstep",
               "--namespace", "realism_lockstep", "--csv", str(out)]
    with NodeProcess.start(command, ros_env(LOCKSTEP_DOMAIN), cwd=ROOT) as process:
        code = process.wait(timeout=240)
        assert code == 0, process.output()
    graph = read_csv(out)
    offline = run_experiment(load_experiment(path))
    assert len(graph["T"]) == len(offline.t) == 601
    assert np.array_equal(graph["T"], offline.y)          # the true temperature, bit for bit
    assert np.array_equal(graph["u"], offline.u)
    assert np.std(offline.y_measured - offline.y) > 0.03   # the controller did read noise
    assert not np.array_equal(offline.valve, offline.u)    # and the valve lagged


def test_a_bumpless_start_with_the_gap_path_and_a_deadband_valve_in_lockstep_equals_the_offline_run(tmp_path):
    """
    The protocol's bumpless start, the gap path and a valve with lag: the graph's run is the offline one.

    protocol: bumpless (the controller node tracks u_s at the setpoint before the test, the plant's valve starts there),
    the law's gap path, and a valve with lag, rate limit and positioner deadband: the graph's run is the offline one bit
    for bit, and its first u is the plant's steady input.
    """
    data = yaml.safe_load((CONFIG / "realistic_tdof_npid_disturbance.yaml").read_text())
    data.update(duration=20.0, realism={"seed": 3, "sensor": {"noise_std": 0.05},
                                        "actuator": {"lag": 0.5, "rate_limit": 0.5, "deadband": 0.01}})
    data["controller"]["gains"].update(tf=2.0, gap=0.1, gap_filter=0.1, gap_kp=2.0, gap_ki=1.0)
    path = tmp_path / "bumpless.yaml"
    path.write_text(yaml.safe_dump(data))
    out = tmp_path / "graph.csv"
    command = [sys.executable, "-m", "reactor_sim.tools.cli", "run", str(path), "--mode", "lockstep",
               "--namespace", "bumpless_lockstep", "--csv", str(out)]
    with NodeProcess.start(command, ros_env(BUMPLESS_DOMAIN), cwd=ROOT) as process:
        code = process.wait(timeout=240)
        assert code == 0, process.output()
    graph = read_csv(out)
    experiment = load_experiment(path)
    offline = run_experiment(experiment)
    assert len(graph["T"]) == len(offline.t) == 401
    assert np.array_equal(graph["T"], offline.y) and np.array_equal(graph["u"], offline.u)
    assert abs(offline.u[0] - experiment.initial_output) < 0.01 and experiment.protocol == "bumpless"


class Probe:
    def __init__(self, context):
        self.node = rclpy.create_node("realism_probe", namespace="/live", context=context)
        self.executor = SingleThreadedExecutor(context=context)
        self.executor.add_node(self.node)
        self.measured, self.true = {}, {}
        self.node.create_subscription(Temperature, "temperature", self.store(self.measured), SAMPLE_QOS)
        self.node.create_subscription(Temperature, "true_temperature", self.store(self.true), SAMPLE_QOS)
        self.set_client = self.node.create_client(SetParameters, "/live/plant/set_parameters")
        self.get_client = self.node.create_client(GetParameters, "/live/plant/get_parameters")

    @staticmethod
    def store(target):
        return lambda msg: target.__setitem__(stamp_ns(msg.header.stamp), msg.temperature)

    def spin(self, seconds):
        self.executor.spin_once(timeout_sec=seconds)

    def call(self, client, request):
        assert wait_until(client.service_is_ready, 30, spin=self.spin)
        future = client.call_async(request)
        self.executor.spin_until_future_complete(future, timeout_sec=30)
        return future.result()

    def set(self, **values):
        request = SetParameters.Request(parameters=[Parameter(k, value=v).to_parameter_msg()
                                                    for k, v in values.items()])
        return self.call(self.set_client, request).results[0]

    def get(self, name):
        return self.call(self.get_client, GetParameters.Request(names=[name])).values[0].double_value

    def deviations(self, samples=20):
        """|measured − true| of the next ``samples`` samples published."""
        start = max(self.true, default=-1)
        assert wait_until(lambda: len([s for s in self.true if s > start and s in self.measured]) >= samples, 30,
                          spin=self.spin)
        stamps = sorted(s for s in self.true if s > start and s in self.measured)[:samples]
        return np.array([abs(self.measured[s] - self.true[s]) for s in stamps])


def test_noise_and_lag_change_live_and_a_bad_value_is_refused_with_its_reason():
    command = ["plant", "--ros-args", "-r", "__ns:=/live", "-p", "lockstep:=false",
               "-p", "initial_state:=[0.0,0.0,50.0]", "-p", "failsafe_u:=0.29", "-p", "noise_seed:=3"]
    with NodeProcess.start(command, ros_env(LIVE_DOMAIN)) as plant, ros_context(LIVE_DOMAIN) as context:
        probe = Probe(context)
        assert np.all(probe.deviations() == 0.0)                       # no noise: the sensor reads the truth
        assert probe.set(noise_std=0.5).successful
        while probe.deviations(1)[0] == 0.0:                           # samples taken before the change
            pass
        noisy = probe.deviations(40)
        assert 0.2 < np.std(noisy) < 1.0 and np.all(noisy > 0)
        assert probe.set(quantization=0.25).successful

        def quantized(stamp):
            return probe.measured[stamp] / 0.25 == round(probe.measured[stamp] / 0.25)

        while True:                                                    # the first reading on the 0.25 grid
            probe.deviations(1)
            newest = max(stamp for stamp in probe.true if stamp in probe.measured)
            if quantized(newest):
                break
        start = newest
        probe.deviations(10)
        later = [stamp for stamp in probe.measured if stamp > start and stamp in probe.true]
        assert len(later) >= 10 and all(quantized(stamp) for stamp in later)
        refused = probe.set(noise_std=-0.1)
        assert not refused.successful and refused.reason.startswith("noise_std: -0.1 out of range [0.0, ")
        assert probe.get("noise_std") == 0.5
        assert probe.set(lag=2.0).successful and probe.get("lag") == 2.0
        refused = probe.set(lag=math.nan)
        assert not refused.successful and "lag" in refused.reason
        refused = probe.set(rate_limit=0.0)
        assert not refused.successful and "rate_limit" in refused.reason and "> 0" in refused.reason
        assert not probe.set(delay=3).successful                       # read-only: fixed at start
        assert plant.alive(), plant.output()
