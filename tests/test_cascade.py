"""
The outer loop of the cascade (reactor_control.laws.cascade).

Analyser timing, delay, noise, the law, its validation and the experiment file's cascade section; the cascade node alone
over Fast DDS: its setpoint answers concentrations with the law's value, live parameters are validated with a reason.
"""
from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
import rclpy
from rcl_interfaces.msg import Parameter as ParameterMsg
from rcl_interfaces.srv import SetParameters
from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter import Parameter
from sensor_msgs.msg import JointState, Temperature

from reactor_control.laws.cascade import CascadeSettings, ProductTrim
from reactor_control.loop.experiment import ExperimentError, experiment_from_dict
from reactor_sim.ros.qos import SAMPLE_QOS
from reactor_sim.ros.stamps import sample_stamp_ns, set_stamp, stamp_ns
from tests.rosgraph import NodeProcess, ros_context, ros_env, wait_until

pytestmark = pytest.mark.ros

REFERENCE = ((0.0, 0.1), (100.0, 0.3))
DOMAIN_ID = 152
H = 0.05


def test_trim_is_the_gain_times_the_deficit_of_the_latest_reading_held_between_readings():
    outer = ProductTrim(CascadeSettings(REFERENCE, gain=20.0, analyser_period=1.0), H)
    assert outer.update(0, 0.05) == pytest.approx(20.0 * (0.1 - 0.05))      # reading at t = 0
    assert outer.update(1, 0.5) == pytest.approx(1.0)                        # held: no reading at t = 0.05
    assert outer.update(20, 0.16) == pytest.approx(20.0 * (0.102 - 0.16))   # t = 1 s: C_B* = 0.102
    assert outer.update(20, 0.0) == pytest.approx(20.0 * (0.102 - 0.16))    # a repeated sample is not re-read


def test_trim_is_limited_and_delayed():
    outer = ProductTrim(CascadeSettings(REFERENCE, gain=1000.0, max_trim=3.0, analyser_period=1.0,
                                        analyser_delay=0.5), H)
    assert [outer.update(k, 0.0) for k in range(10)] == [0.0] * 10          # the t = 0 reading arrives at 0.5 s
    assert outer.update(10, 1.0) == 3.0                                      # the t = 0 reading: deficit 0.1
    assert [outer.update(k, 1.0) for k in range(11, 30)] == [3.0] * 19      # the t = 1 s reading is on its way
    assert outer.update(30, 1.0) == -3.0                                     # and here (C_B = 1)


def test_noise_is_seeded_per_reading():
    settings = CascadeSettings(REFERENCE, gain=1.0, analyser_period=H, analyser_noise=0.01, seed=7)
    runs = []
    for _ in range(2):
        outer = ProductTrim(settings, H)
        runs.append([outer.update(k, 0.1) for k in range(50)])
    assert runs[0] == runs[1]
    assert 0.002 < np.std(runs[0]) < 0.02
    other = ProductTrim(dataclasses.replace(settings, seed=8), H)
    assert [other.update(k, 0.1) for k in range(50)] != runs[0]


@pytest.mark.parametrize("change, message", [
    ({"gain": -1.0}, "gain: expected a finite number >= 0"),
    ({"analyser_period": 0.0}, "analyser_period: expected a finite number > 0"),
    ({"analyser_noise": math.nan}, "analyser_noise: expected a finite number >= 0"),
    ({"product_reference": ((0.0, 0.1), (0.0, 0.2))}, "product_reference: times must increase strictly"),
    ({"product_reference": ()}, "product_reference: expected a non-empty list"),
    ({"seed": 1.5}, "seed: expected an integer"),
])
def test_bad_settings_are_refused_naming_the_field(change, message):
    with pytest.raises(ValueError, match=message):
        CascadeSettings(**{"product_reference": REFERENCE, **change})
    with pytest.raises(ValueError, match="analyser_delay: expected a whole number of samples"):
        ProductTrim(CascadeSettings(REFERENCE, analyser_delay=0.07), H)


def experiment(cascade) -> dict:
    return {"name": "c", "h": H, "duration": 1.0, "cascade": cascade}


