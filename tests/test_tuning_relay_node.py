"""
The relay_autotuner node on the real graph (plant, setpoint, disturbance processes, lockstep over Fast DDS).

It drives the loop with the relay exactly as the offline relay test does, measures the same Ku and Pu, and hands the
loop to Tyreus-Luyben PID without a bump.
"""
import re
import time

import numpy as np
import pytest

from reactor_control.laws.controllers import Controller, Gains
from reactor_control.laws.relay import measure_limit_cycle, tyreus_luyben
from reactor_control.tuning.relay import RelaySettings, relay_test
from reactor_control.loop.experiment import experiment_from_dict
from reactor_sim.tools.node_arguments import format_parameter, node_parameters
from rosgraph import NodeProcess, ros_context, ros_env, wait_until

pytestmark = pytest.mark.ros

DOMAIN_ID = 52
NAMESPACE = "relay_tune"
DURATION = 20.0
H = 0.05
SETTINGS = RelaySettings(setpoint=50.0, amplitude=0.2, hysteresis=0.05, h=H, duration=DURATION)
CYCLES = 10


def ros_arguments(parameters: dict) -> list:
    arguments = ["--ros-args", "-r", f"__ns:=/{NAMESPACE}", "-r", f"/clock:=/{NAMESPACE}/clock"]
    for name, value in parameters.items():
        arguments += ["-p", f"{name}:={format_parameter(value)}"]
    return arguments


def start_plant(node, executor) -> None:
    """Set running := true on the plant (it starts paused, as under the runner, so that no sample is missed)."""
    from rcl_interfaces.msg import Parameter, ParameterType, ParameterValue
    from rcl_interfaces.srv import SetParameters

    client = node.create_client(SetParameters, f"/{NAMESPACE}/plant/set_parameters")
    assert client.wait_for_service(timeout_sec=30.0)
    request = SetParameters.Request(parameters=[Parameter(
        name="running", value=ParameterValue(type=ParameterType.PARAMETER_BOOL, bool_value=True))])
    future = client.call_async(request)
    executor.spin_until_future_complete(future, timeout_sec=10.0)
    assert future.result() is not None and future.result().results[0].successful


@pytest.fixture(scope="module")
def graph_run():
    import rclpy
    from diagnostic_msgs.msg import DiagnosticArray
    from sensor_msgs.msg import JointState, Temperature

    from reactor_sim.ros.qos import DIAGNOSTICS_QOS, SAMPLE_QOS
    from reactor_sim.ros.stamps import sample_time, stamp_ns

    experiment = experiment_from_dict({
        "name": "relay_tune", "h": H, "duration": DURATION,
        "plant": {"initial_state": [0.0, 0.0, 50.0]},
        "setpoint": {"profile": "constant", "value": 50.0}, "disturbance": {"profile": "constant", "value": 0.0}})
    parameters = node_parameters(experiment, "lockstep")
    autotuner = {"h": H, "lockstep": True, "amplitude": SETTINGS.amplitude, "hysteresis": SETTINGS.hysteresis,
                 "cycles": CYCLES, "rule": "thesis"}
    steps = int(round(DURATION / H))
    y = np.full(steps + 1, np.nan)
    u = np.full(steps + 1, np.nan)
    messages = []
    env = ros_env(DOMAIN_ID)
    processes = []
    with ros_context(DOMAIN_ID) as context:
        node = rclpy.create_node("relay_probe", namespace=f"/{NAMESPACE}", context=context)
        executor = rclpy.executors.SingleThreadedExecutor(context=context)
        executor.add_node(node)

        def store(array):
            def callback(msg):
                k = round(sample_time(stamp_ns(msg.header.stamp), H) / H)
                if 0 <= k <= steps:
                    array[k] = msg.temperature if isinstance(msg, Temperature) else msg.position[0]
            return callback

        node.create_subscription(Temperature, "temperature", store(y), SAMPLE_QOS)
        node.create_subscription(JointState, "control_input", store(u), SAMPLE_QOS)
        node.create_subscription(DiagnosticArray, "/diagnostics",
                                 lambda msg: messages.extend(s.message for s in msg.status), DIAGNOSTICS_QOS)
        try:
            # the probe subscribes first so that it misses no sample
            time.sleep(1.0)
            for name in ("setpoint", "disturbance"):
                processes.append(NodeProcess.start([name, *ros_arguments(parameters[name])], env))
            processes.append(NodeProcess.start(["relay_autotuner", *ros_arguments(autotuner)], env))
            processes.append(NodeProcess.start(["plant", *ros_arguments(parameters["plant"])], env))

            def spin(seconds):
                executor.spin_once(timeout_sec=seconds)

            connected = wait_until(lambda: node.count_publishers(f"/{NAMESPACE}/temperature") == 1
                                   and node.count_publishers(f"/{NAMESPACE}/control_input") == 1
                                   and node.count_publishers(f"/{NAMESPACE}/setpoint") == 1, 60.0, spin=spin)
            assert connected, "\n".join(p.output() for p in processes)
            # the probe sees the writers; give the writers time to match the probe too (writer-side
            # discovery), so that the paused plant's first samples reach it
            wait_until(lambda: False, 2.0, spin=spin)
            start_plant(node, executor)
            # the last u and the last temperature (two readers: either callback may run first)
            done = wait_until(lambda: not np.isnan(u[-1]) and not np.isnan(y[-1]), 180.0, spin=spin)
            outputs = [p.output() for p in processes]
            assert done, f"graph did not finish: {np.sum(~np.isnan(u))} samples\n" + "\n".join(outputs)
            assert all(p.alive() for p in processes), "\n".join(outputs)
        finally:
            for process in processes:
                process.kill_group()
            executor.shutdown()
            node.destroy_node()
    return y, u, messages


