"""
The yield NMPC (reactor_control.laws.nmpc).

Settings checks, closed loop near the jacket optimum on a short batch, a forced solver failure falls back to a safe u
and is counted (core and node), never a crash; the nmpc node alone over Fast DDS answers temperature + concentrations
with the core's move.
"""
from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
import rclpy
from diagnostic_msgs.msg import DiagnosticArray
from rcl_interfaces.msg import Parameter as ParameterMsg
from rcl_interfaces.srv import SetParameters
from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter import Parameter
from sensor_msgs.msg import JointState, Temperature

from reactor_control.laws.nmpc import NMPCSettings, YieldNMPC
from reactor_control.loop.experiment import ExperimentError, experiment_from_dict, load_experiment
from reactor_sim.plant.model import ReactorParameters
from reactor_control.loop.nmpc_simulation import run_nmpc
from reactor_sim.plant.optimal_control import optimal_jacket
from reactor_sim.ros.qos import DIAGNOSTICS_QOS, SAMPLE_QOS
from reactor_sim.ros.stamps import sample_stamp_ns, set_stamp, stamp_ns
from tests.rosgraph import NodeProcess, ros_context, ros_env, wait_until

pytestmark = pytest.mark.ros

KELVIN = ReactorParameters(arrhenius_unit="kelvin")
START = (1.0, 0.0, 25.0)
DOMAIN_ID = 156
H = 0.05


@pytest.mark.parametrize("change, message", [
    ({"period": 0.0}, "period: expected a finite number > 0"),
    ({"t_max": math.nan}, "t_max: expected a number > 0"),
    ({"max_iterations": 0}, "max_iterations: expected an integer in \\[1, 2147483647\\]"),
    ({"safe_u": 1.5}, "safe_u: expected a number in \\[0, 1\\]"),
])
def test_bad_settings_are_refused_naming_the_field(change, message):
    with pytest.raises(ValueError, match=message):
        NMPCSettings(**change)


def test_experiment_nmpc_section_is_checked():
    base = {"name": "n", "h": H, "duration": 60.0}
    assert experiment_from_dict({**base, "nmpc": {"period": 5.0}}).nmpc.batch_end == 60.0
    for nmpc, message in [({"perod": 5.0}, "nmpc.perod: unknown key"),
                          ({"period": 0.07}, "nmpc.period: expected a whole number of samples"),
                          ({"safe_u": -1}, "nmpc.safe_u: expected a number in")]:
        with pytest.raises(ExperimentError, match=message):
            experiment_from_dict({**base, "nmpc": nmpc})
    with pytest.raises(ExperimentError, match="no cascade section beside it"):
        experiment_from_dict({**base, "nmpc": {}, "cascade": {"product_reference": [[0, 0]]}})


def short_batch(duration=300.0, **changes):
    experiment = load_experiment("config/nmpc_kelvin.yaml")
    return experiment.with_changes(duration=duration, nmpc=dataclasses.replace(
        experiment.nmpc, period=30.0, batch_end=duration, **changes))


def test_closed_loop_reaches_the_open_loop_optimum_of_a_short_batch():
    experiment = short_batch()
    result, controller = run_nmpc(experiment)
    optimum = optimal_jacket(KELVIN, 300.0, START, intervals=10)
    assert controller.diagnostics.failures == 0 and len(controller.diagnostics.solves) == 10
    assert result.x[-1, 1] == pytest.approx(optimum.c_b_final, abs=2e-4)
    assert np.all((result.u >= 0.0) & (result.u <= 1.0))


def test_path_limits_hold_in_closed_loop():
    experiment = short_batch(t_max=80.0, rate_limit=0.01)
    result, controller = run_nmpc(experiment)
    assert controller.diagnostics.failures == 0
    assert result.x[:, 2].max() <= 80.0 + 0.5
    moves = result.u[::round(30.0 / H)]
    assert np.max(np.abs(np.diff(np.append(0.0, moves)))) <= 0.01 * 30.0 + 1e-6


