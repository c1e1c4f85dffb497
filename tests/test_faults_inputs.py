"""
Issue 5, bad input.

10 000 random and malformed values on the input topics of the plant and the controller (2 500 on each of control_input,
disturbance, temperature, setpoint), 10 000 /clock ticks with any stamp to the setpoint and disturbance nodes, and 10
000 bad parameter values to the parameters of the four nodes, over real DDS to real node processes.

The test process plays the other nodes: it answers the plant's samples (lockstep protocol,
docs/architecture.md) with fuzzed control_input and disturbance, and feeds the controller fuzzed temperature
and setpoint samples. Proof that no bad value is ever integrated or computed with: the plant's temperature
trajectory equals, to the last bit, an offline RK4 run (reactor_sim.plant.model) with the clamped / held inputs,
and the controller's u equals the core Controller fed with the held values. Every rejection is counted on
`diagnostics`, and the counts equal what was sent.
"""
from __future__ import annotations

import math
import os
import re
import time

import numpy as np
import pytest

from reactor_control.laws.controllers import Controller, Gains
from reactor_sim.plant.model import ReactorParameters, rk4_step
from reactor_control.loop.ros_names import status_node
from tests import fuzz_inputs as fuzz
from tests.rosgraph import NodeProcess, ros_context, ros_env, spin_for, wait_until

pytestmark = pytest.mark.ros

DOMAIN_ID = 63
#: in every namespace, so that two test sessions at once on the domain do not see each other's nodes
SESSION = os.getpid()
H = 0.05
SAMPLES = 2_500  # per topic: 10 000 values over the four input topics
CLOCK_TICKS = 10_000
GAINS = Gains(kp=1.7684, ki=3.2153, kd=0.0702, n=10.0)


def diagnostics_counts(msg, namespace: str) -> dict[str, int]:
    """Return the counters of the statuses of the nodes in namespace (/diagnostics is every loop's)."""
    return {kv.key: int(kv.value) for status in msg.status if status_node(status.name, namespace)
            for kv in status.values if kv.value.isdigit()}


@pytest.fixture(scope="module")
def graph_nodes():
    """
    Return a plant (namespace /fz<pid>_plant) and a PID controller (/fz<pid>_controller), lockstep, each alone.

    Setpoint and disturbance nodes and a real-time plant for the /clock and parameter fuzz.
    """
    env = ros_env(DOMAIN_ID)
    plant = NodeProcess.start(["plant", "--ros-args", "-r", f"__ns:=/fz{SESSION}_plant",
                               "-r", f"/clock:=/fz{SESSION}_plant/clock",
                               "-p", "controller_timeout:=120.0", "-p", "retry_interval:=1.0"], env)
    controller = NodeProcess.start(["controller", "--ros-args", "-r", f"__ns:=/fz{SESSION}_controller",
                                    "-p", "controller_type:=pid", *[a for name, value in GAINS.as_dict().items()
                                                                    if name != "sigma"
                                                                    for a in ("-p", f"{name}:={value!r}")]], env)
    profiles = {name: NodeProcess.start([name, "--ros-args", "-r", f"__ns:=/fz{SESSION}_{name}",
                                         "-r", f"/clock:=/fz{SESSION}_{name}/clock",
                                         "-p", "profile:=step", "-p", "initial:=25.0", "-p", "final:=50.0",
                                         "-p", "time:=1.0"], env)
                for name in ("setpoint", "disturbance")}
    realtime_plant = NodeProcess.start(["plant", "--ros-args", "-r", f"__ns:=/fz{SESSION}_plant_realtime", "-r",
                                        f"/clock:=/fz{SESSION}_plant_realtime/clock", "-p", "lockstep:=false"], env)
    nodes = {"plant": plant, "controller": controller, **profiles, "plant_realtime": realtime_plant}
    try:
        yield nodes
    finally:
        for process in nodes.values():
            process.kill_group()


