"""
Every node of the interface table, started alone, has exactly the table's parameters and endpoints.

Each declares exactly the table's parameters (names, types, defaults, descriptors, as `ros2 param list/describe/get` see
them), refuses at run time every value the table's rule refuses, and has exactly the table's publishers, subscriptions
and services.
"""
from __future__ import annotations

import math
import os

import pytest

from reactor_control.loop import interface
from tests.rosgraph import NodeProcess, ros_context, ros_env, wait_until

pytestmark = pytest.mark.ros

DOMAIN_ID = 170
NAMESPACE = f"/interface_{os.getpid()}"
#: what rclpy declares and creates in every node by itself
ROS_PARAMETERS = {"use_sim_time", "start_type_description_service"}
ROS_TOPICS = {"/rosout", "/parameter_events"}
ROS_SERVICES = ("describe_parameters", "get_parameter_types", "get_parameters", "list_parameters",
                "set_parameters", "set_parameters_atomically", "get_type_description")
#: what a node needs to start (the cascade its reference), a plant that does not step, a live view on any free port
START_ARGUMENTS = {"cascade": ["-p", "product_reference:=[0.0,0.0,30.0,0.02]"], "plant": ["-p", "running:=false"],
                   "foxglove": ["-p", "port:=0"]}
#: nodes with parameter services (the recorder starts none: each costs every message a wait-set entry)
SERVED = [name for name in interface.NODES if name != "recorder"]


def resolved(topic: str) -> str:
    """
    Return a table topic as a node in NAMESPACE resolves it.

    /clock is remapped into the namespace; /diagnostics is every loop's.
    """
    return topic if topic == interface.DIAGNOSTICS_TOPIC else f"{NAMESPACE}/{topic.lstrip('/')}"


@pytest.fixture(scope="module")
def graph(tmp_path_factory):
    import rclpy
    from rclpy.executors import SingleThreadedExecutor

    env = ros_env(DOMAIN_ID)
    bag = tmp_path_factory.mktemp("interface") / "bag"
    arguments = dict(START_ARGUMENTS, recorder=["-p", f"bag_dir:={bag}"])
    processes = {name: NodeProcess.start([name, "--ros-args", "-r", f"__ns:={NAMESPACE}", *arguments.get(name, [])],
                                         env) for name in interface.NODES}
    try:
        with ros_context(DOMAIN_ID) as context:
            node = rclpy.create_node("interface_probe", context=context)
            executor = SingleThreadedExecutor(context=context)
            executor.add_node(node)
            started = wait_until(lambda: set(interface.NODES) <= set(node.get_node_names()), 90.0)
            assert started, {name: p.output() for name, p in processes.items()}
            yield node, executor, processes
            executor.shutdown()
            node.destroy_node()
    finally:
        for process in processes.values():
            process.kill_group()


def call(node, executor, kind, service, request):
    client = node.create_client(kind, service)
    assert client.wait_for_service(timeout_sec=60.0), service
    future = client.call_async(request)
    executor.spin_until_future_complete(future, timeout_sec=30.0)
    node.destroy_client(client)
    return future.result()


def python_value(value):
    from rclpy.parameter import parameter_value_to_python

    got = parameter_value_to_python(value)
    return list(got) if isinstance(got, (list, tuple)) or hasattr(got, "tolist") else got


@pytest.mark.parametrize("name", SERVED)
def test_declared_parameters_are_exactly_the_table(graph, name):
    from rcl_interfaces.msg import ParameterType
    from rcl_interfaces.srv import DescribeParameters, GetParameters, ListParameters

    node, executor, _ = graph
    prefix = f"{NAMESPACE}/{name}"
    listed = set(call(node, executor, ListParameters, f"{prefix}/list_parameters",
                      ListParameters.Request()).result.names)
    entries = {entry.name: entry for entry in interface.NODES[name]}
    assert listed - ROS_PARAMETERS == set(entries)
    names = sorted(entries)
    described = call(node, executor, DescribeParameters, f"{prefix}/describe_parameters",
                     DescribeParameters.Request(names=names)).descriptors
    values = call(node, executor, GetParameters, f"{prefix}/get_parameters", GetParameters.Request(names=names)).values
    given = " ".join(START_ARGUMENTS.get(name, []))
    for descriptor, value in zip(described, values):
        entry = entries[descriptor.name]
        assert descriptor.type == getattr(ParameterType, f"PARAMETER_{entry.type.upper()}"), entry.name
        assert (descriptor.description, descriptor.read_only) == (entry.description, entry.read_only), entry.name
        assert descriptor.additional_constraints == entry.constraints, entry.name
        ranges = [(r.from_value, r.to_value) for r in (*descriptor.floating_point_range, *descriptor.integer_range)]
        assert ranges == ([entry.descriptor_range] if entry.descriptor_range else []), entry.name
        if f"{entry.name}:=" in given:
            continue
        if isinstance(entry.default, float) and math.isnan(entry.default):
            assert math.isnan(python_value(value)), entry.name
        else:
            assert python_value(value) == entry.default, entry.name


