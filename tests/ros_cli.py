"""
What the ros2 command line does, with rclpy clients (the CLI itself is not installed in the tests).

    cli = Cli(context)
    cli.param_set("/plant", running=False)       # ros2 param set: SetParameters, one result per parameter
    text = cli.param_dump("/controller")          # ros2 param dump: ListParameters + GetParameters -> YAML
    cli.describe("/controller", "kp")              # ros2 param describe: DescribeParameters
    cli.service_call("/plant/reset", Trigger)      # ros2 service call
    publisher = cli.topic_publisher(JointState, "/disturbance")   # ros2 topic pub: default QoS (reliable, volatile, 10)
"""
from __future__ import annotations

import yaml

from tests.rosgraph import wait_until


class Cli:
    def __init__(self, context, name: str = "cli"):
        import rclpy
        from rclpy.executors import SingleThreadedExecutor

        self.node = rclpy.create_node(name, context=context)
        self.executor = SingleThreadedExecutor(context=context)
        self.executor.add_node(self.node)
        self.clients = {}

    def spin(self, seconds: float) -> None:
        self.executor.spin_once(timeout_sec=seconds)

    def wait(self, future, timeout: float = 30.0):
        self.executor.spin_until_future_complete(future, timeout_sec=timeout)
        assert future.done(), "no answer"
        return future.result()

    def parameters(self, node: str):
        from rclpy.parameter_client import AsyncParameterClient

        if node not in self.clients:
            self.clients[node] = AsyncParameterClient(self.node, node)
        client = self.clients[node]
        assert wait_until(client.services_are_ready, 60, spin=self.spin), f"{node}: no parameter services"
        return client

    def param_set(self, node: str, **values) -> list:
        """`ros2 param set NODE NAME VALUE` for each item, one call each: the results (successful, reason)."""
        from rclpy.parameter import Parameter

        client = self.parameters(node)
        return [self.wait(client.set_parameters([Parameter(name, value=value)])).results[0]
                for name, value in values.items()]

    def param_set_atomically(self, node: str, **values):
        from rclpy.parameter import Parameter

        client = self.parameters(node)
        return self.wait(client.set_parameters_atomically(
            [Parameter(name, value=value) for name, value in values.items()])).result

    def param_values(self, node: str) -> dict:
        """Every parameter's value as `ros2 param dump` collects them (None: not set)."""
        from rclpy.parameter import parameter_value_to_python

        client = self.parameters(node)
        names = sorted(self.wait(client.list_parameters()).result.names)
        values = self.wait(client.get_parameters(names)).values
        assert len(values) == len(names), f"{node}: GetParameters answered {len(values)} of {len(names)} names"
        return {name: parameter_value_to_python(value) for name, value in zip(names, values)}

    def param_dump(self, node: str) -> str:
        """Return the YAML `ros2 param dump NODE` prints."""
        return yaml.dump({node: {"ros__parameters": self.param_values(node)}}, default_flow_style=False)

    def param_load(self, node: str, text: str) -> list:
        """
        `ros2 param load NODE FILE` of a dump's text.

        ros2param sends each value as it reads str(value) back as YAML (so a dumped .inf arrives as the string 'inf'),
        one SetParameters call with every parameter.
        """
        from rcl_interfaces.msg import ParameterType, ParameterValue
        from rcl_interfaces.srv import SetParameters
        from rclpy.parameter import Parameter

        def guessed(value) -> ParameterValue:
            parsed = yaml.safe_load(str(value))
            kinds = {bool: ("BOOL", "bool_value"), int: ("INTEGER", "integer_value"), float: ("DOUBLE", "double_value"),
                     str: ("STRING", "string_value")}
            if type(parsed) in kinds:
                kind, field = kinds[type(parsed)]
                return ParameterValue(type=getattr(ParameterType, f"PARAMETER_{kind}"), **{field: parsed})
            if isinstance(parsed, list) and parsed and len({type(v) for v in parsed}) == 1 and type(parsed[0]) in kinds:
                kind, field = kinds[type(parsed[0])]
                return ParameterValue(type=getattr(ParameterType, f"PARAMETER_{kind}_ARRAY"),
                                      **{field.replace("_value", "_array_value"): parsed})
            return ParameterValue(type=ParameterType.PARAMETER_STRING, string_value=str(value))

        values = yaml.safe_load(text)[node]["ros__parameters"]
        request = SetParameters.Request(parameters=[Parameter(name).to_parameter_msg() for name in values])
        for message, value in zip(request.parameters, values.values()):
            message.value = guessed(value)
        client = self.node.create_client(SetParameters, f"{node}/set_parameters")
        assert wait_until(client.service_is_ready, 60, spin=self.spin), f"{node}/set_parameters not available"
        return self.wait(client.call_async(request)).results

    def describe(self, node: str, name: str):
        client = self.parameters(node)
        return self.wait(client.describe_parameters([name])).descriptors[0]

    def service_call(self, service: str, service_type, request=None):
        client = self.node.create_client(service_type, service)
        assert wait_until(client.service_is_ready, 60, spin=self.spin), f"{service} not available"
        return self.wait(client.call_async(request or service_type.Request()))

    def topic_publisher(self, msg_type, topic: str):
        """Return a publisher with `ros2 topic pub`'s default QoS (reliable, volatile, keep last 10)."""
        return self.node.create_publisher(msg_type, topic, 10)

    def close(self) -> None:
        self.executor.shutdown()
        self.node.destroy_node()