def test_fuzzed_inputs_are_never_integrated_and_every_rejection_is_counted(graph_nodes):
    import rclpy
    from diagnostic_msgs.msg import DiagnosticArray
    from rclpy.executors import SingleThreadedExecutor
    from sensor_msgs.msg import JointState, Temperature

    from reactor_sim.ros.qos import DIAGNOSTICS_QOS, SAMPLE_QOS
    from reactor_sim.ros.stamps import sample_stamp_ns, set_stamp, stamp_ns

    plant, controller = graph_nodes["plant"], graph_nodes["controller"]
    rng = np.random.default_rng(5)
    u_values = fuzz.control_inputs(rng, SAMPLES)
    d_values = fuzz.disturbances(rng, SAMPLES)
    y_values = fuzz.temperatures(rng, SAMPLES, -50.0, 150.0)
    ys_values = fuzz.temperatures(rng, SAMPLES, 0.0, 100.0)

    with ros_context(DOMAIN_ID) as context:
        node = rclpy.create_node("fuzzer", context=context)
        executor = SingleThreadedExecutor(context=context)
        executor.add_node(node)
        temperature_of: dict[int, float] = {}
        u_of: dict[int, float] = {}
        counts = {"plant": {}, "controller": {}}
        node.create_subscription(Temperature, f"/fz{SESSION}_plant/temperature",
                                 lambda m: temperature_of.setdefault(stamp_ns(m.header.stamp), m.temperature),
                                 SAMPLE_QOS)
        node.create_subscription(JointState, f"/fz{SESSION}_controller/control_input",
                                 lambda m: u_of.setdefault(stamp_ns(m.header.stamp), m.position[0]), SAMPLE_QOS)
        for name in counts:
            node.create_subscription(DiagnosticArray, "/diagnostics", lambda m, name=name: counts[name].update(
                diagnostics_counts(m, f"fz{SESSION}_{name}")), DIAGNOSTICS_QOS)
        u_pub = node.create_publisher(JointState, f"/fz{SESSION}_plant/control_input", SAMPLE_QOS)
        d_pub = node.create_publisher(JointState, f"/fz{SESSION}_plant/disturbance", SAMPLE_QOS)
        y_pub = node.create_publisher(Temperature, f"/fz{SESSION}_controller/temperature", SAMPLE_QOS)
        ys_pub = node.create_publisher(Temperature, f"/fz{SESSION}_controller/setpoint", SAMPLE_QOS)

        def spin(timeout):
            executor.spin_once(timeout_sec=timeout)

        assert wait_until(lambda: (u_pub.get_subscription_count() and d_pub.get_subscription_count()
                                   and y_pub.get_subscription_count() and ys_pub.get_subscription_count()
                                   and 0 in temperature_of), 30.0, spin=spin), "nodes did not connect"
        started = time.monotonic()
        u_msg, d_msg = JointState(name=["u"]), JointState(name=["d"])
        y_msg, ys_msg = Temperature(), Temperature()
        for k in range(SAMPLES):
            stamp = sample_stamp_ns(k, H)
            for msg in (u_msg, d_msg, y_msg, ys_msg):
                set_stamp(msg.header.stamp, stamp)
            d_msg.position = list(d_values[k].position)
            u_msg.position = list(u_values[k].position)
            ys_msg.temperature = ys_values[k]
            y_msg.temperature = y_values[k]
            d_pub.publish(d_msg)
            u_pub.publish(u_msg)
            ys_pub.publish(ys_msg)
            y_pub.publish(y_msg)
            next_stamp = sample_stamp_ns(k + 1, H)
            assert wait_until(lambda: next_stamp in temperature_of and stamp in u_of, 10.0, interval=0.01,
                              spin=spin), f"no answer to sample {k}"
        elapsed = time.monotonic() - started

        u_kinds, d_kinds = fuzz.kind_counts(u_values), fuzz.kind_counts(d_values)
        expected = {
            "plant": {"rejected_control_input_nonfinite": u_kinds["nonfinite"] + u_kinds["malformed"],
                      "clamped_control_input": u_kinds["out_of_range"],
                      "rejected_disturbance_nonfinite": d_kinds["nonfinite"] + d_kinds["malformed"]},
            "controller": {"rejected_temperature_nonfinite": sum(not math.isfinite(v) for v in y_values),
                           "rejected_setpoint_nonfinite": sum(not math.isfinite(v) for v in ys_values)}}

        def counts_match():
            return all(counts[name].get(key) == value for name in expected for key, value in expected[name].items())

        wait_until(counts_match, 5.0, spin=spin)
        node.destroy_node()
        executor.shutdown()
    print(f"{SAMPLES} samples of 4 fuzzed topics in {elapsed:.1f} s; counts {counts}")
    for name in expected:
        for key, value in expected[name].items():
            assert counts[name].get(key) == value, (name, key, counts[name])
    assert plant.alive() and controller.alive()

    # the plant integrated exactly the clamped / held values
    params = ReactorParameters()
    applied_u = fuzz.applied_control_inputs(u_values)
    applied_d = fuzz.applied_disturbances(d_values)
    x = np.array([0.0, 0.0, 25.0])
    offline = [x[2]]
    for k in range(SAMPLES):
        x = rk4_step(x, applied_u[k], applied_d[k], H, params)
        offline.append(float(x[2]))
    graph = [temperature_of[sample_stamp_ns(k, H)] for k in range(SAMPLES + 1)]
    assert np.all(np.isfinite(graph))
    assert np.max(np.abs(np.array(graph) - np.array(offline))) == 0.0

    # the controller computed only with finite values (held setpoint; held u for a non-finite temperature)
    law = Controller("pid", GAINS, H)
    held_ys = fuzz.held_finite(ys_values)
    expected_u, u = [], None
    for k in range(SAMPLES):
        if math.isfinite(y_values[k]):
            if law.last is None:
                law.reset(held_ys[k], y_values[k], integral=0.0)
            u = float(law.update(held_ys[k], y_values[k]).u)
        expected_u.append(u)
    got_u = [u_of[sample_stamp_ns(k, H)] for k in range(SAMPLES)]
    assert all(0.0 <= v <= 1.0 for v in got_u)
    assert got_u == expected_u

    # the warnings are throttled (reactor_sim.ros.diagnostics.WARN_THROTTLE_S = 5 s per message site)
    warnings = len(re.findall(r"WARN.*control_input", plant.output()))
    assert 1 <= warnings <= 2 * (elapsed / 5.0 + 1), warnings