def test_experiment_cascade_section_is_checked():
    assert experiment_from_dict(experiment({"product_reference": [[0, 0.1]]})).cascade.gain == 50.0
    assert experiment_from_dict({"name": "c", "h": H, "duration": 1.0}).cascade is None
    for cascade, message in [({"gain": 1.0}, "cascade.product_reference: expected a list"),
                             ({"product_reference": [[0, 0.1]], "gian": 1.0}, "cascade.gian: unknown key"),
                             ({"product_reference": [[0, 0.1]], "gain": -2}, "cascade.gain: expected a finite"),
                             ({"product_reference": [[0, 0.1]], "analyser_period": 0.01},
                              "cascade.analyser_period: expected a whole number of samples")]:
        with pytest.raises(ExperimentError, match=message):
            experiment_from_dict(experiment(cascade))


def test_cascade_node_answers_concentrations_with_the_law_and_validates_live_parameters():
    namespace = "cascade_node_test"
    env = ros_env(DOMAIN_ID)
    command = ["cascade", "--ros-args", "-r", f"__ns:=/{namespace}", "-p", "profile:=constant", "-p", "value:=60.0",
               "-p", "product_reference:=[0.0,0.1,100.0,0.3]", "-p", "gain:=20.0", "-p", "analyser_period:=1.0"]
    with NodeProcess.start(command, env) as node, ros_context(DOMAIN_ID) as context:
        probe = rclpy.create_node("probe", namespace=f"/{namespace}", context=context)
        executor = SingleThreadedExecutor(context=context)
        executor.add_node(probe)
        setpoints = {}
        probe.create_subscription(Temperature, "setpoint",
                                  lambda m: setpoints.__setitem__(round(stamp_ns(m.header.stamp) / (H * 1e9)),
                                                                  m.temperature), SAMPLE_QOS)
        publisher = probe.create_publisher(JointState, "concentrations", SAMPLE_QOS)
        client = probe.create_client(SetParameters, "cascade/set_parameters")
        assert wait_until(lambda: publisher.get_subscription_count() == 1 and client.service_is_ready()
                          and probe.count_publishers("setpoint") == 1, 60, spin=executor.spin_once), node.output()

        def concentrations(k, c_b):
            msg = JointState(name=["C_A", "C_B"], position=[1.0 - c_b, c_b])
            set_stamp(msg.header.stamp, sample_stamp_ns(k, H))
            publisher.publish(msg)

        def set_parameter(name, value):
            request = SetParameters.Request(parameters=[ParameterMsg(
                name=name, value=Parameter(name, value=value).get_parameter_value())])
            future = client.call_async(request)
            assert wait_until(future.done, 10, spin=executor.spin_once)
            return future.result().results[0]

        concentrations(0, 0.05)
        assert wait_until(lambda: 0 in setpoints, 10, spin=executor.spin_once), node.output()
        assert setpoints[0] == pytest.approx(60.0 + 20.0 * (0.1 - 0.05))
        result = set_parameter("gain", -1.0)                                  # the table's words, as at start
        assert not result.successful and result.reason == "gain: -1.0 out of range [0.0, 1.7976931348623157e+308]"
        result = set_parameter("gain", math.inf)
        assert not result.successful and result.reason == "gain=inf: expected a finite number >= 0"
        result = set_parameter("analyser_period", 2.0)
        assert not result.successful
        assert set_parameter("gain", 10.0).successful
        concentrations(20, 0.2)                                               # the t = 1 s reading
        assert wait_until(lambda: 20 in setpoints, 10, spin=executor.spin_once), node.output()
        assert setpoints[20] == pytest.approx(60.0 + 10.0 * (0.102 - 0.2))
        concentrations(21, math.nan)                                          # refused, trim held
        assert wait_until(lambda: 21 in setpoints, 10, spin=executor.spin_once)
        assert setpoints[21] == pytest.approx(setpoints[20])
        probe.destroy_node()


def test_cascade_node_without_a_product_reference_gives_one_line_and_exit_2():
    with NodeProcess.start(["cascade"], ros_env(DOMAIN_ID)) as node:
        assert node.wait(timeout=60) == 2
        assert "product_reference" in node.output()