def tuned_message(messages) -> dict:
    found = [m for m in messages if m.startswith("tuned:")]
    assert found, messages
    fields = dict(re.findall(r"(\w+)=([^\s;]+)", found[-1]))
    return {k: (v if k == "rule" else float(v)) for k, v in fields.items()}


def test_relay_phase_through_dds_is_the_offline_relay_test(graph_run):
    y, u, messages = graph_run
    result = tuned_message(messages)
    offline = relay_test(settings=SETTINGS)
    handover = int(round(result["t"] / H))
    assert np.all(np.isfinite(y)) and np.all(np.isfinite(u))
    assert np.max(np.abs(y[:handover + 1] - offline.y[:handover + 1])) <= 1e-9
    assert np.array_equal(u[:handover + 1], offline.u[:handover + 1])
    ku, pu, a, cycles = measure_limit_cycle(offline.t[:handover + 1], offline.y[:handover + 1],
                                            offline.u[:handover + 1], SETTINGS.amplitude)
    assert cycles == CYCLES
    assert (result["Ku"], result["Pu"], result["a"]) == (ku, pu, a)
    # the full offline test (its whole 20 s measured) agrees to the slow drift of the cycle's amplitude
    assert result["Pu"] == pytest.approx(offline.pu) and result["Ku"] == pytest.approx(offline.ku, rel=5e-3)
    gains = tyreus_luyben(ku, pu, "thesis")
    assert (result["kp"], result["ki"], result["kd"]) == (gains["kp"], gains["ki"], gains["kd"])


def test_handover_to_pid_is_bumpless_and_holds_the_setpoint(graph_run):
    y, u, messages = graph_run
    handover = int(round(tuned_message(messages)["t"] / H))
    relay_levels = set(np.round(u[:handover + 1], 12))
    assert len(relay_levels) == 2                                   # bias ± d while the relay runs
    # the PID starts from the last relay output (Controller.track): replayed offline on the graph's y it
    # gives the graph's u, and its first moves are ordinary control action, not a jump to another level
    result = tuned_message(messages)
    controller = Controller("pid", Gains(kp=result["kp"], ki=result["ki"], kd=result["kd"]), H)
    controller.track(u[handover], 50.0, y[handover])
    replayed = [float(controller.update(50.0, y[k]).u) for k in range(handover + 1, handover + 41)]
    assert np.max(np.abs(np.array(replayed) - u[handover + 1:handover + 41])) <= 1e-12
    steps_after = np.abs(np.diff(u[handover:handover + 40]))
    assert np.max(steps_after) < 0.1 < 0.4 == pytest.approx(2 * SETTINGS.amplitude)   # relay switches by 2d
    assert abs(y[-1] - 50.0) < 1e-3 and np.max(np.abs(y[-100:] - 50.0)) < 5e-3