def test_fuzzed_clock_never_stops_the_profile_nodes(graph_nodes):
    """
    The setpoint and disturbance nodes take /clock ticks with any stamp and still answer a normal tick.

    CLOCK_TICKS /clock ticks with any stamp (negative, beyond int32 seconds after the lookahead, backwards) to the
    setpoint and disturbance nodes: they stay up and still answer a normal tick with the profile's value.
    """
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from rosgraph_msgs.msg import Clock
    from sensor_msgs.msg import JointState, Temperature

    from rclpy.qos import QoSProfile

    from reactor_sim.ros.qos import CLOCK_QOS
    from reactor_sim.ros.stamps import sample_stamp_ns, set_stamp, stamp_ns

    rng = np.random.default_rng(7)
    with ros_context(DOMAIN_ID) as context:
        node = rclpy.create_node("clock_fuzzer", context=context)
        executor = SingleThreadedExecutor(context=context)
        executor.add_node(node)
        values = {"setpoint": {}, "disturbance": {}}
        newest_only = QoSProfile(depth=10)  # the answers to 10 000 fuzzed ticks need not all be taken
        node.create_subscription(Temperature, f"/fz{SESSION}_setpoint/setpoint",
                                 lambda m: values["setpoint"].update({stamp_ns(m.header.stamp): m.temperature}),
                                 newest_only)
        node.create_subscription(JointState, f"/fz{SESSION}_disturbance/disturbance",
                                 lambda m: values["disturbance"].update({stamp_ns(m.header.stamp): m.position[0]}),
                                 newest_only)
        publishers = [node.create_publisher(Clock, f"/fz{SESSION}_{name}/clock", CLOCK_QOS) for name in values]
        assert wait_until(lambda: all(p.get_subscription_count() for p in publishers), 30.0,
                          spin=spin_for(executor))
        clock = Clock()
        for i in range(CLOCK_TICKS):
            clock.clock.sec = int(rng.integers(-2**31, 2**31))
            clock.clock.nanosec = int(rng.integers(0, 2**32))
            for publisher in publishers:
                publisher.publish(clock)
            if i % 200 == 0:
                executor.spin_once(timeout_sec=0.01)
        final = sample_stamp_ns(40, H)
        set_stamp(clock.clock, final)

        def answered():
            for publisher in publishers:
                publisher.publish(clock)
            return all(final in v for v in values.values())

        assert wait_until(answered, 20.0, interval=0.2, spin=spin_for(executor))
        node.destroy_node()
        executor.shutdown()
    assert graph_nodes["setpoint"].alive(), graph_nodes["setpoint"].output()[-2000:]
    assert graph_nodes["disturbance"].alive(), graph_nodes["disturbance"].output()[-2000:]
    assert values["setpoint"][final] == 50.0 and values["disturbance"][final] == 50.0


PARAMETER_VALUES_PER_NODE = 2500
#: the only non-finite parameter values that mean something: no end, no limit, a linear integral (NPID σ),
#: a valve with no rate limit.
MEANINGFUL_INFINITIES = {("end_time", math.inf), ("safety_limit", math.inf), ("sigma", math.inf),
                         ("rate_limit", math.inf)}


def parameter_value_equal(a, b) -> bool:
    if isinstance(a, float) and isinstance(b, float) and math.isnan(a) and math.isnan(b):
        return True
    if isinstance(a, (list, tuple)) or isinstance(b, (list, tuple)):
        return len(a) == len(b) and all(parameter_value_equal(x, y) for x, y in zip(a, b))
    return a == b