def refused_values(entry) -> list:
    """
    Values of the right type that the entry's rule refuses.

    Beyond each bound, an open bound itself, infinities where finite, NaN where ranged, a choice that is none.
    """
    if entry.choices:
        return ["no_such_choice"]
    if entry.type == "integer":
        return [v for v in (None if entry.low is None else entry.low - 1,
                            None if entry.high is None else entry.high + 1) if v is not None]
    if entry.type != "double":
        return []
    values = []
    if entry.low is not None:
        values.append(entry.low if entry.above else entry.low - max(1.0, abs(entry.low)) * 1e-3)
        values.append(-math.inf)
    if entry.high is not None:
        values.append(entry.high + max(1.0, abs(entry.high)) * 1e-3)
    if entry.finite:
        values.append(math.inf)
    if entry.low is not None or entry.high is not None or entry.finite:
        values.append(math.nan)
    return values


@pytest.mark.parametrize("name", SERVED)
def test_every_value_the_table_refuses_is_refused_at_run_time_and_changes_nothing(graph, name):
    from rcl_interfaces.srv import GetParameters, SetParameters
    from rclpy.parameter import Parameter

    node, executor, _ = graph
    prefix = f"{NAMESPACE}/{name}"
    live = [entry for entry in interface.NODES[name] if not entry.read_only and refused_values(entry)]
    cases = [(entry, value) for entry in live for value in refused_values(entry)]
    if not cases:
        pytest.skip(f"{name}: no live parameter with a rule")
    for entry, value in cases:
        assert entry.problem(value), (entry.name, value)
    before = call(node, executor, GetParameters, f"{prefix}/get_parameters",
                  GetParameters.Request(names=[entry.name for entry in live])).values
    results = call(node, executor, SetParameters, f"{prefix}/set_parameters", SetParameters.Request(
        parameters=[Parameter(entry.name, value=value).to_parameter_msg() for entry, value in cases])).results
    accepted = [(entry.name, value) for (entry, value), result in zip(cases, results) if result.successful]
    assert not accepted
    after = call(node, executor, GetParameters, f"{prefix}/get_parameters",
                 GetParameters.Request(names=[entry.name for entry in live])).values
    assert [python_value(v) for v in after] == [python_value(v) for v in before]


@pytest.mark.parametrize("name", list(interface.NODES))
def test_publishers_subscriptions_and_services_are_exactly_the_table(graph, name):
    from rcl_interfaces.srv import GetParameters
    from rclpy.qos import ReliabilityPolicy

    from reactor_sim.ros.qos import TOPIC_QOS

    node, executor, _ = graph
    expected_publishers = {(resolved(t.name), t.type) for t in interface.TOPICS if name in t.publishers}
    expected_subscriptions = {(resolved(t.name), t.type) for t in interface.TOPICS if name in t.subscribers}
    if name in SERVED:
        sim_time = call(node, executor, GetParameters, f"{NAMESPACE}/{name}/get_parameters",
                        GetParameters.Request(names=["use_sim_time"])).values[0].bool_value
        clock = next(t for t in interface.TOPICS if t.name == "/clock")
        if sim_time and name not in clock.publishers:   # rclpy's time source reads the sim time (the plant
            # hands the /clock it publishes to its time source: ros/sim_time.py, clock_in_hand)
            expected_subscriptions.add((resolved("/clock"), "rosgraph_msgs/msg/Clock"))

    def by_node(kind):
        return {(topic, types[0]) for topic, types in kind(name, NAMESPACE) if topic not in ROS_TOPICS}

    assert wait_until(lambda: by_node(node.get_publisher_names_and_types_by_node) == expected_publishers, 30.0), \
        (by_node(node.get_publisher_names_and_types_by_node), expected_publishers)
    if name != "recorder":  # the recorder subscribes to every topic it is given (interface.RECORDED_TOPICS)
        assert wait_until(lambda: by_node(node.get_subscriber_names_and_types_by_node) == expected_subscriptions,
                          30.0), (by_node(node.get_subscriber_names_and_types_by_node), expected_subscriptions)
    for topic, _ in expected_publishers:
        qos = TOPIC_QOS[topic.rsplit("/", 1)[-1]]
        offered = [info.qos_profile for info in node.get_publishers_info_by_topic(topic) if info.node_name == name]
        assert offered and all(
            (q.reliability, q.durability) == (qos.reliability, qos.durability) for q in offered), (topic, offered)
        assert qos.reliability == ReliabilityPolicy.RELIABLE
    expected_services = {(f"{NAMESPACE}/{name}/{s.name[2:]}", s.type) for s in interface.SERVICES if s.node == name}

    def services():
        return {(service, types[0]) for service, types in node.get_service_names_and_types_by_node(name, NAMESPACE)
                if service.rsplit("/", 1)[-1] not in ROS_SERVICES}

    assert wait_until(lambda: services() == expected_services, 30.0), (services(), expected_services)