def test_forced_solver_failure_falls_back_to_the_safe_u_then_to_the_last_plan():
    settings = NMPCSettings(period=30.0, batch_end=300.0, max_iterations=1, safe_u=0.25)
    controller = YieldNMPC(KELVIN, settings)
    assert controller.move(0.0, START, 0.0) == 0.25                      # no plan yet: safe_u
    record = controller.diagnostics.solves[-1]
    assert record.fallback and record.status == "Maximum_Iterations_Exceeded"
    assert controller.move(30.0, (1.0, 0.0, math.nan), 0.25) == 0.25     # a non-finite state: no solve, counted
    assert controller.diagnostics.failures == 2
    good = YieldNMPC(KELVIN, dataclasses.replace(settings, max_iterations=100))
    first = good.move(0.0, START, 0.0)
    plan = good.plan[1]
    assert first == plan[0]
    good.warm_solver = lambda **kwargs: (_ for _ in ()).throw(RuntimeError("forced"))   # the solver itself raises
    assert good.move(30.0, START, first) == pytest.approx(plan[1])      # the last plan's next move
    assert good.diagnostics.failures == 1 and "forced" in good.diagnostics.solves[-1].status


def test_nmpc_node_answers_the_state_and_survives_a_forced_failure():
    namespace = "nmpc_node_test"
    command = ["nmpc", "--ros-args", "-r", f"__ns:=/{namespace}", "-p", "arrhenius_unit:=kelvin",
               "-p", "period:=1.0", "-p", "batch_end:=10.0", "-p", "max_iterations:=1", "-p", "safe_u:=0.3"]
    with NodeProcess.start(command, ros_env(DOMAIN_ID)) as node, ros_context(DOMAIN_ID) as context:
        probe = rclpy.create_node("probe", namespace=f"/{namespace}", context=context)
        executor = SingleThreadedExecutor(context=context)
        executor.add_node(probe)
        answers, counts = {}, {}
        probe.create_subscription(JointState, "control_input", lambda m: answers.__setitem__(
            round(stamp_ns(m.header.stamp) / (H * 1e9)), m.position[0]), SAMPLE_QOS)

        def on_diagnostics(msg):
            for status in msg.status:
                counts.update({v.key: v.value for v in status.values})
        probe.create_subscription(DiagnosticArray, "/diagnostics", on_diagnostics, DIAGNOSTICS_QOS)
        temperature = probe.create_publisher(Temperature, "temperature", SAMPLE_QOS)
        concentrations = probe.create_publisher(JointState, "concentrations", SAMPLE_QOS)
        client = probe.create_client(SetParameters, "nmpc/set_parameters")
        assert wait_until(lambda: temperature.get_subscription_count() == 1 and client.service_is_ready()
                          and concentrations.get_subscription_count() == 1, 60, spin=executor.spin_once), node.output()

        def sample(k, t_celsius):
            msg = Temperature(temperature=t_celsius)
            set_stamp(msg.header.stamp, sample_stamp_ns(k, H))
            temperature.publish(msg)
            state = JointState(name=["C_A", "C_B"], position=[1.0, 0.0])
            set_stamp(state.header.stamp, sample_stamp_ns(k, H))
            concentrations.publish(state)

        def set_parameter(name, value):
            future = client.call_async(SetParameters.Request(parameters=[ParameterMsg(
                name=name, value=Parameter(name, value=value).get_parameter_value())]))
            assert wait_until(future.done, 10, spin=executor.spin_once)
            return future.result().results[0]

        sample(0, 25.0)
        assert wait_until(lambda: 0 in answers, 30, spin=executor.spin_once), node.output()
        assert answers[0] == 0.3                                       # the forced failure: safe_u
        assert wait_until(lambda: counts.get("solver_fallbacks") == "1", 10, spin=executor.spin_once), counts
        assert not set_parameter("safe_u", 1.5).successful               # out of [0, 1]
        assert not set_parameter("max_iterations", 50).successful        # read-only: the NLP is built
        assert set_parameter("safe_u", 0.6).successful
        sample(1, 25.1)                                                  # between solves: u held
        assert wait_until(lambda: 1 in answers, 10, spin=executor.spin_once)
        assert answers[1] == 0.3
        sample(20, 30.0)                                                 # the next solve fails too: new safe_u
        assert wait_until(lambda: 20 in answers, 30, spin=executor.spin_once)
        assert answers[20] == 0.6
        assert node.alive()
        probe.destroy_node()