@pytest.mark.parametrize("process", ["plant_realtime", "controller", "setpoint", "disturbance"])
def test_fuzzed_parameters_are_rejected_with_a_reason_and_change_nothing(graph_nodes, process):
    """
    Fuzzed parameter values are each refused with a reason, counted, and change nothing.

    2 500 random values (every type, NaN, ±inf, negative, huge, unknown names of profiles and laws) to random parameters
    of each node (10 000 over the four), through the SetParameters service ("ros2 param set"): every rejection comes
    back successful=false with a reason that names the parameter and is counted in the node's diagnostics
    (rejected_parameter_changes equals the refusals the caller saw); afterwards each parameter holds the last value
    accepted (the node kept its previous valid configuration), and the node is up. The plant runs in real time here: in
    lockstep, alone, it would (rightly) stop once a fuzzed controller_timeout passes without a controller.
    """
    name = process.split("_")[0]
    import rclpy
    from diagnostic_msgs.msg import DiagnosticArray
    from rcl_interfaces.srv import GetParameters, ListParameters, SetParameters
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.parameter import Parameter, parameter_value_to_python

    from reactor_sim.ros.qos import DIAGNOSTICS_QOS

    rng = np.random.default_rng(sum(map(ord, name)))
    with ros_context(DOMAIN_ID) as context:
        node = rclpy.create_node("parameter_fuzzer", context=context)
        executor = SingleThreadedExecutor(context=context)
        executor.add_node(node)

        def call(service, request):
            client = clients[service]
            assert client.wait_for_service(timeout_sec=30.0), f"{service} not available"
            future = client.call_async(request)
            executor.spin_until_future_complete(future, timeout_sec=30.0)
            assert future.done(), f"{service} did not answer"
            return future.result()

        counted = {}
        node.create_subscription(DiagnosticArray, "/diagnostics",
                                 lambda m: counted.update(diagnostics_counts(m, f"fz{SESSION}_{process}")),
                                 DIAGNOSTICS_QOS)
        prefix = f"/fz{SESSION}_{process}/{name}"
        clients = {service: node.create_client(kind, f"{prefix}/{service}") for service, kind in
                   (("list_parameters", ListParameters), ("set_parameters", SetParameters),
                    ("get_parameters", GetParameters))}
        names = sorted(call("list_parameters", ListParameters.Request()).result.names)

        def current() -> dict:
            """Each parameter's value (one call each: the service answers nothing for a list holding an unset one)."""
            out = {}
            for n in names:
                got = call("get_parameters", GetParameters.Request(names=[n])).values
                out[n] = parameter_value_to_python(got[0]) if got else None
            return out

        last_accepted = current()
        values = fuzz.parameter_values(rng, PARAMETER_VALUES_PER_NODE)
        targets = [names[int(i)] for i in rng.integers(0, len(names), len(values))]
        rejected = accepted = 0
        accepted_nonfinite = set()
        for start in range(0, len(values), 250):
            batch = [Parameter(target, value=value) for target, value in
                     zip(targets[start:start + 250], values[start:start + 250])]
            results = call("set_parameters", SetParameters.Request(
                parameters=[p.to_parameter_msg() for p in batch])).results
            assert len(results) == len(batch)
            for parameter, result in zip(batch, results):
                if result.successful:
                    accepted += 1
                    last_accepted[parameter.name] = parameter.value
                    if isinstance(parameter.value, float) and not math.isfinite(parameter.value):
                        accepted_nonfinite.add((parameter.name, parameter.value))
                else:
                    rejected += 1
                    assert parameter.name in result.reason or result.reason.startswith("Wrong parameter type"), \
                        (parameter.name, parameter.value, result.reason)
        final = current()
        wait_until(lambda: counted.get("rejected_parameter_changes") == rejected, 5.0,
                   spin=spin_for(executor))
        node.destroy_node()
        executor.shutdown()
    for n in names:
        assert parameter_value_equal(final[n], last_accepted[n]), (n, final[n], last_accepted[n])
    assert rejected + accepted == PARAMETER_VALUES_PER_NODE and rejected > accepted
    assert counted.get("rejected_parameter_changes") == rejected, counted
    print(f"{name}: {len(names)} parameters, {rejected} rejected, {accepted} accepted")
    assert accepted_nonfinite <= MEANINGFUL_INFINITIES, accepted_nonfinite
    assert graph_nodes[process].alive(), graph_nodes[process].output()[-3000:]
